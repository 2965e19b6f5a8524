"""The functional core stays pure, and the mock (the plant) never imports the controller or the estimator."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from .conftest import ROOT

PKG = ROOT / "src" / "funnelpilot"
SHELL_MODULES = {
    "socket",
    "time",
    "pymavlink",
    "subprocess",
    "threading",
    "asyncio",
    "argparse",
    "yaml",
    "os",
    "sys",
    "logging",
    "random",
    "matplotlib",
    "tqdm",
    "funnelpilot.mavlink",
    "funnelpilot.cli",
    "funnelpilot.config",
    "funnelpilot.sim",
    "datetime",
}


def imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize(
    "path", sorted((PKG / "control").glob("*.py")) + sorted((PKG / "vehicle").glob("*.py")), ids=lambda p: p.name
)
def test_core_imports_no_shell(path):
    bad = {n for n in imports(path) if any(n == s or n.startswith(s + ".") for s in SHELL_MODULES)}
    assert not bad, f"{path.name} imports {bad}"


def test_core_has_no_print_or_clock():
    for path in list((PKG / "control").glob("*.py")) + list((PKG / "vehicle").glob("*.py")):
        text = path.read_text()
        assert "print(" not in text and "perf_counter" not in text and "time.time" not in text, path.name


def test_mock_never_imports_the_controller():
    files = sorted((ROOT / "sitl_mock").rglob("*.py"))  # the flavours' rooms and the plants too
    assert files, "sitl_mock has no modules"
    for path in files:
        bad = {n for n in imports(path) if n.startswith("funnelpilot.control") or n.startswith("funnelpilot.mavlink")}
        assert not bad, f"{path.name} imports {bad}"

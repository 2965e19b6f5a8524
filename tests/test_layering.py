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


#: Standard-library modules whose classes are made to be subclassed but keep private state of their own in the
#: subclass's namespace, under names that change from one Python to the next (3.13's ``threading.Thread._handle``
#: took the name of the fake autopilot's dispatch method): own an instance (``threading.Thread(target=...)``)
#: instead of subclassing.
STDLIB_BASES = ("threading", "socketserver", "asyncio", "multiprocessing")


def _stdlib_bases(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    imported = {}  # a local name: the module it came from (``from threading import Thread``, ``import asyncio as a``)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {(a.asname or a.name).split(".")[0]: a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            imported |= {a.asname or a.name: node.module for a in node.names}
    found = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.ClassDef):
            continue
        for base in node.bases:
            root = base
            while isinstance(root, ast.Attribute):
                root = root.value
            module = imported.get(root.id, "") if isinstance(root, ast.Name) else ""
            if module.split(".")[0] in STDLIB_BASES:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} class {node.name}({ast.unparse(base)})")
    return found


def test_no_class_subclasses_a_stdlib_thread_server_or_event_loop_class():
    files = [p for d in ("src", "sitl_mock", "tests", "benchmarks") for p in sorted((ROOT / d).rglob("*.py"))]
    assert len(files) > 50
    found = [hit for path in files for hit in _stdlib_bases(path)]
    assert not found, found

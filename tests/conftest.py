"""Shared test helpers: the paper's scenario as a config dict, shortened for CI."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from funnelpilot.config import load_config

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared"


@pytest.fixture(scope="session")
def paper_cfg():
    return load_config(ROOT / "configs" / "paper.yaml")


@pytest.fixture
def short_paper(paper_cfg):
    cfg = copy.deepcopy(paper_cfg)
    cfg["scenario"]["duration_s"] = 3.0
    return cfg


def shared_path(*parts: str) -> Path:
    """A file under ../shared, or skip the test with the reason."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"{path} is absent (../shared holds the paper and the shared logs; a user's clone has none)")
    return path


def free_udp_port() -> int:
    """A loopback UDP port that was free a moment ago."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def mock_argv(flavor: str, target_port: int, *extra: str) -> list[str]:
    """The command line of the bundled mock in lockstep, bound to a free port, sending to ``target_port``."""
    import sys

    return [
        sys.executable,
        "-m",
        "sitl_mock",
        "--flavor",
        flavor,
        "--lockstep",
        "--bind",
        "127.0.0.1:0",
        "--target",
        f"127.0.0.1:{target_port}",
        *extra,
    ]


def start_mock(flavor: str, target_port: int, *extra: str):
    """Start the mock (``mock_argv``) and wait for its first line; returns the Popen (text pipes)."""
    import subprocess

    proc = subprocess.Popen(
        mock_argv(flavor, target_port, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )
    line = proc.stdout.readline()
    assert "listening on" in line, f"the mock did not start: {line!r}"
    return proc

"""Shared test helpers: the paper's scenario as a config dict, shortened for CI."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import pytest

from funnelpilot.config import load_config
from sitl_mock import process as mock_process
from sitl_mock.process import mock_argv  # noqa: F401 - re-exported for the tests

ROOT = Path(__file__).resolve().parents[1]
#: The paper and the shared logs: ../shared beside the clone, or $FUNNELPILOT_SHARED (a git worktree elsewhere)
SHARED = Path(os.environ.get("FUNNELPILOT_SHARED") or ROOT.parent / "shared")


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
        pytest.skip(
            f"{path} is absent (../shared, or $FUNNELPILOT_SHARED, holds the paper and the shared logs; a user's clone "
            "has none)"
        )
    return path


def free_udp_port() -> int:
    """A loopback UDP port that was free a moment ago."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_mock(flavor: str, target_port: int, *extra: str):
    """The mock in lockstep sending to ``target_port``, started and past its first line."""
    return mock_process.start(flavor, target_port, *extra, cwd=ROOT)


def cli_argv(*args: str) -> list[str]:
    """``python -m funnelpilot.cli ARGS``, the command as a user runs it, in this interpreter."""
    import sys

    return [sys.executable, "-m", "funnelpilot.cli", *args]


@pytest.fixture
def mock():
    """``mock(flavor, *args, clock="--lockstep")``: a ``python -m sitl_mock`` over the wire (``tests.test_mock.Mock``),
    closed after the test."""
    from tests.test_mock import Mock

    started = []

    def start(flavor: str, *extra: str, clock: str = "--lockstep") -> Mock:
        m = Mock(flavor, *extra, clock=clock)
        started.append(m)
        return m

    yield start
    for m in started:
        m.close()

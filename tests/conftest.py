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

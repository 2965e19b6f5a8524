"""The documents that say they hold the same text do."""

from __future__ import annotations

from pathlib import Path

DOCS = Path(__file__).resolve().parents[1] / "docs"


def _section(lines: list[str], start: str, end_prefix: str) -> list[str]:
    a = lines.index(start)
    b = next(i for i in range(a + 1, len(lines)) if lines[i].startswith(end_prefix))
    block = lines[a:b]
    while block and not block[-1].strip():
        block.pop()
    return block


def test_the_mocks_faults_and_safety_are_the_same_text_in_both_documents():
    """docs/safety.md says its section on the mock's faults "stands in docs/mock.md" (one heading level deeper)."""
    safety = (DOCS / "safety.md").read_text().splitlines()
    mock = (DOCS / "mock.md").read_text().splitlines()
    in_safety = [line.replace("#### ", "### ", 1) for line in _section(safety, "#### Link faults", "(The same text")]
    assert in_safety == _section(mock, "### Link faults", "## Layout")

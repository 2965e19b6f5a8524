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


def test_mock_doc_lists_every_parameter_the_flavours_serve():
    """docs/mock.md's parameter tables are ``sitl_mock.params.markdown_table`` of each flavour's declarations, as
    booted with the bundled config (regenerate them from it)."""
    from funnelpilot.config import load_config
    from sitl_mock.params import markdown_table
    from sitl_mock.settings import settings_from_config
    from sitl_mock.vehicle import default_params

    text = (DOCS / "mock.md").read_text()
    for flavor in ("px4", "ardupilot"):
        table = markdown_table(default_params(settings_from_config(load_config(None), flavor)).specs.values())
        assert table in text, f"docs/mock.md: the {flavor} parameter table is stale"

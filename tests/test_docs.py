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


def test_the_supported_pythons_are_the_same_in_the_readme_the_classifiers_and_ci():
    """README's "Python versions", pyproject.toml's classifiers and requires-python, and .ci/run's OLDEST and NEWEST
    (the interpreters CI runs besides the default one) name the same range."""
    import re

    root = DOCS.parent
    pyproject = (root / "pyproject.toml").read_text()  # no tomllib on 3.10
    classified = sorted(
        (int(a), int(b)) for a, b in re.findall(r'"Programming Language :: Python :: (\d+)\.(\d+)"', pyproject)
    )
    assert classified, "pyproject.toml: no Python classifiers"
    floor = re.search(r'^requires-python = ">=(\d+)\.(\d+)"', pyproject, re.M)
    assert floor and (int(floor[1]), int(floor[2])) == classified[0]
    assert classified == [(3, minor) for minor in range(classified[0][1], classified[-1][1] + 1)]  # no gap
    versions = [f"{major}.{minor}" for major, minor in classified]
    ci = (root / ".ci" / "run").read_text()
    assert re.search(r"^OLDEST=(\S+)", ci, re.M)[1] == versions[0]
    assert re.search(r"^NEWEST=(\S+)", ci, re.M)[1] == versions[-1]
    readme = (root / "README.md").read_text().splitlines()
    section = " ".join(_section(readme, "## Python versions", "## "))
    names = ", ".join(versions[:-1]) + " and " + versions[-1]
    assert f"Python {names} " in section, names

"""Configs are refused with a message naming the key and exit status 2; the sim command's outputs."""

from __future__ import annotations

import json
import subprocess

import pytest
import yaml

from funnelpilot.cli import main
from funnelpilot.config import ConfigError, load_config, validate

from .conftest import ROOT, cli_argv

PAPER = ROOT / "configs" / "paper.yaml"


def _paper_dict():
    return yaml.safe_load(PAPER.read_text())


def test_paper_config_holds_section5_and_table1():
    cfg = load_config(PAPER)
    sc, ctl = cfg["scenario"], cfg["controller"]
    assert cfg["plant"]["inertia"] == [0.16, 0.16, 0.32] and cfg["plant"]["inertia_uncertainty"] == [0.012] * 3
    assert sc["initial_attitude_deg"] == [-2, 3, 1] and sc["reference_deg"][0] == "15*sin(0.25*t)"
    assert ctl["usde"]["k"] == 0.01 and ctl["funnel"] == {"alpha_deg": 5.0, "l": 0.6, "gamma_deg": 0.3}
    assert ctl["gains"]["k_theta"] == [1, 1, 1] and ctl["gains"]["k_omega"] == [4, 4, 4]


def _set(d, dotted, value):
    *path, last = dotted.split(".")
    for p in path:
        d = d.setdefault(p, {})
    d[last] = value


@pytest.mark.parametrize(
    "key, value, named",
    [
        ("scenario.durations_s", 3, "scenario.durations_s"),
        ("controller.funnel.alpha_deg", 0.1, "controller.funnel.alpha_deg"),
        ("controller.usde.k", 0.0, "controller.usde.k"),
        ("controller.usde.k", -1, "controller.usde.k"),
        ("scenario.initial_attitude_deg", [-2, 3, 20], "scenario.initial_attitude_deg"),
        ("scenario.reference_deg", ["15*sin(x)", "0", "0"], "scenario.reference_deg[0]"),
        ("scenario.disturbance_deg_s2", ["__import__('os')", "0", "0"], "scenario.disturbance_deg_s2[0]"),
        ("plant.inertia", [0.1, "a", 0.2], "plant.inertia[1]"),
        ("controller.gains.k_omega", [4, 4], "controller.gains.k_omega"),
        ("scenario.model", "quadcopter", "scenario.model"),
        ("controller.hua2018", {"nonsense": 1}, "controller.hua2018.nonsense"),
    ],
)
def test_bad_config_is_refused_naming_the_key(tmp_path, capsys, key, value, named):
    d = _paper_dict()
    _set(d, key, value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(d))
    rc = main(["sim", "--config", str(path), "--compare", "--json"])
    err = capsys.readouterr()
    assert rc == 2
    assert named in err.err and err.out == ""  # refused before anything ran


@pytest.mark.parametrize("text", ["scenario: [unclosed", "- just\n- a list\n", "\x00\x01"])
def test_malformed_yaml_is_one_clear_line(tmp_path, capsys, text):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    assert main(["sim", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "config error" in err and str(path) in err


def test_a_json_config_is_the_same_settings_and_malformed_json_names_line_and_column(tmp_path, capsys):
    """JSON is YAML's flow style: a .json file holds the same settings (the demo hands the mock its config so);
    a malformed one is refused with the file, the line and the column named, exit status 2."""
    good = tmp_path / "paper.json"
    good.write_text(json.dumps(_paper_dict(), indent=1))
    assert load_config(good) == load_config("paper")
    bad = tmp_path / "bad.json"
    bad.write_text('{"scenario": {"duration_s": 1.0,\n  "dt_s": }}')
    with pytest.raises(ConfigError, match=r"bad.json: malformed JSON at line 2, column 11: Expecting value"):
        load_config(bad)
    assert main(["sim", "--config", str(bad)]) == 2
    assert "malformed JSON" in capsys.readouterr().err


def test_missing_file_and_missing_key():
    with pytest.raises(ConfigError, match="cannot read"):
        load_config("/nonexistent/x.yaml")
    d = _paper_dict()
    del d["scenario"]["reference_deg"]
    with pytest.raises(ConfigError, match="scenario.reference_deg: missing"):
        validate(d)


def test_sim_json_and_table_and_plots(tmp_path):
    d = _paper_dict()
    d["scenario"]["duration_s"] = 2.0
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(d))
    out = subprocess.run(
        cli_argv("sim", "--config", str(path), "--compare", "--json", "--plot", str(tmp_path / "figs")),
        capture_output=True,
        text=True,
        check=True,
    )
    obj = json.loads(out.stdout)
    assert obj["scenario"] == "paper"
    assert set(obj["controllers"]) == {"usde-funnel", "hua2018", "pid"}
    for c in obj["controllers"].values():
        assert isinstance(c["funnel_held"], bool)
        for axis in ("roll", "pitch", "yaw"):
            assert set(c["axes"][axis]) >= {
                "convergence_time_s",
                "tracking_std_deg",
                "tracking_rms_deg",
                "tracking_rms_whole_deg",
                "iae_u",
                "funnel_max_ratio",
            }
        assert c["tracking_window_s"] == [1.0, 2.0]  # the second half of the run
    assert obj["controllers"]["usde-funnel"]["funnel_held"] is True
    figs = sorted(p.name for p in (tmp_path / "figs").glob("*.png"))
    assert {
        "fig2_attitude_usde-funnel.png",
        "fig3_disturbance_usde-funnel.png",
        "fig4_funnel_usde-funnel.png",
        "fig5_inputs_usde-funnel.png",
        "fig6_errors_hua2018.png",
        "fig6_errors_pid.png",
    } <= set(figs)
    table = subprocess.run(
        cli_argv("sim", "--config", str(path), "--no-progress"),
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "Convergence time [s]" in table and "usde-funnel" in table and "Funnel held" in table


def test_parameter_doc_is_generated_from_the_schema():
    from funnelpilot.config import parameter_table

    text = (ROOT / "docs" / "parameters.md").read_text()
    assert parameter_table() in text, "docs/parameters.md is stale: regenerate it from funnelpilot.config"

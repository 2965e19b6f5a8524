"""The plant contract without JSBSim: the rigid-body plant on its test rig, the selection and its errors."""

from __future__ import annotations

import copy
import sys

import pytest

from funnelpilot.cli import main as cli_main
from funnelpilot.config import ConfigError, load_config, validate
from sitl_mock.__main__ import main as mock_main
from sitl_mock.plants import Translation, require
from sitl_mock.settings import PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle


@pytest.fixture(scope="module")
def demo_cfg():
    return load_config(None)


def with_mock(cfg, **keys):
    cfg = copy.deepcopy(cfg)
    cfg["mock"].update(keys)
    return validate(cfg, "demo")


def test_the_rigid_body_is_on_a_test_rig_at_a_fixed_point(demo_cfg):
    v = MockVehicle(settings_from_config(demo_cfg, PX4, armed_at_boot=True))
    assert v.plant.name == "rigid-body"
    rig = Translation((0.0, 0.0, -10.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), False)
    for _ in range(50):
        v.step()
        assert v.translation == rig
    high = MockVehicle(settings_from_config(with_mock(demo_cfg, rig_height_m=3.5), PX4))
    assert high.translation.position_ned_m == (0.0, 0.0, -3.5)


def test_a_plant_key_is_checked_and_wind_is_refused_on_the_rigid_body(demo_cfg):
    bad = copy.deepcopy(demo_cfg)
    bad["mock"]["plant"] = "rotorpy"
    with pytest.raises(ConfigError, match=r"mock\.plant: must be one of rigid-body, jsbsim-f450"):
        validate(bad, "demo")
    for key, value in (
        ("wind_ned_m_s", [3.0, 0.0, 0.0]),
        ("gust_ned_m_s", ["0", "sin(t)", "0"]),
        ("turbulence", {"severity": 3, "wind_20ft_m_s": 5.0}),
    ):
        with pytest.raises(ConfigError, match=rf"mock\.{key}.*needs mock.plant jsbsim-f450"):
            settings_from_config(with_mock(demo_cfg, **{key: value}), PX4)
    with pytest.raises(ConfigError, match=r"mock\.airframe: px4-sih-quadx is a vehicle of the rigid-body plant"):
        settings_from_config(with_mock(demo_cfg, plant="jsbsim-f450", airframe="px4-sih-quadx"), PX4)


def test_a_missing_jsbsim_names_the_extra_to_install(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "jsbsim", None)  # as if it were not installed: find_spec finds nothing
    require("rigid-body")  # needs nothing
    with pytest.raises(ConfigError, match=r"mock\.plant: jsbsim-f450 needs the 'jsbsim' package.*\.\[plant\]"):
        require("jsbsim-f450")
    assert mock_main(["--plant", "jsbsim-f450", "--bind", "127.0.0.1:0", "--target", "none"]) == 2
    err = capsys.readouterr().err
    assert "sitl_mock: error: --plant: jsbsim-f450 needs the 'jsbsim' package" in err and ".[plant]" in err
    assert cli_main(["demo", "--plant", "jsbsim-f450"]) == 2  # before anything starts
    assert "config error: --plant: jsbsim-f450 needs the 'jsbsim' package" in capsys.readouterr().err

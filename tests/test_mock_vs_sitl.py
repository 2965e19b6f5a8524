"""The mock beside the real SITLs (issue 16, part 2; the table in docs/mock.md; ``benchmarks/mock_vs_sitl.py``).

The client of before issue 16 (mapping (M1)/(M2), the USDE fed u_applied) flown on the mock's flavours with the
configs of the three SITL flights in ``../shared/sitl/``, on the mock's airframes of those SITLs: it must show what
ArduPilot 4.5 and PX4 1.17 showed (a yaw limit cycle with the command at its limit most of the time; roll and pitch
tracking of the order of SITL's; the milder cycle with ATC_ACCEL_Y_MAX 0). Then today's client on the same: the
funnel held, no step at a rate limit. The flights are in-process (the mock's vehicle and the law, one ATTITUDE
answered per step: what the lockstep does over UDP), 20 s each.
"""

from __future__ import annotations

import importlib.util

import pytest

from tests.conftest import ROOT, SHARED, shared_path


def _module():
    spec = importlib.util.spec_from_file_location("mock_vs_sitl", ROOT / "benchmarks" / "mock_vs_sitl.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MODULE = _module()
#: The SITL flights' figures (``../shared/sitl/README.md`` and their logs), for a clone without ../shared:
#: (tracking std r/p/y [deg], yaw at its limit after 1 s)
SITL = {
    "arducopter-4.5-air-nogps": ((0.77, 0.85, 10.89), 0.81),
    "arducopter-4.5-nogps-yawaccel0": ((0.27, 0.31, 1.41), 0.61),
    "px4-1.17-sih-air": ((0.22, 0.19, 1.34), 0.51),
}


@pytest.fixture(scope="module")
def legacy():
    return MODULE.compare(SHARED if SHARED.is_dir() else None, "legacy")


@pytest.mark.parametrize("name", list(SITL))
def test_the_old_client_on_the_mock_shows_what_the_sitl_showed(legacy, name):
    mock = legacy[name]["mock"]
    std, yaw_at_limit = SITL[name]
    assert mock["at_limit"][0] == mock["at_limit"][1] == 0.0  # roll and pitch never at their limit, as in SITL
    assert abs(mock["at_limit"][2] - yaw_at_limit) < 0.08, mock["at_limit"]  # measured 81, 60, 50 %
    for axis in range(3):
        assert 0.5 * std[axis] <= mock["tracking_std_deg"][axis] <= 2.0 * std[axis], (axis, mock, std)
    assert max(mock["funnel_ratio"]) >= 0.97  # the law's own funnel restarted: the configured one not held


@pytest.mark.parametrize("name", list(SITL))
def test_the_sitl_figures_are_the_logs(legacy, name):
    """The figures above, read off the SITL flights' logs (when ../shared is there)."""
    shared_path("sitl", name, "client.tlog")
    sitl = legacy[name]["sitl"]
    std, yaw_at_limit = SITL[name]
    assert sitl["tracking_std_deg"] == pytest.approx(std, abs=0.01)
    assert sitl["at_limit"][2] == pytest.approx(yaw_at_limit, abs=0.01)


@pytest.mark.parametrize("name", list(SITL))
def test_todays_client_holds_the_funnel_on_the_same_mock(name):
    flavor, airframe, params = MODULE.FLIGHTS[name]
    cfg = MODULE.flight_config(SHARED if SHARED.is_dir() else None, name)
    mock = MODULE.mock_flight(cfg, flavor, airframe, params, client="interface")
    assert max(mock["at_limit"]) == 0.0
    assert max(mock["funnel_ratio"]) < 0.95, mock["funnel_ratio"]  # measured 0.88, 0.89, 0.65 (roll)
    assert mock["tracking_std_deg"][2] < 0.2  # yaw: 0.08-0.10 deg, against 1.1-9.5 deg before

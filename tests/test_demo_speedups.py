"""What the demo's speed-ups must not change: the streams of the lazily made generators, the CRC shortcut, the
rate loop on non-finite samples, and the rate mapping on a NaN command."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from funnelpilot.config import load_config
from funnelpilot.control.rate_mapping import body_rate_setpoint, thrust_setpoint
from funnelpilot.mavlink import codec
from funnelpilot.vehicle.rate_loop import RateLoop
from sitl_mock import wire
from sitl_mock.faults import FaultSettings, LinkFaults
from sitl_mock.settings import PX4, settings_from_config
from sitl_mock.vehicle import MockVehicle


def test_the_lazy_generators_draw_the_streams_of_the_seed():
    """The mock's generators are made at the first draw, from the same seed sequences as before."""
    v = MockVehicle(settings_from_config(load_config(None), PX4, loss_ratio=0.3, seed=5))
    noise, out, inn = (np.random.default_rng(s) for s in np.random.SeedSequence(5).spawn(3))
    assert [v.drop_outgoing() for _ in range(40)] == [bool(out.random() < 0.3) for _ in range(40)]
    assert [v.drop_incoming() for _ in range(40)] == [bool(inn.random() < 0.3) for _ in range(40)]
    faults = LinkFaults(FaultSettings(jitter_s=0.01, duplicate_ratio=0.5, seed=7))
    jitter, _, dup = (np.random.default_rng(s) for s in np.random.SeedSequence([7, 0xFA17]).spawn(3))
    for _ in range(20):
        out_ = faults.schedule(b"x", ("127.0.0.1", 1), 0.0)
        delay = float(jitter.random()) * 0.01
        assert out_[0][0] == pytest.approx(delay, abs=0.0)
        assert len(out_) == (2 if dup.random() < 0.5 else 1)


def test_the_crc_shortcut_is_pymavlinks_x25crc():
    rng = np.random.default_rng(0)
    for n in (0, 1, 9, 38, 280):
        body = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        for extra in (b"\x27", b"\xfe"):
            want = mavlink.x25crc(body + extra).crc
            assert codec._crc(body, extra) == want and wire._crc(body, extra) == want


def test_the_rate_loop_keeps_its_integral_over_a_non_finite_sample():
    for ff, inf_out in ((0.0, math.nan), (0.1, 1.0)):  # FF 0 times an infinite setpoint is NaN, as in PX4's sum
        loop = RateLoop(ff=ff)
        for _ in range(5):
            loop.update(np.array([0.5, -0.5, 0.2]), np.zeros(3), 0.004)
        integral = loop.integral.copy()
        with np.errstate(invalid="ignore"):
            out = loop.update(np.array([np.nan, -0.5, np.inf]), np.zeros(3), 0.004)
        assert math.isnan(out[0]) and (out[2] == inf_out or math.isnan(inf_out) and math.isnan(out[2]))
        assert loop.integral[0] == integral[0] and loop.integral[2] == integral[2]  # not integrated
        assert loop.integral[1] != integral[1]


def test_the_rate_mapping_on_a_nan_command_and_the_thrust_clip():
    euler, omega = np.array([0.1, -0.2, 0.3]), np.zeros(3)
    limit = np.deg2rad([220.0, 220.0, 200.0])
    omega_sp, u_applied = body_rate_setpoint(euler, omega, np.array([np.nan, 1.0, 0.0]), [0.07, 0.07, 0.3], limit)
    assert np.isnan(omega_sp[0]) and np.isnan(u_applied).any()  # NaN is not "nothing clipped"
    with pytest.raises(ValueError, match="rate limit"):
        body_rate_setpoint(euler, omega, np.zeros(3), [0.07, 0.07, 0.3], [1.0, np.nan, 1.0])
    assert thrust_setpoint(np.array([0.0, 0.0, 0.0]), 0.5) == 0.5
    assert thrust_setpoint(np.array([1.4, 0.0, 0.0]), 0.9) == 1.0  # floored cosine, then clipped
    assert type(thrust_setpoint(np.zeros(3), 0.5)) is float

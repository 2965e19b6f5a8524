"""The one contract, run over every controller: reset/step/status, shapes, refusals, time not advancing."""

from __future__ import annotations

import numpy as np
import pytest

from funnelpilot.scenario import CONTROLLERS, build_controller
from funnelpilot.types import Command, Reference, VehicleState

DEG = np.pi / 180


def _ref(shape=(3,)):
    z = np.zeros(shape)
    return Reference(z, z, z)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_contract(name, paper_cfg):
    ctl = build_controller(name, paper_cfg)
    assert ctl.name == name
    s = VehicleState(np.zeros(3), np.zeros(3))
    ctl.reset(0.0, s, _ref())
    cmd = ctl.step(0.001, s, _ref())
    assert isinstance(cmd, Command) and cmd.torque_nm.shape == (3,) and cmd.euler_accel_rad_s2.shape == (3,)
    np.testing.assert_allclose(cmd.torque_nm, 0.0, atol=1e-12)  # all zero in, zero out
    tilted = VehicleState(DEG * np.array([3.0, -2.0, 1.0]), np.array([0.1, 0.0, -0.1]))
    cmd = ctl.step(0.002, tilted, _ref())
    assert np.all(np.isfinite(cmd.torque_nm)) and np.any(cmd.torque_nm != 0)
    st = ctl.status()
    assert {"e", "u", "rejected"} <= set(st)
    np.testing.assert_allclose(st["e"], tilted.euler_rad)
    bad = ctl.step(0.003, VehicleState(np.array([np.nan, 0, 0]), np.zeros(3)), _ref())
    assert bad is cmd and int(ctl.status()["rejected"]) == 1


@pytest.mark.parametrize("name", CONTROLLERS)
def test_batch_shape_and_first_column_equals_single(name, paper_cfg):
    n = 5
    rng = np.random.default_rng(0)
    e0 = DEG * rng.uniform(-3, 3, (3, n))
    batch, single = build_controller(name, paper_cfg), build_controller(name, paper_cfg)
    sb, s1 = VehicleState(e0, np.zeros((3, n))), VehicleState(e0[:, 0].copy(), np.zeros(3))
    batch.reset(0.0, sb, _ref((3, 1)))
    single.reset(0.0, s1, _ref())
    for k in range(1, 20):
        cb = batch.step(k * 0.001, sb, _ref((3, 1)))
        c1 = single.step(k * 0.001, s1, _ref())
    assert cb.torque_nm.shape == (3, n)
    np.testing.assert_allclose(cb.torque_nm[:, 0], c1.torque_nm, rtol=1e-10, atol=1e-14)

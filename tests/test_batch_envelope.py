"""The envelope of docs/reproduction.md ("The funnel over the randomised batch"): inside which initial errors the
paper's law (w = 0) keeps the funnel over ``benchmarks/batch.py``'s randomisation, the named runs outside it, and
the cross term (w = 1 deg/s^2) holding those. Run i of the batch is column i % 500 of ``sim.randomised(cfg, 500,
seed=1000 + i // 500)``. Every breach of the batch happens in the first 0.6 s, so 1.5 s runs decide each case."""

from __future__ import annotations

import itertools

import numpy as np

from funnelpilot.config import load_config
from funnelpilot.sim import nominal_start_condition, randomised, simulate_variants
from funnelpilot.types import VehicleState
from funnelpilot.units import DEG

#: As docs/reproduction.md names them: runs outside the envelope (roll e(0)/(alpha + gamma) -0.786, -0.795,
#: -0.796, -0.739), the one run in the band between its edges (64: -0.7384, which leaves), and the three runs inside
#: it nearest its edge (-0.7355, -0.7333, -0.7330).
OUTSIDE = (30, 175, 846, 904)
IN_BAND = (64,)
INSIDE_NEAR_EDGE = (805, 676, 964)
#: The envelope's edges, as fractions of alpha + gamma: roll behind the reference, pitch and yaw either way.
ROLL_HOLDS, ROLL_LEAVES = -0.736, -0.739
PITCH_YAW_HOLDS, PITCH_YAW_LEAVES = 0.90, 0.911
NAMED = (OUTSIDE, IN_BAND, INSIDE_NEAR_EDGE)


def _config(duration_s: float = 1.5, cross_deg_s2: float = 0.0) -> dict:
    cfg = load_config("paper")
    cfg["scenario"]["duration_s"] = duration_s
    cfg["controller"]["gains"]["cross_term_deg_s2"] = cross_deg_s2
    return cfg


def _batch_runs(cfg: dict, runs) -> tuple[np.ndarray, np.ndarray, VehicleState]:
    blocks = {seed: randomised(cfg, 500, seed) for seed in {1000 + i // 500 for i in runs}}
    cols = [(blocks[1000 + i // 500], i % 500) for i in runs]
    j_star, amp = (np.stack([b[k][:, c] for b, c in cols], axis=1) for k in (0, 1))
    euler = np.stack([b[2].euler_rad[:, c] for b, c in cols], axis=1)
    return j_star, amp, VehicleState(euler, np.zeros_like(euler))


def _made_runs(fractions: list, j_star_scale: list, amp: list) -> tuple[np.ndarray, np.ndarray, VehicleState]:
    """Runs from initial errors e(0) = fraction (alpha + gamma) about r(0) = (0, 5, 5) deg, at rest."""
    e0 = np.array(fractions, dtype=float).T * 5.3 * DEG
    euler = np.array([0.0, 5.0, 5.0])[:, None] * DEG + e0
    return 0.012 * np.array(j_star_scale, float).T, np.array(amp, float).T, VehicleState(euler, np.zeros_like(euler))


def _join(*parts):
    return (
        np.concatenate([p[0] for p in parts], axis=1),
        np.concatenate([p[1] for p in parts], axis=1),
        VehicleState(
            *(np.concatenate([getattr(p[2], k) for p in parts], axis=1) for k in ("euler_rad", "body_rates_rad_s"))
        ),
    )


def test_the_batch_runs_named_outside_the_envelope_are_outside_it():
    """The named runs start where docs/reproduction.md says: outside, in the band, inside near the edge."""
    cfg = _config()
    outside, band, inside = (_batch_runs(cfg, runs)[2].euler_rad[0] / DEG / 5.3 for runs in NAMED)
    assert np.all(outside <= ROLL_LEAVES), outside
    assert np.all((band > ROLL_LEAVES) & (band < ROLL_HOLDS)), band
    assert np.all(inside >= ROLL_HOLDS), inside


def test_the_paper_law_holds_the_funnel_inside_the_envelope_and_leaves_it_outside():
    """w = 0: the named runs outside leave on roll, those inside near the edge hold; made runs at the envelope's
    edges, at the corners of the inertia error and disturbance amplitude that move it most, do the same."""
    corners = list(itertools.product((0.0, 2.0), (0.5, 1.5)))  # J*/J*_nom and amplitude on the axis
    made_hold, made_leave = [], []
    for (j, a), sign, other in itertools.product(corners, (-1, 1), (-0.8, 0.8)):
        made_hold.append(([ROLL_HOLDS, other, -other], [j, 1, 1], [a, 1, 1]))
        made_leave.append(([ROLL_LEAVES, other, -other], [j, 1, 1], [a, 1, 1]))
        made_hold.append(([0.8, sign * PITCH_YAW_HOLDS, other], [1, j, 1], [1, a, 1]))  # roll ahead, pitch at edge
        made_hold.append(([0.0, other, sign * PITCH_YAW_HOLDS], [1, 1, j], [1, 1, a]))
        made_leave.append(([0.0, sign * PITCH_YAW_LEAVES, other], [1, j, 1], [1, a, 1]))
        made_leave.append(([0.0, 0.0, sign * PITCH_YAW_LEAVES], [1, 1, j], [1, 1, a]))
    parts = [_batch_runs(_config(), runs) for runs in NAMED]
    parts += [_made_runs(*zip(*made, strict=True)) for made in (made_hold, made_leave)]
    res = simulate_variants(_config(), *_join(*parts), engine="numpy")
    edges = np.cumsum([0] + [p[0].shape[1] for p in parts])
    outside, band, inside, hold, leave = (res.max_ratio[lo:hi] for lo, hi in zip(edges, edges[1:]))
    leaving = np.concatenate([outside, band])
    np.testing.assert_allclose(leaving, [1.032, 1.039, 1.040, 1.0008, 1.0004], atol=6e-4)
    assert np.all(leaving >= 1.0), leaving
    assert np.all(np.argmax(res.axis_max_ratio[:, : leaving.size], axis=0) == 0)  # on roll
    assert np.all(inside < 1.0), inside
    assert np.all(hold < 1.0), hold.max()
    assert np.all(leave >= 1.0), leave.min()


def test_the_cross_term_holds_the_runs_outside_the_envelope():
    """w = 1 deg/s^2 (Theorem 4's term, docs/derivation.md section 4) keeps the funnel from the same starts."""
    res = simulate_variants(_config(cross_deg_s2=1.0), *_batch_runs(_config(), OUTSIDE), engine="numpy")
    assert res.held == len(OUTSIDE), res.max_ratio


def test_the_nominal_start_condition_over_the_batch():
    """(F2) of docs/derivation.md section 4 over the batch's starts: 889 of the 1000 meet it on every axis, none of
    the named runs outside the envelope does, and it is stricter than the measured envelope (roll behind the
    reference to about -0.617, pitch and yaw to about 0.811)."""
    cfg = _config()
    state = _batch_runs(cfg, range(1000))[2]
    z0, bound = nominal_start_condition(cfg, state)
    meets = np.all(z0 < bound, axis=0)
    assert meets.sum() == 889
    assert not meets[list(OUTSIDE + IN_BAND)].any()
    edge = _made_runs([[-0.616, 0.81, -0.81], [-0.618, 0.0, 0.812]], [[1, 1, 1]] * 2, [[1, 1, 1]] * 2)[2]
    z0, bound = nominal_start_condition(cfg, edge)
    assert np.array_equal(z0 < bound, np.array([[True, False], [True, True], [True, False]]))


def test_normalised_error_identity_f1():
    """(F1) of docs/derivation.md section 4 along the paper's run (w = 0): s = |e|/theta_b obeys s_dot =
    -s (1 - s)(2 k_theta + theta_b_dot/theta_b)/(2 - s) + sign(e) z/theta_b (central differences at 1 kHz)."""
    from funnelpilot.scenario import build_controller, build_plant
    from funnelpilot.sim import initial_state, scenario_signals

    cfg = _config(duration_s=1.0)
    ref, dist = scenario_signals(cfg)
    plant, law, state = build_plant(cfg, dist=dist), build_controller("usde-funnel", cfg), initial_state(cfg)
    law.reset(0.0, state, ref(0.0))
    rows = []
    for k in range(1001):
        t = k * 1e-3
        cmd = law.step(t, state, ref(t))
        s = law.status()
        rows.append((s["e"], s["theta_b"], law.bound(t)[1], s["z"]))
        state = plant.step(state, cmd, t, 1e-3)
    e, theta_b, theta_b_dot, z = (np.array(v) for v in zip(*rows, strict=True))
    s = np.abs(e) / theta_b
    rhs = -s * (1 - s) * (2.0 + theta_b_dot / theta_b) / (2 - s) + np.sign(e) * z / theta_b
    s_dot = (s[2:] - s[:-2]) / 2e-3
    assert law.restarts.sum() == 0
    assert np.abs(s_dot - rhs[1:-1]).max() < 2e-5, np.abs(s_dot - rhs[1:-1]).max()

"""The compiled batch (``compiled_batch``: the law's and the plant's functions compiled with numba) against the
numpy batch, which tests/test_law.py and tests/test_plant.py check against one vehicle's runs: the same equations,
so the same funnel ratios and final states to rounding."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from funnelpilot import compiled_batch
from funnelpilot.config import load_config
from funnelpilot.sim import simulate_batch

from .conftest import ROOT

pytest.importorskip("numba", reason="the compiled batch needs numba (pip install 'funnelpilot[fast]')")


def _config(reading: str, duration_s: float = 1.5, **changes) -> dict:
    cfg = load_config(ROOT / "configs" / reading)
    cfg["scenario"]["duration_s"] = duration_s
    for dotted, value in changes.items():
        section, *keys = dotted.split("__")
        node = cfg[section]
        for key in keys[:-1]:
            node = node[key]
        node[keys[-1]] = value
    return cfg


def _both(cfg: dict, n: int = 24, seed: int = 11):
    a = simulate_batch(cfg, n, seed=seed, engine="numpy")
    b = simulate_batch(cfg, n, seed=seed, engine="compiled")
    assert (a.engine, b.engine) == ("numpy", "compiled")
    np.testing.assert_allclose(b.max_ratio, a.max_ratio, rtol=1e-12, atol=0)
    np.testing.assert_allclose(b.axis_max_ratio, a.axis_max_ratio, rtol=1e-12, atol=0)
    for got, want in (
        (b.final_state.euler_rad, a.final_state.euler_rad),
        (b.final_state.body_rates_rad_s, a.final_state.body_rates_rad_s),
    ):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
    assert a.held == b.held
    return a, b


@pytest.mark.parametrize(
    "reading, changes",
    [
        ("paper.yaml", {}),  # acceleration disturbance, the paper's (24)
        ("paper-torque.yaml", {}),  # torque disturbance: d / J per vehicle
        ("paper.yaml", {"controller__gains__cross_term_deg_s2": 1.0}),  # the cross term
    ],
)
def test_compiled_equals_numpy(reading, changes):
    _both(_config(reading, **changes))


def test_compiled_equals_numpy_through_funnel_restarts():
    """Without the cross term some of these starts leave the paper's funnel (tests/test_law.py), so the law
    restarts funnels in both engines: the same vehicles, at the same steps."""
    a, _ = _both(_config("paper.yaml", 3.0), n=48, seed=7)
    assert a.held < 48  # restarts happened


def test_compiled_equals_numpy_under_torque_saturation():
    """A controller torque limit well below what the law asks: F is clipped and u recomputed from the applied F
    (contract.command_from_accel), and the plant clips at its own, lower limit."""
    free, _ = _both(_config("paper-torque.yaml"))
    cfg = _config(
        "paper-torque.yaml", controller__torque_limit_nm=[0.02, 0.02, 0.03], plant__torque_limit_nm=[0.015] * 3
    )
    limited, _ = _both(cfg)
    assert np.abs(limited.final_state.euler_rad - free.final_state.euler_rad).max() > 1e-3  # the limits bit


def test_auto_takes_the_compiled_engine_where_it_applies():
    cfg = _config("paper.yaml", 0.05)
    assert simulate_batch(cfg, 3, engine="auto").engine == "compiled"
    assert simulate_batch(cfg, 3, engine="auto", controller_name="hua2018").engine == "numpy"
    chain = _config("paper.yaml", 0.05, scenario__model="euler-chain")
    assert simulate_batch(chain, 3, engine="auto").engine == "numpy"


@pytest.mark.parametrize(
    "controller, model, message",
    [("pid", "rigid-body", "usde-funnel law only, not 'pid'"), ("usde-funnel", "euler-chain", "rigid-body model only")],
)
def test_compiled_refuses_what_it_does_not_run(controller, model, message):
    cfg = _config("paper.yaml", 0.05, scenario__model=model)
    with pytest.raises(ValueError, match=message):
        simulate_batch(cfg, 2, engine="compiled", controller_name=controller)


def test_an_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine must be"):
        simulate_batch(_config("paper.yaml", 0.05), 2, engine="jax")


def test_the_cache_key_follows_the_shared_sources(monkeypatch, tmp_path):
    """The kernel's cache directory is keyed by the sources of every module it compiles, so an edit to a shared
    function (here: the funnel's module read as changed) lands in a new directory, not on a stale kernel."""
    from funnelpilot.control import funnel

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    first = compiled_batch.cache_dir()
    assert first.parent == tmp_path / "funnelpilot" / "numba"
    edited = tmp_path / "funnel.py"
    edited.write_bytes(Path(funnel.__file__).read_bytes() + b"\n# an edit\n")
    monkeypatch.setattr(funnel, "__file__", str(edited))
    assert compiled_batch.cache_dir() != first


def test_an_unwritable_cache_only_costs_the_compile(monkeypatch, tmp_path):
    """Where the cache directory cannot be made (here a file stands in its way) the kernel compiles in memory,
    and runs as the cached one does."""
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    cfg = _config("paper.yaml", 0.2)
    want = simulate_batch(cfg, 4, seed=2, engine="compiled")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setattr(compiled_batch, "_kernel", None)
    got = simulate_batch(cfg, 4, seed=2, engine="compiled")
    assert not blocker.is_dir() and got.compile_s > 0
    np.testing.assert_array_equal(got.max_ratio, want.max_ratio)


def test_a_numba_that_does_not_import_counts_as_absent(monkeypatch):
    """A numba built for another numpy raises ImportError on import: "auto" then runs the numpy batch, and
    "compiled" says what is missing."""
    import builtins

    real_import = builtins.__import__

    def refuse_numba(name, *args, **kwargs):
        if name == "numba" or name.startswith("numba."):
            raise ImportError("Numba needs NumPy 2.3 or less")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(compiled_batch, "_numba_ok", None)
    monkeypatch.setattr(builtins, "__import__", refuse_numba)
    monkeypatch.setattr(compiled_batch.importlib, "import_module", lambda name: refuse_numba(name))
    cfg = _config("paper.yaml", 0.05)
    assert simulate_batch(cfg, 2, engine="auto").engine == "numpy"
    with pytest.raises(ValueError, match="numba is not installed"):
        simulate_batch(cfg, 2, engine="compiled")

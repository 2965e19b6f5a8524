"""The paper's Figures 2-6 from simulation results, as PNG files (matplotlib, headless). Degrees on the axes."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path

from funnelpilot.metrics import AXES
from funnelpilot.units import DEG


class PlotError(ValueError):
    """An output directory (``--plot``, the replay's ``--out``) that cannot hold the figures, or no matplotlib."""


def check_output_dir(path: str, option: str) -> None:
    """``PlotError`` naming ``option`` when ``path`` is an existing file (a directory, or nothing yet, is fine)."""
    if Path(path).exists() and not Path(path).is_dir():
        raise PlotError(f"{option} {path}: is a file, not a directory")


def require_matplotlib(what: str) -> None:
    """``PlotError`` naming ``what`` (the option asking for figures) when matplotlib is not installed."""
    if importlib.util.find_spec("matplotlib") is None:
        raise PlotError(f"{what}: the figures need matplotlib, not installed: pip install 'funnelpilot[plots]'")


def checked_plot_dir(path: str | None) -> str | None:
    """``--plot DIR``, or ``PlotError`` when DIR is an existing file or matplotlib is missing: refused before the
    run, whose figures would otherwise be lost after it."""
    if path is None:
        return None
    check_output_dir(path, "--plot")
    require_matplotlib(f"--plot {path}")
    return path


def write_plots(write: Callable[[], list[Path]], plot_dir: str | None) -> tuple[list[Path], str | None]:
    """(the figures ``write`` wrote into ``plot_dir``, None) or ([], the error) when they could not be written, so
    that the run's figures are still printed; nothing without ``plot_dir``."""
    if not plot_dir:
        return [], None
    try:
        return write(), None
    except OSError as exc:
        return [], f"--plot {plot_dir}: cannot write the figures: {exc.strerror or exc} ({exc.filename})"


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _three(plt, title: str):
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    fig.suptitle(title)
    axs[-1].set_xlabel("t [s]")
    return fig, axs


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path


def attitude_figures(t, euler, reference, error, theta_b, u, delta_true, delta_hat, out: Path, tag: str) -> list[Path]:
    """Fig. 2 (attitude vs reference), 3 (Delta vs Delta_hat), 4 (errors in the funnel), 5 (inputs) for one run.

    Arrays are time-first (T, 3) in SI/radians; ``delta_true`` or ``delta_hat`` may be None.
    """
    plt = _plt()
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axs = _three(plt, f"Fig. 2 - attitude vs reference ({tag})")
    for i, ax in enumerate(axs):
        ax.plot(t, reference[:, i] / DEG, "k--", lw=1, label="reference")
        ax.plot(t, euler[:, i] / DEG, lw=1.2, label=AXES[i])
        ax.set_ylabel(f"{AXES[i]} [deg]")
        ax.legend(loc="upper right", fontsize=8)
    paths.append(_save(fig, out / f"fig2_attitude_{tag}.png"))
    plt.close(fig)
    if delta_hat is not None or delta_true is not None:
        fig, axs = _three(plt, f"Fig. 3 - lumped disturbance and its USDE estimate ({tag})")
        for i, ax in enumerate(axs):
            if delta_true is not None:
                ax.plot(t, delta_true[:, i] / DEG, "k", lw=1, label="Delta (true)")
            if delta_hat is not None:
                ax.plot(t, delta_hat[:, i] / DEG, "r--", lw=1, label="Delta_hat (USDE)")
            ax.set_ylabel(f"{AXES[i]} [deg/s^2]")
            ax.legend(loc="upper right", fontsize=8)
        paths.append(_save(fig, out / f"fig3_disturbance_{tag}.png"))
        plt.close(fig)
    paths.append(
        funnel_figure(t, error, theta_b, out / f"fig4_funnel_{tag}.png", f"Fig. 4 - errors in the funnel ({tag})")
    )
    fig, axs = _three(plt, f"Fig. 5 - control inputs u ({tag})")
    for i, ax in enumerate(axs):
        ax.plot(t, u[:, i] / DEG, lw=1)
        ax.set_ylabel(f"u_{AXES[i]} [deg/s^2]")
    paths.append(_save(fig, out / f"fig5_inputs_{tag}.png"))
    plt.close(fig)
    return paths


def funnel_figure(t, error, theta_b, path: Path, title: str) -> Path:
    """Errors e (T, 3) against +-theta_b (T, 3), in degrees (Figs. 4 and 6)."""
    plt = _plt()
    fig, axs = _three(plt, title)
    for i, ax in enumerate(axs):
        ax.fill_between(t, -theta_b[:, i] / DEG, theta_b[:, i] / DEG, color="0.9", label="funnel")
        ax.plot(t, theta_b[:, i] / DEG, "k", lw=0.8)
        ax.plot(t, -theta_b[:, i] / DEG, "k", lw=0.8)
        ax.plot(t, error[:, i] / DEG, lw=1.2, label=f"e_{AXES[i]}")
        ax.set_ylabel(f"e_{AXES[i]} [deg]")
        ax.legend(loc="upper right", fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    out = _save(fig, path)
    plt.close(fig)
    return out


def sim_figures(results, out: Path) -> list[Path]:
    """Figs. 2-5 for the law (or the first result) and Fig. 6 (the baselines' errors in the same funnel)."""
    paths = []
    main = next((r for r in results if r.controller == "usde-funnel"), results[0])
    paths += attitude_figures(
        main.t_s,
        main.euler_rad,
        main.reference_rad,
        main.error_rad,
        main.theta_b_rad,
        main.u_rad_s2,
        main.delta_true,
        main.delta_hat,
        out,
        main.controller,
    )
    for r in results:
        if r is not main:
            paths.append(
                funnel_figure(
                    r.t_s,
                    r.error_rad,
                    r.theta_b_rad,
                    out / f"fig6_errors_{r.controller}.png",
                    f"Fig. 6 - angle errors under {r.controller}",
                )
            )
    return paths

"""The figure of ``rip verify --plot``: beta, alpha and v of the nominal balancing runs, with the limits.

matplotlib is imported where a figure is drawn, not at module top: ``rip verify`` without
``--plot`` (and ``rip sweep``, which checks ``--plot``'s format here) does not pay its import.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rip_cli.core.errors import InputError
from rip_cli.core.transaction import atomic_write
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.verify.balance import Verification, state_text

PLOT_FORMATS = ("png", "pdf", "svg")


def plain_text(text: object) -> str:
    """``text`` as matplotlib draws it literally: every ``$`` escaped, so no math text is parsed.

    A user's string (a rig's name, a log's file name) may hold ``$``; between two of them
    matplotlib parses math text and fails on ``$\\frac{$``. Escaped, it draws the characters.
    """
    return str(text).replace("$", r"\$")


def plot_format(path: str | Path) -> str:
    """The image format of ``path`` from its suffix, or an InputError."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in PLOT_FORMATS:
        raise InputError(f"--plot {path}: expected a .png, .pdf or .svg file name")
    return suffix


def plot_nominal(result: Verification, path: str | Path) -> None:
    """Draw beta, alpha and v against time for the nominal runs, with the limits; atomic write."""
    fmt = plot_format(path)
    fig = nominal_figure(result)
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110))


#: Window of the averaged command drawn over the raw one in the plot [s].
RIPPLE_AVERAGE_S = 0.05


def quantization_ripple(K, loop: dict) -> dict | None:
    """How far one encoder count moves the command, through the angle and the velocity filter.

    A count of ``step = 2 pi / cpr`` moves the filtered-difference velocity by
    ``(1 - p) step / dt`` at once (``p`` the filter's pole), so ``u = -K x_hat`` jumps by
    ``|K_angle| step + |K_rate| (1 - p) step / dt``: with fine sampling this is the
    ±0.5 V chatter of a balanced pendulum's command, not noise in the plant.

    Parameters
    ----------
    K : (1, 4)
    loop : dict
        ``Verification.loop`` (sample_time, velocity_cutoff, quantized, alpha_cpr, beta_cpr).

    Returns
    -------
    dict or None
        ``alpha_v``, ``beta_v`` [V per count], ``pole``; None for ideal encoders.
    """
    if not loop.get("quantized") or not (loop.get("alpha_cpr") or loop.get("beta_cpr")):
        return None
    K = np.asarray(K, dtype=float).ravel()
    dt = loop["sample_time"]
    pole = VelocityFilter.from_cutoff(loop["velocity_cutoff"], dt).pole
    out = {"pole": pole}
    for name, cpr, angle, rate in (("alpha", loop.get("alpha_cpr"), K[0], K[2]), ("beta", loop.get("beta_cpr"), K[1], K[3])):
        step = 2 * math.pi / cpr if cpr else 0.0
        out[f"{name}_v"] = abs(angle) * step + abs(rate) * (1 - pole) * step / dt
    return out


def _moving_average(values: np.ndarray, span: int) -> np.ndarray:
    """Centred moving average over ``span`` samples (shorter at the ends)."""
    kernel = np.ones(span)
    total = np.convolve(values, kernel, mode="same")
    count = np.convolve(np.ones_like(values), kernel, mode="same")
    return total / count


def nominal_figure(result: Verification):
    """A matplotlib Figure (no pyplot state) of beta, alpha and v of the nominal runs.

    With quantized encoders a fourth panel zooms on the command once settled: the
    chatter there is the encoders' counts through the velocity filter
    (:func:`quantization_ripple`), drawn with its average.
    """
    from matplotlib.figure import Figure  # here: only a figure drawn pays matplotlib's import

    limits = result.limits
    run = result.nominal
    t = run.t
    dt = result.loop["sample_time"]
    ripple = quantization_ripple(result.K, result.loop)
    settled = t >= limits.settle_time
    zoom = ripple is not None and np.count_nonzero(settled) > 2
    fig = Figure(figsize=(9.0, 10.0 if zoom else 8.0), layout="constrained")
    axes = fig.subplots(4 if zoom else 3, 1, sharex=False, gridspec_kw={"height_ratios": [3, 2, 2, 2] if zoom else [3, 2, 2]})
    ax_beta, ax_alpha, ax_v = axes[:3]
    for ax in axes[1:3]:
        ax.sharex(ax_beta)
    span = max(1, int(round(RIPPLE_AVERAGE_S / dt)))
    for j, state in enumerate(result.x0):
        label = f"x0 = ({state_text(state)})"
        (line,) = ax_beta.plot(t, run.x[:, j, 1], lw=1.2, label=label)
        ax_alpha.plot(t, run.x[:, j, 0], lw=1.2)
        ax_v.step(t, run.v[:, j], where="post", lw=0.7, alpha=0.8)
        if zoom and j == 0:  # one run: the others chatter alike
            axes[3].step(t[settled], run.v[settled, j], where="post", lw=0.5, alpha=0.45, color=line.get_color())
            axes[3].plot(t[settled], _moving_average(run.v[:, j], span)[settled], lw=1.6, color=line.get_color())
    end = t[-1] if t.size else 0.0
    ax_beta.fill_between(
        [limits.settle_time, end], -limits.settle_band, limits.settle_band, color="tab:green", alpha=0.2,
        label=f"settle band ±{limits.settle_band:g} rad from {limits.settle_time:g} s",
    )
    bounds = (
        (ax_beta, limits.max_beta, f"max |beta| {limits.max_beta:g} rad"),
        (ax_alpha, limits.max_alpha, f"max |alpha| {limits.max_alpha:g} rad"),
        (ax_v, result.loop["v_max"], "v_max" if result.loop["v_max"] is None else f"±v_max {result.loop['v_max']:g} V"),
    )
    for ax, bound, label in bounds:
        if bound is not None:
            ax.axhline(bound, color="tab:red", ls="--", lw=1.0, label=label)
            ax.axhline(-bound, color="tab:red", ls="--", lw=1.0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax_beta.set_ylabel("beta [rad] (0 = upright)")
    ax_alpha.set_ylabel("alpha (arm) [rad]")
    ax_v.set_ylabel("v (command) [V]")
    ax_v.set_xlabel("time [s]")
    if zoom and ripple is not None:
        ax_q = axes[3]
        ax_q.grid(alpha=0.3)
        ax_q.set_ylabel("v once settled [V]")
        ax_q.set_xlabel("time [s]")
        ax_q.set_title(
            f"The command once settled (first run). Thin: as sent; it jumps by {ripple['beta_v']:.2g} V at each "
            f"count of the pendulum encoder ({ripple['alpha_v']:.2g} V of the arm's):\nthe encoders' counts "
            f"through the {result.loop['velocity_cutoff']:g} Hz velocity filter, |K|·(1−p)·(2π/cpr)/dt, not "
            f"noise in the plant.\nIt averages out: thick, the command averaged over {span * dt * 1e3:.0f} ms.",
            fontsize=8, loc="left",
        )
    verdict = "PASSED" if result.passed else "FAILED: " + ", ".join(result.failed)
    name = result.plant.get("model") or result.plant.get("rig")
    fig.suptitle(
        f"rip verify, {plain_text(name)}: {verdict}\n"
        f"K = [{', '.join(f'{k:.4g}' for k in result.K.ravel())}], dt = {result.loop['sample_time']:g} s, "
        f"delay = {result.loop['delay']}, velocity cutoff {result.loop['velocity_cutoff']:g} Hz",
        fontsize=10,
    )
    return fig

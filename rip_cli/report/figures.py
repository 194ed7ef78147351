"""The report's pictures: the identification fit, the held-out prediction, the sampled loop's responses and poles.

Each function takes numbers already computed (:mod:`rip_cli.report.loop`, the
identifier's equations, a validation) and returns a Matplotlib figure; nothing here reads
a file or computes a result.
"""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from rip_cli.report.loop import PULSE_S, PULSE_V, STEP_RAD
from rip_cli.verify.plot import plain_text


def fit_figure(equations: list[dict]):
    """Measured vs predicted beta'' (9-8) and arm equation (9-9), with residuals."""
    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.2, 3, 1.2]})
    eq = equations[0]  # one experiment keeps the picture readable; the R² in the text pools all
    t = eq["t"]
    axes[0].plot(t, eq["E"], lw=1.0, color="tab:blue", label="measured β'' (filtered)")
    axes[0].plot(t, eq["E_hat"], lw=1.0, ls="--", color="tab:orange", label="predicted G·[ρ2 ρ3 ρ5 ρ7]")
    axes[1].plot(t, eq["E"] - eq["E_hat"], lw=0.8, color="tab:red")
    axes[2].plot(t, eq["F"], lw=1.0, color="tab:blue", label="F of (9-9) (filtered)")
    axes[2].plot(t, eq["F_hat"], lw=1.0, ls="--", color="tab:orange", label="predicted H·[ρ1 ρ4 ρ6]")
    axes[3].plot(t, eq["F"] - eq["F_hat"], lw=0.8, color="tab:red")
    axes[0].set_ylabel("β'' [rad/s²]")
    axes[1].set_ylabel("residual")
    axes[2].set_ylabel("F [rad/s²]")
    axes[3].set_ylabel("residual")
    axes[3].set_xlabel("time in the experiment [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"identification fit: {plain_text(eq['name'])}", fontsize=10)
    return fig


def validation_figure(validation, dt: float, fit: np.ndarray, seconds: float = 12.0, first_fit=None,
                      first_name: str | None = None, closed_loop: bool = False):
    """Measured angles and the model's predictions, window by window, on the first validation segment.

    ``fit`` (2,) is pooled over every held-out window; ``first_fit`` (2,) the drawn log's
    own, both shown so neither is taken for the other. ``closed_loop``: the windows are a
    replay of the log's controller on the model (titled so), not the logged voltage.
    """
    fig = Figure(figsize=(10, 5.8), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    first = validation.names[0]
    windows = [w for w, name in enumerate(validation.names) if name == first]
    length = validation.measured.shape[1]
    shown = [w for w in windows if validation.t_start[w] < seconds] or windows[:1]
    for i, (ax, label) in enumerate(zip(axes, ("alpha (arm)", "beta (pendulum)"))):
        for n, w in enumerate(shown):
            t = validation.t_start[w] + dt * np.arange(1, length + 1)
            ax.plot(t, validation.measured[w, :, i], color="tab:blue", lw=1.1, label="measured" if n == 0 else None)
            ax.plot(t, validation.predicted[w, :, i], color="tab:orange", lw=1.1, ls="--",
                    label=f"simulated from each window's start ({validation.window_s:g} s windows)" if n == 0 else None)
            ax.axvline(validation.t_start[w], color="#bbb", lw=0.6)
        ax.set_ylabel(f"{label} [rad]")
        this = "" if first_fit is None else f"this log {100 * first_fit[i]:.1f} %, "
        ax.set_title(f"{label}: fit {this}all held-out windows {100 * fit[i]:.1f} %", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel(f"time in {plain_text(first_name or first)} [s]")
    if closed_loop:
        title = ("held-out closed-loop replay: the log's controller run on the model from each window's logged "
                 "state, not fitted to this log")
    else:
        title = "held-out prediction: the model under the logged voltage, not fitted to this log"
    fig.suptitle(title, fontsize=10)
    return fig


def poles_figure(open_loop: np.ndarray, closed_loop: np.ndarray, discrete: np.ndarray | None, dt: float):
    """The poles in both planes, each readable.

    s-plane on symmetric-log axes (open loop, continuous closed loop, and the sampled
    loop's poles mapped by ``s = ln(z) / dt``); z-plane whole, and zoomed on z = 1 where
    a loop sampled fast puts all its poles.
    """
    fig = Figure(figsize=(11, 5.0), layout="constrained")
    ax_s, ax_z, ax_zoom = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1.25, 1, 1]})
    ax_s.scatter(open_loop.real, open_loop.imag, marker="x", s=60, color="tab:red", label="open loop (A)")
    ax_s.scatter(closed_loop.real, closed_loop.imag, marker="o", s=46, facecolors="none", edgecolors="tab:blue",
                 label="continuous closed loop (A − B K)")
    theta = np.linspace(0, 2 * np.pi, 600)
    mapped = np.zeros(0, complex)
    if discrete is not None and discrete.size:
        nonzero = discrete[np.abs(discrete) > 1e-12]
        mapped = np.log(nonzero) / dt
        ax_s.scatter(mapped.real, mapped.imag, marker="+", s=70, color="tab:green",
                     label="sampled loop, s = ln(z)/dt")
    ax_s.axvline(0, color="k", lw=0.8)
    ax_s.axhline(0, color="k", lw=0.5)
    ax_s.set_xscale("symlog", linthresh=1.0)
    ax_s.set_yscale("symlog", linthresh=1.0)
    every = np.concatenate([open_loop, closed_loop, mapped])
    every = every[np.isfinite(every)]
    if every.size:
        # A decade of room on the log axes, so no pole sits on an edge.
        reach_re = max(1.0, float(np.abs(every.real).max())) * 3
        reach_im = max(1.0, float(np.abs(every.imag).max())) * 3
        ax_s.set_xlim(-reach_re, max(1.0, float(every.real.max()) * 3))
        ax_s.set_ylim(-reach_im, reach_im)
    ax_s.set_xlabel("Re s [1/s] (symmetric log)")
    ax_s.set_ylabel("Im s [1/s] (symmetric log)")
    ax_s.set_title("s-plane", fontsize=10)
    ax_s.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1, frameon=False)
    ax_s.grid(alpha=0.3, which="both")

    for ax in (ax_z, ax_zoom):
        ax.plot(np.cos(theta), np.sin(theta), color="k", lw=0.8)
        ax.axhline(0, color="k", lw=0.4)
        ax.grid(alpha=0.3)
        ax.set_xlabel("Re z")
    ax_z.set_ylabel("Im z")
    ax_z.set_aspect("equal")
    ax_z.set_title("z-plane (unit circle = stability limit)", fontsize=10)
    if discrete is not None and discrete.size:
        for ax in (ax_z, ax_zoom):
            ax.scatter(discrete.real, discrete.imag, marker="o", s=40, facecolors="none", edgecolors="tab:green",
                       label=f"sampled closed loop, dt = {dt:g} s")
        ax_z.legend(fontsize=7, loc="lower left")
        near = discrete[np.abs(discrete) > 0.5]
        if near.size:
            lo = min(float(near.real.min()), 1.0)
            span = max(1.0 - lo, float(np.abs(near.imag).max()), 1e-3) * 1.25
            ax_zoom.set_xlim(1.0 - span, 1.0 + 0.25 * span)
            ax_zoom.set_ylim(-0.75 * span, 0.75 * span)
            # Circles of constant decay rate |z| = exp(-sigma dt) read the zoom in 1/s.
            for sigma in _nice_rates(-np.log(np.abs(near)) / dt):
                r = math.exp(-sigma * dt)
                ax_zoom.plot(r * np.cos(theta), r * np.sin(theta), color="#aaa", lw=0.6, ls=":")
                ax_zoom.annotate(f"{sigma:g}/s", (r, 0), xytext=(2, 3), textcoords="offset points", fontsize=6,
                                 color="#777")
    ax_zoom.set_title("z-plane near z = 1 (dotted: decay rate)", fontsize=10)
    return fig


def _nice_rates(rates: np.ndarray) -> list[float]:
    """A few round decay rates [1/s] spanning ``rates``."""
    rates = rates[np.isfinite(rates) & (rates > 0)]
    if not rates.size:
        return []
    out = []
    for exponent in range(int(math.floor(math.log10(rates.min()))), int(math.ceil(math.log10(rates.max()))) + 1):
        for mantissa in (1, 3):
            value = mantissa * 10.0**exponent
            if rates.min() / 3 <= value <= rates.max() * 3:
                out.append(value)
    return out[:6]


def responses_figure(step: dict, pulse: dict):
    """Arm set-point step and input disturbance of the sampled linear loop."""
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    axes = fig.subplots(3, 2, sharex="col")
    for col, (resp, title) in enumerate(((step, f"arm set-point step of {STEP_RAD:g} rad"),
                                         (pulse, f"{PULSE_V:g} V pulse of {PULSE_S * 1e3:g} ms at the motor input"))):
        t = resp["t"]
        axes[0, col].plot(t, resp["alpha"], color="tab:blue")
        if col == 0:
            axes[0, col].axhline(STEP_RAD, color="#999", ls="--", lw=0.8)
        axes[1, col].plot(t, resp["beta"], color="tab:purple")
        axes[2, col].step(t, resp["u"], where="post", color="tab:green")
        axes[0, col].set_title(title, fontsize=10)
        axes[2, col].set_xlabel("time [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("alpha [rad]")
    axes[1, 0].set_ylabel("beta [rad]")
    axes[2, 0].set_ylabel("u [V]")
    fig.suptitle("the sampled linear loop (zero-order hold at dt, input delay, u = −K x): no quantization or clamp",
                 fontsize=10)
    return fig

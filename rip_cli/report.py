"""``rip report``: one self-contained HTML page that answers a lab's questions about a chain.

The page opens with a plain-language summary — what was identified from which logs, how
well the model predicts data it was not fitted to, the design, and whether ``verify``
passed and by how much — and the warnings. Then, with every picture embedded as a PNG
data URI (no external files):

* identification: the parameter table with standard errors and 95 % intervals, and the
  fit of the equations (9-8), (9-9) on the identification log;
* held-out prediction: measured and simulated angles on the validation log(s), with the
  fit % of each angle, ``100 (1 - NRMSE)`` in the windows of ``rip identify --validate``;
* design: K, the gain, phase, delay and disk margins of the sampled loop at the plant
  input, step and disturbance responses of that loop, and a pole map readable in both
  planes (s-plane on log axes; z-plane whole and zoomed on z = 1);
* verification: the checks, the Monte Carlo success rate with its exact 95 % (Clopper-Pearson) interval and
  the worst cases, and the nominal runs (with the command's quantization ripple shown);
* provenance: which log gave which rho, which A and B, which K, with every sha256.

The verification is ``verify``'s own: either its JSON report (``rip verify --report``),
whose nominal runs are re-run only for the pictures and held to the file's numbers, or a
run with the same settings, Monte Carlo included. Its warnings are ``verify``'s; gains
made for another rig or model are never shown as PASSED.

The core builds the page as a string and never prints; the CLI writes it atomically.
What the page and its JSON hold is fixed in docs/contract.md (``rip report``).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .defaults import REPORT_MONTE_CARLO, SEED, VALIDATE_WINDOW_S, VERIFY_DURATION_S
from .errors import InputError
from .loop import VELOCITY_CUTOFF_HZ
from .model import RHO_NAMES
from .render import interval, percent

#: Arm set-point step of the step response [rad], input pulse of the disturbance response.
STEP_RAD = 0.1
PULSE_V, PULSE_S = 1.0, 0.05

#: Shown in the browser once every embedded picture has decoded; a test reads it.
_RENDER_CHECK = """
<script>
window.addEventListener("load", function () {
  var imgs = Array.prototype.slice.call(document.querySelectorAll("img.plot"));
  var ok = imgs.filter(function (im) { return im.complete && im.naturalWidth > 0; }).length;
  document.body.setAttribute("data-plots", ok + "/" + imgs.length);
  document.getElementById("render-status").textContent = ok + " of " + imgs.length + " plots rendered";
});
</script>
"""

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; margin-bottom: .2em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ddd; padding: .25em .6em; text-align: right; }
th:first-child, td:first-child, td.t { text-align: left; }
th { background: #f3f3f3; }
.pass { color: #17702a; font-weight: 600; } .fail { color: #b00020; font-weight: 600; }
.caution { color: #8a5a00; font-weight: 600; }
.warn { color: #8a5a00; } code { background: #f4f4f4; padding: 0 .25em; }
img.plot { max-width: 100%; border: 1px solid #eee; }
.muted { color: #666; font-size: .9em; } ul.chain { list-style: none; padding-left: 1.2em; }
ul.chain li { margin: .3em 0; }
.summary { background: #f7f9fc; border: 1px solid #d8e0ea; border-radius: 6px; padding: .6em 1.2em; }
.summary li { margin: .35em 0; }
.verdict { font-size: 1.15em; padding: .3em .8em; border-radius: 4px; display: inline-block; margin: .3em 0; }
.verdict.pass { background: #e6f4ea; } .verdict.fail { background: #fde8ec; } .verdict.caution { background: #fff4e0; }
.warnings { border-left: 4px solid #e0a000; background: #fffaf0; padding: .4em 1em; }
"""


@dataclass
class Report:
    """A rendered report: the HTML and what it says (its ``to_dict`` is the ``--json``).

    ``verify_passed`` is true only when every check passed *and* the artefacts belong
    together (no ``mismatches``); ``verdict`` is ``passed``, ``failed`` or ``mismatch``.
    """

    html: str
    sections: list[str]
    plots: int
    verify_passed: bool
    verdict: str
    summary: dict
    warnings: list[str] = field(default_factory=list)
    mismatches: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"sections": self.sections, "plots": self.plots, "verify_passed": self.verify_passed,
                "verdict": self.verdict, "summary": self.summary, "warnings": self.warnings,
                "mismatches": self.mismatches}


# --------------------------------------------------------------------------------------
# HTML helpers


def _png(fig, alt: str = "plot") -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img class="plot" alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def _table(header: list[str], rows: list[list], classes: list[str] | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = []
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td{_align(c)}>{_cell(c)}</td>" for c in row) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _align(value) -> str:
    """Words read from the left, numbers line up on the right."""
    if isinstance(value, str) and value and not value.lstrip("×≤≥<+-−").lstrip()[:1].isdigit():
        return " class='t'"
    return ""


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if value is None:
        return "—"
    return html.escape(str(value))


def _e(text) -> str:
    return html.escape(str(text))


def _pct(value: float | None, digits: int = 1) -> str:
    return "—" if value is None or not math.isfinite(value) else f"{100 * value:.{digits}f} %"


# --------------------------------------------------------------------------------------
# Figures


def fit_figure(equations: list[dict]):
    """Measured vs predicted beta'' (9-8) and arm equation (9-9), with residuals."""
    from matplotlib.figure import Figure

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
    fig.suptitle(f"identification fit: {eq['name']}", fontsize=10)
    return fig


def validation_figure(validation, dt: float, fit: np.ndarray, seconds: float = 12.0):
    """Measured angles and the model's predictions, window by window, on the first validation segment."""
    from matplotlib.figure import Figure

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
        ax.set_title(f"{label}: fit {100 * fit[i]:.1f} % over all held-out windows", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel(f"time in {first} [s]")
    fig.suptitle("held-out prediction: the model under the logged voltage, not fitted to this log", fontsize=10)
    return fig


def poles_figure(open_loop: np.ndarray, closed_loop: np.ndarray, discrete: np.ndarray | None, dt: float):
    """The poles in both planes, each readable.

    s-plane on symmetric-log axes (open loop, continuous closed loop, and the sampled
    loop's poles mapped by ``s = ln(z) / dt``); z-plane whole, and zoomed on z = 1 where
    a loop sampled fast puts all its poles.
    """
    from matplotlib.figure import Figure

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
    from matplotlib.figure import Figure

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


# --------------------------------------------------------------------------------------
# The loop's linear analysis


def sampled_responses(Ad: np.ndarray, Bd: np.ndarray, K: np.ndarray, dt: float) -> tuple[dict, dict]:
    """Step and pulse responses of ``x+ = Ad x + Bd (u + d)``, ``u = -K (x - r)``.

    ``Ad``, ``Bd`` may carry delay states (the first four states are the plant's).
    Returns two dicts of ``t``, ``alpha``, ``beta``, ``u`` and figures of merit.
    """
    n_x = Ad.shape[0]
    K_aug = np.zeros(n_x)
    K_aug[:4] = np.asarray(K, dtype=float).ravel()
    radius = np.abs(np.linalg.eigvals(Ad - Bd @ K_aug[None, :]))
    radius = radius[(radius > 1e-9) & (radius < 1.0)]
    slowest = float(-np.log(radius.max()) / dt) if radius.size else 1.0
    n = int(min(max(1.0, 8.0 / max(slowest, 1e-3)), 15.0) / dt)  # 8 time constants of the slowest pole

    def run(reference: float, disturbance: np.ndarray) -> dict:
        x = np.zeros(n_x)
        r = np.zeros(n_x)
        r[0] = reference
        xs, us = np.empty((n, n_x)), np.empty(n)
        for k in range(n):
            u = -K_aug @ (x - r)
            xs[k], us[k] = x, u
            x = Ad @ x + Bd[:, 0] * (u + disturbance[k])
        return {"t": np.arange(n) * dt, "alpha": xs[:, 0], "beta": xs[:, 1], "u": us}

    step = run(STEP_RAD, np.zeros(n))
    pulse_samples = max(1, int(round(PULSE_S / dt)))
    disturbance = np.zeros(n)
    disturbance[:pulse_samples] = PULSE_V
    pulse = run(0.0, disturbance)
    step.update(_step_merit(step, STEP_RAD))
    pulse.update(_pulse_merit(pulse))
    return step, pulse


def _settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float:
    outside = np.nonzero(np.abs(error) > band)[0]
    if not outside.size:
        return 0.0
    last = int(outside[-1])
    return float(t[last + 1]) if last + 1 < t.size else math.inf


def _step_merit(resp: dict, size: float) -> dict:
    alpha = resp["alpha"]
    return {
        "overshoot": float(max(0.0, alpha.max() - size) / size),
        "undershoot": float(max(0.0, -alpha.min()) / size),  # the arm first swings the other way
        "settling_time": _settling_time(resp["t"], alpha - size, 0.02 * size),
        "peak_beta": float(np.abs(resp["beta"]).max()),
        "peak_u": float(np.abs(resp["u"]).max()),
    }


def _pulse_merit(resp: dict) -> dict:
    beta = resp["beta"]
    peak = float(np.abs(beta).max())
    return {
        "peak_beta": peak,
        "peak_alpha": float(np.abs(resp["alpha"]).max()),
        "recovery_time": _settling_time(resp["t"], beta, 0.02 * peak) if peak > 0 else 0.0,
        "peak_u": float(np.abs(resp["u"]).max()),
    }


# --------------------------------------------------------------------------------------
# Provenance


def _chain(meta: dict, name: str, sha256: str, schema: str, depth: int = 0) -> str:
    """The provenance of one artefact, with what it was made from, as nested lists."""
    command = " ".join(map(str, meta.get("command", []))) or "?"
    parts = [
        f"<li><b>{_e(name)}</b> <span class='muted'>({_e(schema)}, sha256 "
        f"<code>{_e(sha256[:16])}…</code>, {_e(meta.get('created_utc', '?'))}, rip "
        f"{_e(meta.get('version', '?'))})</span><br><code>{_e(command)}</code>"
    ]
    children = []
    parents = list(meta.get("lineage", []))
    for entry in meta.get("inputs", []):
        label = _e(entry.get("path"))
        role = f" — {_e(entry['role'])}" if entry.get("role") else ""
        if entry.get("schema") and parents and depth < 8:
            children.append(_chain(parents.pop(0), str(entry.get("path")), str(entry.get("sha256", "")),
                                   str(entry["schema"]), depth + 1))
        else:
            children.append(f"<li>{label}{role} <span class='muted'>(sha256 <code>{_e(str(entry.get('sha256', ''))[:16])}…"
                            f"</code>)</span></li>")
    if children:
        parts.append("<ul class='chain'>" + "".join(children) + "</ul>")
    parts.append("</li>")
    return "".join(parts)


def gains_lineage_fit(meta: dict) -> str:
    """The R² figures an identification recorded, found anywhere up the gains' lineage."""
    stack = [meta]
    while stack:
        current = stack.pop()
        fit = current.get("fit")
        if isinstance(fit, dict):
            r2 = {k: v for k, v in fit.items() if "r2" in k.lower() and isinstance(v, (int, float))}
            if r2:
                return ", ".join(f"{k} = {v:.6f}" for k, v in r2.items())
        stack.extend(entry for entry in current.get("lineage", []) if isinstance(entry, dict))
    return ""


def _fitted_logs(model_meta: dict) -> list[dict]:
    """The logs a model was fitted to (not its validation logs), from its meta."""
    return [entry for entry in model_meta.get("inputs", [])
            if isinstance(entry, dict) and not entry.get("schema") and entry.get("role") is None]


# --------------------------------------------------------------------------------------
# The verification: verify's JSON, or a run with the same settings


def _run_verify(gains, rig, model, settings: dict):
    from .verify import verify_gains

    return verify_gains(gains, rig, model, **settings)


def _settings_of(summary: dict) -> dict:
    """The settings of a verify JSON report, as :func:`rip_cli.verify.verify` takes them."""
    from .verify import Limits

    loop, limits = summary["loop"], dict(summary["limits"])
    return {
        "x0": np.array([run["x0"] for run in summary["nominal"]], dtype=float),
        "duration": float(loop["duration"]),
        "velocity_cutoff": float(loop["velocity_cutoff"]),
        "limits": Limits(**limits),
        "substeps": int(loop["substeps"]),
        "quantized": bool(loop["quantized"]),
        "noise_std": float(loop["noise_std"]),
        "seed": int(loop.get("seed", 0)),
    }


def _json_mismatches(saved: dict, rerun: dict, K: np.ndarray, where: str) -> list[str]:
    """Where a verify JSON report is not a report of these gains on this rig and model."""
    out = []
    saved_K = np.asarray(saved.get("K", []), dtype=float)
    if saved_K.shape != (4,) or not np.allclose(saved_K, K.ravel(), rtol=1e-12, atol=0):
        out.append(f"{where} checked the gains K = {saved.get('K')}, not these gains K = {K.ravel().tolist()}")
    rho_saved = np.array([saved.get("rho", {}).get(name, np.nan) for name in RHO_NAMES], dtype=float)
    rho_now = np.array([rerun["rho"][name] for name in RHO_NAMES])
    if not np.allclose(rho_saved, rho_now, rtol=1e-12, atol=0):
        out.append(f"{where} checked another plant (rho differs from the "
                   f"{'model' if rerun['plant']['kind'] == 'identified' else 'rig'} given here)")
    for key in ("sample_time", "delay", "v_max", "alpha_cpr", "beta_cpr"):
        if saved["loop"].get(key) != rerun["loop"].get(key):
            out.append(f"{where} ran with {key} = {saved['loop'].get(key)}, but the rig here has {rerun['loop'].get(key)}")
    if not out:
        # Same gains, plant and loop: the nominal runs must come out the same again.
        for a, b in zip(saved["checks"], rerun["checks"]):
            if a["name"] == b["name"] and a["value"] is not None and b["value"] is not None and not math.isclose(
                    a["value"], b["value"], rel_tol=1e-6, abs_tol=1e-12):
                out.append(f"{where}: check '{a['name']}' was {a['value']:.6g} there but {b['value']:.6g} when "
                           "re-run on these artefacts")
    return out


#: Headed the checks' column of the margin (:func:`margin`); the report's words for it.
MARGIN_HEADER = "margin (room left to the limit; below 0 fails)"


def margin(check: dict) -> float | None:
    """How far a check is from failing, as a share of the room its limit leaves: > 0 passes.

    An upper bound (``<=``, ``<``) leaves the room from 0 to the limit: ``(limit - value) /
    limit``. A lower bound on a fraction (the Monte Carlo's share of plants, ``>=``)
    leaves the room from the limit up to all of them: ``(value - limit) / (1 - limit)``;
    on anything else (the region's tilt) ``(value - limit) / limit``. So 1 of 1 plants
    against 0.95 is 100 % (no plant more could pass), 0.1 rad against <= 0.2 is 50 %. The
    sampled loop's spectral radius has none (``None``): any fast-sampled loop sits near
    |z| = 1, so its room says nothing; the design's gain, phase, delay and disk margins do.
    """
    value, limit = check.get("value"), check.get("limit")
    if check.get("name") == "discrete_stability":
        return None
    if value is None or limit is None or not (math.isfinite(value) and math.isfinite(limit)):
        return -math.inf if not check.get("passed") else None
    if check["comparison"] in ("<=", "<"):
        return (limit - value) / limit if limit else (0.0 if value <= limit else -math.inf)
    room = (1.0 - limit) if check.get("unit") == "fraction" and limit < 1 else abs(limit)
    return (value - limit) / room if room else (0.0 if value >= limit else -math.inf)


def _margin_text(check: dict) -> str:
    m = margin(check)
    if m is None:
        return "— (see the design's margins)" if check.get("name") == "discrete_stability" else "—"
    if m == -math.inf:
        return "none: over the limit"
    return f"{100 * m:+.1f} %" if abs(m) < 0.01 else f"{100 * m:+.0f} %"  # a small margin keeps its sign


def _ratio(check: dict) -> float | None:
    """How much of its limit a check uses (< 1 passes for <=; > 1 is a failure)."""
    value, limit = check.get("value"), check.get("limit")
    if value is None or limit is None:
        return math.inf
    if check["comparison"] in ("<=", "<"):
        return value / limit if limit else math.inf
    return limit / value if value > 0 else math.inf


# --------------------------------------------------------------------------------------
# The page


@dataclass
class Checked:
    """``verify``'s answer as the report gives it: from its JSON report or run here.

    ``result`` is a :class:`~rip_cli.verify.Verification` of the nominal runs (for the
    pictures); ``checks``, ``monte_carlo`` and ``limits`` are what is reported, in
    ``Verification.to_dict`` form.
    """

    result: object
    checks: list[dict]
    monte_carlo: dict | None
    limits: dict
    warnings: list[str]
    mismatches: list[str]
    source: str
    checks_passed: bool

    @property
    def verdict(self) -> str:
        """``mismatch`` (never PASSED), ``failed`` or ``passed``."""
        if self.mismatches:
            return "mismatch"
        return "passed" if self.checks_passed else "failed"

    @property
    def headline(self) -> tuple[str, str]:
        """CSS class and words of the verdict."""
        if self.verdict == "mismatch":
            return "fail", "NOT VERIFIED: the artefacts do not belong together"
        if self.verdict == "failed":
            return "fail", "FAILED"
        if not self.monte_carlo:
            return "caution", "PASSED on the nominal plant only (no Monte Carlo)"
        return "pass", "PASSED"

    @property
    def success_interval(self) -> tuple[float, float] | None:
        """95 % exact (Clopper-Pearson) interval of the Monte Carlo success rate, as verify gives it."""
        from .montecarlo import clopper_pearson

        mc = self.monte_carlo
        if not mc:
            return None
        return tuple(mc.get("success_interval") or clopper_pearson(int(mc["passed_plants"]), int(mc["plants"])))

    def closest(self) -> dict | None:
        """The trajectory check (or region) that came closest to its limit.

        The sampled loop's radius sits near 1 for any fast-sampled loop (the margins say
        more) and the Monte Carlo has its own interval: neither is a run's headroom.
        """
        runs = [c for c in self.checks if c["name"] not in ("monte_carlo_success", "discrete_stability")]
        return min(runs, key=lambda c: math.inf if margin(c) is None else margin(c)) if runs else None


def check_chain(gains, rig, model, verify_report: dict | None, verify_report_path: str, settings: dict,
                progress=None) -> Checked:
    """Take ``verify``'s JSON report (re-running its nominal runs, held to its numbers) or run verify.

    ``progress(done, total)``, optional, follows verify's runs.
    """
    if verify_report is None:
        result = _run_verify(gains, rig, model, {**settings, "progress": progress})
        run = result.to_dict()
        plants = settings.get("monte_carlo", 0)
        return Checked(result, run["checks"], run["monte_carlo"], run["limits"], list(run["warnings"]),
                       list(run["mismatches"]),
                       f"run here with {plants} Monte Carlo plants" if plants else "run here, without Monte Carlo",
                       bool(run["passed"]))
    try:
        settings = _settings_of(verify_report)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"--verify {verify_report_path}: its loop, limits or initial states are not those of "
                         "a rip verify report; write it again with rip verify --report") from None
    result = _run_verify(gains, rig, model, {**settings, "progress": progress})
    rerun = result.to_dict()
    problems = _json_mismatches(verify_report, rerun, gains[0], verify_report_path)
    derived, forged = _rederived(verify_report, verify_report_path)
    problems += forged
    return Checked(
        result, verify_report["checks"], verify_report.get("monte_carlo"), verify_report["limits"],
        list(dict.fromkeys([*verify_report.get("warnings", []), *rerun["warnings"], *problems])),
        list(dict.fromkeys([*verify_report.get("mismatches", []), *rerun["mismatches"], *problems])),
        f"from {verify_report_path}, its nominal runs re-run here for the pictures",
        derived,
    )


def _rederived(report: dict, where: str) -> tuple[bool, list[str]]:
    """Pass/fail of a verify JSON re-derived from each check's value, limit and comparison.

    Returns whether every check passes by its own numbers, and where the file's flags say
    otherwise (a ``passed`` edited to true, ``"yes"``, NaN; a Monte Carlo whose counts and
    rate disagree): such a file is NOT VERIFIED, whatever it claims (docs/contract.md,
    rip report).
    """
    from .artefacts import clip
    from .engine import COMPARE

    problems, verdicts = [], []
    for check in report["checks"]:
        value, limit = check["value"], check["limit"]
        # No value (JSON's null for a non-finite one): nothing to pass on.
        passes = value is not None and bool(COMPARE[check["comparison"]](value, limit))
        verdicts.append(passes)
        if check.get("passed") is not passes:
            problems.append(f"{where}: check '{check['name'][:40]}' says passed = {clip(check.get('passed'), 20)}, "
                            f"but its value {value} against {check['comparison']} {limit:g} "
                            f"{'passes' if passes else 'fails'}")
    if report["passed"] is not all(verdicts):
        problems.append(f"{where}: says passed = {clip(report['passed'], 20)}, but its checks "
                        f"{'pass' if all(verdicts) else 'do not all pass'} by their own values")
    mc = report.get("monte_carlo")
    if mc:
        rate = mc["passed_plants"] / mc["plants"] if mc["plants"] > 0 else math.nan
        if not math.isclose(rate, mc["success_rate"], rel_tol=1e-9, abs_tol=1e-12):
            problems.append(f"{where}: its Monte Carlo says {mc['passed_plants']:g} of {mc['plants']:g} plants "
                            f"passed but a success rate of {mc['success_rate']:g}")
        for check in report["checks"]:
            if check["name"] == "monte_carlo_success" and check["value"] is not None and not math.isclose(
                    check["value"], mc["success_rate"], rel_tol=1e-9, abs_tol=1e-12):
                problems.append(f"{where}: check 'monte_carlo_success' is {check['value']:g} but its Monte Carlo's "
                                f"success rate is {mc['success_rate']:g}")
    return all(verdicts) and not problems, problems


@dataclass
class SampledLoop:
    """The loop as the controller runs it, linearized: ZOH at ``dt``, ``delay`` states."""

    dt: float
    delay: int
    A: np.ndarray
    B: np.ndarray
    analysis: object  # rip_cli.design.LoopAnalysis
    step: dict
    pulse: dict

    @property
    def margins(self) -> dict | None:
        return None if self.analysis.margins is None else self.analysis.margins.to_dict()


def sampled_loop(rho, K, dt: float, delay: int) -> SampledLoop:
    """Margins, poles and responses of ``u = -K x`` on (9-18) of ``rho`` sampled at ``dt``."""
    from .design import analyse
    from .linearize import discretize, state_matrices

    A, B = state_matrices(rho)
    Ad, Bd = discretize(A, B, dt, delay=delay)
    step, pulse = sampled_responses(Ad, Bd, K, dt)
    return SampledLoop(dt, delay, A, B, analyse(Ad, Bd, K, dt, delay), step, pulse)


class _Page:
    """The page as it is built: HTML pieces, the sections and the pictures."""

    def __init__(self):
        self.body: list[str] = []
        self.sections: list[str] = []
        self.plots = 0

    def add(self, *pieces: str) -> None:
        self.body.extend(pieces)

    def section(self, name: str, title: str | None = None) -> None:
        self.sections.append(name)
        if title:
            self.body.append(f"<h2>{_e(title)}</h2>")

    def picture(self, fig, alt: str) -> None:
        self.body.append(_png(fig, alt))
        self.plots += 1


def _swingup(page: _Page, K, gains_artefact, rig, model, seed: int) -> None:
    """Gains with a swing-up (design --swing-up): the whole controller from hanging (rip_cli.swingup)."""
    from .swingup_verify import report_section

    section = report_section(K, gains_artefact, rig, model, seed=seed)
    if section is not None:
        page.section("swingup", "Swing-up from hanging")
        page.add(section.html)
        page.picture(section.figure, "swing-up from hanging: angles, voltage, energy, mode")


def _report_progress(progress, steps: int):
    """``(verify_progress, step)`` for a report's ``progress(done, 100)`` (both do nothing without one).

    Verify's runs fill the first half; each of the page's ``steps`` later steps (figures,
    the swing-up's runs) an equal share of the rest, the last one reaching 100.
    """
    if progress is None:
        return None, lambda: None
    state = {"steps": 0}

    def verify_progress(done: int, total: int) -> None:
        progress(min(49, 50 * done // max(1, total)), 100)

    def step() -> None:
        state["steps"] = min(steps, state["steps"] + 1)
        progress(50 + 50 * state["steps"] // steps, 100)

    return verify_progress, step


def build_report(
    gains,
    rig,
    model=None,
    segments=None,
    *,
    model_meta: dict | None = None,
    validation_segments=None,
    verify_report: dict | None = None,
    verify_report_path: str = "verify.json",
    duration: float = VERIFY_DURATION_S,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    monte_carlo: int = REPORT_MONTE_CARLO,
    spread: float | None = None,
    seed: int = SEED,
    filter_cutoff: float | None = None,
    identifier=None,
    notes: list[str] | None = None,
    progress=None,
    compare=None,
    validation_controller=None,
) -> Report:
    """Render the report of a chain.

    Parameters
    ----------
    gains : tuple (K (1, 4), dt, Artefact)
        As returned by :func:`rip_cli.artefacts.load_gains`.
    rig : Rig
        The rig the gains are for (sensors and actuator used by ``verify``).
    model : IdentifiedModel, optional
        The identified model (from ``rip identify``); verify runs against it and its
        parameter table and fit are shown.
    segments : list of Segment, optional
        The identification log(s), for the fit plot.
    model_meta : dict, optional
        The model artefact's meta (which logs, method, samples).
    validation_segments : list of Segment, optional
        Held-out log(s) the model was not fitted to, for the prediction fit.
    verify_report : dict, optional
        ``rip verify --report`` JSON: its checks and Monte Carlo are reported, its
        nominal runs re-run for the pictures (and held to its numbers). Without it,
        verify runs here with ``duration``, ``velocity_cutoff``, ``monte_carlo``,
        ``spread`` and ``seed``.
    filter_cutoff : Hz, the identification's regressor filter (default: identify's).
    identifier : LeastSquaresIdentifier, optional
        The identifier ``rip identify`` used (:func:`rip_cli.identify.identifier_from_meta`);
        it rebuilds the fit exactly. Default: one with ``filter_cutoff``.
    notes : list of str
        Remarks of the CLI (e.g. logs found from the model's meta), shown in the summary.
    progress : callable, optional
        ``progress(done, 100)``: verify's runs fill the first half, the page's steps the rest.
    compare : rip_cli.controller.ControllerSpec, optional
        The lab's controller, analysed on the same sampled loop beside the design.
    validation_controller : rip_cli.controller.ControllerSpec, optional
        The controller of the validation logs, when not the model's (its meta's).
    """
    K, _, gains_artefact = gains
    verify_progress, step = _report_progress(progress, steps=5)
    model_meta = model_meta or {}
    rho = model.rho if model is not None else rig.plant.rho()
    checked = check_chain(gains, rig, model, verify_report, verify_report_path,
                          {"duration": duration, "velocity_cutoff": velocity_cutoff, "monte_carlo": monte_carlo,
                           "spread": spread, "seed": seed}, progress=verify_progress)
    validation = None
    if model is not None and validation_segments:
        from .identify import validation_options
        from .refine import validate

        # With the delay, pendulum zero and inner loop the model was identified with, as
        # identify --validate scores it.
        options = validation_options(model_meta, model)
        if isinstance(model_meta.get("controller"), dict) or validation_controller is not None:
            # Identified under a controller: judged as identify judged it, by replaying the
            # held-out logs' controller (docs/contract.md, "Closed-loop validation").
            from .law import LinearLaw
            from .replay import replay_fit

            law = (LinearLaw.from_spec(validation_controller) if validation_controller is not None
                   else LinearLaw.from_dict(model_meta["controller"]))
            validation = replay_fit(rho, list(validation_segments), law, delay=options.get("delay") or 0.0,
                                    beta_offset=options.get("beta_offset") or 0.0)
        else:
            validation = validate(rho, list(validation_segments), VALIDATE_WINDOW_S, **options)
    step()
    loop = sampled_loop(rho, K, float(checked.result.loop["sample_time"]), int(checked.result.loop["delay"]))

    page = _Page()
    cls, word = checked.headline
    created = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page.add(
        f"<h1>rip report: {_e(rig.name)}</h1><p class='muted'>rip {__version__}, {created}. "
        f"Gains <code>{_e(gains_artefact.path)}</code> checked against "
        f"<code>{_e(model.source if model is not None else rig.name)}</code>. <span id='render-status'></span></p>"
        f"<div class='verdict {cls}' id='verdict'>verify: {word}</div>"
    )
    items, facts = _summary(K, rig, model, model_meta, gains_artefact, validation, loop, checked)
    items += [f"<span class='muted'>{_e(note)}</span>" for note in notes or []]
    page.section("summary", "Summary")
    page.add("<ul class='summary'>" + "".join(f"<li>{item}</li>" for item in items) + "</ul>")
    if checked.warnings:
        page.section("warnings")
        page.add("<div class='warnings' id='warnings'><b>Warnings</b>"
                 + "".join(f"<p class='warn'>warning: {_e(m)}</p>" for m in checked.warnings) + "</div>")
    if model is not None:
        _identification(page, rig, model, model_meta, gains_artefact, segments, filter_cutoff, identifier)
        _held_out(page, validation, validation_segments)
    step()
    _design(page, K, loop)
    if compare is not None:
        facts["compare"] = _compared(page, K, loop, compare)
    step()
    facts["verify"]["ripple"] = _verification(page, K, checked)
    step()
    _swingup(page, K, gains_artefact, rig, model, seed)
    step()
    page.section("provenance", "Provenance")
    page.add("<p class='muted'>Each artefact with the inputs it was made from (read from its meta).</p>",
             "<ul class='chain'>" + _chain(gains_artefact.meta, gains_artefact.path, gains_artefact.sha256,
                                           gains_artefact.schema) + "</ul>")
    text = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>rip report: {_e(rig.name)}</title><style>{_STYLE}</style></head>"
        f"<body data-verdict='{checked.verdict}'>" + "".join(page.body) + _RENDER_CHECK + "</body></html>"
    )
    return Report(html=text, sections=page.sections, plots=page.plots, verify_passed=checked.verdict == "passed",
                  verdict=checked.verdict, summary=facts, warnings=checked.warnings, mismatches=checked.mismatches)


def _summary(K, rig, model, model_meta, gains_artefact, validation, loop: SampledLoop,
             checked: Checked) -> tuple[list[str], dict]:
    """The summary's sentences (HTML) and the facts behind them (the ``--json`` ``summary``)."""
    from .validation import finite_or_none

    items, facts = [], {}
    fitted_logs = _fitted_logs(model_meta)
    if model is not None:
        logs_text = ", ".join(f"<code>{_e(entry.get('path'))}</code>" for entry in fitted_logs) or "logs not recorded"
        samples = model_meta.get("samples")
        items.append(
            f"<b>Model.</b> rho was identified ({_e(model_meta.get('method', 'identification'))}) from {logs_text}"
            + (f", {int(samples)} samples" if isinstance(samples, (int, float)) else "")
            + f" (<code>{_e(model.source)}</code>); its parameters sit within "
            + f"{_worst_relative_std(model):.1%} (largest relative standard error)."
        )
    else:
        items.append(f"<b>Model.</b> the physical parameters of the rig file <code>{_e(rig.source)}</code> "
                     "(no identification given: --model).")
    facts["identified_from"] = [entry.get("path") for entry in fitted_logs] if model is not None else []
    if validation is not None:
        fit = 1.0 - validation.pooled_nrmse
        names = sorted({_log_name(n) for n in validation.names})
        items.append(
            f"<b>Held-out data.</b> On {', '.join(f'<code>{_e(n)}</code>' for n in names)} (not used for fitting), "
            f"the model predicts the arm angle with a fit of <b>{_pct(fit[0])}</b> and the pendulum angle with "
            f"<b>{_pct(fit[1])}</b> ({validation.windows} windows of {validation.window_s:g} s, each started "
            + ("from the logged state with the controller that ran replayed in closed loop; 100 % is perfect, 0 % "
               "is no better than the angle's mean)." if getattr(validation, "method", None) == "closed-loop replay"
               else "from the measured state; 100 % is perfect, 0 % is no better than holding the window's first "
                    "value).")
        )
        facts["validation_fit"] = {"alpha": float(fit[0]), "beta": float(fit[1]),
                                   "windows": int(validation.windows), "logs": names}
    elif model is not None:
        items.append("<b>Held-out data.</b> <span class='warn'>none given</span>: the model was not scored on a log "
                     "it was not fitted to (give --validate LOG.csv).")
        facts["validation_fit"] = None

    method = str(gains_artefact.meta.get("method", gains_artefact.arrays.get("method", "?")))
    margins, step = loop.margins, loop.step
    margin_text = (
        f"gain margin ×{margins['gain_lower']:.3g} … ×{_g(margins['gain_upper'])}, phase margin "
        f"{_g(margins['phase_deg'])}°, delay margin {_ms(margins['delay_s'])}, disk margin {margins['disk']:.3g} "
        f"(±{_g(margins['disk_gain_db'])} dB with ±{margins['disk_phase_deg']:.3g}° at once)"
        if margins else "<span class='fail'>the sampled loop is not stable: no margins</span>"
    )
    items.append(
        f"<b>Design.</b> {_e(method)} gains K = [{', '.join(f'{k:.4g}' for k in K.ravel())}] for u = −K x. "
        f"Run as the digital loop (dt = {loop.dt:g} s, delay {loop.delay}), the largest pole radius is "
        f"{loop.analysis.stability_measure:.4f}; {margin_text}. An arm step of {STEP_RAD:g} rad settles in "
        f"{_s(step['settling_time'])} with {_pct(step['overshoot'], 0)} overshoot and a peak of "
        f"{step['peak_u']:.2g} V."
    )
    facts["design"] = {"method": method, "K": K.ravel().tolist(), "spectral_radius": loop.analysis.stability_measure,
                       "margins": margins, "step": _scalars(loop.step), "pulse": _scalars(loop.pulse)}

    cls, word = checked.headline
    closest = checked.closest()
    text = (f"<b>Verify</b>, {_e(checked.source)}: <span class='{cls}'>{_e(word)}</span>. "
            f"{sum(bool(c['passed']) for c in checked.checks)} of {len(checked.checks)} checks pass")
    if closest is not None:
        which = "the closest to its limit" if closest["passed"] else "the furthest over its limit"
        text += (f"; {which} is <code>{_e(closest['name'])}</code> at {_g(closest['value'])} "
                 f"against {_SYMBOLS[closest['comparison']]} {closest['limit']:g} "
                 f"(margin {_margin_text(closest)}")
        tilt = float(np.abs(checked.result.x0[:, 1]).max())
        if closest["name"] == "upright" and closest["value"] is not None and closest["value"] <= tilt * 1.01:
            text += f"; that is the initial tilt of {tilt:g} rad: no run leaned further than it started"
        text += ")"
    text += "."
    mc, mc_facts = checked.monte_carlo, None
    if mc:
        lo, hi = checked.success_interval
        need = float(checked.limits["min_success"])
        text += (f" Monte Carlo: {mc['passed_plants']} of {mc['plants']} plants pass ({percent(mc['success_rate'], space=' ')}, "
                 f"95 % interval {interval(lo, hi, space=' ')}, Clopper-Pearson), against the {_pct(need, 0)} required")
        if lo >= need:
            text += "; the whole interval clears it."
        elif mc["success_rate"] >= need:
            text += "; <span class='warn'>the interval reaches below it: more plants would tell</span>."
        else:
            text += "."
        mc_facts = {"plants": mc["plants"], "passed": mc["passed_plants"], "success_rate": mc["success_rate"],
                    "ci95": [lo, hi], "min_success": need}
    items.append(text)
    if checked.warnings:
        n = len(checked.warnings)
        items.append(f"<b>{n} warning{'s' if n > 1 else ''}</b>, the same as <code>rip verify</code> gives — see below"
                     + ("; the gains were made for another rig or model, so this is <b>not</b> a verification "
                        "of them." if checked.mismatches else "."))
    facts["verify"] = {"verdict": checked.verdict, "checks_passed": checked.checks_passed, "source": checked.source,
                       "closest": None if closest is None else {"name": closest["name"],
                                                                 "ratio": finite_or_none(_ratio(closest)),
                                                                 "margin": finite_or_none(margin(closest))},
                       "monte_carlo": mc_facts}
    return items, facts


def _identification(page: _Page, rig, model, model_meta, gains_artefact, segments, filter_cutoff,
                    identifier=None) -> None:
    from .identify import LeastSquaresIdentifier

    page.section("identification", "Identification")
    rho, nominal = model.rho, rig.plant.rho()
    std = np.sqrt(np.clip(np.diag(model.rho_cov), 0, None))
    rows = [[name, float(r), float(s), float(r - 1.96 * s), float(r + 1.96 * s), float(n), f"{(r - n) / n:+.2%}"]
            for name, r, s, n in zip(RHO_NAMES, rho, std, nominal)]
    page.add(_table(["", "estimate", "std", "95% low", "95% high", f"nominal ({rig.name})", "diff."], rows))
    fit = gains_lineage_fit(gains_artefact.meta) or gains_lineage_fit(model_meta)
    if fit:
        page.add("<p class='muted'>least-squares fit: " + _e(fit) + "</p>")
    if not segments:
        page.add("<p class='warn'>No identification log given (--log): the fit of the equations is not shown.</p>")
        return
    if identifier is None:
        identifier = LeastSquaresIdentifier() if filter_cutoff is None else LeastSquaresIdentifier(
            cutoff_hz=filter_cutoff)
    equations = identifier.equations(segments, rho)
    r2 = [1 - np.sum((e["E"] - e["E_hat"]) ** 2) / np.sum((e["E"] - e["E"].mean()) ** 2) for e in equations]
    page.picture(fit_figure(equations), "identification fit")
    page.add(f"<p class='muted'>R² of (9-8) with this rho on the log: {min(r2):.6f}"
             f"{' (worst experiment)' if len(r2) > 1 else ''}.</p>")


def _held_out(page: _Page, validation, validation_segments) -> None:
    page.section("validation", "Prediction on held-out data")
    if validation is None:
        page.add("<p class='warn'>No held-out log given (--validate LOG.csv, a log the model was not fitted to): "
                 "how well the model predicts is not shown.</p>")
        return
    fit = 1.0 - validation.pooled_nrmse
    rows = []
    for name in sorted(set(validation.names)):
        of = [w for w, n in enumerate(validation.names) if n == name]
        name = _log_name(name)
        nrmse = np.sqrt(np.mean(validation.nrmse[of] ** 2, axis=0))
        rmse = np.sqrt(np.mean(validation.rmse[of] ** 2, axis=0))
        rows.append([name, len(of), _pct(1 - nrmse[0]), _pct(1 - nrmse[1]), float(rmse[0]), float(rmse[1])])
    rows.append(["all", validation.windows, _pct(fit[0]), _pct(fit[1]), float(validation.pooled_rmse[0]),
                 float(validation.pooled_rmse[1])])
    page.add(_table(["log", "windows", "fit alpha", "fit beta", "RMSE alpha [rad]", "RMSE beta [rad]"], rows))
    page.picture(validation_figure(validation, validation_segments[0].dt, fit), "held-out prediction")
    if getattr(validation, "method", None) == "closed-loop replay":
        page.add(f"<p class='muted'>fit = 100 % × (1 − |y_sim − y| / |y − mean y|), pooled over windows, as "
                 "<code>rip identify --validate --controller</code> scores it: each window starts at the logged "
                 "state (Savitzky-Golay rates), the controller that ran replayed on the model with the logged "
                 f"references and feedforward, its filter run over the logged past; windows of "
                 f"{validation.window_s:g} s from t = {validation.start_s:g} s.</p>")
    else:
        page.add(f"<p class='muted'>fit = 100 % × (1 − NRMSE): the RMS error of the simulated angle over the RMS of "
                 f"the angle's motion within each window, as <code>rip identify --validate</code> scores it; each "
                 f"window's initial velocities are fitted to its first {validation.head_s:g} s, the rest is "
                 "prediction.</p>")


def _compared(page: _Page, K, loop: SampledLoop, spec) -> dict:
    """The lab's controller (a controller file's law as ``u = -K_rip x``) on the design's sampled loop."""
    from .design import analyse
    from .linearize import discretize

    K_lab = np.asarray(spec.rip_gains(), dtype=float).reshape(1, 4)
    Ad, Bd = discretize(loop.A, loop.B, loop.dt, delay=loop.delay)
    lab = analyse(Ad, Bd, K_lab, loop.dt, loop.delay)
    ours, theirs = loop.margins or {}, (lab.margins.to_dict() if lab.margins is not None else {})

    def row(name, key, text):
        return [name, text(ours[key]) if key in ours else "—", text(theirs[key]) if key in theirs else "—"]

    page.add(f"<h3>Beside the lab's controller (<code>{_e(spec.source)}</code>)</h3>")
    page.add(_table(
        ["on the same sampled loop", "this design", "the lab's controller"],
        [["K (u = −K x, rip's frame)", ", ".join(f"{k:.4g}" for k in K[0]), ", ".join(f"{k:.4g}" for k in K_lab[0])],
         ["spectral radius", f"{float(np.max(np.abs(loop.analysis.poles))):.4f}",
          f"{float(np.max(np.abs(lab.poles))):.4f}"],
         row("gain margin", "gain_lower", lambda v: f"×{v:.3g} (lower)"),
         row("phase margin", "phase_deg", lambda v: f"{_g(v)}°"),
         row("delay margin", "delay_s", _ms),
         row("disk margin", "disk", lambda v: f"{v:.3g}")],
    ))
    page.add("<p class='muted'>Both as state feedback of the same sampled model and delay; rip verify runs each "
             "with its own rates' filter (rip verify CTRL.yaml for the lab's).</p>")
    return {"source": spec.source, "K": K_lab[0].tolist(), "stable": lab.stable,
            "spectral_radius": float(np.max(np.abs(lab.poles))), "margins": theirs or None}


def _design(page: _Page, K, loop: SampledLoop) -> None:
    from .design import pole_damping

    page.section("design", "Design, margins and poles")
    page.add(_table(["", "alpha", "beta", "alpha_dot", "beta_dot"], [["K (u = −K x)", *map(float, K[0])]]))
    m = loop.margins
    if m:
        page.add(_table(
            ["margin at the plant input (sampled loop)", "value", "meaning"],
            [["gain", f"×{m['gain_lower']:.3g} … ×{_g(m['gain_upper'])}",
              "the loop stays stable for u = −k K x with k in this range"],
             ["gain [dB]", f"{_g(m['gain_lower_db'])} … {_g(m['gain_upper_db'])}", ""],
             ["phase", f"{_g(m['phase_deg'])}°", f"at {_g(m['phase_frequency'])} rad/s"],
             ["delay", _ms(m["delay_s"]), "extra loop delay before instability"],
             ["disk", f"{m['disk']:.4g}", f"gain ×{m['disk_gain'][0]:.3g} … ×{_g(m['disk_gain'][1])} and "
              f"±{m['disk_phase_deg']:.3g}° together, at {m['disk_frequency']:.3g} rad/s"]],
        ))
    else:
        page.add("<p class='fail'>The sampled loop is not stable on this model: margins are undefined.</p>")
    step, pulse = loop.step, loop.pulse
    page.add(_table(
        ["response (sampled linear loop)", "figure", "value"],
        [[f"arm step {STEP_RAD:g} rad", "settling time (2 %)", _s(step["settling_time"])],
         ["", "overshoot / first swing the other way", f"{_pct(step['overshoot'], 0)} / {_pct(step['undershoot'], 0)}"],
         ["", "peak |beta| / peak |u|", f"{step['peak_beta']:.3g} rad / {step['peak_u']:.3g} V"],
         [f"{PULSE_V:g} V × {PULSE_S * 1e3:g} ms input pulse", "peak |beta| / peak |alpha|",
          f"{pulse['peak_beta']:.3g} rad / {pulse['peak_alpha']:.3g} rad"],
         ["", "recovery (beta within 2 % of its peak)", _s(pulse["recovery_time"])],
         ["", "peak |u|", f"{pulse['peak_u']:.3g} V"]],
    ))
    page.picture(responses_figure(step, pulse), "step and disturbance responses")
    poles = np.asarray(loop.analysis.poles)
    zeta, wn = pole_damping(poles, loop.dt)
    page.add(_table(
        ["sampled-loop pole z", "|z|", "s = ln(z)/dt [1/s]", "damping", "natural frequency [rad/s]"],
        [[f"{p.real:.6f}{p.imag:+.6f}j", float(abs(p)),
          "delay state (z = 0)" if abs(p) < 1e-12 else f"{np.log(p).real / loop.dt:.4g}{np.log(p).imag / loop.dt:+.4g}j",
          float(z), None if not math.isfinite(w) else float(w)] for p, z, w in zip(poles, zeta, wn)],
    ))
    page.picture(poles_figure(np.linalg.eigvals(loop.A), np.linalg.eigvals(loop.A - loop.B @ K), poles, loop.dt),
                 "pole map")


def _verification(page: _Page, K, checked: Checked) -> dict | None:
    """The verify section; returns the command's quantization ripple (or None)."""
    from .verify import TRAJECTORY_CHECKS
    from .verify_plot import nominal_figure, quantization_ripple

    loop = checked.result.loop
    page.section("verify", "Closed loop as it runs on hardware (verify)")
    page.add(f"<p class='muted'>Checks {_e(checked.source)}: the nonlinear model, quantized encoders, "
             f"filtered-difference velocities ({loop['velocity_cutoff']:g} Hz), sample-and-hold, saturation at "
             f"±{_g(loop['v_max'])} V, delay {loop['delay']}.</p>")
    page.add(_table(
        ["check", "value", "limit", MARGIN_HEADER, "result", "what"],
        [[c["name"], c["value"], f"{_SYMBOLS[c['comparison']]} {c['limit']:g}", _margin_text(c),
          "pass" if c["passed"] else "FAIL", c["description"]] for c in checked.checks],
        ["" if c["passed"] else "fail" for c in checked.checks],
    ))
    mc = checked.monte_carlo
    if mc:
        page.section("monte_carlo")
        lo, hi = checked.success_interval
        page.add(f"<h3>Monte Carlo</h3><p>{mc['passed_plants']} of {mc['plants']} plants ({_e(_mc_source(mc))}) pass "
                 f"every check from every initial state: <b>{percent(mc['success_rate'], space=' ')}</b>, 95 % interval "
                 f"{interval(lo, hi, space=' ')} (exact, Clopper-Pearson); required {_pct(checked.limits['min_success'], 0)}. "
                 "Failures by check: " + ", ".join(f"{_e(k)} {v}" for k, v in mc.get("failures", {}).items()) + ".</p>")
        worst = mc.get("worst_cases") or [mc["worst"]]
        bounds = {name: checked.limits[bound] for name, _, bound, *_ in TRAJECTORY_CHECKS}
        page.add("<p>The plants closest to failing, worst first, with the share of each limit their worst run used "
                 "(the initial tilt alone uses part of the upright limit):</p>")
        page.add(_table(
            ["plant", "passed", *bounds, "largest deviations from the nominal"],
            [[w["plant"], "yes" if w["passed"] else "NO",
              *[_pct(None if w["values"].get(name) is None else w["values"][name] / bound, 0)
                for name, bound in bounds.items()], _deviations(w)] for w in worst],
            ["" if w["passed"] else "fail" for w in worst],
        ))
        if mc.get("sensitivity"):
            page.add("<p class='muted'>Parameters that bring a plant closer to failing (rank correlation): "
                     + ", ".join(f"{_e(k)} {v:+.2f}" for k, v in list(mc["sensitivity"].items())[:4]) + ".</p>")
    else:
        page.add("<p class='warn'>No Monte Carlo: the gains were checked on the nominal plant only.</p>")
    page.picture(nominal_figure(checked.result), "nominal runs")
    ripple = quantization_ripple(K, loop)
    if ripple is not None:
        page.add(f"<p class='muted'>The command's chatter once balanced is the encoders' quantization through the "
                 f"velocity filter: one count of the pendulum moves u by {ripple['beta_v']:.2g} V, one of the arm by "
                 f"{ripple['alpha_v']:.2g} V (bottom panel; the thick line is its average).</p>")
    return ripple


def _log_name(segment_name: str) -> str:
    """A held-out segment's name as the user gave the file (its reading context dropped)."""
    return segment_name.removeprefix("validation log ")


def _scalars(response: dict) -> dict:
    """The figures of merit of a response (its traces left out), JSON-safe (inf: None)."""
    from .validation import finite_or_none

    return {key: finite_or_none(value) for key, value in response.items() if np.ndim(value) == 0}


_SYMBOLS = {"<=": "≤", "<": "<", ">=": "≥"}


def _worst_relative_std(model) -> float:
    std = np.sqrt(np.clip(np.diag(model.rho_cov), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.abs(std / model.rho)
    rel = rel[np.isfinite(rel)]
    return float(rel.max()) if rel.size else 0.0


def _mc_source(mc: dict) -> str:
    if mc.get("source") == "physical":
        return f"each physical parameter within ±{mc.get('spread', 0):.0%}"
    return "rho drawn from the identification's covariance"


def _deviations(worst: dict) -> str:
    parts = []
    for entry in worst.get("largest_deviations", []):
        if "factor" in entry:
            parts.append(f"{entry['name']} ×{entry['factor']:.3f}")
        else:
            parts.append(f"{entry['name']} {entry['z']:+.2f}σ")
    return ", ".join(parts)


def _g(value) -> str:
    return "∞" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.3g}"


def _s(value: float) -> str:
    return "never (within the run)" if not math.isfinite(value) else f"{value:.3g} s"


def _ms(value) -> str:
    return "∞" if value is None else f"{value * 1e3:.3g} ms"


# --------------------------------------------------------------------------------------
# From files: what ``rip report`` runs


def report_files(gains, rig_file, model=None, logs=(), *, validate=(), verify_file=None,
                 duration: float = VERIFY_DURATION_S, velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
                 monte_carlo: int = REPORT_MONTE_CARLO, spread: float | None = None, seed: int = SEED,
                 progress=None, compare=None, validate_controller=None) -> Report:
    """Load the chain's files and render the report, as ``rip report`` does: its one core call.

    The logs (``logs`` for the identification fit, ``validate`` held out) are read exactly
    as ``rip identify`` read them for ``model``, and the fit is rebuilt with the
    identifier's own settings, both from the model's meta. Without logs given, the
    model's own logs are used when they are still unchanged at their recorded paths.

    Parameters
    ----------
    gains, rig_file, model : paths
    logs, validate : sequences of paths
    verify_file : path, optional
        ``rip verify --report`` JSON (see :func:`build_report`'s ``verify_report``).
    duration, velocity_cutoff, monte_carlo, spread, seed
        The verify run made here without ``verify_file``.
    progress : ``progress(done, total)``, optional (:func:`build_report`).
    compare : path, optional
        A controller file (the lab's own controller) shown beside the design.
    validate_controller : path, optional
        The controller file of the ``validate`` logs when another controller ran them
        than the one the model was identified under (its meta's).

    Returns
    -------
    Report
        Its warnings start with those about the logs (not among the model's inputs; a
        validation log the model was fitted to).

    Raises
    ------
    InputError
        Logs without ``model``, unreadable or malformed files.
    """
    from .artefacts import load_artefact, load_gains, read_input_bytes
    from .rig import load_rig
    from .plants import IdentifiedModel

    if (logs or validate or validate_controller) and model is None:
        raise InputError("--log, --validate and --validate-controller show the fit of a model: "
                         "give the model with --model")
    rig = load_rig(rig_file)
    gains_loaded = load_gains(gains)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    spec = None
    if compare is not None:
        from .controller import load_controller

        spec = load_controller(compare)
    verify_report = None
    if verify_file is not None:
        verify_report = load_verify_report(verify_file, read_input_bytes(verify_file, "verify report"))
    meta, notes, warnings = {}, [], []
    segments, validation_segments, identifier, other = [], [], None, None
    if identified is not None:
        from .identify import identifier_from_meta

        meta = load_artefact(model, "rip.rho/1").meta
        identifier = identifier_from_meta(meta)
        segments = _model_logs(model, meta, list(logs), None, notes, warnings)
        if validate_controller is not None:
            from .controller import load_controller

            if not validate:
                raise InputError("--validate-controller is the controller of --validate logs: give them")
            other = load_controller(validate_controller)
        validation_segments = _model_logs(model, meta, list(validate), "validation", notes, warnings,
                                          columns=None if other is None else other.columns())
    result = build_report(
        gains_loaded, rig, identified, segments, model_meta=meta, validation_segments=validation_segments,
        verify_report=verify_report, verify_report_path=str(verify_file), duration=duration,
        velocity_cutoff=velocity_cutoff, monte_carlo=monte_carlo, spread=spread, seed=seed, identifier=identifier,
        notes=notes, progress=progress, compare=spec, validation_controller=other,
    )
    result.warnings[:0] = warnings
    return result


def _model_logs(model_path, meta: dict, paths: list, role: str | None, notes: list, warnings: list,
                columns=None) -> list:
    """Segments of the logs given, or of the model's own (fitted, or ``role`` validation) ones.

    ``columns``: the controller columns to read instead of the model's (another controller's logs).
    """
    from .artefacts import read_input_bytes, sha256_bytes
    from .logs import LogOptions, read_log

    what = "log" if role is None else "validation log"
    recorded = [entry for entry in meta.get("inputs", []) if isinstance(entry, dict) and not entry.get("schema")]
    fitted = {entry.get("sha256") for entry in recorded if entry.get("role") is None}
    if paths:
        from .logs import expand_log_paths

        chosen = [(path, read_input_bytes(path, what))
                  for path in expand_log_paths(paths, "--log" if role is None else "--validate")]
    else:  # the model's own logs, if they are still where and what they were
        chosen = []
        for entry in recorded:
            path = entry.get("path")
            if entry.get("role") == role and isinstance(path, str) and path != "-" and Path(path).is_file():
                data = read_input_bytes(path, what)
                if sha256_bytes(data) == entry.get("sha256"):
                    chosen.append((path, data))
        if chosen:
            notes.append(f"{what}(s) {', '.join(p for p, _ in chosen)} found from the model's meta")
    stored = meta.get("log_options") or {}
    fields = {k: v for k, v in stored.items() if k in LogOptions.__dataclass_fields__}
    fields["columns"] = tuple(fields.get("columns") or ()) if columns is None else tuple(columns)
    options = LogOptions(**fields).validate()
    segments = []
    for path, data in chosen:
        digest = sha256_bytes(data)
        if role is None and fitted and digest not in fitted:
            warnings.append(f"log {path} is not one {model_path} was identified from (its sha256 is not in the model's meta)")
        if role == "validation" and digest in fitted:
            warnings.append(f"validation log {path} is one {model_path} was fitted to: its fit % is not a held-out score")
        segments += read_log(data, f"{what} {path}", options)
    if segments:
        from .identify import split_logs

        # Split where samples were dropped, as identify split them (a jump ruins a fit or a window).
        segments, found = split_logs(segments, VALIDATE_WINDOW_S if role == "validation" else None)
        warnings += found
    return segments


def load_verify_report(path, data: bytes) -> dict:
    """A ``rip verify --report`` JSON object, or an InputError naming the file and what is wrong."""
    import json

    try:
        report = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise InputError(f"--verify {path}: not a JSON file (expected the output of rip verify --report)") from None
    required = ("passed", "checks", "K", "rho", "loop", "limits", "nominal")
    if not isinstance(report, dict) or any(key not in report for key in required):
        raise InputError(f"--verify {path}: not a rip verify report (expected the keys {', '.join(required)})")
    if not _well_formed(report):
        raise InputError(f"--verify {path}: a rip verify report with missing or malformed entries; "
                         "write it again with rip verify --report")
    return report


def _well_formed(report: dict) -> bool:
    """Every entry the report reads has the type ``rip verify`` writes."""
    def number(value, none_ok: bool = False) -> bool:
        return (value is None and none_ok) or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                               and math.isfinite(value))

    loop, checks, nominal, mc = report["loop"], report["checks"], report["nominal"], report.get("monte_carlo")
    if not (isinstance(checks, list) and isinstance(nominal, list) and nominal and isinstance(loop, dict)
            and isinstance(report["limits"], dict) and isinstance(report["rho"], dict)):
        return False
    if not (isinstance(report["K"], list) and len(report["K"]) == 4 and all(number(k) for k in report["K"])
            and all(number(report["rho"].get(name)) for name in RHO_NAMES)):
        return False
    if not all(isinstance(report.get(key, []), list) and all(isinstance(m, str) for m in report.get(key, []))
               for key in ("warnings", "mismatches")):
        return False
    # A check's ``passed`` may hold anything: it is re-derived (_rederived), not believed.
    if not all(isinstance(c, dict) and isinstance(c.get("name"), str)
               and c.get("comparison") in _SYMBOLS and number(c.get("value"), none_ok=True) and number(c.get("limit"))
               and isinstance(c.get("description", ""), str) for c in checks):
        return False
    if not all(isinstance(run, dict) and isinstance(run.get("x0"), list) and len(run["x0"]) == 4 for run in nominal):
        return False
    if any(key not in loop for key in ("duration", "velocity_cutoff", "substeps", "quantized", "noise_std",
                                       "sample_time")):
        return False
    if mc is None:
        return True
    if not (isinstance(mc, dict) and all(number(mc.get(key)) for key in ("plants", "passed_plants", "success_rate"))
            and isinstance(mc.get("worst"), dict)):
        return False
    cases = mc.get("worst_cases", [])
    return isinstance(cases, list) and all(
        isinstance(w, dict) and isinstance(w.get("values"), dict) and isinstance(w.get("x0", []), list)
        and all(number(v, none_ok=True) for v in w["values"].values()) for w in [mc["worst"], *cases])

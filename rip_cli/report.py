"""``rip report``: one self-contained HTML page from a finished chain of artefacts.

The page holds, with every picture embedded as a PNG data URI (no external files):

* the identification fit: measured and predicted ``beta''`` (9-8) and the arm equation
  (9-9) on the log, with their residuals, for the model's rho;
* the parameter table with standard errors, 95 % intervals and the rig's nominal rho;
* the poles: open loop (9-18), the continuous closed loop ``A - B K``, and the sampled
  closed loop with its delay states (z-plane);
* the closed-loop responses of ``verify`` (the realistic loop) and its checks;
* the provenance chain read from the artefacts' meta: which log gave which rho, which
  A and B, which K, with every file's sha256.

The core builds the page as a string and never prints; the CLI writes it atomically.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
from dataclasses import dataclass, field

import numpy as np

from .defaults import VERIFY_DURATION_S
from . import __version__
from .model import RHO_NAMES
from .loop import VELOCITY_CUTOFF_HZ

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
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; margin-top: 2em; }
table { border-collapse: collapse; margin: .8em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ddd; padding: .25em .6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
th { background: #f3f3f3; }
.pass { color: #17702a; font-weight: 600; } .fail { color: #b00020; font-weight: 600; }
.warn { color: #8a5a00; } code { background: #f4f4f4; padding: 0 .25em; }
img.plot { max-width: 100%; border: 1px solid #eee; }
.muted { color: #666; font-size: .9em; } ul.chain { list-style: none; padding-left: 1.2em; }
ul.chain li { margin: .3em 0; }
"""


@dataclass
class Report:
    """A rendered report: the HTML and what it contains (its ``to_dict`` is the ``--json``)."""

    html: str
    sections: list[str]
    plots: int
    verify_passed: bool
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"sections": self.sections, "plots": self.plots, "verify_passed": self.verify_passed,
                "warnings": self.warnings}


def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    data = base64.b64encode(buffer.getvalue()).decode("ascii")
    return f'<img class="plot" alt="plot" src="data:image/png;base64,{data}">'


def _table(header: list[str], rows: list[list], classes: list[str] | None = None) -> str:
    head = "".join(f"<th>{html.escape(str(h))}</th>" for h in header)
    body = []
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes and classes[i] else ""
        body.append(f"<tr{cls}>" + "".join(f"<td>{_cell(c)}</td>" for c in row) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def _cell(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return html.escape(str(value))


def fit_figure(equations: list[dict]):
    """Measured vs predicted beta'' (9-8) and arm equation (9-9), with residuals."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 7.5), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.2, 3, 1.2]})
    for eq in equations:
        t = eq["t"]
        axes[0].plot(t, eq["E"], lw=1.0, color="tab:blue", label="measured β'' (filtered)")
        axes[0].plot(t, eq["E_hat"], lw=1.0, ls="--", color="tab:orange", label="predicted G·[ρ2 ρ3 ρ5 ρ7]")
        axes[1].plot(t, eq["E"] - eq["E_hat"], lw=0.8, color="tab:red")
        axes[2].plot(t, eq["F"], lw=1.0, color="tab:blue", label="F of (9-9) (filtered)")
        axes[2].plot(t, eq["F_hat"], lw=1.0, ls="--", color="tab:orange", label="predicted H·[ρ1 ρ4 ρ6]")
        axes[3].plot(t, eq["F"] - eq["F_hat"], lw=0.8, color="tab:red")
        break  # one experiment keeps the picture readable; the R² in the table pools all
    axes[0].set_ylabel("β'' [rad/s²]")
    axes[1].set_ylabel("residual")
    axes[2].set_ylabel("F [rad/s²]")
    axes[3].set_ylabel("residual")
    axes[3].set_xlabel("time in the experiment [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"identification fit: {equations[0]['name']}", fontsize=10)
    return fig


def poles_figure(open_loop: np.ndarray, closed_loop: np.ndarray, discrete: np.ndarray | None, dt: float):
    """s-plane (open and closed loop) and z-plane (sampled closed loop with delay)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.2), layout="constrained")
    ax_s, ax_z = fig.subplots(1, 2)
    ax_s.scatter(open_loop.real, open_loop.imag, marker="x", s=60, color="tab:red", label="open loop (A)")
    ax_s.scatter(closed_loop.real, closed_loop.imag, marker="o", s=40, facecolors="none", edgecolors="tab:blue",
                 label="closed loop (A − B K)")
    ax_s.axvline(0, color="k", lw=0.8)
    ax_s.axhline(0, color="k", lw=0.5)
    ax_s.set_xlabel("Re s [1/s]")
    ax_s.set_ylabel("Im s [1/s]")
    ax_s.set_title("s-plane", fontsize=10)
    ax_s.legend(fontsize=8)
    ax_s.grid(alpha=0.3)
    theta = np.linspace(0, 2 * np.pi, 400)
    ax_z.plot(np.cos(theta), np.sin(theta), color="k", lw=0.8)
    if discrete is not None and discrete.size:
        ax_z.scatter(discrete.real, discrete.imag, marker="o", s=40, facecolors="none", edgecolors="tab:blue",
                     label=f"sampled closed loop, dt = {dt:g} s")
        ax_z.legend(fontsize=8, loc="lower left")
    ax_z.set_aspect("equal")
    ax_z.set_xlabel("Re z")
    ax_z.set_ylabel("Im z")
    ax_z.set_title("z-plane (unit circle = stability limit)", fontsize=10)
    ax_z.grid(alpha=0.3)
    return fig


def _chain(meta: dict, name: str, sha256: str, schema: str, depth: int = 0) -> str:
    """The provenance of one artefact, with what it was made from, as nested lists."""
    command = " ".join(meta.get("command", [])) or "?"
    parts = [
        f"<li><b>{html.escape(name)}</b> <span class='muted'>({html.escape(schema)}, sha256 "
        f"<code>{sha256[:16]}…</code>, {html.escape(str(meta.get('created_utc', '?')))}, rip "
        f"{html.escape(str(meta.get('version', '?')))})</span><br><code>{html.escape(command)}</code>"
    ]
    children = []
    parents = list(meta.get("lineage", []))
    for entry in meta.get("inputs", []):
        label = html.escape(str(entry.get("path")))
        role = f" — {html.escape(entry['role'])}" if entry.get("role") else ""
        if entry.get("schema") and parents and depth < 8:
            children.append(_chain(parents.pop(0), str(entry.get("path")), entry.get("sha256", ""), entry["schema"],
                                   depth + 1))
        else:
            children.append(f"<li>{label}{role} <span class='muted'>(sha256 <code>{str(entry.get('sha256', ''))[:16]}…"
                            f"</code>)</span></li>")
    if children:
        parts.append("<ul class='chain'>" + "".join(children) + "</ul>")
    parts.append("</li>")
    return "".join(parts)


def build_report(
    gains,
    rig,
    model=None,
    segments=None,
    duration: float = VERIFY_DURATION_S,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    filter_cutoff: float | None = None,
    identifier=None,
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
    duration : s, length of the verify runs.
    velocity_cutoff : Hz, the controller's velocity filter.
    filter_cutoff : Hz, the identification's regressor filter (default: identify's).
    identifier : LeastSquaresIdentifier, optional
        The identifier ``rip identify`` used (:func:`rip_cli.identify.identifier_from_meta`);
        it rebuilds the fit exactly. Default: one with ``filter_cutoff``.
    """
    from .identify import LeastSquaresIdentifier
    from .linearize import state_matrices
    from .loop import gains_timing
    from .verify import nominal_figure, verify

    K, _, gains_artefact = gains
    gains_dt, gains_delay = gains_timing(gains_artefact)
    rho = model.rho if model is not None else rig.plant.rho()
    sections: list[str] = []
    body: list[str] = []
    warnings: list[str] = []
    plots = 0

    result = verify(K, rig, model, duration=duration, velocity_cutoff=velocity_cutoff, gains_dt=gains_dt,
                    gains_delay=gains_delay)
    summary = result.to_dict()
    warnings += summary["warnings"]
    verdict = "<span class='pass'>PASSED</span>" if summary["passed"] else "<span class='fail'>FAILED</span>"
    plant_name = model.source if model is not None else rig.name
    created = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    body.append(
        f"<h1>rip report: {html.escape(rig.name)}</h1><p class='muted'>rip {__version__}, {created}. "
        f"Gains <code>{html.escape(gains_artefact.path)}</code> checked against "
        f"<code>{html.escape(plant_name)}</code>: verify {verdict}. "
        f"<span id='render-status'></span></p>"
    )

    if model is not None:
        sections.append("identification")
        body.append("<h2>Identification</h2>")
        nominal = rig.plant.rho()
        std = np.sqrt(np.clip(np.diag(model.rho_cov), 0, None))
        rows = [
            [name, float(r), float(s), float(r - 1.96 * s), float(r + 1.96 * s), float(n), f"{(r - n) / n:+.2%}"]
            for name, r, s, n in zip(RHO_NAMES, rho, std, nominal)
        ]
        body.append(_table(["", "estimate", "std", "95% low", "95% high", f"nominal ({rig.name})", "diff."], rows))
        fit = gains_lineage_fit(gains_artefact.meta)
        if fit:
            body.append("<p class='muted'>least-squares fit: " + html.escape(fit) + "</p>")
        if segments:
            if identifier is None:
                identifier = LeastSquaresIdentifier() if filter_cutoff is None else LeastSquaresIdentifier(
                    cutoff_hz=filter_cutoff)
            equations = identifier.equations(segments, rho)
            r2 = [1 - np.sum((e["E"] - e["E_hat"]) ** 2) / np.sum((e["E"] - e["E"].mean()) ** 2) for e in equations]
            body.append(_png(fit_figure(equations)))
            body.append(f"<p class='muted'>R² of (9-8) with this rho on the log: {min(r2):.6f}"
                        f"{' (worst experiment)' if len(r2) > 1 else ''}.</p>")
            plots += 1
        else:
            body.append("<p class='warn'>No log given (--log): the fit of the equations is not shown.</p>")

    sections.append("poles")
    body.append("<h2>Linear model and poles</h2>")
    A, B = state_matrices(rho)
    open_loop = np.linalg.eigvals(A)
    closed = np.linalg.eigvals(A - B @ K)
    discrete = np.array([complex(re, im) for re, im in summary["discrete_loop"]["poles"]])
    body.append(_table(["", "alpha", "beta", "alpha_dot", "beta_dot"], [["K (u = −K x)", *map(float, K[0])]]))
    body.append(_table(
        ["pole", "open loop (A)", "closed loop (A − B K)"],
        [[i + 1, f"{o.real:.4g}{o.imag:+.4g}j", f"{c.real:.4g}{c.imag:+.4g}j"]
         for i, (o, c) in enumerate(zip(np.sort_complex(open_loop), np.sort_complex(closed)))],
    ))
    body.append(_png(poles_figure(open_loop, closed, discrete, summary["loop"]["sample_time"])))
    plots += 1

    sections.append("verify")
    body.append("<h2>Closed loop as it runs on hardware (verify)</h2>")
    symbols = {"<=": "≤", "<": "<", ">=": "≥"}
    body.append(_table(
        ["check", "value", "limit", "result", "what"],
        [[c["name"], c["value"], f"{symbols[c['comparison']]} {c['limit']:g}", "pass" if c["passed"] else "FAIL",
          c["description"]] for c in summary["checks"]],
        ["" if c["passed"] else "fail" for c in summary["checks"]],
    ))
    body.append(_png(nominal_figure(result)))
    plots += 1
    for message in warnings:
        body.append(f"<p class='warn'>warning: {html.escape(message)}</p>")

    sections.append("provenance")
    body.append("<h2>Provenance</h2><p class='muted'>Each artefact with the inputs it was made from "
                "(read from its meta).</p>")
    body.append("<ul class='chain'>" + _chain(gains_artefact.meta, gains_artefact.path, gains_artefact.sha256,
                                              gains_artefact.schema) + "</ul>")
    page = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>rip report: {html.escape(rig.name)}</title><style>{_STYLE}</style></head><body>"
        + "".join(body) + _RENDER_CHECK + "</body></html>"
    )
    return Report(html=page, sections=sections, plots=plots, verify_passed=bool(summary["passed"]), warnings=warnings)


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


def report_files(gains, rig_file, model=None, logs=(), duration: float = VERIFY_DURATION_S,
                 velocity_cutoff: float = VELOCITY_CUTOFF_HZ) -> Report:
    """Load the chain's files and render the report, as ``rip report`` does: its one core call.

    The logs (``--log``) are read exactly as ``rip identify`` read them for ``model``, and
    the fit is rebuilt with the identifier's own settings, both from the model's meta
    (:func:`rip_cli.identify.read_identified_logs`).

    Raises
    ------
    InputError
        ``logs`` without ``model``, unreadable files.
    """
    from .artefacts import load_gains
    from .errors import InputError
    from .identify import read_identified_logs
    from .rig import load_rig
    from .verify import IdentifiedModel

    rig = load_rig(rig_file)
    gains_loaded = load_gains(gains)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    segments, identifier, warnings = [], None, []
    if logs:
        if identified is None:
            raise InputError("--log shows the identification fit of a model: give the model with --model")
        segments, identifier, warnings = read_identified_logs(model, list(logs))
    result = build_report(gains_loaded, rig, identified, segments, duration=duration,
                          velocity_cutoff=velocity_cutoff, identifier=identifier)
    result.warnings[:0] = warnings
    return result

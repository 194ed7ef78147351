"""The report's page: its HTML pieces and sections, rendered from what the report holds.

:func:`render_page` lays out the page of docs/contract.md (rip report): the summary, the
warnings, identification, held-out prediction, design, verification, swing-up and
provenance, every picture embedded as a PNG data URI. It renders numbers already read or
computed (:mod:`rip_cli.report.build`); where a figure is re-computed rather than read from an
artefact, the page says so beside it.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
from typing import cast

import numpy as np

from rip_cli import __version__
from rip_cli.artefacts.gains import GainsArtefact
from rip_cli.artefacts.lineage import lineage_fit
from rip_cli.control.stability import pole_damping
from rip_cli.core.checks import finite_or_none
from rip_cli.core.messages import interval, percent, value_and_limit
from rip_cli.plant.model import RHO_NAMES
from rip_cli.report.checks import COMPARISON_SYMBOLS, MARGIN_HEADER, Checked, limit_used, margin, margin_text
from rip_cli.report.figures import fit_figure, poles_figure, responses_figure, validation_figure
from rip_cli.report.loop import PULSE_S, PULSE_V, STEP_RAD, SampledLoop, compared_loop, response_scalars
from rip_cli.report.page_style import RENDER_CHECK, STYLE
from rip_cli.verify.batches import TRAJECTORY_CHECKS
from rip_cli.verify.plot import nominal_figure, quantization_ripple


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


def render_page(*, K, rig, model, model_meta: dict, gains: GainsArtefact, checked: Checked, loop: SampledLoop,
                validation, validation_segments, equations: list[dict], notes: list[str], compare=None,
                swingup=None, step=lambda: None) -> tuple[str, list[str], int, dict]:
    """The page of the report, from what :func:`rip_cli.report.build.build_report` read and computed.

    Parameters
    ----------
    K : ndarray (1, 4)
        The gains, as their artefact (``gains``) holds them.
    rig, model, model_meta
        The rig, the identified model (or None) and its artefact's meta.
    checked : Checked
        Verify's answer (:func:`rip_cli.report.checks.check_chain`).
    loop : SampledLoop
        The sampled loop of the design section (:func:`rip_cli.report.loop.sampled_loop`).
    validation, validation_segments
        The held-out prediction (or None) and its logs.
    equations : list of dict
        Both sides of (9-8)/(9-9) on the identification logs (empty: none given).
    notes : list of str
        Remarks for the summary.
    compare : ControllerSpec, optional
        The lab's controller, beside the design.
    swingup : optional
        The swing-up section (:func:`rip_cli.swingup.verify.report_section`), or None.
    step : callable
        Called after the identification, the design and the verification sections (the report's progress).

    Returns
    -------
    html, sections, plots, summary
        The page, its sections' names, its number of pictures, and the ``--json`` summary.
    """
    page = _Page()
    cls, word = checked.headline
    created = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page.add(
        f"<h1>rip report: {_e(rig.name)}</h1><p class='muted'>rip {__version__}, {created}. "
        f"Gains <code>{_e(gains.path)}</code> checked against "
        f"<code>{_e(model.source if model is not None else rig.name)}</code>. <span id='render-status'></span></p>"
        f"<div class='verdict {cls}' id='verdict'>verify: {word}</div>"
    )
    items, facts = _summary(K, rig, model, model_meta, gains, validation, loop, checked)
    items += [f"<span class='muted'>{_e(note)}</span>" for note in notes]
    page.section("summary", "Summary")
    page.add("<ul class='summary'>" + "".join(f"<li>{item}</li>" for item in items) + "</ul>")
    if checked.warnings:
        page.section("warnings")
        page.add("<div class='warnings' id='warnings'><b>Warnings</b>"
                 + "".join(f"<p class='warn'>warning: {_e(m)}</p>" for m in checked.warnings) + "</div>")
    if model is not None:
        _identification(page, rig, model, model_meta, gains, equations)
        _held_out(page, validation, validation_segments)
    step()
    _design(page, K, loop)
    if compare is not None:
        facts["compare"] = _compared(page, K, loop, compare)
    step()
    facts["verify"]["ripple"] = _verification(page, K, checked)
    step()
    _swingup(page, swingup)
    page.section("provenance", "Provenance")
    page.add("<p class='muted'>Each artefact with the inputs it was made from (read from its meta).</p>",
             "<ul class='chain'>" + _chain(gains.meta, gains.path, gains.sha256, gains.schema) + "</ul>")
    text = (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>rip report: {_e(rig.name)}</title><style>{STYLE}</style></head>"
        f"<body data-verdict='{checked.verdict}'>" + "".join(page.body) + RENDER_CHECK + "</body></html>"
    )
    return text, page.sections, page.plots, facts


def _summary(K, rig, model, model_meta, gains, validation, loop: SampledLoop,
             checked: Checked) -> tuple[list[str], dict]:
    """The summary's sentences (HTML) and the facts behind them (the ``--json`` ``summary``)."""
    parts = [_model_summary(rig, model, model_meta), _validation_summary(model, validation),
             _design_summary(K, gains, loop), _verify_summary(checked)]
    items = [sentence for sentences, _ in parts for sentence in sentences]
    facts = {key: value for _, part in parts for key, value in part.items()}
    return items, facts


def _model_summary(rig, model, model_meta) -> tuple[list[str], dict]:
    """The summary's sentence on the model (identified from which logs, or the rig file's) and its facts."""
    fitted_logs = _fitted_logs(model_meta)
    if model is not None:
        logs_text = ", ".join(f"<code>{_e(entry.get('path'))}</code>" for entry in fitted_logs) or "logs not recorded"
        samples = model_meta.get("samples")
        sentence = (
            f"<b>Model.</b> rho was identified ({_e(model_meta.get('method', 'identification'))}) from {logs_text}"
            + (f", {int(samples)} samples" if isinstance(samples, (int, float)) else "")
            + f" (<code>{_e(model.source)}</code>); its parameters sit within "
            + f"{_worst_relative_std(model):.1%} (largest relative standard error)."
        )
    else:
        sentence = (f"<b>Model.</b> the physical parameters of the rig file <code>{_e(rig.source)}</code> "
                    "(no identification given: --model).")
    return [sentence], {"identified_from": [entry.get("path") for entry in fitted_logs] if model is not None else []}


def _validation_summary(model, validation) -> tuple[list[str], dict]:
    """The summary's sentence on the held-out prediction (or its absence) and its facts; none without a model
    or a validation."""
    if validation is not None:
        fit = 1.0 - validation.pooled_nrmse
        names = sorted({_log_name(n) for n in validation.names})
        sentence = (
            f"<b>Held-out data.</b> On {', '.join(f'<code>{_e(n)}</code>' for n in names)} (not used for fitting), "
            f"the model predicts the arm angle with a fit of <b>{_pct(fit[0])}</b> and the pendulum angle with "
            f"<b>{_pct(fit[1])}</b> ({validation.windows} windows of {validation.window_s:g} s, each started "
            + ("from the logged state with the controller that ran replayed in closed loop; 100 % is perfect, 0 % "
               "is no better than the angle's mean)." if getattr(validation, "method", None) == "closed-loop replay"
               else "from the measured state; 100 % is perfect, 0 % is no better than holding the window's first "
                    "value).")
        )
        return [sentence], {"validation_fit": {"alpha": float(fit[0]), "beta": float(fit[1]),
                                               "windows": int(validation.windows), "logs": names}}
    if model is not None:
        return ["<b>Held-out data.</b> <span class='warn'>none given</span>: the model was not scored on a log "
                "it was not fitted to (give --validate LOG.csv)."], {"validation_fit": None}
    return [], {}


def _design_summary(K, gains, loop: SampledLoop) -> tuple[list[str], dict]:
    """The summary's sentence on the design (its gains, the sampled loop's poles, margins and step) and its facts."""
    method = "?" if gains.method is None else gains.method
    margins, step = loop.margins, loop.step
    margins_sentence = (
        f"gain margin ×{margins['gain_lower']:.3g} … ×{_g(margins['gain_upper'])}, phase margin "
        f"{_g(margins['phase_deg'])}°, delay margin {_ms(margins['delay_s'])}, disk margin {margins['disk']:.3g} "
        f"(±{_g(margins['disk_gain_db'])} dB with ±{margins['disk_phase_deg']:.3g}° at once)"
        if margins else "<span class='fail'>the sampled loop is not stable: no margins</span>"
    )
    sentence = (
        f"<b>Design.</b> {_e(method)} gains K = [{', '.join(f'{k:.4g}' for k in K.ravel())}] for u = −K x. "
        f"Run as the digital loop (dt = {loop.dt:g} s, delay {loop.delay}), the largest pole radius is "
        f"{loop.analysis.stability_measure:.4f}; {margins_sentence}. An arm step of {STEP_RAD:g} rad settles in "
        f"{_s(step['settling_time'])} with {_pct(step['overshoot'], 0)} overshoot and a peak of "
        f"{step['peak_u']:.2g} V."
    )
    return [sentence], {"design": {"method": method, "K": K.ravel().tolist(),
                                   "spectral_radius": loop.analysis.stability_measure, "margins": margins,
                                   "step": response_scalars(loop.step), "pulse": response_scalars(loop.pulse)}}


def _verify_summary(checked: Checked) -> tuple[list[str], dict]:
    """The summary's sentences on the verification (its verdict, the check closest to its limit, the Monte
    Carlo, the warnings) and its facts."""
    items = []
    cls, word = checked.headline
    closest = checked.closest()
    text = (f"<b>Verify</b>, {_e(checked.source)}: <span class='{cls}'>{_e(word)}</span>. "
            f"{sum(bool(c['passed']) for c in checked.checks)} of {len(checked.checks)} checks pass")
    if closest is not None:
        which = "the closest to its limit" if closest["passed"] else "the furthest over its limit"
        text += (f"; {which} is <code>{_e(closest['name'])}</code> at {_g(closest['value'])} "
                 f"against {COMPARISON_SYMBOLS[closest['comparison']]} {closest['limit']:g} "
                 f"(margin {margin_text(closest)}")
        tilt = float(np.abs(checked.x0[:, 1]).max())
        if closest["name"] == "upright" and closest["value"] is not None and closest["value"] <= tilt * 1.01:
            text += f"; that is the initial tilt of {tilt:g} rad: no run leaned further than it started"
        text += ")"
    text += "."
    mc, mc_facts = checked.monte_carlo, None
    if mc:
        lo, hi = cast(tuple[float, float], checked.success_interval)  # a Monte Carlo has one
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
    return items, {"verify": {"verdict": checked.verdict, "checks_passed": checked.checks_passed,
                              "source": checked.source,
                              "closest": None if closest is None else {"name": closest["name"],
                                                                       "ratio": finite_or_none(limit_used(closest)),
                                                                       "margin": finite_or_none(margin(closest))},
                              "monte_carlo": mc_facts}}


def _identification(page: _Page, rig, model, model_meta, gains: GainsArtefact, equations) -> None:
    """rho as the model artefact holds it, the fit its lineage recorded, and the fit re-computed on the logs."""
    page.section("identification", "Identification")
    rho, nominal = model.rho, rig.plant.rho()
    std = np.sqrt(np.clip(np.diag(model.rho_cov), 0, None))
    # A parameter with no variance at all was held, not estimated (rho3 at the top): said so,
    # never shown as "± 0" with an interval of one point.
    rows = [[name, float(r), "held" if s == 0 else float(s), "—" if s == 0 else float(r - 1.96 * s),
             "—" if s == 0 else float(r + 1.96 * s), float(n), f"{(r - n) / n:+.2%}"]
            for name, r, s, n in zip(RHO_NAMES, rho, std, nominal)]
    page.add(_table(["", "estimate", "std", "95% low", "95% high", f"nominal ({rig.name})", "diff."], rows))
    held = [name for name, s in zip(RHO_NAMES, std) if s == 0]
    if held:
        page.add(f"<p class='muted'>{', '.join(held)} held at {'its' if len(held) == 1 else 'their'} start, not "
                 "estimated (the logs do not excite it; see identify's warnings below): no standard error, no "
                 "interval.</p>")
    said = [w for w in model_meta.get("warnings", []) if isinstance(w, str)]
    if said:
        page.add("<div class='warnings'><b>identify's warnings</b> (from the model's meta)"
                 + "".join(f"<p class='warn'>warning: {_e(w)}</p>" for w in said) + "</div>")
    fit = fit_text(gains.lineage_fit()) or fit_text(lineage_fit(model_meta))
    if fit:
        page.add("<p class='muted'>least-squares fit: " + _e(fit) + "</p>")
    if not equations:
        page.add("<p class='warn'>No identification log given (--log): the fit of the equations is not shown.</p>")
        return
    r2 = [1 - np.sum((e["E"] - e["E_hat"]) ** 2) / np.sum((e["E"] - e["E"].mean()) ** 2) for e in equations]
    page.picture(fit_figure(equations), "identification fit")
    page.add(f"<p class='muted'>R² of (9-8) with this rho on the log: {min(r2):.6f}"
             f"{' (worst experiment)' if len(r2) > 1 else ''}. Re-computed here: the model artefact records its "
             "fit's R² (above), not the fit itself, so the equations are rebuilt from the log with the "
             "identifier settings its meta records.</p>")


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
    first = validation.names[0]
    of_first = [w for w, n in enumerate(validation.names) if n == first]
    fit_first = 1.0 - np.sqrt(np.mean(validation.nrmse[of_first] ** 2, axis=0))
    replay = getattr(validation, "method", None) == "closed-loop replay"
    page.picture(validation_figure(validation, validation_segments[0].dt, fit, first_fit=fit_first,
                                   first_name=_log_name(first), closed_loop=replay),
                 "held-out closed-loop replay" if replay else "held-out prediction")
    page.add(f"<p class='muted'>The figure draws one log, {_e(_log_name(first))} (fit alpha {_pct(fit_first[0])}, "
             f"beta {_pct(fit_first[1])}); the row \"all\" and the headline pool every held-out window "
             f"(alpha {_pct(fit[0])}, beta {_pct(fit[1])}).</p>")
    page.add("<p class='muted'>Re-computed here: the model artefact does not store a held-out prediction, so the "
             "model is run on these logs as <code>rip identify --validate</code> runs it.</p>")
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
    K_lab, lab = compared_loop(loop, spec)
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
    page.section("design", "Design, margins and poles")
    page.add(_table(["", "alpha", "beta", "alpha_dot", "beta_dot"], [["K (u = −K x)", *map(float, K[0])]]))
    page.add(f"<p class='muted'>Computed here: the gains artefact stores K and the design's own poles, not the "
             f"margins and responses of the loop as this rig runs it (dt = {loop.dt:g} s, delay {loop.delay}, on "
             "the model checked), so they are worked out from K and that model.</p>")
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
    loop = checked.loop
    page.section("verify", "Closed loop as it runs on hardware (verify)")
    page.add(f"<p class='muted'>Checks {_e(checked.source)}: the nonlinear model, quantized encoders, "
             f"filtered-difference velocities ({loop['velocity_cutoff']:g} Hz), sample-and-hold, saturation at "
             f"±{_g(loop['v_max'])} V, delay {loop['delay']}.</p>")
    page.add(_table(
        ["check", "value", "limit", MARGIN_HEADER, "result", "what"],
        [[c["name"], *_value_and_limit(c), margin_text(c), "pass" if c["passed"] else "FAIL", c["description"]]
         for c in checked.checks],
        ["" if c["passed"] else "fail" for c in checked.checks],
    ))
    mc = checked.monte_carlo
    if mc:
        page.section("monte_carlo")
        lo, hi = cast(tuple[float, float], checked.success_interval)  # a Monte Carlo has one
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
    page.add("<p class='muted'>The nominal runs are re-run here for this picture: no file stores their traces"
             + (f"; their checks are held to those of <code>{_e(checked.report_path)}</code>"
                if checked.report_path is not None else "") + ".</p>")
    ripple = quantization_ripple(K, loop)
    if ripple is not None:
        page.add(f"<p class='muted'>The command's chatter once balanced is the encoders' quantization through the "
                 f"velocity filter: one count of the pendulum moves u by {ripple['beta_v']:.2g} V, one of the arm by "
                 f"{ripple['alpha_v']:.2g} V (bottom panel; the thick line is its average).</p>")
    return ripple


def _swingup(page: _Page, section) -> None:
    """Gains with a swing-up (design --swing-up): the whole controller from hanging, run here."""
    if section is not None:
        page.section("swingup", "Swing-up from hanging")
        page.add("<p class='muted'>Run here: the gains store the swing-up's parameters, not its runs.</p>")
        page.add(section.html)
        page.picture(section.figure, "swing-up from hanging: angles, voltage, energy, mode")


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


def fit_text(r2: dict[str, float]) -> str:
    """The R² figures an identification recorded (:func:`rip_cli.artefacts.lineage.lineage_fit`), named."""
    return ", ".join(f"{R2_NAMES.get(k, k)} {v:.6f}" for k, v in r2.items())


def _fitted_logs(model_meta: dict) -> list[dict]:
    """The logs a model was fitted to (not its validation logs), from its meta."""
    return [entry for entry in model_meta.get("inputs", [])
            if isinstance(entry, dict) and not entry.get("schema") and entry.get("role") is None]


# --------------------------------------------------------------------------------------
# HTML and number helpers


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


def _log_name(segment_name: str) -> str:
    """A held-out segment's name as the user gave the file (its reading context dropped)."""
    return segment_name.removeprefix("validation log ")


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


#: The fit's R² as identify names them (not the JSON keys).
R2_NAMES = {"r2_E": "R² pendulum equation (9-10)", "r2_F": "R² arm equation (9-11)"}


def _value_and_limit(check: dict) -> list[str]:
    """A check's value and limit as verify prints them: units, fractions as %, the digits that differ."""
    value, limit = value_and_limit(check["value"], check["limit"], check.get("unit", ""))
    return [value, f"{COMPARISON_SYMBOLS[check['comparison']]} {limit}"]


def _g(value) -> str:
    return "∞" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.3g}"


def _s(value: float) -> str:
    return "never (within the run)" if not math.isfinite(value) else f"{value:.3g} s"


def _ms(value) -> str:
    return "∞" if value is None else f"{value * 1e3:.3g} ms"

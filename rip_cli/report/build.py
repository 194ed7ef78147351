"""``rip report``: one self-contained HTML page that answers a lab's questions about a chain.

The page opens with a plain-language summary — what was identified from which logs, how
well the model predicts data it was not fitted to, the design, and whether ``verify``
passed and by how much — and the warnings. Then, with every picture embedded as a PNG
data URI (no external files): identification, held-out prediction, design (margins,
responses, poles), verification (checks, Monte Carlo, nominal runs), swing-up, provenance
(docs/contract.md, rip report, fixes what the page and its JSON hold).

The report renders what the artefacts hold and re-runs only what none of them stores:

* read: ``K`` and the method from the gains; ``rho`` and ``rho_cov`` (the parameter
  table), the logs, samples and method, the reading options and the identifier's settings
  from the model's meta; the least-squares fit's R² from the lineage; the provenance chain
  from every meta; with ``--verify verify.json`` its checks, Monte Carlo (counts, interval,
  worst plants, sensitivity), limits, loop (sample time, delay, velocity cut-off, v_max,
  encoder counts), initial states, warnings and mismatches.
* re-run, because no artefact holds it: the fit of (9-8)/(9-9) on the logs (the model stores
  its R², not the traces), the held-out prediction, the margins, responses and poles of the
  sampled loop as the rig runs it (the gains store the design's own poles only), the
  swing-up's runs, and verify's nominal runs — for the pictures, and with ``--verify`` held
  to the file's numbers while its pass/fail is re-derived from each check's value, limit and
  comparison (:mod:`rip_cli.report.checks`). Without ``--verify``, verify runs here, Monte
  Carlo included. The page says beside each re-computed figure that it is.

Modules: this one loads the files and computes what must be; :mod:`rip_cli.report.checks`
takes verify's answer; :mod:`rip_cli.report.loop` the sampled loop; :mod:`rip_cli.report.page`
lays out the page and :mod:`rip_cli.report.figures` draws it. The core builds the page as a
string and never prints; the CLI writes it atomically.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rip_cli.artefacts.gains import GainsArtefact, load_gains
from rip_cli.artefacts.rho import load_rho_artefact
from rip_cli.core.csvtable import expand_log_paths
from rip_cli.core.defaults import REPORT_MONTE_CARLO, SEED, VALIDATE_WINDOW_S, VELOCITY_CUTOFF_HZ, VERIFY_DURATION_S
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import read_input_bytes, sha256_bytes
from rip_cli.identify.files import (
    identifier_from_meta,
    other_controller_log_options,
    read_controller_log,
    validation_options,
)
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.logs import LogOptions
from rip_cli.identify.pipeline import split_logs
from rip_cli.identify.prediction import Validation, judge_held_out
from rip_cli.identify.replay import ReplayFit
from rip_cli.loop.controller_file import load_controller
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.rig import load_rig
from rip_cli.report.checks import check_chain, load_verify_report
from rip_cli.report.loop import sampled_loop
from rip_cli.report.page import render_page
from rip_cli.swingup.verify import report_section
from rip_cli.verify.plants import IdentifiedModel
from rip_cli.verify.runs import BalanceOptions, LoopOptions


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
    gains: GainsArtefact,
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
    identifier=None,
    notes: list[str] | None = None,
    progress=None,
    compare=None,
    validation_controller=None,
) -> Report:
    """Render the report of a chain.

    Parameters
    ----------
    gains : GainsArtefact
        As :func:`rip_cli.artefacts.gains.load_gains` returns them.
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
        ``rip verify --report`` JSON: its checks, Monte Carlo, limits, loop and initial
        states are reported, its nominal runs re-run for the pictures (and held to its
        numbers). Without it,
        verify runs here with ``duration``, ``velocity_cutoff``, ``monte_carlo``,
        ``spread`` and ``seed``.
    identifier : LeastSquaresIdentifier, optional
        The identifier ``rip identify`` used (:func:`rip_cli.identify.files.identifier_from_meta`);
        it rebuilds the fit exactly. Default: identify's default identifier.
    notes : list of str
        Remarks of the CLI (e.g. logs found from the model's meta), shown in the summary.
    progress : callable, optional
        ``progress(done, 100)``: verify's runs fill the first half, the page's steps the rest.
    compare : rip_cli.loop.controller_file.ControllerSpec, optional
        The lab's controller, analysed on the same sampled loop beside the design.
    validation_controller : rip_cli.loop.controller_file.ControllerSpec, optional
        The controller of the validation logs, when not the model's (its meta's).
    """
    K = gains.K
    verify_progress, step = _report_progress(progress, steps=5)
    model_meta = model_meta or {}
    rho = model.rho if model is not None else rig.plant.rho()
    # Verify runs here only without a verify report (with one, the run is the report's).
    run = None if verify_report is not None else BalanceOptions(
        duration=duration, loop=LoopOptions(velocity_cutoff=velocity_cutoff, monte_carlo=monte_carlo, spread=spread,
                                        seed=seed))
    checked = check_chain(gains, rig, model, verify_report, verify_report_path, run, progress=verify_progress)
    validation: ReplayFit | Validation | None = None
    if model is not None and validation_segments:
        # With the delay, pendulum zero and inner loop the model was identified with, the
        # controller the logs ran under and identify's window: identify --validate's judgement
        # (judge_held_out; docs/contract.md, "Closed-loop validation").
        held_out = validation_options(model_meta, model)
        law = None
        if validation_controller is not None:
            law = LinearLaw.from_spec(validation_controller)
        elif isinstance(model_meta.get("controller"), dict):
            law = LinearLaw.from_dict(model_meta["controller"])
        validation = judge_held_out(rho, validation_segments, held_out_window(model_meta), law, held_out)
    step()
    equations: list = []
    if model is not None and segments:
        equations = (identifier or LeastSquaresIdentifier()).equations(segments, model.rho)
    swingup = report_section(K, gains, rig, model, monte_carlo=monte_carlo, seed=seed)
    step()
    # The loop as the rig runs it (the run's: the rig's sample time, its or the model's delay,
    # fractional as verify checks it).
    loop = sampled_loop(rho, K, float(checked.result.loop["sample_time"]), float(checked.result.loop["delay"]))
    text, sections, plots, facts = render_page(
        K=K, rig=rig, model=model, model_meta=model_meta, gains=gains, checked=checked, loop=loop,
        validation=validation, validation_segments=validation_segments, equations=equations, notes=list(notes or []),
        compare=compare, swingup=swingup, step=step)
    return Report(html=text, sections=sections, plots=plots, verify_passed=checked.verdict == "passed",
                  verdict=checked.verdict, summary=facts, warnings=checked.warnings, mismatches=checked.mismatches)


def held_out_window(model_meta: dict) -> float:
    """The window [s] identify judged held-out logs with: the model's meta ``validate_window``
    (its ``--validate-window``), else identify's default."""
    window = model_meta.get("validate_window")
    if isinstance(window, (int, float)) and not isinstance(window, bool) and window > 0:
        return float(window)
    return VALIDATE_WINDOW_S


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
    if (logs or validate or validate_controller) and model is None:
        raise InputError("--log, --validate and --validate-controller show the fit of a model: "
                         "give the model with --model")
    rig = load_rig(rig_file)
    gains_loaded = load_gains(gains)
    # The model read once, through the one rho loader: its plant, delay and meta.
    loaded = load_rho_artefact(model) if model is not None else None
    identified = IdentifiedModel.from_rho(loaded) if loaded is not None else None
    spec = None
    if compare is not None:
        spec = load_controller(compare)
    verify_report = None
    if verify_file is not None:
        verify_report = load_verify_report(verify_file, read_input_bytes(verify_file, "verify report"))
    meta: dict = {}
    notes: list[str] = []
    warnings: list[str] = []
    segments, validation_segments, identifier, other = [], [], None, None
    if loaded is not None and identified is not None:
        meta = loaded.meta
        identifier = identifier_from_meta(meta)
        segments = _model_logs(model, meta, list(logs), None, notes, warnings)
        if validate_controller is not None:
            if not validate:
                raise InputError("--validate-controller is the controller of --validate logs: give them")
            other = load_controller(validate_controller)
        validation_segments = _model_logs(model, meta, list(validate), "validation", notes, warnings,
                                          controller=other)
    result = build_report(
        gains_loaded, rig, identified, segments, model_meta=meta, validation_segments=validation_segments,
        verify_report=verify_report, verify_report_path=str(verify_file), duration=duration,
        velocity_cutoff=velocity_cutoff, monte_carlo=monte_carlo, spread=spread, seed=seed, identifier=identifier,
        notes=notes, progress=progress, compare=spec, validation_controller=other,
    )
    result.warnings[:0] = warnings
    return result


def _model_logs(model_path, meta: dict, paths: list, role: str | None, notes: list, warnings: list,
                controller=None) -> list:
    """Segments of the logs given, or of the model's own (fitted, or ``role`` validation) ones.

    ``controller``: the controller that ran them when not the model's, checked as identify
    checks it (:func:`~rip_cli.identify.files.other_controller_log_options`,
    :func:`~rip_cli.identify.files.read_controller_log`).
    """
    what = "log" if role is None else "validation log"
    recorded = [entry for entry in meta.get("inputs", []) if isinstance(entry, dict) and not entry.get("schema")]
    fitted = {entry.get("sha256") for entry in recorded if entry.get("role") is None}
    if paths:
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
    fields["columns"] = tuple(fields.get("columns") or ())
    options = LogOptions(**fields).check()
    if controller is not None:
        options = other_controller_log_options(options, controller, f"the logs of {model_path}")
    segments = []
    for path, data in chosen:
        digest = sha256_bytes(data)
        if role is None and fitted and digest not in fitted:
            warnings.append(f"log {path} is not one {model_path} was identified from (its sha256 is not in the model's meta)")
        if role == "validation" and digest in fitted:
            warnings.append(f"validation log {path} is one {model_path} was fitted to: its fit % is not a held-out score")
        segments += read_controller_log(data, f"{what} {path}", options, controller)
    if segments:
        # Split where samples were dropped, as identify split them (a jump ruins a fit or a window).
        segments, found = split_logs(segments, held_out_window(meta) if role == "validation" else None)
        warnings += found
    return segments

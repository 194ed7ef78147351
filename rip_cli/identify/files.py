"""What ``rip identify`` and ``rip report`` read: logs, rig and controller files, and artefacts.

:func:`identify_logs` reads the logs (and the files the options name) as the command
does, records each file's sha256 and role in the provenance, and runs
:func:`rip_cli.identify.pipeline.identify`; the rest rebuild, from a ``rip.rho/1`` artefact's meta,
how its logs were read and fitted, so a report sees them as ``identify`` did.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence, cast

from rip_cli.artefacts.gains import gains_argument
from rip_cli.artefacts.store import Provenance
from rip_cli.core.compressed import decompressed
from rip_cli.core.csvtable import expand_log_paths
from rip_cli.core.defaults import DIFFERENTIATOR, FILTER_CUTOFF_HZ, LOG_OPTIONS
from rip_cli.core.errors import InputError
from rip_cli.core.frame import FRAME_KEYS
from rip_cli.core.inputs import read_input_bytes, sha256_bytes
from rip_cli.identify.advice import shell_glob_advice
from rip_cli.identify.differentiate import DIFFERENTIATORS, make_differentiator
from rip_cli.identify.holdout import HoldOut, split_held_out
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.logs import LogOptions, read_log
from rip_cli.identify.pipeline import IdentifySettings, identify
from rip_cli.identify.prediction import HeldOutModel
from rip_cli.loop.controller_file import check_log_timing, load_controller
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.rig import load_rig


def identify_logs(
    paths: Sequence[str],
    log_options: LogOptions | None = None,
    settings: IdentifySettings | None = None,
    *,
    validate: Sequence[str] = (),
    compare=None,
    starts: Sequence = (),
    feedback: str | None = None,
    controller=None,
    validate_controller=None,
    progress=None,
    hold_out: str | None = None,
):
    """Read the logs as ``rip identify`` does and identify: the command's one core call.

    Parameters
    ----------
    paths : list of str
        Logs to fit, pooled (``-`` = standard input, once).
    log_options : logs.LogOptions, optional
        How to read every log (validation logs too).
    validate : list of str
        Logs scored but not fitted (role ``validation`` in the provenance).
    settings : IdentifySettings, optional
        How to fit (default: the command's defaults).
    compare : path, optional
        A rig file whose nominal rho the result is compared with (role ``compare``).
    starts : list of path
        Rig files whose nominal rho the refinement also starts from (`--start`, role ``start``).
    feedback : str, optional
        A known controller on the motor: a ``rip.gains/1`` artefact (role ``feedback``)
        or ``k1,k2,k3,k4``; about ``settings.feedback_about``.
    controller : path, optional
        The controller file of the controller that ran (role ``controller``): its
        angles' signs and offset are the logs' (an option that contradicts them is
        refused), its columns are read, its sample time must be the logs'.
    validate_controller : path, optional
        The controller file of the ``validate`` logs, when another controller ran them
        (role ``validation-controller``): they are read with its columns and scored by
        replaying it; its angles must be the fitted logs'.
    progress : callable, optional
        Given to the refinement's ``fit``.
    hold_out : str, optional
        ``every:K`` or ``NAME,…``: experiments of the fitted logs held out and scored as
        ``validate`` logs are (:mod:`rip_cli.identify.holdout`); not with ``validate``.

    Returns
    -------
    (Identification, Provenance)
        The provenance holds every file read, by sha256 and role; the identification
        its settings and how the logs were read (:meth:`Identification.meta`).

    Raises
    ------
    InputError
        Unreadable logs, the same data twice, stdin twice, bad options.
    """
    settings = IdentifySettings() if settings is None else settings
    options = (log_options or LogOptions()).check()
    law = spec = controller_data = None
    if controller is not None:
        options, law, spec, controller_data = _fitted_controller(controller, options, settings, feedback)
    rule = None
    if hold_out is not None:
        rule = HoldOut.parse(hold_out)
        if validate:
            raise InputError("--hold-out and --validate both give held-out logs: give one of them")
        if validate_controller is not None:
            raise InputError("--validate-controller is the controller of --validate logs; --hold-out holds out "
                             "logs of the fitted ones' controller (--controller)")
    paths = expand_log_paths(paths, "log")
    validate = expand_log_paths(validate or [], "--validate")
    shell_advice = shell_glob_advice(paths, validate)
    if [*paths, *validate].count("-") > 1:
        raise InputError("standard input ('-') can be read only once; give the other logs as files")
    provenance = Provenance()
    inputs, segments, experiments = _read_fitted_logs(paths, options, spec, provenance)
    if law is not None:
        check_filter_start(law, spec, segments)
    validation_segments: list = []
    if rule is not None:
        segments, validation_segments = split_held_out(experiments, rule)
    validation_law, validation_options, other = None, options, None
    if validate_controller is not None:
        if law is None:
            raise InputError("--validate-controller names the controller of the held-out logs; give the fitted "
                             "logs' with --controller too")
        if not validate:
            raise InputError("--validate-controller is the controller of --validate logs: give them")
        other_data = read_input_bytes(validate_controller, "controller file")
        other = load_controller(validate_controller, data=other_data)
        validation_options = other_controller_log_options(options, other, f"controller file {controller}")
        validation_law = LinearLaw.from_spec(other)
        provenance.add_file(validate_controller, other_data, role="validation-controller")
    for path in validate:
        data = read_input_bytes(path, "validation log")
        provenance.add_file(path, data, role="validation")
        validation_segments += read_controller_log(data, f"validation log {path}", validation_options, other)
    nominal = None
    if compare is not None:
        rig = load_rig(compare)
        provenance.add_digest(compare, rig.sha256, role="compare")
        nominal = {"rig": rig.name, "file": str(compare), "rho": rig.plant.rho()}
    if controller is not None and controller_data is not None:
        provenance.add_file(controller, controller_data, role="controller")
    refine_starts = []
    for path in starts:
        start_rig = load_rig(path)
        provenance.add_digest(path, start_rig.sha256, role="start")
        refine_starts.append((f"{start_rig.name} ({path})", start_rig.plant.rho()))
    settings = settings.resolved(segments, feedback is not None)
    known = None
    if feedback is not None:
        K, gains = gains_argument(feedback, "--feedback")
        if gains is not None:
            provenance.add_artefact(gains.artefact)
            provenance.inputs[-1]["role"] = "feedback"
        known = LinearLaw.from_feedback(K, about=cast(str, settings.feedback_about))
    result = identify(
        segments, settings, validation_segments=validation_segments, nominal=nominal, logs=inputs,
        delay=options.delay, skip=options.skip, controller=law if law is not None else known,
        refine_starts=refine_starts, validation_law=validation_law, progress=progress,
    )
    result.log_options = options
    result.advice = shell_advice + result.advice
    if rule is not None:
        result.hold_out = {"rule": rule.describe(), "held_out": [seg.name for seg in validation_segments],
                           "fitted": len(segments)}
    return result, provenance


def _fitted_controller(controller, options: LogOptions, settings: IdentifySettings, feedback):
    """The fitted logs' controller file (``--controller``), read once: ``(options, law, spec,
    data)``, the log options its frame implies; refuses the options that describe another
    controller (a ``--feedback``, an estimated one, their clamp and filter)."""
    data = read_input_bytes(controller, "controller file")  # read once: its law and its sha256
    spec = load_controller(controller, data=data)
    options = controller_log_options(options, spec)
    law = LinearLaw.from_spec(spec)
    if feedback is not None or settings.estimate_feedback:
        raise InputError("--controller says which controller ran; --feedback and --estimate-feedback describe "
                         "one too: give one of them")
    described = [flag for flag, given in (("--v-max", settings.v_max is not None),
                                          ("--feedback-velocity-cutoff", settings.feedback_velocity_cutoff is not None))
                 if given]
    if described:
        raise InputError(f"{', '.join(described)} with --controller: the controller file says its clamp ('v_max') "
                         "and its velocity filter ('velocity'); these options describe a --feedback or "
                         "--estimate-feedback controller")
    return options, law, spec, data


def _read_fitted_logs(paths, options: LogOptions, spec, provenance: Provenance):
    """The fitted logs, each read once and recorded in ``provenance`` in order: ``(inputs,
    segments, experiments)`` (the logs' summaries, their segments, and ``(path, segment
    name or None, segment)`` for ``--hold-out``). The same data given twice is refused."""
    inputs: list[dict] = []
    segments: list = []
    experiments: list = []
    seen: dict[str, tuple[str, bool]] = {}  # content sha256 -> (path, stored plain)
    for path in paths:
        data = read_input_bytes(path, "log")
        entry = provenance.add_file(path, data)
        # Pooled twice, the same samples would halve the variance the fit reports: the
        # content compared is the CSV itself, so run.csv and run.csv.gz are one log.
        plain = decompressed(data, f"log {path}")
        content = entry["sha256"] if plain is data else sha256_bytes(plain)
        if content in seen:
            how = "" if plain is data and seen[content][1] else " once decompressed"
            raise InputError(f"log {path} holds the same data as log {seen[content][0]}{how}; "
                             "give each experiment once")
        seen[content] = (path, plain is data)
        found = read_controller_log(plain, f"log {path}", options, spec)
        segments += found
        prefix = f"log {path} segment "
        experiments += [(path, seg.name[len(prefix):] if seg.name.startswith(prefix) else None, seg) for seg in found]
        inputs.append({"path": path, "sha256": entry["sha256"], "segments": len(found),
                       "samples": int(sum(len(s) for s in found))})
    return inputs, segments, experiments


def controller_log_options(options, spec):
    """``options`` with the controller file's angles and columns (docs/contract.md, Controller file).

    The file's signs and offset say how the log's angles map to rip's, as
    ``--alpha-sign``, ``--beta-sign``, ``--beta-offset`` and ``--v-sign`` do: an option
    left at its default takes the file's value, one given otherwise must agree.

    Raises
    ------
    InputError
        An option contradicting the file (naming both), or ``--delay`` (the file's
        ``delay`` is the controller's).
    """
    clash = []
    given_frame, wanted_frame = options.frame, spec.frame
    for name in FRAME_KEYS:  # the option --alpha-sign is the file's angles.alpha_sign, ...
        given, wanted = getattr(given_frame, name), getattr(wanted_frame, name)
        if given != LOG_OPTIONS[name] and not math.isclose(given, wanted, abs_tol=1e-12):
            clash.append(f"--{name.replace('_', '-')} {given:g} but angles.{name} is {wanted:g}")
    if clash:
        raise InputError(f"controller file {spec.source}: " + "; ".join(clash)
                         + ": the log options contradict how the controller read the angles (drop the option, "
                         "or correct the file)")
    if options.delay:
        raise InputError(f"--delay {options.delay} with --controller: the controller's delay is its file's "
                         f"'delay' ({spec.delay:g} in {spec.source}); drop --delay")
    return dataclasses.replace(options, **spec.frame.to_dict(), columns=tuple(spec.columns())).check()


def other_controller_log_options(options, spec, fitted: str):
    """How logs run under another controller ``spec`` are read, beside logs read with ``options``.

    Its columns replace the fitted logs' (and ``delay`` is the file's, as for
    :func:`controller_log_options`); its angles must map the logs as ``options`` do. One
    check, for ``identify --validate-controller`` and ``report --validate-controller``.

    Raises
    ------
    InputError
        Naming ``fitted`` (what read the fitted logs), the file and the ``angles.*`` key that
        differ: the same rig's logs map to rip's angles one way.
    """
    plain = {name: LOG_OPTIONS[name] for name in FRAME_KEYS}
    other = controller_log_options(dataclasses.replace(options, columns=(), delay=0, **plain), spec)
    for name in plain:
        if not math.isclose(getattr(other, name), getattr(options, name), abs_tol=1e-12):
            raise InputError(f"{fitted} and controller file {spec.source} read the angles differently "
                             f"(angles.{name} {getattr(other, name):g}, not {getattr(options, name):g}): "
                             "the same rig's logs map to rip's angles one way")
    return other


def check_filter_start(law, spec, segments) -> None:
    """Refuse a controller whose rates' filter is still starting up at the end of every log.

    The fit uses a log's samples only once the filter has forgotten how it started
    (:meth:`~rip_cli.loop.law.LinearLaw.settle_samples`); a ``velocity.tau`` so small that
    this outlasts every log leaves nothing to fit, said as that (docs/contract.md,
    Controller file).
    """
    if not segments or spec is None or not spec.velocity_given:
        return
    head = law.settle_samples()
    longest = max(len(seg) for seg in segments)
    if head < longest:
        return
    raise InputError(
        f"controller file {spec.source}: its {spec.velocity_filter} velocity filter ('velocity.tau' = {spec.tau:g} "
        f"rad/s, pole {law.pole:.6g} at {spec.sample_time:g} s) takes {head} samples ({head * spec.sample_time:.4g} s) "
        f"to forget its start, more than every log holds (the longest: {longest} samples): no sample is left to "
        "fit; is 'velocity.tau' in rad/s?")


def read_controller_log(data: bytes, where: str, options, spec=None) -> list:
    """:func:`read_log` of a log the controller ``spec`` ran (if any): its columns present, its sample time.

    Raises
    ------
    InputError
        Every controller column missing, with its key (``reference.alpha: column … not
        in log …``); a segment whose sample time is not the file's ``sample_time``.
    """
    found = read_log(data, where, options, controller=spec)
    if spec is not None:
        for seg in found:
            check_log_timing(spec, seg.dt, seg.name)
    return found


def identifier_from_meta(meta: dict) -> LeastSquaresIdentifier:
    """The least-squares identifier a ``rip.rho/1`` artefact was made with (from its meta).

    Artefacts written before the settings were recorded in full (``identifier`` holding
    ``filter_cutoff``, ``differentiator`` and ``window``) are read too.
    """
    settings = meta.get("identifier") or {}
    if isinstance(settings.get("least_squares"), dict):
        return LeastSquaresIdentifier.from_params(settings["least_squares"])
    cutoff = settings.get("filter_cutoff", FILTER_CUTOFF_HZ)
    name = settings.get("differentiator") or DIFFERENTIATOR
    if name not in DIFFERENTIATORS:
        make_differentiator(name, option="the model's differentiator")
    return LeastSquaresIdentifier(DIFFERENTIATORS[name].for_identification(cutoff, settings.get("window")), cutoff)


def validation_options(meta: dict, model) -> HeldOutModel:
    """What ``identify --validate`` ran a written model with besides rho, rebuilt from its artefact.

    The same as :attr:`Identification.model_options` of the identification that wrote it:
    its inner loop and clamp; after a refinement, also the refined (or given) delay beyond
    the logs' own ``--delay`` shift and the refined (or given) pendulum zero.

    Parameters
    ----------
    meta : dict
        The ``rip.rho/1`` artefact's meta (:meth:`Identification.meta`).
    model : rip_cli.verify.plants.IdentifiedModel
        The artefact as loaded (its total ``delay`` and ``feedback``).

    Returns
    -------
    HeldOutModel
        As :func:`rip_cli.identify.prediction.judge_held_out` takes it.
    """
    settings = meta.get("identifier") or {}
    refine = settings.get("refine")
    if not isinstance(refine, dict):
        return HeldOutModel(feedback=model.feedback, v_max=(settings.get("least_squares") or {}).get("v_max"))
    read = float((meta.get("log_options") or {}).get("delay") or 0)
    delay = float(model.delay) - read if model.delay is not None else float(refine.get("delay") or 0.0)
    offset = meta.get("beta_offset")
    refined = isinstance(offset, dict) and offset.get("source") == "refine"
    beta_offset = float(cast(dict, offset)["value"]) if refined else float(refine.get("beta_offset") or 0.0)
    return HeldOutModel(delay=delay, beta_offset=beta_offset, feedback=model.feedback, v_max=refine.get("v_max"))


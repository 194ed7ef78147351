"""``rip identify``'s pipeline: its settings, the whole identification, and what it found.

:func:`identify` reads nothing: it takes segments and runs the least squares
(:mod:`rip_cli.identify.leastsquares`), the advice on how the logs were read
(:mod:`rip_cli.identify.advice`, :mod:`rip_cli.identify.delays`), the refinement (:mod:`rip_cli.identify.refine`)
and the validation, under one :class:`IdentifySettings`; :class:`Identification` is its
result (:mod:`rip_cli.identify.identification`). Reading the log files is :mod:`rip_cli.identify.files`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import cast

import numpy as np

from rip_cli.core.checks import check_window, spans_window, window_steps
from rip_cli.core.defaults import (
    CLOSED_LOOP_CUTOFF_HZ,
    DIFFERENTIATOR,
    FEEDBACK_ABOUT,
    FILTER_CUTOFF_HZ,
    REFINE_LOSS,
    REFINE_MAX_NFEV,
    REFINE_WINDOW_S,
    VALIDATE_WINDOW_S,
    VELOCITY_CUTOFF_HZ,
)
from rip_cli.core.errors import EstimationError, InputError, RipError
from rip_cli.identify.advice import (
    POLE_SEARCH,
    RHO3_PRIOR_SPREAD,
    counts_advice,
    delay_options,
    drop_arm_side_warnings,
    estimate_law_pole,
    estimate_velocity_cutoff,
    feedback_advice,
    first_row_advice,
    given_refine,
    junk_advice,
    rho3_prior,
    rho3_prior_note,
    smooth_step,
    velocity_advice,
)
from rip_cli.identify.delays import delay_advice, delay_search, with_voltage
from rip_cli.identify.differentiate import DIFFERENTIATORS, Differentiator, make_differentiator
from rip_cli.identify.identification import Identification, relative_difference  # noqa: F401 (re-exported)
from rip_cli.identify.instruments import closed_loop_least_squares
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.leastsquares_report import R2_WARN
from rip_cli.identify.logs import UPRIGHT_TILT, dropout_warning, max_tilt, split_at_dropouts
from rip_cli.identify.prediction import HeldOutModel, judge_held_out
from rip_cli.identify.refine import OutputErrorRefiner
from rip_cli.loop.law import LinearLaw, law_or_feedback, side_of
from rip_cli.plant.model import UNIFORM_ROD_RHO3
from rip_cli.plant.physical import physical_start

#: The refinement's relative cost decrease that counts as converged under a controller file.
CLOSED_LOOP_FTOL = 1e-6
#: The datasheet prior of the refinement under a controller file: each rho's standard
#: deviation relative to it (0.5: a factor of about 1.6, far wider than a datasheet's error).
PRIOR_SPREAD = 0.5
#: A prior's relative spread that says nothing (the refinement's prior on rho3 alone).
UNINFORMATIVE = 1e3


#: Options that set up the refinement, refused without it.
NEEDS_REFINE = "--start, --refine-delay and --refine-offset set up the refinement: add --refine"


@dataclasses.dataclass(frozen=True)
class IdentifySettings:
    """How ``rip identify`` fits, besides how the logs are read (docs/contract.md, identify).

    Each field is the option of the same name (``refine_window`` is ``--refine-window``)
    and holds its default. The fields are checked once, when the settings are made: a bad
    one raises :class:`~rip_cli.core.errors.InputError` naming its option. (``refine_loss`` is
    the refinement's, checked when it runs.)

    Attributes
    ----------
    differentiator : str
        A name in :data:`~rip_cli.identify.differentiate.DIFFERENTIATORS`.
    window : int, optional
        Savitzky–Golay window [samples]; default: each experiment's, from its sample time
        and encoder step.
    filter_cutoff : float, optional
        Cut-off of the low-pass on every regressor and target [Hz]; default
        :meth:`cutoff`'s.
    refine : bool
        Refine by the output-error fit (:class:`~rip_cli.identify.refine.OutputErrorRefiner`),
        started from the least squares, with windows of ``refine_window`` [s].
    refine_delay, refine_offset : bool
        The refinement also estimates a fractional input delay beyond the logs' ``--delay``,
        the pendulum's zero offset.
    refine_loss : str
        The refinement's loss (``linear`` or ``soft_l1``).
    refine_max_nfev : int
        The refinement's most cost evaluations per start.
    validate_window : float
        Prediction window of the validation [s].
    feedback_about : str, optional
        Reference state of a known or estimated feedback (``upright`` or ``hanging``); None:
        the side the fitted logs sit on (:meth:`resolved`, :func:`rip_cli.loop.law.side_of`).
    estimate_feedback : bool
        Estimate a hidden linear feedback (and a voltage offset) with rho.
    feedback_velocity_cutoff : float, optional
        Cut-off of the logging controller's velocity filter [Hz]; default
        ``VELOCITY_CUTOFF_HZ``, or estimated with ``estimate_feedback``.
    v_max : float, optional
        The amplifier's clamp [V]: the motor saw the feedback's voltage clamped to it.
    """

    differentiator: str = DIFFERENTIATOR
    window: int | None = None
    filter_cutoff: float | None = None
    refine: bool = False
    refine_window: float = REFINE_WINDOW_S
    refine_delay: bool = False
    refine_offset: bool = False
    refine_loss: str = REFINE_LOSS
    refine_max_nfev: int = REFINE_MAX_NFEV
    validate_window: float = VALIDATE_WINDOW_S
    feedback_about: str | None = None
    estimate_feedback: bool = False
    feedback_velocity_cutoff: float | None = None
    v_max: float | None = None

    def __post_init__(self):
        # Seconds as floats, as the refinement and the validation record them.
        object.__setattr__(self, "refine_window", check_window(self.refine_window, "--refine-window"))
        object.__setattr__(self, "validate_window", check_window(self.validate_window, "--validate-window"))
        nfev = self.refine_max_nfev
        if isinstance(nfev, bool) or not isinstance(nfev, numbers.Integral) or nfev < 1:
            # Named here, as the option: the refinement itself would call it max_nfev.
            raise InputError(f"--refine-max-nfev must be a whole number of evaluations >= 1, got {nfev!r}")
        if self.differentiator not in DIFFERENTIATORS:
            make_differentiator(self.differentiator)  # the error naming the choices
        # The identifier's own checks, on what it will be given.
        LeastSquaresIdentifier(
            cutoff_hz=FILTER_CUTOFF_HZ if self.filter_cutoff is None else self.filter_cutoff,
            estimate_feedback=self.estimate_feedback,
            feedback_about=FEEDBACK_ABOUT if self.feedback_about is None else self.feedback_about,
            velocity_cutoff=VELOCITY_CUTOFF_HZ if self.feedback_velocity_cutoff is None
            else self.feedback_velocity_cutoff,
            v_max=self.v_max,
        ).check()
        self.make_differentiator(FILTER_CUTOFF_HZ if self.filter_cutoff is None else self.filter_cutoff)
        if not self.refine and (self.refine_delay or self.refine_offset):
            raise InputError(NEEDS_REFINE)

    def resolved(self, segments, known_feedback: bool) -> "IdentifySettings":
        """These settings with the feedback's reference decided: as given; else, with a feedback
        (``known_feedback``, or ``estimate_feedback``), the side the fitted ``segments`` sit on (a
        feedback about the other rest would see beta's error wrap at ±pi on every sample);
        else :data:`~rip_cli.core.defaults.FEEDBACK_ABOUT`, which then only names a default."""
        if self.feedback_about is not None:
            return self
        sided = (known_feedback or self.estimate_feedback) and segments
        about = side_of(np.concatenate([seg.beta for seg in segments])) if sided else FEEDBACK_ABOUT
        return dataclasses.replace(self, feedback_about=about)

    def cutoff(self, segments, law=None) -> float:
        """The filter cut-off [Hz]: ``filter_cutoff``, else ``FILTER_CUTOFF_HZ``; under a controller
        (``law``) ``CLOSED_LOOP_CUTOFF_HZ`` for logs that stay within 0.3 rad of the top, going
        smoothly (:func:`smooth_step`) to ``FILTER_CUTOFF_HZ`` as their largest tilt reaches pi / 2."""
        if self.filter_cutoff is not None:
            return self.filter_cutoff
        # A balancing loop's motion lies above the 3 Hz that suits swinging logs: filtered
        # at 3 Hz, what tells the arm equation apart is gone (docs/contract.md, identify).
        if law is None:
            return FILTER_CUTOFF_HZ
        # A balancing loop's motion lies above the 3 Hz that suits swinging logs. A threshold
        # on the tilt was a cliff (one encoder count switched 10 to 3 Hz), and the
        # instrumental-variable estimate moves with the cut-off even by parts in 1e5; so the
        # cut-off goes from 10 Hz at the top to 3 Hz with the pendulum horizontal along a
        # smooth step whose every derivative is 0 at both ends: a count past 0.3 rad moves it
        # by less than a double's precision (docs/contract.md, identify).
        reach = smooth_step((max_tilt(segments) - UPRIGHT_TILT) / (0.5 * math.pi - UPRIGHT_TILT))
        return CLOSED_LOOP_CUTOFF_HZ * (FILTER_CUTOFF_HZ / CLOSED_LOOP_CUTOFF_HZ) ** reach

    def make_differentiator(self, cutoff: float) -> Differentiator | None:
        """The differentiator before a low-pass at ``cutoff`` [Hz]; None: each experiment's own."""
        return DIFFERENTIATORS[self.differentiator].for_identification(cutoff, self.window)


def _numeric_failures(function):
    """Report NumPy/SciPy numeric failures of ``function`` as one :class:`EstimationError`."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except RipError:
            raise  # already one clear message (InputError is a ValueError too)
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError, ValueError) as exc:
            detail = " ".join(str(exc).split()) or type(exc).__name__
            raise EstimationError(
                f"the identification failed numerically ({type(exc).__name__}: {detail}); the logs and options "
                "leave the model undetermined there: check the angle columns and units (--counts), the filter "
                "(--filter-cutoff) and the excitation; nothing was written"
            ) from None

    return wrapper


@_numeric_failures
def identify(
    segments,
    settings: IdentifySettings | None = None,
    *,
    validation_segments=(),
    nominal: dict | None = None,
    logs=(),
    delay: int = 0,
    skip: int = 0,
    controller: LinearLaw | None = None,
    refine_starts=(),
    validation_law: LinearLaw | None = None,
    progress=None,
) -> Identification:
    """The whole identification of ``rip identify``: least squares, refinement, validation.

    Parameters
    ----------
    segments : list of Segment
        The experiments to fit, pooled.
    settings : IdentifySettings, optional
        How to fit (default: the command's defaults).
    validation_segments : list of Segment
        Experiments not fitted, on which the final model's predictions are scored over
        windows of ``settings.validate_window`` s.
    nominal : dict, optional
        ``{"rig", "file", "rho"}``: a rig's nominal rho to compare with.
    logs : list of dict
        Descriptions of the logs read, carried into :meth:`Identification.to_dict`.
    delay, skip : int
        The input delay and junk samples the logs were read with, so the advice on a
        wrong delay (:func:`~rip_cli.identify.delays.delay_advice`) or junk at the start
        (:func:`~rip_cli.identify.advice.junk_advice`) can name the option values to use instead.
    controller : LinearLaw, optional
        The controller that ran while the logs were recorded, known (one type for every kind).
        A feedback (``--feedback``, :meth:`~rip_cli.loop.law.LinearLaw.from_feedback`) acted on
        the motor (see :class:`~rip_cli.identify.leastsquares.LeastSquaresIdentifier` and
        docs/contract.md, "closed-loop logs"); ``settings.estimate_feedback`` estimates one
        instead. A controller file's law (with its own rates' filter; docs/contract.md,
        "Identifying under the lab's controller"): the least squares regresses on the voltage the
        motor saw, with instruments from the closed loop replayed on an auxiliary model
        (:mod:`rip_cli.identify.instruments`); the refinement replays the closed loop in each
        window; validation scores the closed-loop replay (:func:`rip_cli.identify.replay.replay_fit`).
    validation_law : rip_cli.loop.law.LinearLaw, optional
        The controller of the validation logs when it is another one (default the fitted logs'
        controller file): a
        model identified under one controller scored on logs of another.
    progress : callable, optional
        Given to the refinement's ``fit``.

    Every experiment (fitted or validated) is first split where samples were dropped
    (:func:`split_logs`). Numeric failures anywhere are reported as
    :class:`EstimationError`, never as a NumPy or SciPy exception.
    """
    # One slot, two ways a known controller acted: a controller file's law ran its own rates'
    # filter (replayed), a feedback acted on the logged readings (regressed with rho).
    law, feedback = law_or_feedback(controller)
    settings = (IdentifySettings() if settings is None else settings).resolved(segments, feedback is not None)
    if refine_starts and not settings.refine:
        raise InputError(NEEDS_REFINE)
    validate_window = settings.validate_window
    filter_cutoff = settings.cutoff(segments, law)
    differentiator = settings.make_differentiator(filter_cutoff)
    counts = counts_advice(segments)
    advice = first_row_advice(segments, skip, delay) + junk_advice(segments, skip, delay)
    segments, notes = split_logs(segments)
    advice += notes
    if validation_segments:
        validation_segments, notes = split_logs(validation_segments, validate_window)
        advice += notes
    if law is not None and law.pole_estimated:
        # The controller file gave no rates' filter: its pole is estimated with its gains.
        law = estimate_law_pole(segments, law, lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=filter_cutoff))
        advice.append(f"the controller's rates' filter was not given: its pole is estimated, {law.pole:.5g} per sample "
                      f"(rip's matched filter at {law.velocity_filter.cutoff:.4g} Hz)")
    if law is not None:
        if law.voltage == "excitation":
            # The least squares needs the voltage the motor saw: the law rebuilds it.
            segments = [with_voltage(seg, law.commanded(seg)) for seg in segments]
    ls, plain = _least_squares(segments, law, settings, differentiator, filter_cutoff, feedback, delay,
                               refine_starts, nominal, advice, counts)
    advice = _advise(segments, ls, law, settings, delay, counts, advice)
    refiner = _refine(segments, ls, law, settings, refine_starts, nominal, progress, advice) if settings.refine else None
    result = Identification(ls, refiner, nominal=nominal, logs=logs, advice=advice, known_delay=delay)
    result.law = law
    result.plain_least_squares = plain
    validation_law = validation_law or law
    result.validate_window = validate_window
    if validation_segments:
        # The one judgement of held-out logs (judge_held_out): under a controller the model
        # is judged in closed loop, the held-out logs' own controller replayed on it
        # (docs/contract.md, "Closed-loop validation"); the report judges them the same way.
        result.validation = judge_held_out(result.rho, validation_segments, validate_window, validation_law,
                                           result.model_options)
        if nominal is not None:
            # The rig file's model on the same windows, with what the user told (a known
            # controller and its clamp) and nothing estimated: the baseline to beat.
            nominal_options = (HeldOutModel(delay=float(validation_law.delay)) if validation_law is not None
                               else result.nominal_options)
            result.nominal_validation = judge_held_out(nominal["rho"], validation_segments, validate_window,
                                                       validation_law, nominal_options)
        if refiner is not None:
            # The refinement's start on the same windows: a refinement that predicts them
            # worse than where it began says so (docs/contract.md, "The validation decides").
            start = dataclasses.replace(result.model_options, delay=float(refiner.delay),
                                        beta_offset=float(refiner.beta_offset))
            result.start_validation = judge_held_out(refiner.rho0_, validation_segments, validate_window,
                                                     validation_law, start)
        if validation_law is not None and max_tilt(validation_segments) < 0.5 * math.pi:
            # What a replay far below 0 % cannot tell: whether the loop itself is unstable on
            # that model, or stable and drifting from the logged motion. The held-out logs stay
            # above the horizontal, where the upright's linear model describes them.
            result.loop_radius = _loop_radius(validation_law, result.rho, result.model_options.delay or 0.0)
            if nominal is not None:
                result.nominal_loop_radius = _loop_radius(validation_law, nominal["rho"], float(validation_law.delay))
    return result


def _least_squares(segments, law, settings: IdentifySettings, differentiator, filter_cutoff, feedback, delay: int,
                   refine_starts, nominal, advice: list[str], counts: list[str]):
    """The least squares of :func:`identify`: in closed loop under a controller file's ``law``
    (instruments, rho3's prior), else with the feedback options; ``(ls, plain)``, the advice
    appended to ``advice``. A failure is raised with what is wrong with the logs in its message."""
    plain = None
    try:
        if law is not None:
            aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
            # rho3 acts through sin(beta)^2 alone, which a balancing loop hardly moves: its prior
            # (the rig's, else a uniform rod's) weighs against what the logs say, whatever
            # they say; no threshold on the tilt decides (docs/contract.md, "At the top").
            prior = rho3_prior(aux)
            ls, plain, notes = closed_loop_least_squares(
                lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=filter_cutoff, rho3_prior=prior),
                segments, law, aux)
            advice += notes
            if not settings.refine:  # (the refinement says it of its own)
                advice += rho3_prior_note(ls.rho_[2], ls.std_[2], prior, aux is not None)
        else:
            given = settings.feedback_velocity_cutoff
            estimate_pole = settings.estimate_feedback and given is None
            velocity_cutoff = VELOCITY_CUTOFF_HZ if given is None else given
            make = lambda cutoff: LeastSquaresIdentifier(  # noqa: E731
                differentiator, cutoff_hz=filter_cutoff, feedback=feedback, estimate_feedback=settings.estimate_feedback,
                feedback_about=cast(str, settings.feedback_about), velocity_cutoff=cutoff, v_max=settings.v_max,
                feedback_delay=delay,
            )
            ls = make(velocity_cutoff).fit(segments)
            if estimate_pole:
                # The hidden controller's velocity filter is estimated with its gains.
                found = estimate_velocity_cutoff(segments, ls)
                if found is None:
                    advice.append(
                        f"the hidden controller's velocity filter could not be estimated: the arm equation asks for a "
                        f"cut-off beyond {POLE_SEARCH:g} times {velocity_cutoff:g} Hz either way, which looks "
                        "like an input delay or friction the model lacks, not a filter; it was taken at "
                        f"{velocity_cutoff:g} Hz"
                        + (", where the refinement starts its estimate with the gains and rho" if settings.refine else
                           f" (--feedback-velocity-cutoff HZ gives it; {delay_options(settings, delay)})"))
                else:
                    ls = make(found).fit(segments)
                    ls.velocity_cutoff_estimated_ = True
    except EstimationError as exc:
        if advice or counts:
            # What is wrong with the logs explains the failure: say it in the one message.
            raise EstimationError(f"{exc}; note: " + "; ".join(counts + advice)) from None
        raise
    return ls, plain


def _advise(segments, ls, law, settings: IdentifySettings, delay: int, counts: list[str], advice: list[str]) -> list[str]:
    """The advice after the least squares: counts read as radians first, then (without a
    controller file) the delay, the hidden controller and the velocity filter."""
    if counts and (ls.r2_["E"] < R2_WARN or not ls.consistent_):
        # Counts read as radians: the cause of everything else, so first.
        advice = counts + advice
    # A delay that makes the arm equation fit outright is the cause of its misfit, not a
    # controller; otherwise a controller explains the misfit, and the delay is not named.
    if law is None:
        # (With the controller given, the advice on a hidden one or on a delay is moot.)
        search = delay_search(segments, ls, delay)
        late = search is not None and search.fits
        if late:
            drop_arm_side_warnings(ls)
        controller = [] if late else feedback_advice(segments, ls)
        # A filter estimated, or searched for without success (which said so, and what it
        # took), is not second-guessed by the coarse refits of velocity_advice.
        estimated_pole = settings.estimate_feedback and settings.feedback_velocity_cutoff is None
        advice += controller + ([] if estimated_pole else velocity_advice(segments, ls))
        if not controller:
            advice += [given_refine(a, settings) for a in delay_advice(segments, ls, delay, search)]
    return advice


def _refine(segments, ls, law, settings: IdentifySettings, refine_starts, nominal, progress, advice: list[str]):
    """The refinement of :func:`identify` (``--refine``) from the least squares ``ls``: the
    closed-loop priors under a controller file, the hidden controller whole with
    ``--estimate-feedback``; its notes appended to ``advice``. Returns the fitted
    :class:`OutputErrorRefiner`."""
    refine_window = settings.refine_window
    # Refine on what the least squares used, less experiments shorter than a window
    # (under a law the least squares used pieces of every log).
    used = segments if law is not None else [seg for seg in segments if seg.name in set(ls.segments_)]
    # Counted as the refinement counts them (checks.spans_window), so an experiment
    # exactly one window long is refined and one a sample shorter is skipped, not refused.
    long_enough = [seg for seg in used if spans_window(len(seg), refine_window, seg.dt)]
    for seg in used:
        if seg not in long_enough:
            advice.append(f"{seg.name}: {len(seg)} samples ({(len(seg) - 1) * seg.dt:.3g} s) do not span one "
                          f"refinement window of {refine_window:g} s "
                          f"({window_steps(refine_window, seg.dt) + 1} samples); refined without it")
    if not long_enough:
        raise InputError(f"no experiment is as long as one refinement window of {refine_window:g} s; "
                         "give a shorter --refine-window")
    options = {
        "fit_delay": settings.refine_delay, "fit_beta_offset": settings.refine_offset,
        "loss": settings.refine_loss, "max_nfev": settings.refine_max_nfev, "feedback": ls.feedback_,
        # The refinement starts from the zero the least squares corrected (true = logged + offset).
        "beta_offset": (ls.beta_offset_ or 0.0) if ls.beta_offset_corrected_ else 0.0,
        "v_max": ls.v_max, "velocity_cutoff": ls.velocity_cutoff,
    }
    if settings.estimate_feedback and law is None:
        # The hidden controller whole, with rho and the delay: the least squares' start, its
        # alpha-rate gain folded into rho4 (docs/contract.md, "closed-loop logs").
        options["fit_feedback"] = True
    if law is not None:
        options.update(law=law, delay=float(law.delay))
        aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
        if aux is not None:
            # The replayed loop barely sees the arm's reaction to the pendulum: its inertia
            # and motor gain can grow together along a valley, hundreds of times over. The
            # rig's datasheet, within a factor of about 1.6 (PRIOR_SPREAD in log terms), is
            # the refinement's prior there; where the logs speak they outweigh it. The
            # datasheet is a start too (the IV estimate can be far off on weak excitation).
            aux = np.asarray(aux, dtype=float)
            spread = np.full(7, PRIOR_SPREAD)
            spread[2] = RHO3_PRIOR_SPREAD
            options["prior"] = (aux, np.diag((spread * aux) ** 2))
            if not refine_starts:
                refine_starts = [(f"{cast(dict, nominal)['rig']} (--compare)", aux)]
        else:
            # No rig: the prior is on rho3 alone (a uniform rod's); the rest is the logs'.
            mean = physical_start(np.concatenate([ls.rho_[:2], [UNIFORM_ROD_RHO3], ls.rho_[3:]]))[0]
            variance = (UNINFORMATIVE * mean) ** 2
            variance[2] = (RHO3_PRIOR_SPREAD * mean[2]) ** 2
            options["prior"] = (mean, np.diag(variance))
        # Along that valley the cost falls by parts in 1e8 per step for hundreds of
        # steps while the prediction no longer changes: a part in 1e6 is converged.
        options["ftol"] = CLOSED_LOOP_FTOL
    refiner = OutputErrorRefiner(window=refine_window, **options).fit(
        long_enough, ls.rho_, starts=refine_starts, progress=progress)
    if options.get("fit_feedback") and refiner.hidden_problem_ is not None:
        # Logs that do not show the controller's filter (no rate gains, or no lag that tells
        # the alpha-rate gain from rho4) leave a valley: the least squares' controller is kept.
        advice.append(f"the hidden controller could not be estimated whole with rho ({refiner.hidden_problem_}): "
                      "the refinement kept the least squares' gains and filter, the alpha-rate gain folded into "
                      "rho4 (docs/contract.md, closed-loop logs)")
        options["fit_feedback"] = False
        refiner = OutputErrorRefiner(window=refine_window, **options).fit(
            long_enough, ls.rho_, starts=refine_starts, progress=progress)
    if law is not None:
        mean, variance = options["prior"][0][2], options["prior"][1][2, 2]
        advice += rho3_prior_note(refiner.rho_[2], refiner.std_[2], (float(mean), math.sqrt(variance)),
                                  aux is not None)
    return refiner


def _loop_radius(law, rho, delay: float) -> float | None:
    """:meth:`LinearLaw.spectral_radius`, or None for a model with no linear model (rho1 = rho2²)."""
    try:
        return law.spectral_radius(rho, delay=delay)
    except InputError:
        return None


def split_logs(segments, validate_window: float | None = None) -> tuple[list, list[str]]:
    """Experiments split where samples were dropped, as ``identify`` and ``report`` read them.

    Parameters
    ----------
    segments : list of Segment
    validate_window : s, optional
        Given for validation logs: pieces shorter than one prediction window cannot be
        scored and are left out, named.

    Returns
    -------
    pieces : list of Segment
    warnings : list of str
        The dropouts found (:func:`rip_cli.identify.logs.dropout_warning`) and the pieces left out.

    Raises
    ------
    InputError
        No validation piece is as long as one window.
    """
    pieces, dropped = split_at_dropouts(segments)
    warnings = dropout_warning(dropped, "the fitted logs" if validate_window is None else "the validation logs")
    if validate_window is None or not dropped:
        return pieces, warnings
    short = [seg for seg in pieces if (len(seg) - 1) * seg.dt < validate_window]
    pieces = [seg for seg in pieces if seg not in short]
    if short:
        warnings.append(f"{len(short)} validation piece(s) shorter than one --validate-window of "
                        f"{validate_window:g} s were not scored: " + ", ".join(seg.name for seg in short[:6])
                        + (" …" if len(short) > 6 else ""))
    if not pieces:
        raise InputError("after splitting at dropped samples no validation piece is as long as one "
                         f"--validate-window of {validate_window:g} s; give a shorter window")
    return pieces, warnings


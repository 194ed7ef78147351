"""What the logs say beyond rho: how they were read, and what acted on the motor.

Each advice names the option value that fixes what it found: junk samples at an
experiment's start (``--skip``), angles in raw counts (``--counts``), a controller
acting on the motor while only the excitation was logged (``--estimate-feedback``), a
wrong controller velocity filter (``--feedback-velocity-cutoff``), a pattern the shell
expanded (``--validate``). The logging controller's velocity filter is also estimated
here, by the same trial refits of the arm equation (:mod:`rip_cli.identify.delays`).
"""

from __future__ import annotations

import dataclasses
import math
import os
from typing import Sequence

import numpy as np
from scipy.optimize import minimize_scalar

from rip_cli.core.errors import EstimationError, InputError
from rip_cli.core.frame import FRAME_KEYS
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.identify.delays import DELAY_GAIN, JUNK_HEAD, TRIAL_SEGMENTS, trial_segments, trial_unexplained, with_voltage
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.leastsquares_report import R2_WARN, REL_STD_WARN, REL_STD_WARN_DEFAULT
from rip_cli.loop.feedback import controller_estimate
from rip_cli.loop.law import REFERENCES, LinearLaw
from rip_cli.plant.model import RHO_NAMES, UNIFORM_ROD_RHO3

#: Junk at an experiment's start: a step between samples this many times the largest
#: elsewhere (and above JUNK_MIN_STEP rad), within its first 1 / JUNK_HEAD.
JUNK_RATIO = 20.0
JUNK_MIN_STEP = 0.1
#: The hidden controller's velocity cut-off is searched within this factor of the default
#: either way (a balancing controller's filter is near its loop's bandwidth).
POLE_SEARCH = 2.0


def junk_advice(segments, skip: int = 0, delay: int = 0) -> list[str]:
    """Advice when an experiment starts with samples that jump far more than the rest.

    The ``--skip`` named drops the junk from every column: the angles of sample ``i``
    were logged ``delay`` rows after its voltage (:func:`rip_cli.identify.logs.read_log`), so
    followed with the same ``--delay`` it leaves no junk, and no advice, behind.
    """
    advice = []
    for seg in segments:
        steps = np.abs(np.diff(seg.angles, axis=0)).max(axis=1)
        head = steps.size // JUNK_HEAD
        if head < 1:
            continue
        elsewhere = float(steps[head:].max())
        jumps = np.nonzero(steps[:head] > max(JUNK_RATIO * elsewhere, JUNK_MIN_STEP))[0]
        if jumps.size and not (jumps.size == 1 and jumps[0] == 0 and first_row_advice([seg])):
            # (A jump at the first step alone is the first row's, advised once for all.)
            last = int(jumps[-1])
            row = f" (row {seg.first_row + last + 1})" if seg.first_row is not None else ""
            advice.append(
                f"{seg.name}: the angles jump by {steps[last]:.3g} rad between two samples near its start{row}, "
                f"against at most {elsewhere:.3g} rad elsewhere: junk samples at the start of the experiment? "
                f"pass --skip {skip + delay + last + 1} (or a few more)"
            )
    return advice


#: A first row whose step to the second beats the largest of the next FIRST_ROW_LOOK steps
#: this many times (and FIRST_ROW_COUNTS encoder counts, or JUNK_MIN_STEP rad) is not a sample.
FIRST_ROW_RATIO = 5.0
FIRST_ROW_LOOK = 10
FIRST_ROW_COUNTS = 6.0


def first_row_advice(segments, skip: int = 0, delay: int = 0) -> list[str]:
    """One advice when experiments begin with a row that is not a sample of their motion.

    Loggers often write an initial row (all zeros, or the state before the experiment) at the
    head of every trajectory: its step to the next row is a jump that no motion explains
    (read as a dropped sample, it splits off a one-sample piece). The advice counts the
    experiments whose first step beats :data:`FIRST_ROW_RATIO` times the largest of the
    next :data:`FIRST_ROW_LOOK` steps, and names the ``--skip`` that drops the row (counted
    as :func:`junk_advice` counts it, with ``--delay``).
    """
    odd, zero = [], 0
    for seg in segments:
        if len(seg) < FIRST_ROW_LOOK + 2:
            continue
        steps = np.abs(np.diff(seg.angles[: FIRST_ROW_LOOK + 2], axis=0))
        floor = np.array([FIRST_ROW_COUNTS * (seg.alpha_step or JUNK_MIN_STEP / FIRST_ROW_COUNTS),
                          FIRST_ROW_COUNTS * (seg.beta_step or JUNK_MIN_STEP / FIRST_ROW_COUNTS)])
        if np.any((steps[0] > FIRST_ROW_RATIO * steps[1:].max(axis=0)) & (steps[0] > floor)):
            odd.append(seg)
            zero += bool(seg.alpha[0] == 0.0 and seg.v[0] == 0.0)
    if not odd:
        return []
    names = ", ".join(seg.name for seg in odd[:3]) + (" …" if len(odd) > 3 else "")
    kind = f" ({zero} of them an all-zero row: a logger's initial row)" if zero else ""
    return [f"{len(odd)} of {len(segments)} experiments start with a row that jumps to the next far beyond the "
            f"motion after it{kind}: {names}; it is no sample of the experiment (read as one, it is a dropped sample "
            f"and a piece too short to fit): pass --skip {skip + delay + 1}"]


#: The prior on rho3 under a controller file, relative to its mean (rho3 = m1 l1^2 /
#: (J1 + m1 l1^2) is geometry: 0.75 for a uniform rod, towards 1 for a mass at the tip).
#: Tight because the refinement weighs its residuals as independent, which the model's own
#: misfit is not: at 10 % DECAR's 21 balancing runs drove rho3 to 2.5 (at 2 %: 0.81 ± 0.009,
#: the same held-out fit); logs that swing the pendulum determine rho3 to far better than 2 %.
RHO3_PRIOR_SPREAD = 0.02
#: rho3's standard error above this fraction of its prior's: the value is mostly the prior's.
RHO3_PRIOR_NOTE = 0.5


#: Angles beyond this many turns in one experiment are probably not radians (a QUBE arm's
#: cable allows about one turn); named only when the fit fails or is poor, since a
#: pendulum spun freely for long can turn that far.
COUNTS_TURNS = 20


def counts_advice(segments) -> list[str]:
    """Advice when angles read in radians reach far beyond any physical number of turns."""
    for seg in segments:
        for name, values, known in (("alpha", seg.alpha, seg.alpha_step), ("beta", seg.beta, seg.beta_step)):
            if known:
                continue  # read as counts already
            peak = float(np.max(np.abs(values))) if len(values) else 0.0
            if peak > COUNTS_TURNS * 2 * math.pi:
                return [
                    f"{seg.name}: {name} reaches {peak:.4g} rad ({peak / (2 * math.pi):.0f} turns), far beyond "
                    "what a rig turns: the angles are probably raw encoder counts; pass --counts CPR (the counts "
                    "per revolution, e.g. 2048) or --alpha-cpr/--beta-cpr"
                ]
    return []


def drop_arm_side_warnings(ls: LeastSquaresIdentifier) -> None:
    """Drop the plain fit's arm-side advice (excite the arm over a wider band; not a
    pendulum): once a controller or a late command explains the arm equation, it points
    the wrong way."""
    ls.warnings_ = [w for w in ls.warnings_ if "excite the arm" not in w and "arm equation (9-11) explains" not in w
                    and not w.startswith("the estimate is not a physical pendulum")]


def feedback_advice(segments, ls: LeastSquaresIdentifier) -> list[str]:
    """Advice on a controller acting on the motor, from how the two equations fit.

    Without a feedback option: when the pendulum equation (9-10) fits and the arm
    equation (9-11) does not (or gives no pendulum), a hidden linear feedback is tried
    about either reference; if it explains the arm, ``--estimate-feedback`` is named with
    the reference and the fit it gives. With one and no ``--v-max``: the feedback's
    voltage peak is named, since an amplifier clamp it hits is outside the linear model.
    """
    if ls.feedback_mode_ is not None and ls.feedback_ is not None:  # a feedback mode sets feedback_
        if ls.r2_["E"] >= R2_WARN and ls.r2_["F"] < R2_WARN:
            other = "hanging" if ls.feedback_.about == "upright" else "upright"
            return [
                f"with the {ls.feedback_mode_} feedback the arm equation (9-11) still explains only "
                f"{ls.r2_['F']:.1%} of its target while the pendulum equation fits (R² {ls.r2_['E']:.4f}): check "
                f"the reference (--feedback-about {other}?), the gains' sign (the motor saw v - K (x - x_ref)), "
                "--feedback-velocity-cutoff and --v-max"
            ]
        if ls.v_max is not None:
            return []
        peak = 0.0
        for seg in segments:
            x_hat = controller_estimate(seg.alpha, seg.beta, seg.dt, ls.velocity_cutoff)
            peak = max(peak, float(np.max(np.abs(ls.feedback_.applied(seg.v, x_hat)))))
        excitation = max(float(np.max(np.abs(seg.v))) for seg in segments)
        if peak > 1.05 * excitation:
            return [
                f"with the feedback the motor's voltage reaches {peak:.3g} V against at most {excitation:.3g} V "
                "logged; if the amplifier clamps below that, pass --v-max (its limit in V), or the clamped samples "
                "bias the fit"
            ]
        return []
    if not (ls.r2_["E"] >= R2_WARN and (ls.r2_["F"] < R2_WARN or not ls.consistent_)):
        return []
    if ls.rho_[1] < 0 or ls.rho_[6] < 0:
        # rho2 and rho7 come from the pendulum equation (9-10), which no voltage enters: no
        # controller on the motor flips them. A pendulum zeroed hanging (rho7 < 0) or
        # counting the other way (rho2 < 0) does, and the fit's own advice names it.
        return []
    base = 1.0 - ls.r2_["F"]
    best = None
    for about in REFERENCES:
        try:
            trial = LeastSquaresIdentifier(**{**ls.get_params(), "estimate_feedback": True, "feedback_about": about,
                                              "fit_beta_offset": False}).fit(segments, covariance=False)
        except (InputError, EstimationError, np.linalg.LinAlgError, ValueError):
            continue
        if best is None or trial.r2_["F"] > best.r2_["F"]:
            best = trial
    if ls.r2_["F"] < R2_WARN:
        symptom = (f"the pendulum equation (9-10) fits (R² {ls.r2_['E']:.4f}) but the arm equation (9-11) does not "
                   f"(R² {ls.r2_['F']:.3f}{'' if ls.consistent_ else ', and rho is not a pendulum'})")
    else:  # both fit: what is wrong is the arm's parameters, not its fit
        symptom = (f"both equations fit (R² {ls.r2_['E']:.4f} and {ls.r2_['F']:.4f}) but the arm's parameters are "
                   "not a pendulum's")
    if best is not None and 1.0 - best.r2_["F"] < 0.5 * base and best.consistent_:
        drop_arm_side_warnings(ls)
        return [
            f"{symptom}: a controller was probably acting on the motor while only the excitation was logged; "
            f"with a linear feedback about the {best.feedback_about} position estimated too, the arm equation fits "
            f"with R² {best.r2_['F']:.4f}: pass --estimate-feedback --feedback-about {best.feedback_about} "
            "(or --feedback k1,k2,k3,k4 if you know the gains)"
        ]
    return [
        f"{symptom}: a controller may be acting on the motor (try --estimate-feedback, with --feedback-about "
        "upright or hanging), or the voltage column is not the voltage that reached the motor (--v-col, --v-sign, "
        "--delay)"
    ]


#: Cut-offs tried against the one given, as factors, when a feedback acts (velocity_advice).
VELOCITY_FACTORS = (0.25, 0.5, 2.0, 4.0)


def velocity_advice(segments, ls: LeastSquaresIdentifier) -> list[str]:
    """Advice when the arm equation fits much better with another controller velocity filter.

    The feedback's ``alpha_dot``/``beta_dot`` are the controller's filtered differences; a
    wrong ``--feedback-velocity-cutoff`` biases rho1, rho4, rho6 by percents (16 Hz taken
    for 8 Hz: rho1 by 4 %) while R² stays near 1, and leaves several times the unexplained
    variance of the right one. Tried like :func:`rip_cli.identify.delays.delay_advice`.
    """
    if ls.feedback_mode_ is None:
        return []
    subset = trial_segments(segments, ls)
    if not subset:
        return []
    base = trial_unexplained(subset, ls)
    nyquist = 0.5 / min(seg.dt for seg in subset)
    trials = {cutoff: trial_unexplained(subset, ls, velocity_cutoff=cutoff)
              for cutoff in (factor * ls.velocity_cutoff for factor in VELOCITY_FACTORS) if cutoff < 0.9 * nyquist}
    if not trials:
        return []
    best = min(trials, key=trials.__getitem__)
    if trials[best] < DELAY_GAIN * base:
        return [
            f"the arm equation fits {base / max(trials[best], 1e-300):.0f} times better with the controller's velocity "
            f"filter at {best:g} Hz than at {ls.velocity_cutoff:g} Hz (1 - R² {base:.2g} -> {trials[best]:.2g}, on "
            f"{len(subset)} experiments): pass --feedback-velocity-cutoff {best:g} (or the cut-off your controller "
            "really uses; try values around it)"
        ]
    return []


def estimate_velocity_cutoff(segments, ls: LeastSquaresIdentifier) -> float | None:
    """The logging controller's velocity cut-off [Hz] that lets the arm equation fit best.

    With a hidden (estimated) feedback the filter's pole is identifiable with the gains:
    the feedback's rates are the controller's filtered differences, and any other pole
    leaves unexplained variance in (9-11) (several times the right one's, see
    :func:`velocity_advice`). The cut-off of rip's matched filter stands for the pole
    (``p = exp(-2 pi f_c T)``; a backward-Euler or Tustin filter is the same recursion
    with another pole, :attr:`rip_cli.core.velocity_filter.VelocityFilter.cutoff`): bounded Brent on its
    logarithm within :data:`POLE_SEARCH` of ``ls.velocity_cutoff`` either way (below 0.4
    of the Nyquist frequency), over the experiments the advice uses. ``None`` when the
    best lies at the search's edge (not a filter: see the comment).
    """
    subset = trial_segments(segments, ls) or list(segments)[:TRIAL_SEGMENTS]
    nyquist = 0.5 / min(seg.dt for seg in subset)
    low, high = ls.velocity_cutoff / POLE_SEARCH, min(ls.velocity_cutoff * POLE_SEARCH, 0.4 * nyquist)
    result = minimize_scalar(lambda log_fc: trial_unexplained(subset, ls, velocity_cutoff=math.exp(log_fc)),
                             bounds=(math.log(low), math.log(high)), method="bounded", options={"xatol": 2e-3})
    found = float(math.exp(result.x))
    if not (low * 1.01 < found < high / 1.01):
        # At the search's edge the arm equation asks for a lag no velocity filter of a
        # balancing controller has: an input delay or friction the model lacks takes that
        # shape (a stand-in with 1.5 samples of delay went to 1.5 Hz for 8). Not an estimate.
        return None
    return found


def estimate_law_pole(segments, law, make) -> LinearLaw:
    """``law`` with its rates' filter pole estimated from the logs (a file without ``velocity``).

    The gains are known, so the pole is identifiable: with the applied voltage logged, as
    the pole whose commands match the logged voltage best (least squares over the samples
    the law does not clamp); with only the excitation logged, as the pole whose rebuilt
    voltage leaves the least unexplained variance in (9-11) (as
    :func:`estimate_velocity_cutoff` does for a hidden feedback). Bounded Brent on the
    matched cut-off's logarithm, 0.25 Hz to 0.4 of the Nyquist frequency.
    """
    subset = list(segments)[:TRIAL_SEGMENTS]
    dt = law.dt

    def with_cutoff(log_fc: float):
        pole = VelocityFilter.from_cutoff(math.exp(log_fc), dt).pole
        return dataclasses.replace(law, pole=pole, pole_estimated=True)

    def misfit(log_fc: float) -> float:
        trial = with_cutoff(log_fc)
        if law.voltage == "applied":
            # Past the filter's start (how a controller starts its filter is its own).
            head = trial.settle_samples()
            total = 0.0
            for seg in subset:
                u = trial.commanded(seg)[head:]
                free = np.abs(u) < trial.v_max
                total += float(np.sum((u - seg.v[head:])[free] ** 2))
            return total
        try:
            fitted = make().fit([with_voltage(seg, trial.commanded(seg)) for seg in subset], covariance=False)
        except (InputError, EstimationError):
            return math.inf
        return 1.0 - fitted.r2_["F"]

    result = minimize_scalar(misfit, bounds=(math.log(0.25), math.log(0.2 / dt)), method="bounded",
                             options={"xatol": 2e-3})
    found = with_cutoff(float(result.x))
    return found if found.velocity_filter.cutoff > 0 else law


def shell_glob_advice(paths: Sequence[str], validate: Sequence[str]) -> list[str]:
    """A warning when an unquoted ``--validate PATTERN`` was expanded by the shell.

    The option then got the pattern's first match and the others were fitted. The
    signature: for some prefix P of the validation log's name (empty: the whole folder,
    ``held/*.csv``; longer: ``run_1*.csv``), the folder's files ``P*SUFFIX`` sort with the
    validation log first and at least two others, every one of them fitted. The longest
    such P is named.
    """
    fitted = {os.path.abspath(p) for p in paths if p != "-"}
    folders: dict[str, list[str]] = {}
    for path in validate:
        if path != "-":
            folders.setdefault(os.path.dirname(os.path.abspath(path)), []).append(path)
    advice = []
    for folder, held in folders.items():
        if len(held) != 1:
            continue
        name = os.path.basename(held[0])
        suffix = os.path.splitext(name)[1]
        try:
            names = sorted(n for n in os.listdir(folder) if n.endswith(suffix))
        except OSError:
            continue
        for k in range(len(name) - len(suffix), -1, -1):
            matches = [n for n in names if n.startswith(name[:k])]
            others = [os.path.join(folder, n) for n in matches[1:]]
            if matches[0] == name and len(others) >= 2 and all(p in fitted for p in others):
                shown = os.path.join(os.path.dirname(held[0]), f"{name[:k]}*{suffix}")
                advice.append(
                    f"--validate got one log of {os.path.dirname(held[0]) or '.'} ({held[0]}) and {len(others)} "
                    f"others that {shown} matches are fitted: if you wrote --validate {shown}, the shell gave "
                    f"--validate only its first file; quote the pattern (--validate '{shown}') or give the folder")
                break
    return advice


#: The sign options and what stands for them under a controller file (docs/contract.md, Controller file).
_CONTROLLER_ANGLES = {f"pass --{name.replace('_', '-')} ": f"correct the controller file's angles.{name} to "
                      for name in FRAME_KEYS}


def to_controller_file(warning: str) -> str:
    """``warning`` with a sign option it advises named as the controller file's key that sets it
    (and the input delay as its ``delay``: ``--delay`` is refused with a controller file)."""
    for option, key in _CONTROLLER_ANGLES.items():
        warning = warning.replace(option, key)
    return warning.replace("(--delay)", "(the controller file's delay)")


def poorly_determined(rho, std, held=()) -> list[str]:
    """Warnings for the parameters of the final model whose relative standard error is above
    the least squares' limits, quoting it as the rho table's "rel." column does."""
    rel = {name: (s / abs(r) if r != 0 else math.inf) for name, r, s in zip(RHO_NAMES, rho, std)}
    poor = [name for i, name in enumerate(RHO_NAMES)
            if i not in held and rel[name] > REL_STD_WARN.get(name, REL_STD_WARN_DEFAULT)]
    if not poor:
        return []
    return [f"{', '.join(poor)} {'is' if len(poor) == 1 else 'are'} poorly determined by the refinement (std "
            + ", ".join(f"{rel[n]:.2%}" for n in poor) + f" of the value{'s' if len(poor) > 1 else ''}): excite the rig "
            "more (swing the pendulum wider, drive the arm over a wider band) or log more experiments"]


def smooth_step(x: float) -> float:
    """0 for ``x <= 0``, 1 for ``x >= 1``, between them ``f(x) / (f(x) + f(1 - x))`` with
    ``f(x) = exp(-1 / x)``: infinitely differentiable, every derivative 0 at both ends."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    f, g = math.exp(-1.0 / x), math.exp(-1.0 / (1.0 - x))
    return f / (f + g)


def rho3_prior(aux) -> tuple[float, float]:
    """``(mean, std)`` of rho3's prior under a controller file: the auxiliary rig's rho3 (else a
    uniform rod's) within :data:`RHO3_PRIOR_SPREAD`."""
    mean = float(aux[2]) if aux is not None and 0.0 < float(aux[2]) < 1.0 else UNIFORM_ROD_RHO3
    return mean, RHO3_PRIOR_SPREAD * mean


def rho3_prior_note(value: float, std: float, prior: tuple[float, float], rig: bool) -> list[str]:
    """A warning when the logs hardly show rho3 (its standard error near its prior's), quoting
    the estimate beside the prior it mostly comes from."""
    if not std > RHO3_PRIOR_NOTE * prior[1]:
        return []
    return [f"the logs hardly show rho3 (a sin(beta)^2 term, which a pendulum near the top does not move): "
            f"rho3 = {value:.4g} ± {std:.2g} is mostly its prior's, {prior[0]:.4g} ± {prior[1]:.2g} "
            f"({'the rig' if rig else 'a uniform rod'}'s); identify it from a log that swings the pendulum"]


def delay_options(settings, delay: int) -> str:
    """How to try an input delay, with only the options not given yet."""
    if settings.refine_delay:
        return "the refined delay is the one to read" if delay else "try --delay 1, 2 with --refine-delay"
    return ("try --delay N, or " if not delay else "") + (
        "--refine-delay" if settings.refine else "--refine --refine-delay")


def given_refine(advice: str, settings) -> str:
    """A delay advice that names ``--refine --refine-delay`` without those already given."""
    wanted = " ".join(flag for flag, given in (("--refine", settings.refine), ("--refine-delay", settings.refine_delay))
                      if not given)
    if "--refine --refine-delay" not in advice:
        return advice
    if not wanted:
        return advice.replace(" with --refine --refine-delay, which estimates the fraction",
                              " (--refine-delay, given, estimates the fraction)")
    return advice.replace("--refine --refine-delay", wanted)

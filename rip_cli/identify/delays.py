"""Trial refits of the arm equation (9-11), and the input delay they find.

A command the motor sees late biases rho1, rho4 and rho6 by percents while every R²
stays near 1; refitted with the command shifted to the right delay, the arm equation
leaves a fraction of the variance it leaves at a wrong one. The same one-pass refits,
on the first experiments and with one setting changed, serve the advice on the
controller's velocity filter and its estimates (:mod:`rip_cli.identify.advice`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rip_cli.core.errors import EstimationError, InputError
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.leastsquares_report import R2_WARN
from rip_cli.identify.logs import Segment

#: Input delays tried against the arm equation, in samples either side of the given one.
DELAY_SEARCH = 3
#: A delay is suggested when it leaves less than this share of the unexplained variance.
DELAY_GAIN = 0.5
#: Junk at an experiment's start is looked for within its first 1 / JUNK_HEAD
#: (:func:`rip_cli.identify.advice.junk_advice`); the trial refits leave that share out.
JUNK_HEAD = 10


def shifted(seg, shift):
    """The segment with its voltage acting ``shift`` samples later (earlier if negative).

    A fractional ``shift = n + f`` is the split hold of docs/contract.md (``simulate
    --input-delay``): over sample ``k`` the motor sees ``v[k-n-1]`` for ``f dt`` and
    ``v[k-n]`` after, on average ``f v[k-n-1] + (1 - f) v[k-n]`` (the first sample is
    dropped).
    """
    whole = math.floor(shift)
    fraction = shift - whole
    if fraction:
        v = np.asarray(seg.v, dtype=float)
        seg = Segment(seg.dt, seg.alpha[1:], seg.beta[1:], fraction * v[:-1] + (1.0 - fraction) * v[1:], seg.name,
                      alpha_step=seg.alpha_step, beta_step=seg.beta_step,
                      first_row=None if seg.first_row is None else seg.first_row + 1)
        shift = whole
    if shift == 0:
        return seg
    if shift > 0:
        alpha, beta, v = seg.alpha[shift:], seg.beta[shift:], seg.v[:-shift]
    else:
        alpha, beta, v = seg.alpha[:shift], seg.beta[:shift], seg.v[-shift:]
    first = None if seg.first_row is None else seg.first_row + max(shift, 0)
    return Segment(seg.dt, alpha, beta, v, seg.name, alpha_step=seg.alpha_step, beta_step=seg.beta_step,
                   first_row=first)


def with_voltage(seg, v):
    """``seg`` with the voltage ``v`` (n,) in place of its logged one."""
    out = seg.piece(0, len(seg), seg.name)
    out.v = np.asarray(v, dtype=float)
    return out


#: Experiments the advice trials (delay, velocity filter) refit: the first ones; enough to
#: tell, and cheap for 150.
TRIAL_SEGMENTS = 24


def trial_unexplained(segments, ls: LeastSquaresIdentifier, **change) -> float:
    """``1 - R²`` of the arm equation refitted with ``ls``'s settings changed, one pass."""
    try:
        # Only R² is read: no covariance (LeastSquaresIdentifier.fit's trial fit).
        trial = LeastSquaresIdentifier(**{**ls.get_params(), "fit_beta_offset": False, **change}).fit(
            segments, covariance=False)
    except (InputError, EstimationError):
        return math.inf
    return 1.0 - trial.r2_["F"]


def trial_segments(segments, ls: LeastSquaresIdentifier) -> list:
    """The experiments the advice trials refit, each without its first tenth.

    The first tenth is where :func:`rip_cli.identify.advice.junk_advice` looks for junk: junk left unskipped
    (found or below its threshold) would otherwise move the delay the trials find, and
    the advice would change once ``--skip`` is followed (``--delay 2``, then ``--delay 0``).
    Without it, the trials' answer does not depend on ``--skip``.
    """
    used = set(ls.segments_)
    return [_without_head(seg) for seg in segments if seg.name in used][:TRIAL_SEGMENTS]


def _without_head(seg):
    head = len(seg) // JUNK_HEAD
    first = None if seg.first_row is None else seg.first_row + head
    return Segment(seg.dt, seg.alpha[head:], seg.beta[head:], seg.v[head:], seg.name, alpha_step=seg.alpha_step,
                   beta_step=seg.beta_step, first_row=first)


@dataclasses.dataclass(frozen=True)
class DelaySearch:
    """How the arm equation (9-11) fits with the command shifted: ``1 - R²`` as read
    (``base``) and at the best shift (``best``, ``shift`` samples, to half a sample)."""

    base: float
    shift: float
    best: float

    @property
    def explains(self) -> bool:
        """A shift leaves less than :data:`DELAY_GAIN` of the misfit."""
        return bool(self.shift) and self.best < DELAY_GAIN * self.base

    @property
    def fits(self) -> bool:
        """The shift explains the arm equation outright (R² at least :data:`R2_WARN`)."""
        return self.explains and self.best < 1.0 - R2_WARN


def delay_search(segments, ls: LeastSquaresIdentifier, delay: int = 0) -> DelaySearch | None:
    """The arm equation refitted with the command shifted by up to :data:`DELAY_SEARCH` samples.

    A command the motor sees late (or a ``--delay`` too long) biases rho1, rho4 and rho6
    by percents while every R² stays near 1; the unexplained variance of (9-11) at the
    right delay is a fraction of that at a wrong one. With a feedback, the feedback is
    shifted with the command (it reached the motor with it). Tried on the first
    :data:`TRIAL_SEGMENTS` experiments, one pass each; None without any to try.
    """
    subset = trial_segments(segments, ls)
    if not subset:
        return None
    unexplained: dict[float, float] = {0: trial_unexplained(subset, ls)}  # by shift [samples]
    for shift in range(-min(delay, DELAY_SEARCH), DELAY_SEARCH + 1):
        if shift:
            unexplained[shift] = trial_unexplained([shifted(seg, shift) for seg in subset], ls,
                                                    feedback_delay=max(0, ls.feedback_delay + shift))
    base = unexplained[0]
    best_shift: float = min(unexplained, key=lambda s: (unexplained[s], abs(s)))
    best = unexplained[best_shift]
    if best_shift == DELAY_SEARCH:  # at the search's edge: one more, to place a fraction below it
        unexplained[best_shift + 1] = trial_unexplained([shifted(seg, best_shift + 1) for seg in subset], ls,
                                                         feedback_delay=max(0, ls.feedback_delay + best_shift + 1))
    vertex = fractional_shift(unexplained, best_shift)
    if not float(vertex).is_integer():
        # Between two whole shifts: measure the half-sample one (the split hold).
        unexplained[vertex] = trial_unexplained([shifted(seg, vertex) for seg in subset], ls,
                                                 feedback_delay=max(0, ls.feedback_delay + math.floor(vertex)))
    fraction = vertex != best_shift and unexplained[vertex] < DELAY_GAIN * best
    if fraction:
        best_shift, best = vertex, unexplained[vertex]
    return DelaySearch(base=base, shift=best_shift, best=best)


def delay_advice(segments, ls: LeastSquaresIdentifier, delay: int = 0,
                 search: DelaySearch | None = None) -> list[str]:
    """Advice when the arm equation fits much better with the command shifted in time
    (:func:`delay_search`, or its ``search`` already made)."""
    search = delay_search(segments, ls, delay) if search is None else search
    if search is None or not search.explains:
        return []
    base, best = search.base, search.best
    total = delay + search.shift
    later = total > delay
    if float(total).is_integer():
        what = f"pass --delay {int(total)}"
    else:
        # --delay shifts whole samples; the refinement estimates the fraction (and
        # linearize/verify take it from the rho artefact).
        what = (f"the input delay is about {total:.1f} samples: pass --delay {math.floor(total)} with "
                "--refine --refine-delay, which estimates the fraction")
    return [
        f"the arm equation (9-11) fits {base / max(best, 1e-300):.0f} times better with the command acting "
        f"{abs(total - delay):g} sample(s) {'later' if later else 'earlier'} (1 - R² {base:.2g} -> "
        f"{best:.2g}): the motor sees the command {'late' if later else 'sooner than assumed'}; {what}"
    ]


def fractional_shift(unexplained: dict, best: float) -> float:
    """The vertex, to half a sample, of the parabola through the best whole shift and its neighbours.

    ``unexplained`` maps a shift [samples] to the arm equation's ``1 - R²``. Near its
    minimum the misfit grows with the square of the misalignment, so between the two
    whole shifts of a fractional delay (1.5 samples: 1 and 2 fit alike, both poorly)
    the vertex tells where to look. ``best`` itself at the search's edge or without a
    minimum.
    """
    mid = unexplained[best]
    if best - 1 not in unexplained or best + 1 not in unexplained:
        return best
    left, right = unexplained[best - 1], unexplained[best + 1]
    curvature = left - 2.0 * mid + right
    if not (math.isfinite(curvature) and curvature > 0):
        return best
    vertex = round(2.0 * (best + 0.5 * (left - right) / curvature)) / 2.0
    # Within half a sample of ``best``: a neighbour below ``mid`` (the search's edge, a log in
    # raw counts) would put it at a whole shift nobody measured.
    return min(max(vertex, best - 0.5), best + 0.5)

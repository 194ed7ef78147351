"""The regressors of (9-8)…(9-11), sample by sample, and the one low-pass every column passes.

Per segment (``rip_cli.identify.logs.Segment``) and differentiator: ``E`` and ``G`` of
(9-8)/(9-10), ``H`` of (9-9)/(9-11), and ``F`` in two parts (its ``rho2`` and its ``rho3``
terms), the voltage half-sample shifted (held over ``[t_k, t_k + dt)``), with the columns a
known or estimated feedback adds; then the zero-phase Butterworth low-pass that removes
the encoder noise without biasing the linear relations (:mod:`rip_cli.identify.leastsquares`
fits them; the column layout is its ``_E``, ``_G``, … constants).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.signal import butter, sosfilt

from rip_cli.core.defaults import FILTER_ORDER, VELOCITY_CUTOFF_HZ
from rip_cli.identify.differentiate import Differentiator
from rip_cli.loop.feedback import controller_estimate
from rip_cli.loop.law import LinearLaw


def regressor_table(seg, differentiator: Differentiator, beta_shift: float = 0.0,
                    feedback: "LinearLaw | str | None" = None,
                    velocity_cutoff: float = VELOCITY_CUTOFF_HZ, v_max: float | None = None,
                    guess: "LinearLaw | None" = None, feedback_delay: int = 0, derivatives=None) -> np.ndarray:
    """Per-sample targets and regressors of (9-8) and (9-9) for one segment, unfiltered.

    Parameters
    ----------
    seg : rip_cli.identify.logs.Segment
    differentiator : Differentiator
    beta_shift : float
        Added to the logged beta before the model's terms are formed [rad] (the pendulum
        zero's correction); the feedback error is formed from the logged beta, as the
        controller saw it.
    feedback : LinearLaw, "upright", "hanging" or None
        A known feedback: ``h6`` becomes the voltage the motor saw,
        ``v - K (x_hat - x_ref) - v0``. A reference name: the error columns
        ``e = x_hat - x_ref`` (and a constant) are appended for an estimated feedback.
        ``x_hat`` is :func:`rip_cli.loop.feedback.controller_estimate` (what the controller
        computed from the same readings).
    velocity_cutoff : float
        Cut-off of that controller's velocity filter [Hz].
    v_max : float, optional
        The amplifier's clamp [V]: a known feedback's voltage is clamped to it; with an
        estimated one and a current estimate ``guess``, the samples ``guess`` puts in
        saturation get ``±v_max`` in ``h6`` and zeros in the error columns (their
        feedback did not reach the motor).
    feedback_delay : int
        Samples the segment's voltage was shifted by (``--delay``): the feedback that
        reached the motor with the command of sample ``k`` was computed from the state at
        ``k - feedback_delay``. Its first ``feedback_delay`` rows are then not valid.
    derivatives : tuple of 3 ndarray (n, 2), optional
        ``differentiator``'s orders 0, 1, 2 of the angles, when already computed.

    Returns
    -------
    ndarray, shape (n - 2 * edge, 11) or (n - 2 * edge, 16)
        Columns ``E, g2, g3, g5, g7, F_rho2, F_rho3, h1, h4, h6, g8`` where
        ``F = rho2 * F_rho2 + rho3 * F_rho3`` and ``g8 = cos(beta)``, then (estimated
        feedback) ``e1…e4, 1``; the samples within the differentiator's edge are dropped.
    """
    dt = seg.dt
    if derivatives is None:
        derivatives = tuple(differentiator.d(seg.angles, dt, order) for order in range(3))
    q, qd, qdd = derivatives
    v = np.asarray(seg.v, dtype=float)
    error = None
    if feedback is not None:
        x_hat = controller_estimate(seg.alpha, seg.beta, dt, velocity_cutoff)
        if feedback_delay:
            x_hat = np.concatenate([np.repeat(x_hat[:1], feedback_delay, axis=0), x_hat[:-feedback_delay]])
        if isinstance(feedback, LinearLaw):
            # The motor saw the excitation less the feedback: that is the input of (9-6).
            v = feedback.applied(v, x_hat)
            if v_max is not None:
                v = np.clip(v, -v_max, v_max)
        else:
            error = LinearLaw.from_feedback(np.zeros(4), about=feedback).error(x_hat)
            one = np.ones_like(v)
            if v_max is not None and guess is not None:
                u = guess.applied(v, x_hat)
                clamped = np.abs(u) >= v_max
                v = np.where(clamped, np.clip(u, -v_max, v_max), v)
                error = np.where(clamped[:, None], 0.0, error)
                one = np.where(clamped, 0.0, one)
            error = np.concatenate([error, one[:, None]], axis=1)
    # Zero-order hold: v[k] acts over [t_k, t_k + dt); centred on t_k is the mean of
    # the samples either side.
    v_mid = np.concatenate([v[:1], 0.5 * (v[1:] + v[:-1])])
    edge = max(1, differentiator.edge(dt))
    keep = slice(edge, len(seg) - edge)
    beta = q[keep, 1] + beta_shift
    ad, bd = qd[keep, 0], qd[keep, 1]
    add, bdd = qdd[keep, 0], qdd[keep, 1]
    s, c = np.sin(beta), np.cos(beta)
    sc = s * c
    columns = [
        bdd,  # E
        c * add,  # g2
        ad * ad * sc,  # g3
        -bd,  # g5
        s,  # g7
        bd * bd * s - c * bdd,  # F, rho2 part
        s * s * add + 2.0 * ad * bd * sc,  # F, rho3 part
        -add,  # h1
        -ad,  # h4
        v_mid[keep],  # h6
        c,  # g8
    ]
    if error is not None:
        e_mid = np.concatenate([error[:1], 0.5 * (error[1:] + error[:-1])])[keep]
        columns += [e_mid[:, j] for j in range(5)]
    return np.stack(columns, axis=-1)


def lowpass(x: np.ndarray, dt: float, cutoff_hz: float, order: int = FILTER_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass along time (axis 0), the same on every column.

    Forward then backward, each pass started from rest (zero state, no padding), so the
    filter is one linear map of the samples with no sample weighted more than the
    filter's own gain. (``sosfiltfilt`` pads by reflecting about the end samples and
    starts from their steady state, which doubles the weight of the first and last
    sample: on noisy derivative estimates that made the filtered rows at the ends as
    noisy as unfiltered ones, and biased the fit.)
    """
    sos = _butter_sos(order, cutoff_hz / (0.5 / dt)).copy()  # sosfilt wants a writable array
    forward = sosfilt(sos, x, axis=0)
    return sosfilt(sos, forward[::-1], axis=0)[::-1]


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, normalized_cutoff: float) -> np.ndarray:
    """The Butterworth sections of :func:`lowpass` (designed once per setting)."""
    return butter(order, normalized_cutoff, output="sos")

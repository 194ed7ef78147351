"""Least-squares identification of rho from encoder logs: the notes' (9-8)…(9-13).

The method of the notes, made to hold on quantized logs:

1. **Derivatives.** Per segment, a smoothing differentiator (Savitzky–Golay by default,
   its window chosen from the sample time and the encoder step, see
   :meth:`~rip_cli.differentiate.SavitzkyGolay.for_encoder`) estimates ``beta``,
   ``alpha_dot``, ``beta_dot``, ``alpha_ddot``, ``beta_ddot``. The samples within its
   edge, where the estimate is not valid, are dropped.
2. **Regressors.** ``E`` and ``G`` of (9-8)/(9-10), ``H`` of (9-9)/(9-11), and ``F`` in
   two parts (its ``rho2`` and its ``rho3`` terms) so it can be formed once regression
   1 has given those two, all sample by sample. The voltage is held over
   ``[t_k, t_k + dt)``, so the value that belongs to ``t_k`` is the half-sample shift
   ``(v[k-1] + v[k]) / 2``.
3. **One filter on every column.** Each regressor and target, the voltage included,
   passes through the same zero-phase low-pass (Butterworth, 3 Hz by default). (9-8)
   and (9-9) are linear in rho, so the filtered columns satisfy them exactly, at every
   sample, the ends included (each pass starts from rest: one linear map, no padding).
   What the filter removes is the encoder noise the differentiator lets through, which
   would otherwise sit in the regressors and bias rho1, rho4 and rho6 towards zero
   (errors in variables); a differentiator alone cannot do it without also distorting
   the products of its estimates that the regressors are made of.
4. **Regression 1** for ``(rho2, rho3, rho5, rho7)`` from (9-10), then ``F`` from (9-9)
   with those estimates, then **regression 2** for ``(rho1, rho4, rho6)``. Segments and
   logs are pooled.

Uncertainty: the filtered residuals are correlated over about ``1 / cutoff``, so the
covariance is a sandwich with a Newey–West (Bartlett) estimate of the score covariance,
summed over segments. Regression 2's covariance includes, to first order, regression
1's uncertainty entering ``F`` and the correlation of the two equations' residuals: with
``a - a0 ≈ A1 G'e1`` and ``b - b0 ≈ A2 H'e2 + J (a - a0)``, ``J = A2 H' dF/da``, the
joint covariance of ``(a, b)`` is ``T S T'`` with ``T = [[A1, 0], [J A1, A2]]`` and ``S``
the HAC covariance of the stacked scores ``[G e1, H e2]``. Modelling errors (filter
mismatch on the nonlinear products) are not in it.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Sequence

import numpy as np

from .defaults import (CLOSED_LOOP_CUTOFF_HZ as _CLOSED_LOOP_CUTOFF_HZ, DIFFERENTIATOR, FILTER_CUTOFF_HZ,
                       FILTER_ORDER as _FILTER_ORDER, REFINE_WINDOW_S, VALIDATE_WINDOW_S)
from .differentiate import DIFFERENTIATORS, Differentiator, SavitzkyGolay, encoder_step, make_differentiator
from .errors import EstimationError, InputError
from .feedback import REFERENCES, VELOCITY_CUTOFF_HZ, Feedback
from .model import RHO_NAMES, UNIFORM_ROD_RHO3, consistency_problems
from .params import Estimator, json_params
from .validation import check_segments, check_window, spans_window, window_steps
from .logs import UPRIGHT_TILT, max_tilt

#: Default cut-off of the filter applied to every regressor and target [Hz], and the
#: order of that (Butterworth) filter; forward and backward, so twice in effect.
CUTOFF_HZ, FILTER_ORDER = FILTER_CUTOFF_HZ, _FILTER_ORDER
#: The cut-off with a controller file (defaults.CLOSED_LOOP_CUTOFF_HZ).
CLOSED_LOOP_CUTOFF_HZ = _CLOSED_LOOP_CUTOFF_HZ
#: The hidden controller's velocity cut-off is searched within this factor of the default
#: either way (a balancing controller's filter is near its loop's bandwidth).
POLE_SEARCH = 2.0
#: The refinement's relative cost decrease that counts as converged under a controller file.
CLOSED_LOOP_FTOL = 1e-6
#: The datasheet prior of the refinement under a controller file: each rho's standard
#: deviation relative to it (0.5: a factor of about 1.6, far wider than a datasheet's error).
PRIOR_SPREAD = 0.5
#: Newey–West lag in units of ``1 / cutoff``: the filtered residuals decorrelate within it.
HAC_LAG_PERIODS = 2.0
#: Rows a segment must keep after the differentiator's edges to be used.
MIN_ROWS = 64
#: Largest condition number of a column-scaled regressor matrix still trusted.
MAX_COND = 1e8
#: Relative standard error above which a parameter is reported as poorly determined
#: (rho5, the pendulum's small damping, is allowed more, as the known-answer tests allow it more error).
REL_STD_WARN = {"rho5": 0.10}
REL_STD_WARN_DEFAULT = 0.02
#: Below this R² an equation is reported as not explaining the data.
R2_WARN = 0.95
#: Largest residual pendulum zero offset corrected [rad]; beyond it --beta-offset is wrong.
MAX_BETA_OFFSET = 0.3
#: A pendulum zero further off than this (and than 3 standard errors) is worth a warning [rad].
BETA_OFFSET_NOTE = 2e-3
Z95 = 1.959963984540054

# Column layout of the per-sample table, shared by both regressions.
_E = 0
_G = slice(1, 5)  # g2, g3, g5, g7
_F2, _F3 = 5, 6  # the rho2 and rho3 parts of F
_H = slice(7, 10)  # h1, h4, h6
_G8 = 10  # cos(beta): the pendulum zero's regressor (coefficient rho7 * beta_offset)
_FB = slice(11, 15)  # e = x_hat - x_ref of a feedback, half-sample shifted like v
_ONE = 15  # a constant (the feedback's voltage offset)
_G_NAMES = ("cos(beta)*alpha_ddot", "alpha_dot^2*sin(beta)*cos(beta)", "-beta_dot", "sin(beta)", "cos(beta)")
_H_NAMES = ("-alpha_ddot", "-alpha_dot", "v")
_FB_NAMES = ("-(alpha - alpha_ref)", "-(beta - beta_ref)", "-alpha_dot (controller's)", "-beta_dot (controller's)",
             "-1")
_G_RHO = ("rho2", "rho3", "rho5", "rho7", "rho7*beta_offset")
_H_RHO = ("rho1", "rho4", "rho6")
_FB_RHO = ("rho6*k1", "rho6*k2", "rho6*k3", "rho6*k4", "rho6*v0")
#: Feedback modes of the arm equation.
FEEDBACK_MODES = (None, "known", "estimated")
#: Most Gauss-Newton passes of the pendulum-zero estimate, and the step that ends them [rad].
OFFSET_ITERATIONS = 6
OFFSET_TOL = 1e-7


def regressor_table(seg, differentiator: Differentiator, beta_shift: float = 0.0,
                    feedback: "Feedback | str | None" = None,
                    velocity_cutoff: float = VELOCITY_CUTOFF_HZ, v_max: float | None = None,
                    guess: "Feedback | None" = None, feedback_delay: int = 0, derivatives=None) -> np.ndarray:
    """Per-sample targets and regressors of (9-8) and (9-9) for one segment, unfiltered.

    Parameters
    ----------
    seg : rip_cli.logs.Segment
    differentiator : Differentiator
    beta_shift : float
        Added to the logged beta before the model's terms are formed [rad] (the pendulum
        zero's correction); the feedback error is formed from the logged beta, as the
        controller saw it.
    feedback : Feedback, "upright", "hanging" or None
        A known feedback: ``h6`` becomes the voltage the motor saw,
        ``v - K (x_hat - x_ref) - v0``. A reference name: the error columns
        ``e = x_hat - x_ref`` (and a constant) are appended for an estimated feedback.
        ``x_hat`` is :func:`rip_cli.feedback.controller_estimate` (what the controller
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
        from .feedback import Feedback, controller_estimate, reference_state

        x_hat = controller_estimate(seg.alpha, seg.beta, dt, velocity_cutoff)
        if feedback_delay:
            x_hat = np.concatenate([np.repeat(x_hat[:1], feedback_delay, axis=0), x_hat[:-feedback_delay]])
        if isinstance(feedback, Feedback):
            # The motor saw the excitation less the feedback: that is the input of (9-6).
            v = feedback.applied(v, x_hat)
            if v_max is not None:
                v = np.clip(v, -v_max, v_max)
        else:
            error = Feedback(np.zeros(4), about=feedback).error(x_hat)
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
    from scipy.signal import sosfilt

    sos = _butter_sos(order, cutoff_hz / (0.5 / dt)).copy()  # sosfilt wants a writable array
    forward = sosfilt(sos, x, axis=0)
    return sosfilt(sos, forward[::-1], axis=0)[::-1]


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, normalized_cutoff: float) -> np.ndarray:
    """The Butterworth sections of :func:`lowpass` (designed once per setting)."""
    from scipy.signal import butter

    return butter(order, normalized_cutoff, output="sos")


def _solve(X: np.ndarray, y: np.ndarray, names: Sequence[str], rho_names: Sequence[str], Z: np.ndarray | None = None):
    """Least squares on column-scaled ``X``: coefficients, ``(X'X)^-1``, cond, raw cond.

    With instruments ``Z`` (the shape of ``X``) the instrumental-variable estimate
    ``(Z'X)^-1 Z'y`` instead, and ``(Z'X)^-1`` in place of ``(X'X)^-1`` (so the
    sandwich covariance built on it, with scores ``Z e``, is the IV one).

    Raises :class:`EstimationError` when ``X`` is (numerically) rank-deficient.
    """
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise EstimationError(
            f"the regressors for {_list(rho_names, [True] * len(rho_names))} are not finite numbers (the filtered "
            "derivatives overflowed); check the logs' units (--counts) and the filter (--filter-cutoff)"
        )
    scale = np.sqrt(np.mean(X * X, axis=0))
    zero = ~(scale > 0)
    if zero.any():
        which = ", ".join(f"{names[i]} (for {rho_names[i]})" for i in np.flatnonzero(zero))
        raise EstimationError(f"the regressor {which} is zero in every log, so {_list(rho_names, zero)} cannot be estimated")
    Xs = X / scale
    U, S, Vt = np.linalg.svd(Xs, full_matrices=False)
    cond = float(S[0] / S[-1]) if S[-1] > 0 else math.inf
    if not cond < MAX_COND:
        null = np.abs(Vt[-1])
        involved = null > 0.2 * null.max()
        which = ", ".join(names[i] for i in np.flatnonzero(involved))
        raise EstimationError(
            f"the regressors {which} are (nearly) proportional in every log (condition number {cond:.3g}), "
            f"so {_list(rho_names, involved)} cannot be told apart; log an experiment that excites them "
            "independently (a richer excitation)"
        )
    raw = np.linalg.svd(X, compute_uv=False)
    if Z is not None:
        return _solve_iv(X, y, Z, scale, names, rho_names) + (cond, float(raw[0] / raw[-1]))
    coef = (Vt.T @ ((U.T @ y) / S)) / scale
    inv = ((Vt.T / S**2) @ Vt) / np.outer(scale, scale)
    return coef, inv, cond, float(raw[0] / raw[-1])


def _solve_iv(X, y, Z, scale, names, rho_names):
    """``(Z'X)^-1 Z'y`` and ``(Z'X)^-1`` on scaled columns (see :func:`_solve`)."""
    if not np.all(np.isfinite(Z)):
        raise EstimationError("the instruments (the closed loop replayed on the auxiliary model) are not finite "
                              "numbers: the replay diverged; give a better --start RIG.yaml")
    z_scale = np.sqrt(np.mean(Z * Z, axis=0))
    weak = ~(z_scale > 0)
    if weak.any():
        raise EstimationError(f"the instrument for {_list(rho_names, weak)} is zero in every log")
    M = (Z / z_scale).T @ (X / scale) / X.shape[0]
    sv = np.linalg.svd(M, compute_uv=False)
    if not (sv[-1] > 0 and sv[0] / sv[-1] < MAX_COND):
        raise EstimationError(
            f"the instruments do not tell {_list(rho_names, [True] * len(rho_names))} apart (condition number "
            f"{sv[0] / sv[-1] if sv[-1] > 0 else math.inf:.3g}): the references and feedforward excite too little")
    inv_s = np.linalg.inv(M) / X.shape[0]
    inv = inv_s / np.outer(scale, z_scale)
    return inv @ (Z.T @ y), inv


def _list(names: Sequence[str], mask) -> str:
    chosen = [n for n, m in zip(names, mask) if m]
    return chosen[0] if len(chosen) == 1 else ", ".join(chosen[:-1]) + " and " + chosen[-1]


def _r2(y: np.ndarray, residual: np.ndarray) -> float:
    total = float(np.sum((y - y.mean()) ** 2))
    return 1.0 - float(np.sum(residual**2)) / total if total > 0 else 0.0


def hac_covariance(scores: Sequence[np.ndarray], lag) -> np.ndarray:
    """Newey–West estimate of ``Cov(sum_t z_t)``, summed over independent blocks.

    Parameters
    ----------
    scores : sequence of ndarray, each shape (n_i, p)
        The per-sample scores ``z_t`` of each segment (regressor times residual).
    lag : int or sequence of int
        Bartlett window: autocovariances up to ``lag`` samples, weighted ``1 - l/(lag+1)``;
        one for all blocks, or one per block.

    Returns
    -------
    ndarray, shape (p, p)
    """
    from scipy.fft import irfft, next_fast_len, rfft

    p = scores[0].shape[1]
    lags = [int(lag)] * len(scores) if np.ndim(lag) == 0 else [int(v) for v in lag]
    total = np.zeros((p, p))
    for z, block_lag in zip(scores, lags):
        n = z.shape[0]
        m = min(block_lag, n - 1)
        nfft = next_fast_len(n + m + 1, real=True)
        Z = rfft(z, nfft, axis=0)
        # R[l] = sum_t z_{t+l} z_t' for l = 0..m (zero padding: no wrap-around).
        R = irfft(Z[:, :, None] * np.conj(Z[:, None, :]), nfft, axis=0)[: m + 1]
        w = 1.0 - np.arange(1, m + 1) / (m + 1.0)
        side = np.tensordot(w, R[1:], axes=1)
        total += R[0] + side + side.T
    return 0.5 * (total + total.T)


class LeastSquaresIdentifier(Estimator):
    """The notes' two-stage least squares (9-8)…(9-13) on pooled segments.

    Parameters
    ----------
    differentiator : Differentiator, optional
        Used on every segment. Default: a Savitzky–Golay filter per segment, its window
        from the segment's sample time and encoder step
        (:meth:`SavitzkyGolay.for_encoder`, passband twice ``cutoff_hz``).
    cutoff_hz : float
        Cut-off of the zero-phase Butterworth low-pass applied to every regressor and
        target [Hz].
    filter_order : int
        Order of that low-pass.
    hold_rho3 : float, optional
        rho3 given, not estimated (logs that never leave the top cannot show its
        ``sin(beta)^2`` term): (9-10) is solved for ``rho2, rho5, rho7`` alone.

    Attributes
    ----------
    rho_ : ndarray, shape (7,)
        rho1…rho7.
    rho_cov_ : ndarray, shape (7, 7)
        Their covariance (see the module docstring).
    std_ : ndarray, shape (7,)
        Standard errors.
    ci95_ : ndarray, shape (7, 2)
        95 % intervals (normal, ``rho ± 1.96 std``).
    r2_ : dict
        R² of each filtered regression: ``E`` (9-10), ``F`` (9-11).
    cond_ : dict
        Condition numbers of ``G`` and ``H`` with unit-RMS columns (a measure of
        collinearity independent of units); ``cond_raw_`` the unscaled ones.
    samples_ : int
        Samples used (after the differentiator's edges).
    segments_ : list of str
        Names of the segments used.
    consistent_ : bool
        ``rho_`` is a physical pendulum (:func:`rip_cli.model.consistency_problems`).
    problems_ : list of str
        What breaks physical consistency.
    warnings_ : list of str
        What a user should do about the data (each says what to change).
    """

    def __init__(self, differentiator: Differentiator | None = None, cutoff_hz: float = CUTOFF_HZ,
                 filter_order: int = FILTER_ORDER, feedback: Feedback | None = None,
                 estimate_feedback: bool = False, feedback_about: str = "upright",
                 velocity_cutoff: float = VELOCITY_CUTOFF_HZ, fit_beta_offset: bool = True,
                 v_max: float | None = None, feedback_delay: int = 0, hold_rho3: float | None = None):
        self.differentiator = differentiator
        self.cutoff_hz = cutoff_hz
        self.filter_order = filter_order
        self.feedback = feedback
        self.estimate_feedback = estimate_feedback
        self.feedback_about = feedback_about
        self.velocity_cutoff = velocity_cutoff
        self.fit_beta_offset = fit_beta_offset
        self.v_max = v_max
        self.feedback_delay = feedback_delay
        self.hold_rho3 = hold_rho3

    def _feedback_argument(self):
        """What :func:`regressor_table` is given: the known Feedback, a reference name, or None."""
        if self.estimate_feedback:
            return self.feedback_about
        return self.feedback

    @classmethod
    def from_params(cls, params: dict) -> "LeastSquaresIdentifier":
        """The identifier whose :func:`~rip_cli.params.json_params` are ``params`` (an artefact's meta)."""
        params = dict(params)
        diff = params.pop("differentiator", None)
        if isinstance(diff, dict):
            settings = {k: v for k, v in diff.items() if k != "name"}
            diff = make_differentiator(str(diff.get("name")), option="the model's differentiator", **settings)
        known = {k: v for k, v in params.items() if k in (
            "cutoff_hz", "filter_order", "estimate_feedback", "feedback_about", "velocity_cutoff", "fit_beta_offset",
            "v_max", "feedback_delay", "hold_rho3")}
        feedback = params.get("feedback")
        if isinstance(feedback, dict):
            feedback = Feedback(feedback["K"], about=feedback.get("about", "upright"), v0=feedback.get("v0", 0.0))
        return cls(differentiator=diff, feedback=feedback if isinstance(feedback, Feedback) else None, **known)

    # ----------------------------------------------------------------------------------

    def _differentiator_for(self, seg) -> Differentiator:
        if self.differentiator is not None:
            return self.differentiator
        steps = []
        for known, signal in ((getattr(seg, "alpha_step", None), seg.alpha), (getattr(seg, "beta_step", None), seg.beta)):
            steps.append(known if known else encoder_step(signal))
        return SavitzkyGolay.for_encoder(seg.dt, max(steps), passband_hz=2.0 * self.cutoff_hz)

    def _check_settings(self, segments) -> list:
        if not (isinstance(self.cutoff_hz, (int, float)) and math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise InputError(f"the filter cut-off must be a positive frequency in Hz, got {self.cutoff_hz!r}")
        if isinstance(self.filter_order, bool) or not isinstance(self.filter_order, int) or not 1 <= self.filter_order <= 12:
            raise InputError(f"the filter order must be a whole number 1…12, got {self.filter_order!r}")
        if self.differentiator is not None and not isinstance(self.differentiator, Differentiator):
            raise InputError(f"differentiator must be a rip Differentiator, got {type(self.differentiator).__name__}")
        if self.feedback is not None and not isinstance(self.feedback, Feedback):
            raise InputError(f"feedback must be a rip Feedback, got {type(self.feedback).__name__}")
        if self.feedback is not None and self.estimate_feedback:
            raise InputError("--feedback gives a known feedback and --estimate-feedback estimates one; give one of them")
        if self.feedback_about not in REFERENCES:
            raise InputError(f"--feedback-about must be one of {', '.join(REFERENCES)}, got {self.feedback_about!r}")
        if not (isinstance(self.velocity_cutoff, (int, float)) and math.isfinite(self.velocity_cutoff)
                and self.velocity_cutoff > 0):
            raise InputError(f"--feedback-velocity-cutoff must be a positive frequency in Hz, got {self.velocity_cutoff!r}")
        if self.v_max is not None and not (math.isfinite(self.v_max) and self.v_max > 0):
            raise InputError(f"--v-max must be a positive voltage, got {self.v_max:g}")
        segments = check_segments(segments, "identify")
        for seg in segments:
            nyquist = 0.5 / seg.dt
            if not self.cutoff_hz < 0.8 * nyquist:
                raise InputError(
                    f"{seg.name}: the filter cut-off {self.cutoff_hz:g} Hz must lie well below the Nyquist "
                    f"frequency {nyquist:g} Hz of its sample time {seg.dt:g} s; lower --filter-cutoff"
                )
        return segments

    def fit(self, segments, instruments=None, cache: dict | None = None) -> "LeastSquaresIdentifier":
        """Estimate rho from segments (``rip_cli.logs.Segment``), pooled.

        ``instruments`` (segments aligned one to one with ``segments``, the same lengths)
        make both regressions instrumental-variable ones: the instruments' regressors,
        formed the same way, stand in for the data's in the normal equations (see
        :mod:`rip_cli.instruments`). ``cache`` keeps the data's derivatives between fits.

        Raises
        ------
        InputError
            No segment long enough for the differentiator and the filter.
        EstimationError
            The data cannot determine rho: the arm or the pendulum never moved, the
            voltage is zero, or the regressors are collinear.
        """
        segments = self._check_settings(segments)
        fb = self._feedback_argument()
        mode = "estimated" if self.estimate_feedback else ("known" if self.feedback is not None else None)
        g_cols = [1, 2, 3, 4, _G8] if self.fit_beta_offset else [1, 2, 3, 4]
        p1 = len(g_cols)
        shift, step, offset_note = 0.0, 0.0, None
        saturating = mode == "estimated" and self.v_max is not None
        guess = None
        # The pendulum zero: beta = logged + d, sin(beta) ~ sin + d cos, so cos(beta) with
        # coefficient rho7 d joins (9-10). Gauss-Newton on d: refit with the corrected
        # beta until the step vanishes (the other terms' O(d) changes then vanish too).
        # An estimated feedback under a clamped amplifier: the samples the current
        # estimate puts in saturation see +-v_max, not the feedback; refit until it settles.
        passes = OFFSET_ITERATIONS if (self.fit_beta_offset or saturating) else 1
        cache = {} if cache is None else cache
        for iteration in range(passes):
            blocks, used, settings, warnings, _ = self._filtered_tables(segments, shift, fb, guess, cache)
            if iteration == 0:
                self._check_motion(used)
            X = np.concatenate(blocks)
            G, E = X[:, g_cols], X[:, _E]
            ZX = X if instruments is None else np.concatenate(
                self._instrument_tables(segments, used, instruments, shift, cache))
            ZG, ZH = ZX[:, g_cols], ZX[:, _H]
            g_names = [_G_NAMES[i - 1] if i != _G8 else _G_NAMES[4] for i in g_cols]
            if self.hold_rho3 is None:
                a, A1, cond_G, cond_G_raw = _solve(G, E, g_names, _G_RHO[:p1], None if instruments is None else ZG)
            else:
                # rho3 given (a pendulum that never left the top cannot show it): its
                # term moves to the target, and its coefficient has no variance.
                rest = [j for j in range(p1) if j != 1]
                a, A1, cond_G, cond_G_raw = _solve(G[:, rest], E - self.hold_rho3 * G[:, 1], [g_names[j] for j in rest],
                                                   [_G_RHO[j] for j in rest], None if instruments is None else ZG[:, rest])
                a = np.insert(a, 1, self.hold_rho3)
                A1 = np.insert(np.insert(A1, 1, 0.0, axis=0), 1, 0.0, axis=1)
            Phi = X[:, [_F2, _F3]]
            F = Phi @ a[:2]
            H = X[:, _H]
            h_names, h_rho = list(_H_NAMES), list(_H_RHO)
            if mode == "estimated":
                H = np.concatenate([H, -X[:, _FB], -X[:, _ONE:_ONE + 1]], axis=1)
                h_names += list(_FB_NAMES)
                h_rho += list(_FB_RHO)
            b, A2, cond_H, cond_H_raw = _solve(H, F, h_names, h_rho, None if instruments is None else ZH)
            settled = True
            if saturating:
                new_guess = Feedback(b[3:7] / b[2], about=self.feedback_about, v0=float(b[7] / b[2]))
                settled = guess is not None and np.allclose(
                    np.append(new_guess.K, new_guess.v0), np.append(guess.K, guess.v0), rtol=1e-6, atol=1e-9)
                guess = new_guess
            if self.fit_beta_offset and offset_note is None:
                step = a[4] / a[3] if a[3] != 0 else 0.0
                if not (abs(shift + step) <= MAX_BETA_OFFSET):
                    offset_note = (
                        f"the pendulum equation puts beta's zero {shift + step:+.3g} rad off, beyond the "
                        f"{MAX_BETA_OFFSET:g} rad a residual offset can be; not corrected (check --beta-offset)"
                    )
                elif abs(step) >= OFFSET_TOL:
                    shift += step
                    settled = False
            if settled:
                break
        e1 = E - G @ a
        e2 = F - H @ b
        p2 = H.shape[1]

        # The filtered residuals decorrelate over a few 1 / cutoff: the same time at any rate.
        lags = [int(math.ceil(HAC_LAG_PERIODS / (self.cutoff_hz * seg.dt))) for seg in used]
        bounds = np.cumsum([0] + [len(block) for block in blocks])
        if instruments is None:
            ZG, ZH = G, H
        scores = [
            np.concatenate([ZG[i:j] * e1[i:j, None], ZH[i:j] * e2[i:j, None]], axis=1)
            for i, j in zip(bounds[:-1], bounds[1:])
        ]
        S = hac_covariance(scores, lags)
        J = A2 @ (ZH.T @ Phi)  # d b / d (rho2, rho3)
        T = np.zeros((p1 + p2, p1 + p2))
        T[:p1, :p1] = A1
        T[p1:, :p1] = J @ A1[:2, :]
        T[p1:, p1:] = A2
        cov_theta = T @ S @ T.T
        theta = np.concatenate([a, b])

        # rho (7,) as a linear map M of theta = (a, b); rho4 is the identifiable arm
        # damping rho4 + rho6 k3 when the feedback is estimated.
        M = np.zeros((7, p1 + p2))
        for row, col in ((0, p1), (1, 0), (2, 1), (3, p1 + 1), (4, 2), (5, p1 + 2), (6, 3)):
            M[row, col] = 1.0
        if mode == "estimated":
            M[3, p1 + 5] = 1.0
        self.rho_ = M @ theta
        self.rho_cov_ = M @ cov_theta @ M.T
        self.std_ = np.sqrt(np.clip(np.diag(self.rho_cov_), 0.0, None))
        self.ci95_ = np.stack([self.rho_ - Z95 * self.std_, self.rho_ + Z95 * self.std_], axis=-1)

        if self.fit_beta_offset:
            # The last pass's own step (below OFFSET_TOL when it converged) completes the estimate.
            grad = np.zeros(p1 + p2)
            grad[3], grad[4] = -a[4] / a[3] ** 2, 1.0 / a[3]
            self.beta_offset_ = float(shift + a[4] / a[3]) if a[3] != 0 else float(shift)
            self.beta_offset_std_ = float(np.sqrt(max(grad @ cov_theta @ grad, 0.0)))
            self.beta_offset_applied_ = float(shift)
            self.beta_offset_corrected_ = offset_note is None
        else:
            self.beta_offset_ = self.beta_offset_std_ = None
            self.beta_offset_applied_ = 0.0
            self.beta_offset_corrected_ = False
        self.feedback_mode_ = mode
        if mode == "estimated":
            rho6 = b[2]
            c = b[3:]
            # [k1, k2, k3 := 0, k4, v0] = c / rho6, the alpha_dot gain folded into rho4.
            values = np.array([c[0], c[1], 0.0, c[3], c[4]]) / rho6
            D = np.zeros((5, p1 + p2))
            for out_row, c_index in ((0, 0), (1, 1), (3, 3), (4, 4)):
                D[out_row, p1 + 3 + c_index] = 1.0 / rho6
                D[out_row, p1 + 2] = -c[c_index] / rho6**2
            self.feedback_ = Feedback(values[:4], about=self.feedback_about, v0=float(values[4]),
                                      cov=D @ cov_theta @ D.T)
            # Cov(rho, [K, v0]) for the artefact's joint use (draws of plant and loop together).
            self.feedback_rho_cov_ = D @ cov_theta @ M.T
        else:
            self.feedback_ = self.feedback
            self.feedback_rho_cov_ = None
        self.instruments_ = instruments is not None
        self.r2_ = {"E": _r2(E, e1), "F": _r2(F, e2)}
        self.rms_ = {"E": float(np.sqrt(np.mean(e1**2))), "F": float(np.sqrt(np.mean(e2**2)))}
        self.cond_ = {"G": cond_G, "H": cond_H}
        self.cond_raw_ = {"G": cond_G_raw, "H": cond_H_raw}
        self.samples_ = int(X.shape[0])
        self.segments_ = [seg.name for seg in used]
        self.hac_lags_ = lags
        self.hac_lag_s_ = HAC_LAG_PERIODS / self.cutoff_hz
        self.differentiators_ = settings
        self.problems_ = consistency_problems(self.rho_)
        self.consistent_ = not self.problems_
        self.swing_ = _swing(used)
        self.warnings_ = warnings + ([offset_note] if offset_note else []) + self._advice()
        return self

    # ----------------------------------------------------------------------------------

    def _filtered_tables(self, segments, beta_shift: float = 0.0, feedback=None, guess=None, cache=None):
        """Filtered regressor tables of the segments long enough to use.

        Returns ``(blocks, used, settings, warnings, times)``: one table per used segment
        (see :func:`regressor_table`), the segments, their differentiators' settings,
        warnings for the segments skipped, and each table's sample times [s from the
        segment's start].
        """
        warnings: list[str] = []
        blocks, used, settings, times = [], [], [], []
        for seg in segments:
            # The derivatives do not change between the passes of one fit: compute them once.
            if cache is not None and id(seg) in cache:
                diff, derivatives = cache[id(seg)]
            else:
                diff = self._differentiator_for(seg)
                derivatives = None
            edge = max(1, diff.edge(seg.dt))
            # A controller's velocity filter starts unknown: wait for it to settle.
            head = 0
            if feedback is not None:
                from .feedback import settle_samples

                head = max(0, settle_samples(seg.dt, self.velocity_cutoff) + self.feedback_delay - edge)
            rows = len(seg) - 2 * edge - head
            if rows < MIN_ROWS:
                warnings.append(
                    f"{seg.name}: skipped, {len(seg)} samples leave {max(rows, 0)} after the differentiator's "
                    f"edges ({edge} at each end){' and the feedback filter start' if head else ''}, fewer than "
                    f"{MIN_ROWS}; log longer experiments"
                )
                continue
            if derivatives is None:
                derivatives = tuple(diff.d(seg.angles, seg.dt, order) for order in range(3))
                if cache is not None:
                    cache[id(seg)] = (diff, derivatives)
            table = regressor_table(seg, diff, beta_shift, feedback, self.velocity_cutoff, self.v_max, guess,
                                    self.feedback_delay, derivatives)[head:]
            blocks.append(lowpass(table, seg.dt, self.cutoff_hz, self.filter_order))
            used.append(seg)
            settings.append(diff.to_dict())
            times.append((edge + head + np.arange(rows)) * seg.dt)
        if len(warnings) > 3:
            # Many short pieces (an experiment split at dropped samples): one line, not a page.
            shown = "; ".join(w.split(": skipped")[0] for w in warnings[:6])
            more = f" and {len(warnings) - 6} more" if len(warnings) > 6 else ""
            warnings = [f"{len(warnings)} experiments or pieces were skipped as too short for the differentiator's "
                        f"edges{' and the feedback filter start' if feedback is not None else ''} (fewer than "
                        f"{MIN_ROWS} rows left): {shown}{more}"]
        if not blocks:
            names = ", ".join(seg.name for seg in segments[:3]) + (
                f" and {len(segments) - 3} more" if len(segments) > 3 else "")
            raise InputError(
                f"{names}: no experiment is long enough to identify from (each needs at least "
                f"{MIN_ROWS} samples beyond the differentiator's edges)"
            )
        return blocks, used, settings, warnings, times

    def _instrument_tables(self, segments, used, instruments, beta_shift: float, cache) -> list[np.ndarray]:
        """Filtered regressor tables of the instruments of the ``used`` segments, each with
        its segment's own differentiator, so that rows align."""
        twin = {id(seg): inst for seg, inst in zip(segments, instruments)}
        tables = []
        for seg in used:
            inst = twin[id(seg)]
            diff = cache[id(seg)][0] if cache is not None and id(seg) in cache else self._differentiator_for(seg)
            table = regressor_table(inst, diff, beta_shift)
            tables.append(lowpass(table, seg.dt, self.cutoff_hz, self.filter_order))
        return tables

    def equations(self, segments, rho) -> list[dict]:
        """Both sides of (9-8) and (9-9) on ``segments``, as the fit sees them, for ``rho``.

        The filtered targets ``E`` (= beta'') and ``F`` against the model's
        predictions ``G [rho2 rho3 rho5 rho7]`` and ``H [rho1 rho4 rho6]``: what a
        report plots to show how well a model explains a log.

        Returns
        -------
        list of dict, one per segment used
            ``name``, ``t`` (n,) [s], ``E``, ``E_hat`` (n,) [rad/s^2], ``F``, ``F_hat`` (n,).
        """
        segments = self._check_settings(segments)
        rho = np.asarray(rho, dtype=float).reshape(7)
        fitted = getattr(self, "feedback_", self.feedback)
        shift = getattr(self, "beta_offset_applied_", 0.0)
        blocks, used, _, _, times = self._filtered_tables(segments, shift, fitted)
        out = []
        for X, seg, t in zip(blocks, used, times):
            out.append({
                "name": seg.name,
                "t": t,
                "E": X[:, _E],
                "E_hat": X[:, _G] @ rho[[1, 2, 4, 6]],
                "F": X[:, [_F2, _F3]] @ rho[[1, 2]],
                "F_hat": X[:, _H] @ rho[[0, 3, 5]],
            })
        return out

    @staticmethod
    def _check_motion(segments) -> None:
        def moved(signal_of, step_of) -> bool:
            for seg in segments:
                x = signal_of(seg)
                step = step_of(seg) or encoder_step(x)
                if np.ptp(x) > max(3.0 * step, 1e-6):
                    return True
            return False

        if not moved(lambda s: s.alpha, lambda s: getattr(s, "alpha_step", None)):
            raise EstimationError(
                "the arm never moved (alpha stays within 3 encoder steps in every experiment), so rho1, rho4 "
                "and rho6 (and rho2, rho3) cannot be estimated; log an experiment in which the motor turns the "
                "arm, e.g. an open-loop multisine of a few volts"
            )
        if not moved(lambda s: s.beta, lambda s: getattr(s, "beta_step", None)):
            raise EstimationError(
                "the pendulum never moved (beta stays within 3 encoder steps in every experiment), so rho2, "
                "rho3, rho5 and rho7 cannot be estimated; check the pendulum is attached and its column is "
                "right (--beta-col), and excite the arm until the pendulum swings"
            )
        if all(not np.any(seg.v) for seg in segments):
            raise EstimationError(
                "the voltage is zero in every experiment, so rho6 (the motor gain) cannot be estimated; "
                "check the voltage column (--v-col) and log a run driven by the motor"
            )

    def _advice(self) -> list[str]:
        rho = dict(zip(RHO_NAMES, self.rho_))
        rel = {name: (s / abs(r) if r != 0 else math.inf) for name, r, s in zip(RHO_NAMES, self.rho_, self.std_)}
        out: list[str] = []
        # Sign conventions: a pendulum zeroed hanging flips rho2 and rho7; one encoder
        # counting the other way flips rho2; a reversed arm flips rho2 and rho6; a
        # reversed voltage flips rho6 (substitute into (9-6)/(9-7) to see it).
        if rho["rho7"] < 0:
            out.append(
                "rho7 < 0: gravity points the wrong way in this beta, so the pendulum angle is probably zeroed "
                "hanging down; pass --beta-offset pi (beta must be 0 upright, pi hanging)"
            )
        elif rho["rho2"] < 0 and rho["rho6"] < 0:
            out.append(
                "rho2 < 0 and rho6 < 0: the arm angle probably counts the other way round; pass --alpha-sign -1"
            )
        elif rho["rho2"] < 0:
            out.append(
                "rho2 < 0: the pendulum angle probably counts the other way round relative to the arm; "
                "pass --beta-sign -1"
            )
        elif rho["rho6"] < 0:
            out.append("rho6 < 0: the voltage is probably logged with the opposite sign; pass --v-sign -1")
        for eq, what in (("E", "pendulum equation (9-10)"), ("F", "arm equation (9-11)")):
            if self.r2_[eq] < R2_WARN:
                out.append(
                    f"the {what} explains only {self.r2_[eq]:.1%} of its filtered target (R² {self.r2_[eq]:.3f}): "
                    "check the column mapping, beta's zero and sign (beta = 0 upright), the voltage column and "
                    "the input delay (--delay)"
                )
        poor = [name for name in RHO_NAMES if rel[name] > REL_STD_WARN.get(name, REL_STD_WARN_DEFAULT)]
        # Small swings about hanging: beta'' = -rho7 (beta - pi), so f = sqrt(rho7) / 2 pi.
        natural = f" (about {math.sqrt(rho['rho7']) / (2 * math.pi):.2g} Hz)" if rho["rho7"] > 0 else ""
        if "rho3" in poor:
            if self.swing_ < 1.0:
                out.append(
                    f"rho3 is poorly determined (std {_pct(rel['rho3'])} of its value): the pendulum stayed within "
                    f"{self.swing_:.2f} rad of hanging or upright, and rho3 (the sin² beta term) only shows in wide "
                    "swings; swing it wider (at least ±1 rad), e.g. a multisine of 5 V over 0.5–3 Hz, around the "
                    f"pendulum's natural frequency{natural}"
                )
            else:
                out.append(
                    f"rho3 is poorly determined (std {_pct(rel['rho3'])} of its value) although the pendulum swung "
                    f"{self.swing_:.2f} rad from rest; log a longer experiment, or several"
                )
        for group, what in (
            (("rho1", "rho4", "rho6"), "the arm's motion does not separate its inertia, damping and motor gain; "
             "excite the arm over a wider band of frequencies (0.5–5 Hz or more) and a larger amplitude"),
            (("rho2", "rho5", "rho7"), f"the pendulum did not swing enough; excite it at its natural frequency{natural} "
             "and include some free swinging (the voltage at 0 for a few seconds)"),
        ):
            names = [n for n in group if n in poor]
            if names:
                verb = "is" if len(names) == 1 else "are"
                out.append(
                    f"{_list(names, [True] * len(names))} {verb} poorly determined (std "
                    f"{', '.join(_pct(rel[n]) for n in names)} of the value{'s' if len(names) > 1 else ''}): {what}"
                )
        if not self.consistent_:
            out.append(
                "the estimate is not a physical pendulum (" + "; ".join(self.problems_) + "); do not design on it"
            )
        return out

    # ----------------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The ``--json`` object of ``rip identify``.

        Keys of docs/contract.md: ``rho`` and ``std`` (``rho1``…``rho7``), ``samples``, ``fit``,
        ``consistent``, ``warnings``. Extras: ``method``, ``ci95`` (``[low, high]`` per
        parameter), ``rho_cov`` (7 x 7), ``segments`` (names used), ``problems``
        (what breaks consistency) and, in ``fit``: ``r2_E``/``r2_F`` (R² of (9-10) and
        (9-11)), ``rms_E``/``rms_F`` (their residual RMS, rad/s^2 and the units of F),
        ``cond_G``/``cond_H`` (unit-RMS columns) and ``*_raw``, ``swing`` (largest
        distance of beta from hanging or upright [rad]), ``differentiator``,
        ``filter``, ``hac_lag_s`` (Newey–West window [s]).
        """
        named = lambda values: {name: float(v) for name, v in zip(RHO_NAMES, values)}  # noqa: E731
        return {
            "method": "least-squares",
            "rho": named(self.rho_),
            "std": named(self.std_),
            "ci95": {name: [float(lo), float(hi)] for name, (lo, hi) in zip(RHO_NAMES, self.ci95_)},
            "rho_cov": self.rho_cov_.tolist(),
            "samples": self.samples_,
            "segments": list(self.segments_),
            "fit": {
                "r2_E": self.r2_["E"],
                "r2_F": self.r2_["F"],
                "rms_E": self.rms_["E"],
                "rms_F": self.rms_["F"],
                "cond_G": self.cond_["G"],
                "cond_H": self.cond_["H"],
                "cond_G_raw": self.cond_raw_["G"],
                "cond_H_raw": self.cond_raw_["H"],
                "swing": self.swing_,
                "differentiator": _unique(self.differentiators_),
                "filter": {"name": "butterworth-zero-phase", "cutoff_hz": float(self.cutoff_hz),
                           "order": int(self.filter_order)},
                "hac_lag_s": float(self.hac_lag_s_),
            },
            "consistent": bool(self.consistent_),
            "problems": list(self.problems_),
            "warnings": list(self.warnings_),
            "beta_offset": None if self.beta_offset_ is None else {
                "value": self.beta_offset_, "std": self.beta_offset_std_, "source": "least-squares",
                "corrected": bool(self.beta_offset_corrected_)},
        }


def _unique(settings: list[dict]):
    distinct = []
    for item in settings:
        if item not in distinct:
            distinct.append(item)
    return distinct[0] if len(distinct) == 1 else distinct


def _pct(x: float) -> str:
    return "inf" if not math.isfinite(x) else f"{100 * x:.2g}%"


def _swing(segments) -> float:
    """Largest distance of the pendulum from its nearest rest (hanging or upright) [rad]."""
    worst = 0.0
    for seg in segments:
        b = np.remainder(seg.beta, math.pi)  # 0 and pi are the rests
        worst = max(worst, float(np.max(np.minimum(b, math.pi - b))))
    return worst


def relative_difference(rho, nominal) -> np.ndarray:
    """``(rho - nominal) / |nominal|`` elementwise, shape (7,)."""
    rho = np.asarray(rho, dtype=float)
    nominal = np.asarray(nominal, dtype=float)
    return (rho - nominal) / np.abs(nominal)


class Identification:
    """What ``rip identify`` found: least squares, optionally refined and validated.

    Built by :func:`identify`; :meth:`to_dict` is the ``--json`` output and
    :meth:`arrays` the ``rip.rho/1`` artefact's arrays.

    Attributes
    ----------
    least_squares : LeastSquaresIdentifier
        The fitted least squares.
    refiner : OutputErrorRefiner or None
        The fitted refinement (``refine=True``); its rho supersedes the least squares'.
    validation : Validation or None
        The prediction fit on the validation logs.
    nominal : dict or None
        ``{"rig", "file", "rho"}`` of a rig to compare with.
    logs : list of dict
        What was read: path, sha256, segments, samples of each log.
    advice : list of str
        Warnings about how the logs were read (junk samples, input delay).
    """

    def __init__(self, least_squares, refiner=None, validation=None, nominal=None, logs=(), advice=(),
                 read_delay: int = 0):
        self.least_squares = least_squares
        self.read_delay = int(read_delay)
        self.advice = list(advice)
        self.refiner = refiner
        self.validation = validation
        self.nominal = nominal
        #: The nominal model's prediction fit on the validation logs (``--compare`` with ``--validate``).
        self.nominal_validation = None
        self.logs = list(logs)
        #: How the logs were read (``logs.LogOptions``), when known; recorded in the meta.
        self.log_options = None
        #: The controller that ran (``law.LinearLaw``, from ``--controller``) and the plain
        #: least squares its instruments replaced.
        self.law = None
        self.plain_least_squares = None

    def settings(self) -> dict:
        """The estimators' settings, JSON-safe: ``least_squares`` and ``refine`` (or None).

        :meth:`LeastSquaresIdentifier.from_params` rebuilds the identifier from them.
        """
        return {
            "least_squares": json_params(self.least_squares),
            "refine": None if self.refiner is None else json_params(self.refiner),
        }

    def meta(self) -> dict:
        """What the ``rip.rho/1`` artefact's meta records of this identification."""
        result = self.to_dict()
        meta = {key: result[key] for key in ("method", "samples", "fit", "consistent", "problems", "warnings")}
        if self.log_options is not None:
            meta["log_options"] = dataclasses.asdict(self.log_options)
        meta["identifier"] = self.settings()
        meta["feedback"] = result.get("feedback")
        meta["beta_offset"] = result.get("beta_offset")
        meta["controller"] = result.get("controller")
        return meta

    def inconsistency(self, written: bool) -> str:
        """The message of the error an unphysical estimate ends ``rip identify`` with."""
        return (
            "the estimate is not a physical pendulum (" + "; ".join(self.problems) + "); "
            + ("nothing was written; " if written else "")
            + "see the warnings for what to change, or pass --allow-inconsistent to write it anyway"
        )

    @property
    def _final(self):
        return self.refiner if self.refiner is not None else self.least_squares

    @property
    def rho(self) -> np.ndarray:
        return self._final.rho_

    @property
    def rho_cov(self) -> np.ndarray:
        return self._final.rho_cov_

    @property
    def std(self) -> np.ndarray:
        return self._final.std_

    @property
    def ci95(self) -> np.ndarray:
        return self._final.ci95_

    @property
    def problems(self) -> list[str]:
        return consistency_problems(self.rho)

    @property
    def consistent(self) -> bool:
        return not self.problems

    @property
    def model_options(self) -> dict:
        """What the final model runs with besides rho (refined delay, pendulum offset), for :func:`validate`."""
        ref, ls = self.refiner, self.least_squares
        if ref is None:
            # The least squares' own inner loop and clamp still shape what the model predicts.
            return {"feedback": self.feedback, "v_max": getattr(ls, "v_max", None)}
        # The refined delay and zero, or those the refinement was given and held.
        delay, offset = getattr(ref, "delay_", None), getattr(ref, "beta_offset_", None)
        return {"delay": float(ref.delay if delay is None else delay),
                "beta_offset": float(ref.beta_offset if offset is None else offset),
                "feedback": getattr(ref, "feedback", None), "v_max": getattr(ref, "v_max", None)}

    @property
    def nominal_options(self) -> dict:
        """What a compared rig's nominal model runs with in :func:`validate`: a known feedback
        (and its clamp) as given; no estimated inner loop, delay or offset."""
        fb = self.feedback
        if fb is None or fb.estimated:
            return {}
        return {"feedback": fb, "v_max": getattr(self.least_squares, "v_max", None)}

    @property
    def method(self) -> str:
        return "least-squares + output-error" if self.refiner is not None else "least-squares"

    @property
    def warnings(self) -> list[str]:
        # Causes (junk, a wrong delay) first: they explain the symptoms that follow.
        warnings = self.advice + list(self.least_squares.warnings_)
        offset = self.beta_offset
        if offset is not None and offset["std"] is not None and abs(offset["value"]) > max(
                BETA_OFFSET_NOTE, 3.0 * offset["std"]):
            warnings.append(
                f"the pendulum's zero is off by {offset['value']:+.4f} ± {offset['std']:.2g} rad (true beta = logged "
                f"+ {offset['value']:+.4f}); {'this fit corrected it, ' if offset['corrected'] else ''}add it to "
                "--beta-offset (and to the controller's zero) so every tool sees the right upright"
            )
        if self.refiner is not None:
            # The least squares' consistency notes are about a model the refinement replaced.
            warnings = [w for w in warnings if not w.startswith("the estimate is not a physical pendulum")]
            warnings += [f"refine: {w}" for w in self.refiner.warnings_]
        return warnings

    def to_dict(self) -> dict:
        """The identify keys of docs/contract.md (``rho``, ``std``, ``samples``, ``fit``, ``consistent``,
        ``warnings``) for the final model, plus ``least_squares``/``refine``,
        ``validation``, ``compare`` and ``logs`` when present."""
        named = lambda values: {name: float(v) for name, v in zip(RHO_NAMES, values)}  # noqa: E731
        result = self.least_squares.to_dict()
        result["logs"] = self.logs
        if self.refiner is not None:
            result["least_squares"] = {key: result[key] for key in ("rho", "std", "ci95", "consistent", "problems")}
            result["refine"] = self.refiner.to_dict()
        result.update(
            method=self.method,
            rho=named(self.rho),
            std=named(self.std),
            ci95={n: [float(lo), float(hi)] for n, (lo, hi) in zip(RHO_NAMES, self.ci95)},
            rho_cov=np.asarray(self.rho_cov).tolist(),
            problems=self.problems,
            consistent=self.consistent,
            warnings=self.warnings,
        )
        if self.validation is not None:
            result["validation"] = self.validation.to_dict()
        if self.law is not None:
            result["controller"] = self.law.to_dict()
            plain = self.plain_least_squares
            result["least_squares_estimator"] = getattr(self.least_squares, "estimator_", None)
            if plain is not None:
                result["plain_least_squares"] = {"rho": named(plain.rho_), "consistent": plain.consistent_,
                                                 "problems": plain.problems_}
        feedback = self.feedback_dict()
        if feedback is not None:
            result["feedback"] = feedback
        offset = self.beta_offset
        if offset is not None:
            result["beta_offset"] = offset
        delay = self.delay
        if delay is not None:
            result["delay"] = {"samples": delay["value"], "std": delay["std"], "source": "refine",
                               "read_delay": self.read_delay}
        if self.nominal is not None:
            result["compare"] = {
                "rig": self.nominal["rig"],
                "file": self.nominal["file"],
                "nominal": named(self.nominal["rho"]),
                "relative_difference": named(relative_difference(self.rho, self.nominal["rho"])),
            }
            if self.nominal_validation is not None:
                result["compare"]["validation"] = self.nominal_validation.to_dict()
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays of the ``rip.rho/1`` artefact: SPEC's ``rho`` and ``rho_cov``, and more.

        ``rho`` and ``rho_cov`` (docs/contract.md); optional: ``feedback_K`` (4,), ``feedback_about``
        (str), ``feedback_v0`` (), ``feedback_estimated`` (bool), ``feedback_cov`` (5, 5)
        of ``[k1, k2, k3, k4, v0]`` (zeros for a known feedback), ``feedback_velocity_cutoff``
        [Hz]; ``beta_offset``/``beta_offset_std`` [rad]; ``delay``/``delay_std`` [samples].
        """
        arrays = {
            "rho": np.asarray(self.rho, float),
            "rho_cov": np.asarray(self.rho_cov, float),
            "std": np.asarray(self.std, float),
            "ci95": np.asarray(self.ci95, float),
            "names": np.array(RHO_NAMES),
            "rho_ls": self.least_squares.rho_,
            "rho_cov_ls": self.least_squares.rho_cov_,
        }
        fb = self.feedback
        if fb is not None:
            arrays.update(
                feedback_K=np.asarray(fb.K, float),
                feedback_about=np.array(fb.about),
                feedback_v0=np.array(fb.v0),
                feedback_estimated=np.array(fb.estimated),
                feedback_cov=np.asarray(fb.cov if fb.cov is not None else np.zeros((5, 5)), float),
                feedback_velocity_cutoff=np.array(float(self.least_squares.velocity_cutoff)),
            )
        offset = self.beta_offset
        if offset is not None:
            arrays.update(beta_offset=np.array(offset["value"]), beta_offset_std=np.array(offset["std"]))
        delay = self.delay
        if delay is not None:
            arrays.update(delay=np.array(delay["value"]), delay_std=np.array(delay["std"]))
        return arrays

    @property
    def feedback(self) -> Feedback | None:
        """The feedback the model's inner loop is: known, or estimated by the least squares."""
        return getattr(self.least_squares, "feedback_", None)

    def feedback_dict(self) -> dict | None:
        """The ``feedback`` object of ``--json`` (None without a feedback option)."""
        fb = self.feedback
        if fb is None:
            return None
        ls = self.least_squares
        out = {
            "mode": ls.feedback_mode_,
            "about": fb.about,
            # An estimated k3 is not identifiable: null here, never a number that looks known.
            "K": [None if fb.estimated and j == 2 else float(k) for j, k in enumerate(fb.K)],
            "K_loop": [float(k) for k in fb.K],
            "v0": float(fb.v0),
            "law": "v_applied = v - K (x_hat - x_ref) - v0",
            "velocity_cutoff_hz": float(ls.velocity_cutoff),
            "velocity_cutoff_estimated": bool(getattr(ls, "velocity_cutoff_estimated_", False)),
            "v_max": None if ls.v_max is None else float(ls.v_max),
        }
        if fb.estimated:
            std = np.sqrt(np.clip(np.diag(fb.cov), 0.0, None))
            out["std"] = {"k1": float(std[0]), "k2": float(std[1]), "k4": float(std[3]), "v0": float(std[4])}
            out["identifiable"] = {
                "rho4_eff": {"value": float(self.rho[3]), "std": float(self.std[3]),
                             "meaning": "rho4 + rho6 k3: arm damping incl. the feedback's alpha_dot gain"},
                "k1": float(fb.K[0]), "k2": float(fb.K[1]), "k4": float(fb.K[3]), "v0": float(fb.v0),
            }
            out["arbitrary"] = ("how rho4_eff splits into arm damping rho4 and the feedback's alpha_dot gain k3 is not "
                                "determined by closed-loop data; rho4 holds rho4_eff and k3 = 0 by convention, "
                                "which gives the same closed loop")
        return out

    @property
    def beta_offset(self) -> dict | None:
        """``{"value", "std", "source"}`` of the residual pendulum zero [rad]: true beta = logged + value."""
        source = self.refiner if getattr(self.refiner, "beta_offset_", None) is not None else self.least_squares
        value = getattr(source, "beta_offset_", None)
        if value is None:
            return None
        std = getattr(source, "beta_offset_std_", None)
        return {"value": float(value), "std": None if std is None else float(std),
                "source": "refine" if source is self.refiner else "least-squares",
                "corrected": source is self.least_squares and bool(self.least_squares.beta_offset_corrected_)}

    @property
    def delay(self) -> dict | None:
        """``{"value", "std"}`` of the input delay [samples] when the refinement estimated one:
        the total, the logs' ``--delay`` plus the refined part."""
        std = getattr(self.refiner, "delay_std_", None)
        if std is None:
            return None
        return {"value": float(self.read_delay + self.refiner.delay_), "std": float(std)}


#: Input delays tried against the arm equation, in samples either side of the given one.
DELAY_SEARCH = 3
#: A delay is suggested when it leaves less than this share of the unexplained variance.
DELAY_GAIN = 0.5
#: Junk at an experiment's start: a step between samples this many times the largest
#: elsewhere (and above JUNK_MIN_STEP rad), within its first tenth.
JUNK_RATIO = 20.0
JUNK_MIN_STEP = 0.1
#: …within the first 1 / JUNK_HEAD of the experiment.
JUNK_HEAD = 10


def shifted(seg, shift):
    """The segment with its voltage acting ``shift`` samples later (earlier if negative).

    A fractional ``shift = n + f`` is the split hold of docs/contract.md (``simulate
    --input-delay``): over sample ``k`` the motor sees ``v[k-n-1]`` for ``f dt`` and
    ``v[k-n]`` after, on average ``f v[k-n-1] + (1 - f) v[k-n]`` (the first sample is
    dropped).
    """
    from .logs import Segment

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


#: Experiments the advice trials (delay, velocity filter) refit: the first ones; enough to
#: tell, and cheap for 150.
TRIAL_SEGMENTS = 24


def _trial_unexplained(segments, ls: LeastSquaresIdentifier, **change) -> float:
    """``1 - R²`` of the arm equation refitted with ``ls``'s settings changed, one pass."""
    try:
        trial = LeastSquaresIdentifier(**{**ls.get_params(), "fit_beta_offset": False, **change}).fit(segments)
    except (InputError, EstimationError):
        return math.inf
    return 1.0 - trial.r2_["F"]


def _trial_segments(segments, ls: LeastSquaresIdentifier) -> list:
    """The experiments the advice trials refit, each without its first tenth.

    The first tenth is where :func:`junk_advice` looks for junk: junk left unskipped
    (found or below its threshold) would otherwise move the delay the trials find, and
    the advice would change once ``--skip`` is followed (``--delay 2``, then ``--delay 0``).
    Without it, the trials' answer does not depend on ``--skip``.
    """
    used = set(ls.segments_)
    return [_without_head(seg) for seg in segments if seg.name in used][:TRIAL_SEGMENTS]


def _without_head(seg):
    from .logs import Segment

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
    subset = _trial_segments(segments, ls)
    if not subset:
        return None
    unexplained = {0: _trial_unexplained(subset, ls)}
    for shift in range(-min(delay, DELAY_SEARCH), DELAY_SEARCH + 1):
        if shift:
            unexplained[shift] = _trial_unexplained([shifted(seg, shift) for seg in subset], ls,
                                                    feedback_delay=max(0, ls.feedback_delay + shift))
    base = unexplained[0]
    best_shift = min(unexplained, key=lambda s: (unexplained[s], abs(s)))
    best = unexplained[best_shift]
    if best_shift == DELAY_SEARCH:  # at the search's edge: one more, to place a fraction below it
        unexplained[best_shift + 1] = _trial_unexplained([shifted(seg, best_shift + 1) for seg in subset], ls,
                                                         feedback_delay=max(0, ls.feedback_delay + best_shift + 1))
    vertex = fractional_shift(unexplained, best_shift)
    if not float(vertex).is_integer():
        # Between two whole shifts: measure the half-sample one (the split hold).
        unexplained[vertex] = _trial_unexplained([shifted(seg, vertex) for seg in subset], ls,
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


def fractional_shift(unexplained: dict, best: int) -> float:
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


def junk_advice(segments, skip: int = 0, delay: int = 0) -> list[str]:
    """Advice when an experiment starts with samples that jump far more than the rest.

    The ``--skip`` named drops the junk from every column: the angles of sample ``i``
    were logged ``delay`` rows after its voltage (:func:`rip_cli.logs.read_log`), so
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
        if jumps.size:
            last = int(jumps[-1])
            row = f" (row {seg.first_row + last + 1})" if seg.first_row is not None else ""
            advice.append(
                f"{seg.name}: the angles jump by {steps[last]:.3g} rad between two samples near its start{row}, "
                f"against at most {elsewhere:.3g} rad elsewhere: junk samples at the start of the experiment? "
                f"pass --skip {skip + delay + last + 1} (or a few more)"
            )
    return advice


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
    if ls.feedback_mode_ is not None:
        if ls.r2_["E"] >= R2_WARN and ls.r2_["F"] < R2_WARN:
            other = "hanging" if ls.feedback_about == "upright" else "upright"
            return [
                f"with the {ls.feedback_mode_} feedback the arm equation (9-11) still explains only "
                f"{ls.r2_['F']:.1%} of its target while the pendulum equation fits (R² {ls.r2_['E']:.4f}): check "
                f"the reference (--feedback-about {other}?), the gains' sign (the motor saw v - K (x - x_ref)), "
                "--feedback-velocity-cutoff and --v-max"
            ]
        if ls.v_max is not None:
            return []
        from .feedback import controller_estimate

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
                                              "fit_beta_offset": False}).fit(segments)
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
    variance of the right one. Tried like :func:`delay_advice`.
    """
    if ls.feedback_mode_ is None:
        return []
    subset = _trial_segments(segments, ls)
    if not subset:
        return []
    base = _trial_unexplained(subset, ls)
    nyquist = 0.5 / min(seg.dt for seg in subset)
    trials = {cutoff: _trial_unexplained(subset, ls, velocity_cutoff=cutoff)
              for cutoff in (factor * ls.velocity_cutoff for factor in VELOCITY_FACTORS) if cutoff < 0.9 * nyquist}
    if not trials:
        return []
    best = min(trials, key=trials.get)
    if trials[best] < DELAY_GAIN * base:
        return [
            f"the arm equation fits {base / max(trials[best], 1e-300):.0f} times better with the controller's velocity "
            f"filter at {best:g} Hz than at {ls.velocity_cutoff:g} Hz (1 - R² {base:.2g} -> {trials[best]:.2g}, on "
            f"{len(subset)} experiments): pass --feedback-velocity-cutoff {best:g} (or the cut-off your controller "
            "really uses; try values around it)"
        ]
    return []


def estimate_velocity_cutoff(segments, ls: LeastSquaresIdentifier) -> float:
    """The logging controller's velocity cut-off [Hz] that lets the arm equation fit best.

    With a hidden (estimated) feedback the filter's pole is identifiable with the gains:
    the feedback's rates are the controller's filtered differences, and any other pole
    leaves unexplained variance in (9-11) (several times the right one's, see
    :func:`velocity_advice`). The cut-off of rip's matched filter stands for the pole
    (``p = exp(-2 pi f_c T)``; a backward-Euler or Tustin filter is the same recursion
    with another pole, :func:`rip_cli.law.equivalent_cutoff`): bounded Brent on its
    logarithm within :data:`POLE_SEARCH` of ``ls.velocity_cutoff`` either way (below 0.4
    of the Nyquist frequency), over the experiments the advice uses. ``None`` when the
    best lies at the search's edge (not a filter: see the comment).
    """
    from scipy.optimize import minimize_scalar

    subset = _trial_segments(segments, ls) or list(segments)[:TRIAL_SEGMENTS]
    nyquist = 0.5 / min(seg.dt for seg in subset)
    low, high = ls.velocity_cutoff / POLE_SEARCH, min(ls.velocity_cutoff * POLE_SEARCH, 0.4 * nyquist)
    result = minimize_scalar(lambda log_fc: _trial_unexplained(subset, ls, velocity_cutoff=math.exp(log_fc)),
                             bounds=(math.log(low), math.log(high)), method="bounded", options={"xatol": 2e-3})
    found = float(math.exp(result.x))
    if not (low * 1.01 < found < high / 1.01):
        # At the search's edge the arm equation asks for a lag no velocity filter of a
        # balancing controller has: an input delay or friction the model lacks takes that
        # shape (a stand-in with 1.5 samples of delay went to 1.5 Hz for 8). Not an estimate.
        return None
    return found


def estimate_law_pole(segments, law, make) -> "LinearLaw":
    """``law`` with its rates' filter pole estimated from the logs (a file without ``velocity``).

    The gains are known, so the pole is identifiable: with the applied voltage logged, as
    the pole whose commands match the logged voltage best (least squares over the samples
    the law does not clamp); with only the excitation logged, as the pole whose rebuilt
    voltage leaves the least unexplained variance in (9-11) (as
    :func:`estimate_velocity_cutoff` does for a hidden feedback). Bounded Brent on the
    matched cut-off's logarithm, 0.25 Hz to 0.4 of the Nyquist frequency.
    """
    from scipy.optimize import minimize_scalar

    from .law import equivalent_cutoff

    subset = list(segments)[:TRIAL_SEGMENTS]
    dt = law.dt

    def with_cutoff(log_fc: float):
        return dataclasses.replace(law, pole=math.exp(-2.0 * math.pi * math.exp(log_fc) * dt), pole_estimated=True)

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
            fitted = make().fit([_with_voltage(seg, trial.commanded(seg)) for seg in subset])
        except (InputError, EstimationError):
            return math.inf
        return 1.0 - fitted.r2_["F"]

    result = minimize_scalar(misfit, bounds=(math.log(0.25), math.log(0.2 / dt)), method="bounded",
                             options={"xatol": 2e-3})
    found = with_cutoff(float(result.x))
    found_cutoff = equivalent_cutoff(found.pole, dt)
    return found if found_cutoff > 0 else law


def shell_glob_advice(paths: Sequence[str], validate: Sequence[str]) -> list[str]:
    """A warning when ``--validate held/*.csv`` was expanded by the shell.

    The option then got the folder's first file and the rest were fitted. The
    signature: a folder's one validation log sorts first among its files of that
    extension, and at least two of the others are fitted.
    """
    import os

    fitted = {os.path.abspath(p) for p in paths if p != "-"}
    folders: dict[str, list[str]] = {}
    for path in validate:
        if path != "-":
            folders.setdefault(os.path.dirname(os.path.abspath(path)), []).append(path)
    advice = []
    for folder, held in folders.items():
        if len(held) != 1:
            continue
        suffix = os.path.splitext(held[0])[1]
        try:
            names = sorted(n for n in os.listdir(folder) if n.endswith(suffix))
        except OSError:
            continue
        others = [os.path.join(folder, n) for n in names if n != os.path.basename(held[0])]
        if names and names[0] == os.path.basename(held[0]) and sum(p in fitted for p in others) >= 2:
            shown = os.path.join(os.path.dirname(held[0]), f"*{suffix}")
            advice.append(
                f"--validate got one log of {os.path.dirname(held[0]) or '.'} ({held[0]}) and the folder's other "
                f"{sum(p in fitted for p in others)} are fitted: if you wrote --validate {shown}, the shell gave "
                f"--validate only its first file; quote the pattern (--validate '{shown}') or give the folder")
    return advice


def _numeric_failures(function):
    """Report NumPy/SciPy numeric failures of ``function`` as one :class:`EstimationError`."""
    import functools

    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        from .errors import RipError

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
    *,
    differentiator: Differentiator | None = None,
    cutoff_hz: float = CUTOFF_HZ,
    refine: bool = False,
    refine_window: float = REFINE_WINDOW_S,
    validation_segments=(),
    validate_window: float = VALIDATE_WINDOW_S,
    nominal: dict | None = None,
    logs=(),
    delay: int = 0,
    skip: int = 0,
    refine_options: dict | None = None,
    refine_starts=(),
    feedback: Feedback | None = None,
    estimate_feedback: bool = False,
    feedback_about: str = "upright",
    feedback_velocity_cutoff: float | None = None,
    v_max: float | None = None,
    law=None,
    validation_law=None,
) -> Identification:
    """The whole identification of ``rip identify``: least squares, refinement, validation.

    Parameters
    ----------
    segments : list of Segment
        The experiments to fit, pooled.
    differentiator, cutoff_hz : see :class:`LeastSquaresIdentifier`.
    refine : bool
        Refine by the output-error fit (:class:`~rip_cli.refine.OutputErrorRefiner`),
        started from the least squares, with windows of ``refine_window`` s.
    validation_segments : list of Segment
        Experiments not fitted, on which the final model's predictions are scored over
        windows of ``validate_window`` s.
    nominal : dict, optional
        ``{"rig", "file", "rho"}``: a rig's nominal rho to compare with.
    logs : list of dict
        Descriptions of the logs read, carried into :meth:`Identification.to_dict`.
    delay, skip : int
        The input delay and junk samples the logs were read with, so the advice on a
        wrong delay (:func:`delay_advice`) or junk at the start (:func:`junk_advice`)
        can name the option values to use instead.
    refine_options : dict, optional
        More settings of :class:`~rip_cli.refine.OutputErrorRefiner` (``fit_delay``,
        ``fit_beta_offset``, ``loss``, ``max_nfev`` …), and ``progress`` for its ``fit``.
    refine_starts : sequence of (name, rho)
        Starts tried besides the least squares (e.g. ``--start RIG.yaml``); the best fit is kept.
    feedback, estimate_feedback, feedback_about, feedback_velocity_cutoff, v_max :
        A controller acting on the motor during the logs, known or to estimate (see
        :class:`LeastSquaresIdentifier` and docs/contract.md, "closed-loop logs").
    law : rip_cli.law.LinearLaw, optional
        The controller that ran, from a controller file (docs/contract.md, "Identifying
        under the lab's controller"): the least squares regresses on the voltage the
        motor saw, with instruments from the closed loop replayed on an auxiliary model
        (:mod:`rip_cli.instruments`); the refinement replays the closed loop in each
        window; validation scores the closed-loop replay (:func:`rip_cli.replay.replay_fit`).
    validation_law : rip_cli.law.LinearLaw, optional
        The controller of the validation logs when it is another one (default ``law``): a
        model identified under one controller scored on logs of another.

    Every experiment (fitted or validated) is first split where samples were dropped
    (:func:`rip_cli.logs.split_at_dropouts`). Numeric failures anywhere are reported as
    :class:`EstimationError`, never as a NumPy or SciPy exception.
    """
    refine_window = check_window(refine_window, "--refine-window")
    validate_window = check_window(validate_window, "--validate-window")
    counts = counts_advice(segments)
    advice = junk_advice(segments, skip, delay)
    segments, notes = split_logs(segments)
    advice += notes
    if validation_segments:
        validation_segments, notes = split_logs(validation_segments, validate_window)
        advice += notes
    if law is not None and law.pole_estimated:
        # The controller file gave no rates' filter: its pole is estimated with its gains.
        law = estimate_law_pole(segments, law, lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=cutoff_hz))
        advice.append(f"the controller's rates' filter was not given: its pole is estimated, {law.pole:.5g} per sample "
                      f"(rip's matched filter at {-math.log(law.pole) / (2 * math.pi * law.dt):.4g} Hz)")
    if law is not None:
        if law.voltage == "excitation":
            # The least squares needs the voltage the motor saw: the law rebuilds it.
            segments = [_with_voltage(seg, law.commanded(seg)) for seg in segments]
    plain = None
    try:
        if law is not None:
            from .instruments import closed_loop_least_squares

            aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
            held = None
            if max_tilt(segments) < UPRIGHT_TILT:
                # Never off the top: rho3 is the auxiliary model's (a rig's), else a uniform rod's.
                held = float(aux[2]) if aux is not None else UNIFORM_ROD_RHO3
                if not refine:  # (the refinement, holding it too, says so)
                        advice.append(f"the pendulum stayed within {max_tilt(segments):.2g} rad of the top, where rho3 (a "
                                  f"sin(beta)^2 term) does not act: rho3 is held at {held:.4g} "
                                  f"({'the rig' if aux is not None else 'a uniform rod'}'s), not estimated (its "
                                  "standard error is 0); identify it from a log that swings the pendulum")
            ls, plain, notes = closed_loop_least_squares(
                lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=cutoff_hz, hold_rho3=held), segments, law, aux)
            advice += notes
        else:
            estimate_pole = estimate_feedback and feedback_velocity_cutoff is None
            if feedback_velocity_cutoff is None:
                feedback_velocity_cutoff = VELOCITY_CUTOFF_HZ
            make = lambda cutoff: LeastSquaresIdentifier(  # noqa: E731
                differentiator, cutoff_hz=cutoff_hz, feedback=feedback, estimate_feedback=estimate_feedback,
                feedback_about=feedback_about, velocity_cutoff=cutoff, v_max=v_max, feedback_delay=delay,
            )
            ls = make(feedback_velocity_cutoff).fit(segments)
            if estimate_pole:
                # The hidden controller's velocity filter is estimated with its gains.
                found = estimate_velocity_cutoff(segments, ls)
                if found is None:
                    advice.append(
                        f"the hidden controller's velocity filter could not be estimated: the arm equation asks for a "
                        f"cut-off beyond {POLE_SEARCH:g} times {feedback_velocity_cutoff:g} Hz either way, which looks "
                        "like an input delay or friction the model lacks, not a filter; it was taken at "
                        f"{feedback_velocity_cutoff:g} Hz (--feedback-velocity-cutoff HZ gives it; try --delay or "
                        "--refine-delay)")
                else:
                    ls = make(found).fit(segments)
                    ls.velocity_cutoff_estimated_ = True
    except EstimationError as exc:
        if advice or counts:
            # What is wrong with the logs explains the failure: say it in the one message.
            raise EstimationError(f"{exc}; note: " + "; ".join(counts + advice)) from None
        raise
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
        estimated_pole = getattr(ls, "velocity_cutoff_estimated_", False)
        advice += controller + ([] if estimated_pole else velocity_advice(segments, ls))
        if not controller:
            advice += delay_advice(segments, ls, delay, search)
    refiner = None
    if refine:
        from .refine import OutputErrorRefiner

        # Refine on what the least squares used, less experiments shorter than a window
        # (under a law the least squares used pieces of every log).
        used = segments if law is not None else [seg for seg in segments if seg.name in set(ls.segments_)]
        # Counted as the refinement counts them (validation.spans_window), so an experiment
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
        options = dict(refine_options or {})
        progress = options.pop("progress", None)
        options.setdefault("feedback", ls.feedback_)
        # The refinement starts from the zero the least squares corrected (true = logged + offset).
        options.setdefault("beta_offset", (ls.beta_offset_ or 0.0) if ls.beta_offset_corrected_ else 0.0)
        options.setdefault("v_max", ls.v_max)
        options.setdefault("velocity_cutoff", ls.velocity_cutoff)
        if law is not None:
            options.setdefault("law", law)
            options.setdefault("delay", float(law.delay))
            aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
            if aux is not None:
                # The replayed loop barely sees the arm's reaction to the pendulum: its inertia
                # and motor gain can grow together along a valley, hundreds of times over. The
                # rig's datasheet, within a factor of about 1.6 (PRIOR_SPREAD in log terms), is
                # the refinement's prior there; where the logs speak they outweigh it. The
                # datasheet is a start too (the IV estimate can be far off on weak excitation).
                aux = np.asarray(aux, dtype=float)
                options.setdefault("prior", (aux, np.diag((PRIOR_SPREAD * aux) ** 2)))
                if not refine_starts:
                    refine_starts = [(f"{nominal['rig']} (--compare)", aux)]
            # Along that valley the cost falls by parts in 1e8 per step for hundreds of
            # steps while the prediction no longer changes: a part in 1e6 is converged.
            options.setdefault("ftol", CLOSED_LOOP_FTOL)
        refiner = OutputErrorRefiner(window=refine_window, **options).fit(
            long_enough, ls.rho_, starts=refine_starts, progress=progress)
    result = Identification(ls, refiner, nominal=nominal, logs=logs, advice=advice, read_delay=delay)
    result.law = law
    result.plain_least_squares = plain
    validation_law = validation_law or law
    if validation_segments and validation_law is not None:
        from .replay import replay_fit

        law = validation_law

        # Under a controller the model is judged in closed loop: the held-out logs' own
        # controller replayed on it (docs/contract.md, "Closed-loop validation").
        model = result.model_options
        result.validation = replay_fit(result.rho, list(validation_segments), law, validate_window,
                                       delay=model.get("delay", 0.0) or 0.0,
                                       beta_offset=model.get("beta_offset", 0.0) or 0.0)
        if nominal is not None:
            result.nominal_validation = replay_fit(nominal["rho"], list(validation_segments), law, validate_window,
                                                   delay=float(law.delay))
    elif validation_segments:
        from .prediction import validate

        result.validation = validate(result.rho, list(validation_segments), validate_window,
                                     **result.model_options)
        if nominal is not None:
            # The rig file's model on the same windows, with what the user told (a known
            # controller and its clamp) and nothing estimated: the baseline to beat.
            result.nominal_validation = validate(nominal["rho"], list(validation_segments), validate_window,
                                                 **result.nominal_options)
    return result


def _with_voltage(seg, v):
    """``seg`` with the voltage ``v`` (n,) in place of its logged one."""
    out = seg.piece(0, len(seg), seg.name)
    out.v = np.asarray(v, dtype=float)
    return out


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
        The dropouts found (:func:`rip_cli.logs.dropout_warning`) and the pieces left out.

    Raises
    ------
    InputError
        No validation piece is as long as one window.
    """
    from .logs import dropout_warning, split_at_dropouts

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


# --------------------------------------------------------------------------------------
# From files: what ``rip identify`` and ``rip report`` read


def identify_logs(
    paths: Sequence[str],
    log_options=None,
    *,
    validate: Sequence[str] = (),
    compare=None,
    differentiator: str = DIFFERENTIATOR,
    window: int | None = None,
    filter_cutoff: float | None = None,
    refine: bool = False,
    refine_window: float = REFINE_WINDOW_S,
    validate_window: float = VALIDATE_WINDOW_S,
    refine_options: dict | None = None,
    starts: Sequence = (),
    feedback: str | None = None,
    feedback_about: str = "upright",
    estimate_feedback: bool = False,
    feedback_velocity_cutoff: float | None = None,
    v_max: float | None = None,
    controller=None,
    validate_controller=None,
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
    compare : path, optional
        A rig file whose nominal rho the result is compared with (role ``compare``).
    differentiator : str
        A name in :data:`~rip_cli.differentiate.DIFFERENTIATORS`.
    window : int, optional
        Savitzky–Golay window (``--window``).
    filter_cutoff : Hz, optional
        Cut-off of the regressors' low-pass (default :data:`CUTOFF_HZ`).
    refine, refine_window, validate_window, refine_options
        As in :func:`identify`.
    starts : list of path
        Rig files whose nominal rho the refinement also starts from (`--start`, role ``start``).
    feedback : str, optional
        A known controller on the motor: a ``rip.gains/1`` artefact (role ``feedback``)
        or ``k1,k2,k3,k4``; about ``feedback_about``.
    estimate_feedback, feedback_velocity_cutoff, v_max
        As in :func:`identify`.
    controller : path, optional
        The controller file of the controller that ran (role ``controller``): its
        angles' signs and offset are the logs' (an option that contradicts them is
        refused), its columns are read, its sample time must be the logs'.
    validate_controller : path, optional
        The controller file of the ``validate`` logs, when another controller ran them
        (role ``validation-controller``): they are read with its columns and scored by
        replaying it; its angles must be the fitted logs'.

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
    from .artefacts import Provenance, read_input_bytes
    from .logs import LogOptions, expand_log_paths, read_log

    options = (log_options or LogOptions()).validate()
    law = spec = None
    if controller is not None:
        from .controller import load_controller
        from .law import LinearLaw

        spec = load_controller(controller)
        options = controller_log_options(options, spec)
        law = LinearLaw.from_spec(spec)
        if feedback is not None or estimate_feedback:
            raise InputError("--controller says which controller ran; --feedback and --estimate-feedback describe "
                             "one too: give one of them")

    paths = expand_log_paths(paths, "log")
    validate = expand_log_paths(validate or [], "--validate")
    shell_advice = shell_glob_advice(paths, validate)
    if [*paths, *validate].count("-") > 1:
        raise InputError("standard input ('-') can be read only once; give the other logs as files")
    if differentiator not in DIFFERENTIATORS:
        make_differentiator(differentiator)  # the error naming the choices
    provenance = Provenance()
    inputs, segments = [], []
    seen: dict[str, str] = {}
    for path in paths:
        data = read_input_bytes(path, "log")
        entry = provenance.add_file(path, data)
        if entry["sha256"] in seen:
            # Pooled twice, the same samples would halve the variance the fit reports.
            raise InputError(f"log {path} holds the same data as log {seen[entry['sha256']]}; give each experiment once")
        seen[entry["sha256"]] = path
        found = read_log(data, f"log {path}", options)
        if spec is not None:
            from .controller import check_sample_time

            for seg in found:
                check_sample_time(spec, seg.dt, seg.name)
        segments += found
        inputs.append({"path": path, "sha256": entry["sha256"], "segments": len(found),
                       "samples": int(sum(len(s) for s in found))})
    validation_segments = []
    validation_law, validation_options, other = None, options, None
    if validate_controller is not None:
        from .controller import load_controller
        from .defaults import LOG_OPTIONS
        from .law import LinearLaw

        if law is None:
            raise InputError("--validate-controller names the controller of the held-out logs; give the fitted "
                             "logs' with --controller too")
        if not validate:
            raise InputError("--validate-controller is the controller of --validate logs: give them")
        other = load_controller(validate_controller)
        plain = {name: LOG_OPTIONS[name] for name in ("alpha_sign", "beta_sign", "beta_offset", "v_sign")}
        validation_options = controller_log_options(dataclasses.replace(options, columns=(), **plain), other)
        for name in plain:
            if not math.isclose(getattr(validation_options, name), getattr(options, name), abs_tol=1e-12):
                raise InputError(f"controller files {controller} and {validate_controller} read the angles "
                                 f"differently (angles.{name}): the same rig's logs map to rip's angles one way")
        validation_law = LinearLaw.from_spec(other)
        provenance.add_file(validate_controller, read_input_bytes(validate_controller, "controller file"),
                            role="validation-controller")
    for path in validate:
        data = read_input_bytes(path, "validation log")
        provenance.add_file(path, data, role="validation")
        found = read_log(data, f"validation log {path}", validation_options)
        if other is not None:
            from .controller import check_sample_time

            for seg in found:
                check_sample_time(other, seg.dt, seg.name)
        validation_segments += found
    nominal = None
    if compare is not None:
        from .rig import load_rig

        rig = load_rig(compare)
        provenance.add_file(compare, read_input_bytes(compare, "rig file"), role="compare")
        nominal = {"rig": rig.name, "file": str(compare), "rho": rig.plant.rho()}
    if controller is not None:
        provenance.add_file(controller, read_input_bytes(controller, "controller file"), role="controller")
    if filter_cutoff is None:
        # A balancing loop's motion lies above the 3 Hz that suits swinging logs: filtered
        # at 3 Hz, what tells the arm equation apart is gone (docs/contract.md, identify).
        filter_cutoff = CLOSED_LOOP_CUTOFF_HZ if law is not None and max_tilt(segments) < UPRIGHT_TILT else CUTOFF_HZ
    diff = DIFFERENTIATORS[differentiator].for_identification(filter_cutoff, window)
    refine_starts = []
    for path in starts:
        from .rig import load_rig

        start_rig = load_rig(path)
        provenance.add_file(path, read_input_bytes(path, "rig file"), role="start")
        refine_starts.append((f"{start_rig.name} ({path})", start_rig.plant.rho()))
    refine_options = dict(refine_options or {})
    if not refine and (refine_starts or refine_options.get("fit_delay") or refine_options.get("fit_beta_offset")):
        raise InputError("--start, --refine-delay and --refine-offset set up the refinement: add --refine")

    known = None
    if feedback is not None:
        from pathlib import Path

        from .feedback import parse_feedback_gains

        if feedback.lower().endswith(".npz") or Path(feedback).is_file():
            from .artefacts import load_gains

            K, _, gains_artefact = load_gains(feedback)
            provenance.add_artefact(gains_artefact)
            provenance.inputs[-1]["role"] = "feedback"
            K = K.reshape(4)
        else:
            K = parse_feedback_gains(feedback)
        known = Feedback(K, about=feedback_about)
    result = identify(
        segments, differentiator=diff, cutoff_hz=filter_cutoff, refine=refine, refine_window=refine_window,
        validation_segments=validation_segments, validate_window=validate_window, nominal=nominal, logs=inputs,
        delay=options.delay, skip=options.skip, refine_options=refine_options, refine_starts=refine_starts,
        feedback=known, estimate_feedback=estimate_feedback,
        feedback_about=feedback_about, feedback_velocity_cutoff=feedback_velocity_cutoff, v_max=v_max,
        law=law, validation_law=validation_law,
    )
    result.log_options = options
    result.advice = shell_advice + result.advice
    return result, provenance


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
    from dataclasses import replace

    from .defaults import LOG_OPTIONS

    clash = []
    for field_name, option, key in (("alpha_sign", "--alpha-sign", "angles.alpha_sign"),
                                    ("beta_sign", "--beta-sign", "angles.beta_sign"),
                                    ("beta_offset", "--beta-offset", "angles.beta_offset"),
                                    ("v_sign", "--v-sign", "angles.v_sign")):
        given, wanted = getattr(options, field_name), getattr(spec, field_name)
        if given != LOG_OPTIONS[field_name] and not math.isclose(given, wanted, abs_tol=1e-12):
            clash.append(f"{option} {given:g} but {key} is {wanted:g}")
    if clash:
        raise InputError(f"controller file {spec.source}: " + "; ".join(clash)
                         + ": the log options contradict how the controller read the angles (drop the option, "
                         "or correct the file)")
    if options.delay:
        raise InputError(f"--delay {options.delay} with --controller: the controller's delay is its file's "
                         f"'delay' ({spec.delay:g} in {spec.source}); drop --delay")
    return replace(options, alpha_sign=spec.alpha_sign, beta_sign=spec.beta_sign, beta_offset=spec.beta_offset,
                   v_sign=spec.v_sign, columns=tuple(spec.columns())).validate()


def identifier_from_meta(meta: dict) -> LeastSquaresIdentifier:
    """The least-squares identifier a ``rip.rho/1`` artefact was made with (from its meta).

    Artefacts written before the settings were recorded in full (``identifier`` holding
    ``filter_cutoff``, ``differentiator`` and ``window``) are read too.
    """
    settings = meta.get("identifier") or {}
    if isinstance(settings.get("least_squares"), dict):
        return LeastSquaresIdentifier.from_params(settings["least_squares"])
    cutoff = settings.get("filter_cutoff", CUTOFF_HZ)
    name = settings.get("differentiator") or DIFFERENTIATOR
    if name not in DIFFERENTIATORS:
        make_differentiator(name, option="the model's differentiator")
    return LeastSquaresIdentifier(DIFFERENTIATORS[name].for_identification(cutoff, settings.get("window")), cutoff)


def validation_options(meta: dict, model) -> dict:
    """What ``identify --validate`` ran a written model with besides rho, rebuilt from its artefact.

    The same as :attr:`Identification.model_options` of the identification that wrote it:
    its inner loop and clamp; after a refinement, also the refined (or given) delay beyond
    the logs' own ``--delay`` shift and the refined (or given) pendulum zero.

    Parameters
    ----------
    meta : dict
        The ``rip.rho/1`` artefact's meta (:meth:`Identification.meta`).
    model : rip_cli.plants.IdentifiedModel
        The artefact as loaded (its total ``delay`` and ``feedback``).

    Returns
    -------
    dict of keyword arguments of :func:`rip_cli.prediction.validate`.
    """
    settings = meta.get("identifier") or {}
    refine = settings.get("refine")
    if not isinstance(refine, dict):
        return {"feedback": model.feedback, "v_max": (settings.get("least_squares") or {}).get("v_max")}
    read = float((meta.get("log_options") or {}).get("delay") or 0)
    delay = float(model.delay) - read if model.delay is not None else float(refine.get("delay") or 0.0)
    offset = meta.get("beta_offset")
    refined = isinstance(offset, dict) and offset.get("source") == "refine"
    beta_offset = float(offset["value"]) if refined else float(refine.get("beta_offset") or 0.0)
    return {"delay": delay, "beta_offset": beta_offset, "feedback": model.feedback, "v_max": refine.get("v_max")}


def read_identified_logs(model_path, paths: Sequence[str]):
    """Logs read exactly as ``rip identify`` read them for the model at ``model_path``.

    Returns
    -------
    segments : list of Segment
    identifier : LeastSquaresIdentifier
        With the settings ``identify`` used (:func:`identifier_from_meta`).
    warnings : list of str
        Logs that are not among the model's inputs (by sha256).
    """
    from .artefacts import load_artefact, read_input_bytes, sha256_bytes
    from .logs import LogOptions, expand_log_paths, read_log

    meta = load_artefact(model_path, "rip.rho/1").meta
    known = {entry.get("sha256") for entry in meta.get("inputs", [])}
    stored = meta.get("log_options") or {}
    options = LogOptions(**{k: v for k, v in stored.items() if k in LogOptions.__dataclass_fields__}).validate()
    segments, warnings = [], []
    for path in expand_log_paths(paths, "log"):
        data = read_input_bytes(path, "log")
        if known and sha256_bytes(data) not in known:
            warnings.append(f"log {path} is not one {model_path} was identified from (its sha256 is not in the model's meta)")
        segments += read_log(data, f"log {path}", options)
    return segments, identifier_from_meta(meta), warnings

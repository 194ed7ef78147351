"""Least-squares identification of rho from encoder logs: the notes' (9-8)…(9-13).

The method of the notes, made to hold on quantized logs:

1. **Derivatives.** Per segment, a smoothing differentiator (Savitzky–Golay by default,
   its window chosen from the sample time and the encoder step, see
   :meth:`~rip_cli.identify.differentiate.SavitzkyGolay.for_encoder`) estimates ``beta``,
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

import math
from typing import cast

import numpy as np

from rip_cli.core.checks import check_segments
from rip_cli.core.defaults import FEEDBACK_ABOUT, FILTER_CUTOFF_HZ, FILTER_ORDER, VELOCITY_CUTOFF_HZ
from rip_cli.core.errors import EstimationError, InputError
from rip_cli.core.options import FEEDBACK_VELOCITY_CUTOFF
from rip_cli.core.params import Estimator
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.identify.differentiate import Differentiator, SavitzkyGolay, encoder_step, make_differentiator
from rip_cli.identify.leastsquares_report import least_squares_advice, least_squares_dict
from rip_cli.identify.regression import hac_covariance, r_squared, solve_regression
from rip_cli.identify.regressors import lowpass, regressor_table
from rip_cli.loop.law import REFERENCES, LinearLaw
from rip_cli.plant.model import consistency_problems

#: Newey–West lag in units of ``1 / cutoff``: the filtered residuals decorrelate within it.
HAC_LAG_PERIODS = 2.0
#: Rows a segment must keep after the differentiator's edges to be used.
MIN_ROWS = 64
#: Largest residual pendulum zero offset corrected [rad]; beyond it --beta-offset is wrong.
MAX_BETA_OFFSET = 0.3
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
#: Most Gauss-Newton passes of the pendulum-zero estimate, and the step that ends them [rad].
OFFSET_ITERATIONS = 6
OFFSET_TOL = 1e-7


def _two_stage_covariance(ZG, ZH, e1, e2, Phi, A1, A2, sizes: list[int], lags: list[int]) -> np.ndarray:
    """Covariance of ``theta = (a, b)`` of the two regressions, the second's target made
    from the first's estimate: a HAC sandwich over the segments (``sizes`` rows each,
    ``lags`` samples of correlation each), with ``d b / d (rho2, rho3)`` carried through.

    ``ZG``, ``ZH`` are the regressors (or their instruments), ``e1``, ``e2`` the residuals,
    ``A1``, ``A2`` the two solutions' maps from scores to coefficients.
    """
    p1, p2 = A1.shape[0], A2.shape[0]
    bounds = np.cumsum([0] + list(sizes))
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
    return T @ S @ T.T


def _rho_map(p1: int, p2: int, estimated: bool) -> np.ndarray:
    """``M`` (7, p1 + p2) with ``rho = M theta``, ``theta = (a, b)``; rho4 is the identifiable
    arm damping rho4 + rho6 k3 when the feedback is estimated."""
    M = np.zeros((7, p1 + p2))
    for row, col in ((0, p1), (1, 0), (2, 1), (3, p1 + 1), (4, 2), (5, p1 + 2), (6, 3)):
        M[row, col] = 1.0
    if estimated:
        M[3, p1 + 5] = 1.0
    return M


def _estimated_feedback(b, cov_theta: np.ndarray | None, p1: int, about: str) -> LinearLaw:
    """The hidden feedback the arm regression's extra coefficients ``b[3:]`` estimate, with its covariance.

    ``[k1, k2, k3 := 0, k4, v0] = b[3:] / rho6`` (``rho6 = b[2]``), the alpha_dot gain folded into rho4.
    """
    rho6 = b[2]
    c = b[3:]
    values = np.array([c[0], c[1], 0.0, c[3], c[4]]) / rho6
    if cov_theta is None:  # a trial fit (covariance=False)
        return LinearLaw.from_feedback(values[:4], about=about, v0=float(values[4]), cov=None)
    D = np.zeros((5, cov_theta.shape[0]))
    for out_row, c_index in ((0, 0), (1, 1), (3, 3), (4, 4)):
        D[out_row, p1 + 3 + c_index] = 1.0 / rho6
        D[out_row, p1 + 2] = -c[c_index] / rho6**2
    return LinearLaw.from_feedback(values[:4], about=about, v0=float(values[4]), cov=D @ cov_theta @ D.T)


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
        ``rho_`` is a physical pendulum (:func:`rip_cli.plant.model.consistency_problems`).
    problems_ : list of str
        What breaks physical consistency.
    warnings_ : list of str
        What a user should do about the data (each says what to change).
    feedback_mode_ : None, "known" or "estimated"
        The feedback of the arm equation.
    velocity_cutoff_estimated_ : bool
        The velocity cut-off was estimated from the logs (set by identify's pipeline).
    """

    velocity_cutoff_estimated_: bool = False

    def __init__(self, differentiator: Differentiator | None = None, cutoff_hz: float = FILTER_CUTOFF_HZ,
                 filter_order: int = FILTER_ORDER, feedback: LinearLaw | None = None,
                 estimate_feedback: bool = False, feedback_about: str = FEEDBACK_ABOUT,
                 velocity_cutoff: float = VELOCITY_CUTOFF_HZ, fit_beta_offset: bool = True,
                 v_max: float | None = None, feedback_delay: int = 0, hold_rho3: float | None = None,
                 rho3_prior: tuple | None = None):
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
        self.rho3_prior = None if rho3_prior is None else tuple(float(v) for v in rho3_prior)

    def _feedback_argument(self):
        """What :func:`regressor_table` is given: the known LinearLaw, a reference name, or None."""
        if self.estimate_feedback:
            return self.feedback_about
        return self.feedback

    @classmethod
    def from_params(cls, params: dict) -> "LeastSquaresIdentifier":
        """The identifier whose :func:`~rip_cli.core.params.json_params` are ``params`` (an artefact's meta)."""
        params = dict(params)
        diff = params.pop("differentiator", None)
        if isinstance(diff, dict):
            settings = {k: v for k, v in diff.items() if k != "name"}
            diff = make_differentiator(str(diff.get("name")), option="the model's differentiator", **settings)
        known = {k: v for k, v in params.items() if k in (
            "cutoff_hz", "filter_order", "estimate_feedback", "feedback_about", "velocity_cutoff", "fit_beta_offset",
            "v_max", "feedback_delay", "hold_rho3", "rho3_prior")}
        feedback = params.get("feedback")
        if isinstance(feedback, dict):
            feedback = LinearLaw.from_dict(feedback, where="the model's meta: identifier.least_squares.feedback")
        return cls(differentiator=diff, feedback=feedback if isinstance(feedback, LinearLaw) else None, **known)

    # ----------------------------------------------------------------------------------

    def _differentiator_for(self, seg) -> Differentiator:
        if self.differentiator is not None:
            return self.differentiator
        steps = []
        for known, signal in ((getattr(seg, "alpha_step", None), seg.alpha), (getattr(seg, "beta_step", None), seg.beta)):
            steps.append(known if known else encoder_step(signal))
        return SavitzkyGolay.for_encoder(seg.dt, max(steps), passband_hz=2.0 * self.cutoff_hz)

    def check(self) -> "LeastSquaresIdentifier":
        """Refuse settings the fit cannot use, naming the option (:class:`InputError`); ``self`` when fine."""
        if not (isinstance(self.cutoff_hz, (int, float)) and math.isfinite(self.cutoff_hz) and self.cutoff_hz > 0):
            raise InputError(f"the filter cut-off must be a positive frequency in Hz, got {self.cutoff_hz!r}")
        if isinstance(self.filter_order, bool) or not isinstance(self.filter_order, int) or not 1 <= self.filter_order <= 12:
            raise InputError(f"the filter order must be a whole number 1…12, got {self.filter_order!r}")
        if self.differentiator is not None and not isinstance(self.differentiator, Differentiator):
            raise InputError(f"differentiator must be a rip Differentiator, got {type(self.differentiator).__name__}")
        if self.feedback is not None and not isinstance(self.feedback, LinearLaw):
            raise InputError(f"feedback must be a rip LinearLaw, got {type(self.feedback).__name__}")
        if self.feedback is not None and self.estimate_feedback:
            raise InputError("--feedback gives a known feedback and --estimate-feedback estimates one; give one of them")
        if self.feedback_about not in REFERENCES:
            raise InputError(f"--feedback-about must be one of {', '.join(REFERENCES)}, got {self.feedback_about!r}")
        FEEDBACK_VELOCITY_CUTOFF.check(self.velocity_cutoff)
        if self.v_max is not None and not (math.isfinite(self.v_max) and self.v_max > 0):
            raise InputError(f"--v-max must be a positive voltage, got {self.v_max:g}")
        return self

    def _check_settings(self, segments) -> list:
        self.check()
        segments = check_segments(segments, "identify")
        for seg in segments:
            nyquist = 0.5 / seg.dt
            if not self.cutoff_hz < 0.8 * nyquist:
                raise InputError(
                    f"{seg.name}: the filter cut-off {self.cutoff_hz:g} Hz must lie well below the Nyquist "
                    f"frequency {nyquist:g} Hz of its sample time {seg.dt:g} s; lower --filter-cutoff"
                )
        return segments

    def fit(self, segments, instruments=None, cache: dict | None = None,
            covariance: bool = True) -> "LeastSquaresIdentifier":
        """Estimate rho from segments (``rip_cli.identify.logs.Segment``), pooled.

        ``instruments`` (segments aligned one to one with ``segments``, the same lengths)
        make both regressions instrumental-variable ones: the instruments' regressors,
        formed the same way, stand in for the data's in the normal equations (see
        :mod:`rip_cli.identify.instruments`). ``cache`` keeps the data's derivatives between fits.
        ``covariance=False`` makes a trial fit, for callers that read only the estimates and
        the fit (``rho_``, ``r2_``, ``rms_``, ``cond_``, ``consistent_``, the feedback's gains):
        no HAC covariance is computed, so ``rho_cov_``, ``std_``, ``ci95_``,
        ``beta_offset_std_`` and the feedback's ``cov`` are None, and the warnings hold only
        the data's and the offset's (the fit's own advice reads the standard errors).

        Kept as one function of about 90 lines on purpose: it is the seed's two regressions
        iterated to their fixed point (the pendulum zero, the clamp's samples) and their
        covariance, over a dozen arrays of the last pass that pieces would only hand along;
        what it records besides is in :meth:`_record_offset` and :meth:`_record_data`.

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
            a, A1, cond_G, cond_G_raw = self._pendulum_regression(G, E, g_names, None if instruments is None else ZG)
            Phi = X[:, [_F2, _F3]]
            F = Phi @ a[:2]
            H = X[:, _H]
            h_names, h_rho = list(_H_NAMES), list(_H_RHO)
            if mode == "estimated":
                H = np.concatenate([H, -X[:, _FB], -X[:, _ONE:_ONE + 1]], axis=1)
                h_names += list(_FB_NAMES)
                h_rho += list(_FB_RHO)
            b, A2, cond_H, cond_H_raw = solve_regression(H, F, h_names, h_rho, None if instruments is None else ZH)
            settled = True
            if saturating:
                new_guess = LinearLaw.from_feedback(b[3:7] / b[2], about=self.feedback_about, v0=float(b[7] / b[2]))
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
        prior = self.rho3_prior is not None and self.hold_rho3 is None
        cov_theta = None
        if covariance or prior:  # rho3's prior weighs itself against the logs' covariance
            if instruments is None:
                ZG, ZH = G, H
            cov_theta = _two_stage_covariance(ZG, ZH, e1, e2, Phi, A1, A2, [len(block) for block in blocks], lags)
        theta = np.concatenate([a, b])
        if prior:
            theta, cov_theta = with_prior(theta, cast(np.ndarray, cov_theta), 1, *cast(tuple, self.rho3_prior))

        M = _rho_map(p1, p2, mode == "estimated")
        self.rho_ = M @ theta
        self.rho_cov_ = self.std_ = self.ci95_ = None
        if covariance:
            self.rho_cov_ = M @ cov_theta @ M.T
            self.std_ = np.sqrt(np.clip(np.diag(self.rho_cov_), 0.0, None))
            self.ci95_ = np.stack([self.rho_ - Z95 * self.std_, self.rho_ + Z95 * self.std_], axis=-1)

        self._record_offset(a, shift, offset_note, cov_theta if covariance else None, p1 + p2)
        self.feedback_mode_ = mode
        self.feedback_: LinearLaw | None = (_estimated_feedback(b, cov_theta if covariance else None, p1,
                                                               self.feedback_about)
                                           if mode == "estimated" else self.feedback)
        self.r2_ = {"E": r_squared(E, e1), "F": r_squared(F, e2)}
        self.rms_ = {"E": float(np.sqrt(np.mean(e1**2))), "F": float(np.sqrt(np.mean(e2**2)))}
        self.cond_ = {"G": cond_G, "H": cond_H}
        self.cond_raw_ = {"G": cond_G_raw, "H": cond_H_raw}
        self._record_data(X, used, lags, settings)
        self.warnings_ = warnings + ([offset_note] if offset_note else []) + (self._advice() if covariance else [])
        return self

    def _record_offset(self, a, shift: float, offset_note: str | None, cov_theta, p: int) -> None:
        """The pendulum zero's fitted attributes, from (9-10)'s coefficients ``a`` of the last pass
        (shifted by ``shift`` [rad]) and the covariance ``cov_theta`` (p, p) of all ``p`` coefficients
        (None: a trial fit)."""
        self.beta_offset_: float | None = None
        self.beta_offset_std_: float | None = None
        if not self.fit_beta_offset:
            self.beta_offset_applied_ = 0.0
            self.beta_offset_corrected_ = False
            return
        # The last pass's own step (below OFFSET_TOL when it converged) completes the estimate.
        grad = np.zeros(p)
        grad[3], grad[4] = -a[4] / a[3] ** 2, 1.0 / a[3]
        self.beta_offset_ = float(shift + a[4] / a[3]) if a[3] != 0 else float(shift)
        self.beta_offset_std_ = float(np.sqrt(max(grad @ cov_theta @ grad, 0.0))) if cov_theta is not None else None
        self.beta_offset_applied_ = float(shift)
        self.beta_offset_corrected_ = offset_note is None

    def _record_data(self, X, used, lags: list[int], settings) -> None:
        """What the fit was made of: samples, segments, HAC lags, differentiators, and what
        the estimate says of itself (consistency, the pendulum's swing)."""
        self.samples_ = int(X.shape[0])
        self.segments_ = [seg.name for seg in used]
        self.hac_lags_ = lags
        self.hac_lag_s_ = HAC_LAG_PERIODS / self.cutoff_hz
        self.differentiators_ = settings
        self.problems_ = consistency_problems(self.rho_)
        self.consistent_ = not self.problems_
        self.swing_ = _swing(used)

    # ----------------------------------------------------------------------------------

    def _pendulum_regression(self, G, E, g_names: list[str], ZG=None):
        """(9-10)'s regression: its coefficients ``a``, their map ``A1``, the condition numbers.

        With ``hold_rho3`` (a pendulum that never left the top cannot show it) rho3's term
        moves to the target, and its coefficient has no variance.
        """
        p1 = G.shape[1]
        if self.hold_rho3 is None:
            return solve_regression(G, E, g_names, _G_RHO[:p1], ZG)
        rest = [j for j in range(p1) if j != 1]
        a, A1, cond_G, cond_G_raw = solve_regression(G[:, rest], E - self.hold_rho3 * G[:, 1], [g_names[j] for j in rest],
                                                     [_G_RHO[j] for j in rest], None if ZG is None else ZG[:, rest])
        a = np.insert(a, 1, self.hold_rho3)
        A1 = np.insert(np.insert(A1, 1, 0.0, axis=0), 1, 0.0, axis=1)
        return a, A1, cond_G, cond_G_raw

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
                settle = VelocityFilter.from_cutoff(self.velocity_cutoff, seg.dt).settle_samples()
                head = max(0, settle + self.feedback_delay - edge)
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
        return least_squares_advice(self)

    def to_dict(self) -> dict:
        """The ``--json`` object of ``rip identify`` (:func:`~rip_cli.identify.leastsquares_report.least_squares_dict`)."""
        return least_squares_dict(self)


def with_prior(theta: np.ndarray, cov: np.ndarray, index: int, mean: float, std: float):
    """``theta`` (p,) and its covariance (p, p) updated by a Gaussian prior on ``theta[index]``.

    The estimate is read as a Gaussian measurement of theta and combined with the prior
    ``N(mean, std^2)`` on one component (the Kalman update): where the logs determine that
    component (its variance far below ``std^2``) the prior changes nothing; where they do
    not, it is the prior's, and the rest of theta moves with it along their covariance (the
    second stage of the seed's regression is linear in the first's coefficients, so the
    update is exact for it). Continuous in the logs: no threshold decides between the two.
    """
    column = cov[:, index]
    total = float(column[index]) + std**2
    gain = column / total
    theta = theta + gain * (mean - theta[index])
    cov = cov - np.outer(gain, column)
    return theta, 0.5 * (cov + cov.T)


def _swing(segments) -> float:
    """Largest distance of the pendulum from its nearest rest (hanging or upright) [rad]."""
    worst = 0.0
    for seg in segments:
        b = np.remainder(seg.beta, math.pi)  # 0 and pi are the rests
        worst = max(worst, float(np.max(np.minimum(b, math.pi - b))))
    return worst

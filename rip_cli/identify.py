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
import math
from typing import Sequence

import numpy as np

from .defaults import DIFFERENTIATOR, FILTER_CUTOFF_HZ, FILTER_ORDER as _FILTER_ORDER, REFINE_WINDOW_S, VALIDATE_WINDOW_S
from .differentiate import DIFFERENTIATORS, Differentiator, SavitzkyGolay, encoder_step, make_differentiator
from .errors import EstimationError, InputError
from .model import RHO_NAMES, consistency_problems
from .params import Estimator, json_params
from .validation import check_segments, check_window, spans_window, window_steps

#: Default cut-off of the filter applied to every regressor and target [Hz], and the
#: order of that (Butterworth) filter; forward and backward, so twice in effect.
CUTOFF_HZ, FILTER_ORDER = FILTER_CUTOFF_HZ, _FILTER_ORDER
#: Newey–West lag in units of ``1 / cutoff``: the filtered residuals decorrelate within it.
HAC_LAG_PERIODS = 2.0
#: Rows a segment must keep after the differentiator's edges to be used.
MIN_ROWS = 64
#: Largest condition number of a column-scaled regressor matrix still trusted.
MAX_COND = 1e8
#: Relative standard error above which a parameter is reported as poorly determined
#: (rho5, the pendulum's small damping, is allowed more, as issue 3 allows it more error).
REL_STD_WARN = {"rho5": 0.10}
REL_STD_WARN_DEFAULT = 0.02
#: Below this R² an equation is reported as not explaining the data.
R2_WARN = 0.95
Z95 = 1.959963984540054

# Column layout of the per-sample table, shared by both regressions.
_E = 0
_G = slice(1, 5)  # g2, g3, g5, g7
_F2, _F3 = 5, 6  # the rho2 and rho3 parts of F
_H = slice(7, 10)  # h1, h4, h6
_G_NAMES = ("cos(beta)*alpha_ddot", "alpha_dot^2*sin(beta)*cos(beta)", "-beta_dot", "sin(beta)")
_H_NAMES = ("-alpha_ddot", "-alpha_dot", "v")
_G_RHO = ("rho2", "rho3", "rho5", "rho7")
_H_RHO = ("rho1", "rho4", "rho6")
# theta = (rho2, rho3, rho5, rho7, rho1, rho4, rho6) -> rho1..rho7
_ORDER = np.array([4, 0, 1, 5, 2, 6, 3])


def regressor_table(seg, differentiator: Differentiator) -> np.ndarray:
    """Per-sample targets and regressors of (9-8) and (9-9) for one segment, unfiltered.

    Parameters
    ----------
    seg : rip_cli.logs.Segment
    differentiator : Differentiator

    Returns
    -------
    ndarray, shape (n - 2 * edge, 10)
        Columns ``E, g2, g3, g5, g7, F_rho2, F_rho3, h1, h4, h6`` where
        ``F = rho2 * F_rho2 + rho3 * F_rho3``; the samples within the
        differentiator's edge are dropped.
    """
    dt = seg.dt
    angles = seg.angles
    q = differentiator.d(angles, dt, 0)
    qd = differentiator.d(angles, dt, 1)
    qdd = differentiator.d(angles, dt, 2)
    v = np.asarray(seg.v, dtype=float)
    # Zero-order hold: v[k] acts over [t_k, t_k + dt); centred on t_k is the mean of
    # the samples either side.
    v_mid = np.concatenate([v[:1], 0.5 * (v[1:] + v[:-1])])
    edge = max(1, differentiator.edge(dt))
    keep = slice(edge, len(seg) - edge)
    beta = q[keep, 1]
    ad, bd = qd[keep, 0], qd[keep, 1]
    add, bdd = qdd[keep, 0], qdd[keep, 1]
    s, c = np.sin(beta), np.cos(beta)
    sc = s * c
    return np.stack(
        [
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
        ],
        axis=-1,
    )


def lowpass(x: np.ndarray, dt: float, cutoff_hz: float, order: int = FILTER_ORDER) -> np.ndarray:
    """Zero-phase Butterworth low-pass along time (axis 0), the same on every column.

    Forward then backward, each pass started from rest (zero state, no padding), so the
    filter is one linear map of the samples with no sample weighted more than the
    filter's own gain. (``sosfiltfilt`` pads by reflecting about the end samples and
    starts from their steady state, which doubles the weight of the first and last
    sample: on noisy derivative estimates that made the filtered rows at the ends as
    noisy as unfiltered ones, and biased the fit.)
    """
    from scipy.signal import butter, sosfilt

    sos = butter(order, cutoff_hz / (0.5 / dt), output="sos")
    forward = sosfilt(sos, x, axis=0)
    return sosfilt(sos, forward[::-1], axis=0)[::-1]


def _solve(X: np.ndarray, y: np.ndarray, names: Sequence[str], rho_names: Sequence[str]):
    """Least squares on column-scaled ``X``: coefficients, ``(X'X)^-1``, cond, raw cond.

    Raises :class:`EstimationError` when ``X`` is (numerically) rank-deficient.
    """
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
    coef = (Vt.T @ ((U.T @ y) / S)) / scale
    inv = ((Vt.T / S**2) @ Vt) / np.outer(scale, scale)
    raw = np.linalg.svd(X, compute_uv=False)
    return coef, inv, cond, float(raw[0] / raw[-1])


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
                 filter_order: int = FILTER_ORDER):
        self.differentiator = differentiator
        self.cutoff_hz = cutoff_hz
        self.filter_order = filter_order

    @classmethod
    def from_params(cls, params: dict) -> "LeastSquaresIdentifier":
        """The identifier whose :func:`~rip_cli.params.json_params` are ``params`` (an artefact's meta)."""
        params = dict(params)
        diff = params.pop("differentiator", None)
        if isinstance(diff, dict):
            settings = {k: v for k, v in diff.items() if k != "name"}
            diff = make_differentiator(str(diff.get("name")), option="the model's differentiator", **settings)
        known = {k: v for k, v in params.items() if k in ("cutoff_hz", "filter_order")}
        return cls(differentiator=diff, **known)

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
        segments = check_segments(segments, "identify")
        for seg in segments:
            nyquist = 0.5 / seg.dt
            if not self.cutoff_hz < 0.8 * nyquist:
                raise InputError(
                    f"{seg.name}: the filter cut-off {self.cutoff_hz:g} Hz must lie well below the Nyquist "
                    f"frequency {nyquist:g} Hz of its sample time {seg.dt:g} s; lower --filter-cutoff"
                )
        return segments

    def fit(self, segments) -> "LeastSquaresIdentifier":
        """Estimate rho from segments (``rip_cli.logs.Segment``), pooled.

        Raises
        ------
        InputError
            No segment long enough for the differentiator and the filter.
        EstimationError
            The data cannot determine rho: the arm or the pendulum never moved, the
            voltage is zero, or the regressors are collinear.
        """
        segments = self._check_settings(segments)
        blocks, used, settings, warnings, _ = self._filtered_tables(segments)
        self._check_motion(used)

        X = np.concatenate(blocks)
        G, E = X[:, _G], X[:, _E]
        a, A1, cond_G, cond_G_raw = _solve(G, E, _G_NAMES, _G_RHO)
        e1 = E - G @ a
        Phi = X[:, [_F2, _F3]]
        F = Phi @ a[:2]
        H = X[:, _H]
        b, A2, cond_H, cond_H_raw = _solve(H, F, _H_NAMES, _H_RHO)
        e2 = F - H @ b

        # The filtered residuals decorrelate over a few 1 / cutoff: the same time at any rate.
        lags = [int(math.ceil(HAC_LAG_PERIODS / (self.cutoff_hz * seg.dt))) for seg in used]
        bounds = np.cumsum([0] + [len(block) for block in blocks])
        scores = [
            np.concatenate([G[i:j] * e1[i:j, None], H[i:j] * e2[i:j, None]], axis=1)
            for i, j in zip(bounds[:-1], bounds[1:])
        ]
        S = hac_covariance(scores, lags)
        J = A2 @ (H.T @ Phi)  # d b / d (rho2, rho3)
        T = np.zeros((7, 7))
        T[:4, :4] = A1
        T[4:, :4] = J @ A1[:2, :]
        T[4:, 4:] = A2
        cov_theta = T @ S @ T.T
        theta = np.concatenate([a, b])

        self.rho_ = theta[_ORDER]
        self.rho_cov_ = cov_theta[np.ix_(_ORDER, _ORDER)]
        self.std_ = np.sqrt(np.clip(np.diag(self.rho_cov_), 0.0, None))
        self.ci95_ = np.stack([self.rho_ - Z95 * self.std_, self.rho_ + Z95 * self.std_], axis=-1)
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
        self.warnings_ = warnings + self._advice()
        return self

    # ----------------------------------------------------------------------------------

    def _filtered_tables(self, segments):
        """Filtered regressor tables of the segments long enough to use.

        Returns ``(blocks, used, settings, warnings, times)``: one table per used segment
        (see :func:`regressor_table`), the segments, their differentiators' settings,
        warnings for the segments skipped, and each table's sample times [s from the
        segment's start].
        """
        warnings: list[str] = []
        blocks, used, settings, times = [], [], [], []
        for seg in segments:
            diff = self._differentiator_for(seg)
            edge = max(1, diff.edge(seg.dt))
            rows = len(seg) - 2 * edge
            if rows < MIN_ROWS:
                warnings.append(
                    f"{seg.name}: skipped, {len(seg)} samples leave {max(rows, 0)} after the differentiator's "
                    f"edges ({edge} at each end), fewer than {MIN_ROWS}; log longer experiments"
                )
                continue
            table = regressor_table(seg, diff)
            blocks.append(lowpass(table, seg.dt, self.cutoff_hz, self.filter_order))
            used.append(seg)
            settings.append(diff.to_dict())
            times.append((edge + np.arange(rows)) * seg.dt)
        if not blocks:
            names = ", ".join(seg.name for seg in segments[:3]) + (
                f" and {len(segments) - 3} more" if len(segments) > 3 else "")
            raise InputError(
                f"{names}: no experiment is long enough to identify from (each needs at least "
                f"{MIN_ROWS} samples beyond the differentiator's edges)"
            )
        return blocks, used, settings, warnings, times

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
        blocks, used, _, _, times = self._filtered_tables(segments)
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

    def __init__(self, least_squares, refiner=None, validation=None, nominal=None, logs=(), advice=()):
        self.least_squares = least_squares
        self.advice = list(advice)
        self.refiner = refiner
        self.validation = validation
        self.nominal = nominal
        self.logs = list(logs)
        #: How the logs were read (``logs.LogOptions``), when known; recorded in the meta.
        self.log_options = None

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
    def method(self) -> str:
        return "least-squares + output-error" if self.refiner is not None else "least-squares"

    @property
    def warnings(self) -> list[str]:
        # Causes (junk, a wrong delay) first: they explain the symptoms that follow.
        warnings = self.advice + list(self.least_squares.warnings_)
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
        if self.nominal is not None:
            result["compare"] = {
                "rig": self.nominal["rig"],
                "file": self.nominal["file"],
                "nominal": named(self.nominal["rho"]),
                "relative_difference": named(relative_difference(self.rho, self.nominal["rho"])),
            }
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays of the ``rip.rho/1`` artefact: ``rho`` and ``rho_cov`` (docs/contract.md), and more."""
        return {
            "rho": np.asarray(self.rho, float),
            "rho_cov": np.asarray(self.rho_cov, float),
            "std": np.asarray(self.std, float),
            "ci95": np.asarray(self.ci95, float),
            "names": np.array(RHO_NAMES),
            "rho_ls": self.least_squares.rho_,
            "rho_cov_ls": self.least_squares.rho_cov_,
        }


#: Input delays tried against the arm equation, in samples either side of the given one.
DELAY_SEARCH = 3
#: A delay is suggested when it leaves less than this share of the unexplained variance.
DELAY_GAIN = 0.5
#: Junk at an experiment's start: a step between samples this many times the largest
#: elsewhere (and above JUNK_MIN_STEP rad), within its first tenth.
JUNK_RATIO = 20.0
JUNK_MIN_STEP = 0.1


def shifted(seg, shift: int):
    """The segment with its voltage acting ``shift`` samples later (earlier if negative)."""
    from .logs import Segment

    if shift == 0:
        return seg
    if shift > 0:
        alpha, beta, v = seg.alpha[shift:], seg.beta[shift:], seg.v[:-shift]
    else:
        alpha, beta, v = seg.alpha[:shift], seg.beta[:shift], seg.v[-shift:]
    first = None if seg.first_row is None else seg.first_row + max(shift, 0)
    return Segment(seg.dt, alpha, beta, v, seg.name, alpha_step=seg.alpha_step, beta_step=seg.beta_step,
                   first_row=first)


def delay_advice(segments, ls: LeastSquaresIdentifier, delay: int = 0) -> list[str]:
    """Advice when the arm equation fits much better with the command shifted in time.

    A command the motor sees late (or a ``--delay`` too long) biases rho1, rho4 and rho6
    by percents while every R² stays near 1; the unexplained variance of (9-11) at the
    right delay is a fraction of that at a wrong one.
    """
    base = 1.0 - ls.r2_["F"]
    best_shift, best = 0, base
    for shift in range(-min(delay, DELAY_SEARCH), DELAY_SEARCH + 1):
        if shift == 0:
            continue
        try:
            trial = LeastSquaresIdentifier(ls.differentiator, ls.cutoff_hz, ls.filter_order).fit(
                [shifted(seg, shift) for seg in segments])
        except (InputError, EstimationError):
            continue
        if 1.0 - trial.r2_["F"] < best:
            best_shift, best = shift, 1.0 - trial.r2_["F"]
    if best_shift and best < DELAY_GAIN * base:
        return [
            f"the arm equation (9-11) fits {base / max(best, 1e-300):.0f} times better with the command acting "
            f"{abs(best_shift)} sample(s) {'later' if best_shift > 0 else 'earlier'} (1 - R² {base:.2g} -> "
            f"{best:.2g}): the motor sees the command {'late' if best_shift > 0 else 'sooner than assumed'}; "
            f"pass --delay {delay + best_shift}"
        ]
    return []


def junk_advice(segments, skip: int = 0) -> list[str]:
    """Advice when an experiment starts with samples that jump far more than the rest."""
    advice = []
    for seg in segments:
        steps = np.abs(np.diff(seg.angles, axis=0)).max(axis=1)
        head = steps.size // 10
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
                f"pass --skip {skip + last + 1} (or a few more)"
            )
    return advice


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
    """
    refine_window = check_window(refine_window, "--refine-window")
    validate_window = check_window(validate_window, "--validate-window")
    advice = junk_advice(segments, skip)
    ls = LeastSquaresIdentifier(differentiator, cutoff_hz=cutoff_hz).fit(segments)
    advice += delay_advice(segments, ls, delay)
    refiner = None
    if refine:
        from .refine import OutputErrorRefiner

        # Refine on what the least squares used, less experiments shorter than a window.
        used = [seg for seg in segments if seg.name in set(ls.segments_)]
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
        refiner = OutputErrorRefiner(window=refine_window).fit(long_enough, ls.rho_)
    result = Identification(ls, refiner, nominal=nominal, logs=logs, advice=advice)
    if validation_segments:
        from .refine import validate

        result.validation = validate(result.rho, list(validation_segments), validate_window)
    return result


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
    refine, refine_window, validate_window
        As in :func:`identify`.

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
    from .logs import LogOptions, read_log

    options = (log_options or LogOptions()).validate()
    filter_cutoff = CUTOFF_HZ if filter_cutoff is None else filter_cutoff
    validate = list(validate or [])
    if [*paths, *validate].count("-") > 1:
        raise InputError("standard input ('-') can be read only once; give the other logs as files")
    if differentiator not in DIFFERENTIATORS:
        make_differentiator(differentiator)  # the error naming the choices
    diff = DIFFERENTIATORS[differentiator].for_identification(filter_cutoff, window)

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
        segments += found
        inputs.append({"path": path, "sha256": entry["sha256"], "segments": len(found),
                       "samples": int(sum(len(s) for s in found))})
    validation_segments = []
    for path in validate:
        data = read_input_bytes(path, "validation log")
        provenance.add_file(path, data, role="validation")
        validation_segments += read_log(data, f"validation log {path}", options)
    nominal = None
    if compare is not None:
        from .rig import load_rig

        rig = load_rig(compare)
        provenance.add_file(compare, read_input_bytes(compare, "rig file"), role="compare")
        nominal = {"rig": rig.name, "file": str(compare), "rho": rig.plant.rho()}

    result = identify(
        segments, differentiator=diff, cutoff_hz=filter_cutoff, refine=refine, refine_window=refine_window,
        validation_segments=validation_segments, validate_window=validate_window, nominal=nominal, logs=inputs,
        delay=options.delay, skip=options.skip,
    )
    result.log_options = options
    return result, provenance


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
    from .logs import LogOptions, read_log

    meta = load_artefact(model_path, "rip.rho/1").meta
    known = {entry.get("sha256") for entry in meta.get("inputs", [])}
    stored = meta.get("log_options") or {}
    options = LogOptions(**{k: v for k, v in stored.items() if k in LogOptions.__dataclass_fields__}).validate()
    segments, warnings = [], []
    for path in paths:
        data = read_input_bytes(path, "log")
        if known and sha256_bytes(data) not in known:
            warnings.append(f"log {path} is not one {model_path} was identified from (its sha256 is not in the model's meta)")
        segments += read_log(data, f"log {path}", options)
    return segments, identifier_from_meta(meta), warnings

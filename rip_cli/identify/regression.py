"""Linear regression on column-scaled regressors, as identification's two regressions use it.

Least squares (or instrumental variables) with the columns scaled to unit RMS, so the
condition number measures collinearity independent of units, and an error that names
the regressors and parameters a rank-deficient matrix cannot tell apart; R²; and the
Newey–West (HAC) covariance of summed scores (:class:`rip_cli.identify.leastsquares.LeastSquaresIdentifier`
builds its sandwich covariance on it).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft

from rip_cli.core.errors import EstimationError

#: Largest condition number of a column-scaled regressor matrix still trusted.
MAX_COND = 1e8


def solve_regression(X: np.ndarray, y: np.ndarray, names: Sequence[str], rho_names: Sequence[str], Z: np.ndarray | None = None):
    """Least squares on column-scaled ``X``: coefficients, ``(X'X)^-1``, cond, raw cond.

    With instruments ``Z`` (the shape of ``X``) the instrumental-variable estimate
    ``(Z'X)^-1 Z'y`` instead, and ``(Z'X)^-1`` in place of ``(X'X)^-1`` (so the
    sandwich covariance built on it, with scores ``Z e``, is the IV one).

    Parameters
    ----------
    X : ndarray, shape (n, p)
    y : ndarray, shape (n,)
    names, rho_names : sequence of str, length p
        Each column's regressor and the parameter it carries, for the messages.
    Z : ndarray, shape (n, p), optional

    Returns
    -------
    coef : ndarray, shape (p,)
    inv : ndarray, shape (p, p)
    cond, cond_raw : float
        Condition numbers of ``X`` with unit-RMS columns and as given.

    Raises :class:`EstimationError` when ``X`` is (numerically) rank-deficient.
    """
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise EstimationError(
            f"the regressors for {name_list(rho_names, [True] * len(rho_names))} are not finite numbers (the filtered "
            "derivatives overflowed); check the logs' units (--counts) and the filter (--filter-cutoff)"
        )
    scale = np.sqrt(np.mean(X * X, axis=0))
    zero = ~(scale > 0)
    if zero.any():
        which = ", ".join(f"{names[i]} (for {rho_names[i]})" for i in np.flatnonzero(zero))
        raise EstimationError(f"the regressor {which} is zero in every log, so {name_list(rho_names, zero)} cannot be estimated")
    Xs = X / scale
    U, S, Vt = np.linalg.svd(Xs, full_matrices=False)
    cond = float(S[0] / S[-1]) if S[-1] > 0 else math.inf
    if not cond < MAX_COND:
        null = np.abs(Vt[-1])
        involved = null > 0.2 * null.max()
        which = ", ".join(names[i] for i in np.flatnonzero(involved))
        raise EstimationError(
            f"the regressors {which} are (nearly) proportional in every log (condition number {cond:.3g}), "
            f"so {name_list(rho_names, involved)} cannot be told apart; log an experiment that excites them "
            "independently (a richer excitation)"
        )
    raw = np.linalg.svd(X, compute_uv=False)
    if Z is not None:
        return _solve_iv(X, y, Z, scale, names, rho_names) + (cond, float(raw[0] / raw[-1]))
    coef = (Vt.T @ ((U.T @ y) / S)) / scale
    inv = ((Vt.T / S**2) @ Vt) / np.outer(scale, scale)
    return coef, inv, cond, float(raw[0] / raw[-1])


def _solve_iv(X, y, Z, scale, names, rho_names):
    """``(Z'X)^-1 Z'y`` and ``(Z'X)^-1`` on scaled columns (see :func:`solve_regression`)."""
    if not np.all(np.isfinite(Z)):
        raise EstimationError("the instruments (the closed loop replayed on the auxiliary model) are not finite "
                              "numbers: the replay diverged; give a better --start RIG.yaml")
    z_scale = np.sqrt(np.mean(Z * Z, axis=0))
    weak = ~(z_scale > 0)
    if weak.any():
        raise EstimationError(f"the instrument for {name_list(rho_names, weak)} is zero in every log")
    M = (Z / z_scale).T @ (X / scale) / X.shape[0]
    sv = np.linalg.svd(M, compute_uv=False)
    if not (sv[-1] > 0 and sv[0] / sv[-1] < MAX_COND):
        raise EstimationError(
            f"the instruments do not tell {name_list(rho_names, [True] * len(rho_names))} apart (condition number "
            f"{sv[0] / sv[-1] if sv[-1] > 0 else math.inf:.3g}): the references and feedforward excite too little")
    inv_s = np.linalg.inv(M) / X.shape[0]
    inv = inv_s / np.outer(scale, z_scale)
    return inv @ (Z.T @ y), inv


def name_list(names: Sequence[str], mask) -> str:
    """The ``names`` that ``mask`` picks, in words: ``"a"``, ``"a and b"``, ``"a, b and c"``."""
    chosen = [n for n, m in zip(names, mask) if m]
    return chosen[0] if len(chosen) == 1 else ", ".join(chosen[:-1]) + " and " + chosen[-1]


def r_squared(y: np.ndarray, residual: np.ndarray) -> float:
    """R² of a fit of ``y`` that leaves ``residual`` (0 for a constant ``y``)."""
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

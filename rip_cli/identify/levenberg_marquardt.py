"""The one Levenberg-Marquardt solver of rip, for least squares over windows.

The problems it solves have *globals* ``q`` (P,) shared by every window and, per window
``w``, its own *states* ``s_w`` (f,); window ``w``'s residuals ``r_w`` (m,) depend on ``q``
and ``s_w`` only. The normal equations are then block-arrow (a block of f × f per window,
the globals' P × P, and their coupling), and the window states are eliminated window by
window (Schur complement), so a step costs W small solves and one P × P solve whatever
the number of windows.

Two uses, one solver (:func:`levenberg_marquardt`):

* the output-error refinement (:class:`rip_cli.identify.refine.OutputErrorRefiner`): globals the
  reparametrised rho, the input delay and the pendulum offset; states each window's
  initial state;
* the fit of the window states alone, the model held fixed
  (:func:`rip_cli.identify.windows.fit_window_states`): no globals (P = 0), so the windows are
  independent problems solved together.

The cost is ``sum_w keep_w sum_k loss(r_wk)`` with SciPy's ``linear`` or ``soft_l1`` loss
(iteratively reweighted: each step solves the normal equations weighted by
``loss'(r) / r``), plus an optional Gaussian prior on the leading globals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

LOSSES = ("soft_l1", "linear")
#: Damping the solver starts from (relative to the normal equations' diagonal).
INITIAL_DAMPING = 1e-3
#: A failed step whose cost rose only in a few windows (each to more than BROKEN_WINDOW
#: times its cost, at most BROKEN_SHARE of the windows) while the rest improved damps
#: those windows' states more instead of the whole step, up to MAX_WINDOW_DAMPING times.
BROKEN_WINDOW = 2.0
BROKEN_SHARE = 0.05
MAX_WINDOW_DAMPING = 1e3


# --------------------------------------------------------------------------------------
# The cost


def window_loss(r: np.ndarray, loss: str, f_scale: float, keep=None) -> np.ndarray:
    """Each window's part of the cost, shape (W,), of residuals ``r`` (W, m).

    ``linear``: ``r^2 / 2``. ``soft_l1`` (SciPy's): ``f^2 (sqrt(1 + (r/f)^2) - 1)``,
    quadratic within ``f_scale``, linear beyond: a window that a dropped sample ruins pulls
    on the fit in proportion to its error, not to its square. ``keep`` (W,) of weights in
    [0, 1] scales each window's part (trimming).
    """
    keep = np.ones(r.shape[0]) if keep is None else keep
    if loss == "linear":
        return 0.5 * keep * np.sum(r * r, axis=1)
    return f_scale**2 * keep * np.sum(np.sqrt(1.0 + (r / f_scale) ** 2) - 1.0, axis=1)


def loss_and_weights(r: np.ndarray, loss: str, f_scale: float, keep=None) -> tuple[float, np.ndarray]:
    """The cost ``sum`` of :func:`window_loss` and the IRLS weights ``loss'(r) / r`` (the shape of ``r``)."""
    keep = np.ones(r.shape[0]) if keep is None else keep
    cost = float(np.sum(window_loss(r, loss, f_scale, keep)))
    if loss == "linear":
        return cost, np.broadcast_to(keep[:, None], r.shape).copy()
    return cost, keep[:, None] / np.sqrt(1.0 + (r / f_scale) ** 2)


def prior_cost(prior, q: np.ndarray) -> float:
    """``0.5 (q - mean)' info (q - mean)`` over the leading globals of ``prior = (mean (k,), info (k, k))``
    (0 without a prior)."""
    if prior is None:
        return 0.0
    mean, info = prior
    d = q[:len(mean)] - mean
    return 0.5 * float(d @ info @ d)


def add_prior(prior, q: np.ndarray, Aqq: np.ndarray, gq: np.ndarray):
    """The normal equations' global block (P, P) and gradient (P,) with the prior's added."""
    if prior is None:
        return Aqq, gq
    mean, info = prior
    k = len(mean)
    Aqq, gq = Aqq.copy(), gq.copy()
    Aqq[:k, :k] += info
    gq[:k] += info @ (q[:k] - mean)
    return Aqq, gq


# --------------------------------------------------------------------------------------
# The step


def normal_equations(Jq: np.ndarray, Js: np.ndarray, w: np.ndarray, r: np.ndarray):
    """Weighted normal equations in blocks.

    Parameters
    ----------
    Jq : ndarray (W, m, P)
        Each window's residuals by the globals.
    Js : ndarray (W, m, f)
        Each window's residuals by its own states.
    w, r : ndarray (W, m)
        Weights and residuals.

    Returns
    -------
    Ass (W, f, f), Asq (W, f, P), Aqq (P, P), gs (W, f), gq (P,)
        ``J' W J`` and ``J' W r`` in blocks.
    """
    wJs = Js * w[..., None]
    wJq = Jq * w[..., None]
    return (np.einsum("wki,wkj->wij", wJs, Js), np.einsum("wki,wkj->wij", wJs, Jq),
            np.einsum("wki,wkj->ij", wJq, Jq), np.einsum("wki,wk->wi", wJs, r), np.einsum("wki,wk->i", wJq, r))


def block_arrow_step(Ass, Asq, Aqq, gs, gq, lam: float, frozen=(), window_damping=None):
    """Solve the damped block-arrow system ``(A + lam diag A) step = -g``: ``(dq (P,), ds (W, f))``.

    Globals in ``frozen`` (at a bound, pushed against it) keep a zero step; window
    ``w``'s states are damped by ``lam * window_damping[w]`` (default 1).

    Raises
    ------
    numpy.linalg.LinAlgError
        A singular block.
    """
    f, P = Ass.shape[-1], Aqq.shape[0]
    if len(frozen):
        Asq, Aqq, gq = Asq.copy(), Aqq.copy(), gq.copy()
        Asq[..., frozen] = 0.0
        Aqq[frozen, :] = 0.0
        Aqq[:, frozen] = 0.0
        Aqq[frozen, frozen] = 1.0
        gq[frozen] = 0.0
    eye_f, eye_p = np.eye(f), np.eye(P)
    lam_s = lam if window_damping is None else lam * window_damping[:, None, None]
    Ass_d = Ass + (lam_s * np.einsum("wii->wi", Ass)[:, :, None] + 1e-12 * (1.0 + lam)) * eye_f
    Aqq_d = Aqq + (lam * np.diag(Aqq) + 1e-12 * (1.0 + lam)) * eye_p
    Y = np.linalg.solve(Ass_d, np.concatenate([Asq, gs[..., None]], axis=-1))
    S = Aqq_d - np.einsum("wfi,wfj->ij", Asq, Y[..., :P])
    b = -gq + np.einsum("wfi,wf->i", Asq, Y[..., P])
    dq = np.linalg.solve(S, b)
    ds = -(Y[..., P] + Y[..., :P] @ dq)
    return dq, ds


# --------------------------------------------------------------------------------------
# The solver


@dataclass
class Solution:
    """Where :func:`levenberg_marquardt` stopped.

    Attributes
    ----------
    q : ndarray (P,)
    s : ndarray (W, f)
    r : ndarray (W, m)
        Residuals there.
    cost : float
        The cost there (loss and prior).
    nfev, njev : int
        Residual and Jacobian evaluations.
    verdict : str
        Which convergence test was met, or why it stopped.
    converged : bool
    """

    q: np.ndarray
    s: np.ndarray
    r: np.ndarray
    cost: float
    nfev: int
    njev: int
    verdict: str
    converged: bool


def levenberg_marquardt(residuals: Callable, jacobian: Callable, q, s, *, loss: str = "linear",
                        f_scale: float = 1.0, keep=None, prior=None, clip: Callable | None = None,
                        frozen: Callable | None = None, ftol: float = 1e-8, xtol: float = 1e-8,
                        gtol: float = 1e-8, max_nfev: int = 100, on_evaluation: Callable | None = None) -> Solution:
    """Minimise the (robust) cost of ``residuals`` from ``(q, s)`` by Levenberg-Marquardt.

    Each iteration takes the Jacobian at the current point and tries damped steps
    (:func:`block_arrow_step`) until one lowers the cost: the damping falls by 3 after a
    success and rises by 4 after a failure. A window whose trajectory flips (a swing over
    the top or not) under a long state step makes every trial at a small damping fail the
    same way while the other windows' steps are good: when the cost rose only in a few
    windows (``BROKEN_*``), those windows' states alone are damped more, from then on,
    instead of the whole step.

    Parameters
    ----------
    residuals : callable
        ``residuals(q, s)`` -> (W, m): finite (a diverging trial must give a large finite
        residual, so that the damping rises instead of overflowing).
    jacobian : callable
        ``jacobian(q, s, r)`` -> ``(Jq (W, m, P), Js (W, m, f))`` at ``(q, s)``, whose
        residuals are ``r``.
    q : array_like (P,)
        Starting globals (P may be 0).
    s : array_like (W, f)
        Starting window states.
    loss, f_scale, keep
        The cost (:func:`window_loss`).
    prior : (mean (k,), info (k, k)), optional
        A Gaussian prior on ``q[:k]`` (:func:`prior_cost`).
    clip : callable, optional
        ``clip(q)`` -> q: the globals moved back into their bounds after a step.
    frozen : callable, optional
        ``frozen(q, gq)`` -> indices of globals held this step (at a bound the descent
        pushes against, or not estimated).
    ftol, xtol, gtol : float
        Convergence: relative cost decrease, relative step, scaled gradient.
    max_nfev : int
        Most residual evaluations.
    on_evaluation : callable, optional
        Called after every residual evaluation (a progress bar).

    Returns
    -------
    Solution
    """
    q, s = np.asarray(q, dtype=float), np.asarray(s, dtype=float)
    W = s.shape[0]

    def evaluate(q, s):
        r = residuals(q, s)
        if on_evaluation is not None:
            on_evaluation()
        return r

    r = evaluate(q, s)
    cost, w = loss_and_weights(r, loss, f_scale, keep)
    cost += prior_cost(prior, q)
    nfev, njev, lam = 1, 0, INITIAL_DAMPING
    window_damping = np.ones(W)
    cost_w = window_loss(r, loss, f_scale, keep)
    verdict, converged = None, False
    while verdict is None:
        Jq, Js = jacobian(q, s, r)
        njev += 1
        Ass, Asq, Aqq, gs, gq = normal_equations(Jq, Js, w, r)
        Aqq, gq = add_prior(prior, q, Aqq, gq)
        scale = np.sqrt(np.concatenate([np.diag(Aqq), np.einsum("wii->wi", Ass).ravel()]))
        gradient = np.concatenate([gq, gs.ravel()])
        with np.errstate(all="ignore"):
            g_scaled = np.max(np.abs(np.where(scale > 0, gradient / scale, 0.0)))
        if g_scaled <= gtol * math.sqrt(max(2.0 * cost, 1e-300)):
            verdict, converged = "converged: gradient below gtol", True
            break
        while True:
            if nfev >= max_nfev:
                verdict = f"stopped at max evaluations ({max_nfev}) before converging"
                break
            if lam > 1e12:
                verdict, converged = "converged: no step lowers the cost (finite-difference precision)", True
                break
            try:
                with np.errstate(all="ignore"):
                    held = [] if frozen is None else frozen(q, gq)
                    dq, ds = block_arrow_step(Ass, Asq, Aqq, gs, gq, lam, held, window_damping)
            except np.linalg.LinAlgError:
                dq = ds = None
            if dq is None or not (np.all(np.isfinite(dq)) and np.all(np.isfinite(ds))):
                lam *= 10.0
                continue
            q_new, s_new = q + dq, s + ds
            if clip is not None:
                q_new = clip(q_new)
            r_new = evaluate(q_new, s_new)
            nfev += 1
            cost_new, w_new = loss_and_weights(r_new, loss, f_scale, keep)
            cost_new += prior_cost(prior, q_new)
            cost_w_new = window_loss(r_new, loss, f_scale, keep)
            if cost_new < cost:
                drop = cost - cost_new
                small_step = (np.all(np.abs(q_new - q) <= xtol * (1.0 + np.abs(q)))
                              and np.all(np.abs(ds) <= xtol * (1.0 + np.abs(s))))
                q, s, r, w, cost_w = q_new, s_new, r_new, w_new, cost_w_new
                previous, cost = cost, cost_new
                lam = max(lam / 3.0, 1e-9)
                if drop <= ftol * previous:
                    verdict, converged = "converged: cost decrease below ftol", True
                elif small_step:
                    verdict, converged = "converged: step below xtol", True
                break
            broke = cost_w_new > BROKEN_WINDOW * cost_w + 1e-12 * cost / W
            # (Held back to the limit and still broken: the global step flips it; damp all.)
            if (broke.any() and broke.sum() <= max(1, BROKEN_SHARE * W)
                    and np.all(window_damping[broke] < MAX_WINDOW_DAMPING)
                    and np.sum(cost_w_new[~broke]) < np.sum(cost_w[~broke])):
                window_damping[broke] *= 10.0  # the same lam, those windows held back
                continue
            lam *= 4.0
    return Solution(q=q, s=s, r=r, cost=cost, nfev=nfev, njev=njev, verdict=verdict, converged=converged)

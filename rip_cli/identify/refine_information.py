"""The refinement's information about its globals: a prior's, mapped to theta, and the fit's.

:func:`prior_in_theta` turns an estimate ``(rho, rho_cov)`` the refinement is regularised
towards into the information it adds to the normal equations; :func:`globals_covariance`
inverts the normal equations' Schur complement (window states eliminated) into the
covariance of the globals, ``s^2 (J^T W J)^-1``; :func:`record_covariance` forms those
normal equations at the kept fit and records the covariance and the estimates it gives
(rho's intervals, the delay, the offset, the hidden controller) on the refiner.
"""

from __future__ import annotations

import math

import numpy as np

from rip_cli.core.errors import EstimationError
from rip_cli.identify.hidden import NAMES as HIDDEN_NAMES
from rip_cli.identify.levenberg_marquardt import add_prior, loss_and_weights, normal_equations
from rip_cli.identify.refine_jacobian import jacobian_blocks
from rip_cli.identify.windows import Windows
from rip_cli.plant.model import RHO_NAMES, consistency_problems
from rip_cli.plant.physical import rho_to_theta, theta_jacobian


def globals_covariance(Ass, Asq, Aqq, weighted, fixed, names, kept: int, free: int):
    """Covariance (P, P) of the globals and the condition number of their scaled information.

    Parameters
    ----------
    Ass, Asq, Aqq : ndarray
        The normal equations' window blocks (W, f, f), (W, f, P) and globals block (P, P)
        (:func:`rip_cli.identify.levenberg_marquardt.normal_equations`, the prior added).
    weighted : ndarray (W, 2 L)
        ``w r^2``: the weighted squared residuals [rad^2].
    fixed : list of int
        Globals held or at a bound: no variance, and no part in the inversion.
    names : list of str
        The globals' names, for the error naming what the logs do not move.
    kept, free : int
        Windows fitted (not trimmed) and free states per window.

    Raises
    ------
    EstimationError
        The information is rank deficient.
    """
    P = Aqq.shape[0]
    est = np.array([i for i in range(P) if i not in fixed])
    Aqq, Asq = Aqq[np.ix_(est, est)], Asq[..., est]
    d = np.sqrt(np.diag(Aqq))
    if not np.all(d > 0):
        bad = [names[est[i]] for i in range(est.size) if not d[i] > 0]
        raise EstimationError(
            "the refinement's Jacobian is rank deficient: the logs do not move " + ", ".join(bad)
            + "; excite the rig more (swing the pendulum, drive the arm)"
        )
    try:
        with np.errstate(all="ignore"):
            eye = np.eye(Ass.shape[-1])
            Y = np.linalg.solve(Ass + 1e-12 * np.einsum("wii->wi", Ass)[:, :, None] * eye, Asq)
            S = Aqq - np.einsum("wfi,wfj->ij", Asq, Y)
            scaled = S / np.outer(d, d)
            if not np.all(np.isfinite(scaled)):
                raise np.linalg.LinAlgError("non-finite")
            eig = np.linalg.eigvalsh(0.5 * (scaled + scaled.T))
            cond = float(eig[-1] / eig[0]) if eig[0] > 0 else math.inf
            inverse = np.linalg.inv(scaled) if math.isfinite(cond) and cond <= 1e14 else None
    except np.linalg.LinAlgError:
        cond, inverse = math.inf, None
    if inverse is None:
        raise EstimationError(
            f"the refinement's Jacobian is rank deficient (condition number {cond:.3g}): the logs do "
            "not determine rho; excite the rig more (swing the pendulum, drive the arm)"
        )
    m, n = kept * weighted.shape[1], est.size + free * kept
    s2 = float(np.sum(weighted)) / max(m - n, 1)
    cov_q = np.zeros((P, P))
    cov_q[np.ix_(est, est)] = inverse / np.outer(d, d) * s2
    # The inverse of an ill-conditioned matrix is symmetric only to its conditioning
    # (1e-6 relative at scale), more than a covariance reader tolerates: symmetrise.
    cov_q = 0.5 * (cov_q + cov_q.T)
    return cov_q, cond


def prior_in_theta(prior, held, residual_variance: float):
    """The prior ``(rho, rho_cov)`` as ``(theta mean (7,), information (7, 7))``, scaled to the
    cost's units (the residual variance), over the globals not ``held``; None without one."""
    if prior is None:
        return None
    rho, cov = (np.asarray(v, dtype=float) for v in prior)
    if consistency_problems(rho) or not np.all(np.isfinite(cov)):
        return None
    theta = rho_to_theta(rho)
    J = np.linalg.inv(theta_jacobian(theta))  # d theta / d rho
    cov_theta = J @ cov @ J.T
    free = [i for i in range(7) if i not in held]
    info = np.zeros((7, 7))
    sub = cov_theta[np.ix_(free, free)]
    # Inverted scaled to unit diagonal: a prior that is tight on one parameter and says
    # nothing of the others (variances 1e-2 and 1e6) keeps both.
    d = np.sqrt(np.clip(np.diag(sub), 1e-300, None))
    info[np.ix_(free, free)] = np.linalg.pinv(0.5 * (sub + sub.T) / np.outer(d, d), rcond=1e-10) / np.outer(d, d)
    return theta, residual_variance * info


def record_covariance(refiner, q, s, r, win: Windows, f_scale: float, keep=None) -> None:
    """Record on ``refiner`` (a fitted :class:`~rip_cli.identify.refine.OutputErrorRefiner`) the
    covariance of its globals, ``s^2`` times the inverse Schur complement of ``J^T W J``, and
    the estimates it gives: ``rho_cov_``, ``std_``, ``ci95_``, ``condition_``, the delay's, the
    offset's and the hidden controller's (its attributes).

    Parameters
    ----------
    q : ndarray (P,)
        The kept fit's globals.
    s : ndarray (W, f)
        Its window states.
    r : ndarray (W, 2 L)
        Its angle errors [rad].
    win : Windows
        The windows fitted.
    f_scale : float
        The loss's knee [rad].
    keep : ndarray (W,), optional
        The windows' weights (1 kept, a token weight trimmed); None for all kept.
    """
    Jq, Js = jacobian_blocks(refiner, q, s, win, r)
    _, w = loss_and_weights(r, refiner.loss, f_scale, keep)
    Ass, Asq, Aqq, _, _ = normal_equations(Jq, Js, w, r)
    Aqq, _ = add_prior(refiner._prior, q, Aqq, np.zeros(Aqq.shape[0]))
    names = (list(RHO_NAMES) + (["delay"] if refiner.fit_delay else [])
             + (["the hidden controller's " + n for n in HIDDEN_NAMES] if refiner.fit_feedback else [])
             + (["beta offset"] if refiner.fit_beta_offset else []))
    fixed = refiner._held() + refiner._floored(q)
    if refiner.fit_feedback:
        # A controller without rate gains leaves its filter's pole nothing to act on: no
        # information, so no estimate (held where it started, said in the warnings).
        pole = refiner._hidden.first + 5
        held = not Aqq[pole, pole] > 1e-12 * float(np.max(np.diag(Aqq)))
        if held:
            fixed.append(pole)
        refiner.hidden_problem_ = refiner._hidden.problem(q, refiner.converged_, held)
    cov_q, cond = globals_covariance(Ass, Asq, Aqq, w * r * r, fixed, names,
                                     win.count if keep is None else int(np.sum(keep == 1)), s.shape[1])
    G = theta_jacobian(q[:7])
    refiner.rho_cov_ = G @ cov_q[:7, :7] @ G.T
    refiner.rho_cov_ = 0.5 * (refiner.rho_cov_ + refiner.rho_cov_.T)
    refiner.std_ = np.sqrt(np.clip(np.diag(refiner.rho_cov_), 0.0, None))
    refiner.ci95_ = np.stack([refiner.rho_ - 1.96 * refiner.std_, refiner.rho_ + 1.96 * refiner.std_], axis=1)
    refiner.condition_ = cond
    # None where the refinement neither estimated nor was given the quantity.
    refiner.delay_ = float(q[7]) if refiner.fit_delay else (float(refiner.delay) if refiner.delay else None)
    refiner.delay_std_ = math.sqrt(max(cov_q[7, 7], 0.0)) if refiner.fit_delay else None
    refiner.beta_offset_ = refiner._offset_of(q) if refiner.fit_beta_offset else None
    refiner.beta_offset_std_ = math.sqrt(max(cov_q[-1, -1], 0.0)) if refiner.fit_beta_offset else None
    refiner.feedback_ = refiner.velocity_cutoff_ = refiner.velocity_cutoff_std_ = None
    refiner.pole_ = refiner.pole_std_ = refiner.hidden_ = None
    if refiner.fit_feedback:
        found = refiner._hidden.result(q, cov_q, 7 if refiner.fit_delay else None)
        refiner.feedback_, refiner.hidden_ = found["feedback"], found["dict"]
        refiner.velocity_cutoff_, refiner.velocity_cutoff_std_ = found["cutoff_hz"], found["cutoff_std_hz"]
        refiner.pole_, refiner.pole_std_ = found["pole"], found["pole_std"]

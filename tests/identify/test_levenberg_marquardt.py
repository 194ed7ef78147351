"""The one Levenberg-Marquardt solver (rip_cli/identify/levenberg_marquardt.py): its block-arrow step,
its cost, and known answers of whole solves, with window states and globals and with states alone."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.identify.levenberg_marquardt import (
    LOSSES,
    block_arrow_step,
    levenberg_marquardt,
    loss_and_weights,
    normal_equations,
    window_loss,
)


def test_schur_step_solves_the_damped_normal_equations_and_window_damping_holds_a_window_back():
    """The block-arrow solve equals a dense solve of ``(A + lam D) p = -g`` with each
    window's diagonal damped by its own factor; a window damped without bound keeps its
    states (a zero step) while the rest solve as if its states were fixed."""
    rng = np.random.default_rng(3)
    W, f, P, m = 5, 2, 3, 12
    Jq, Js, r = rng.normal(size=(W, m, P)), rng.normal(size=(W, m, f)), rng.normal(size=(W, m))
    w = np.ones((W, m))
    Ass, Asq, Aqq, gs, gq = normal_equations(Jq, Js, w, r)
    lam, damping = 0.3, np.array([1.0, 1.0, 7.0, 1.0, 1.0])
    dq, ds = block_arrow_step(Ass, Asq, Aqq, gs, gq, lam, (), damping)
    J = np.zeros((W * m, P + W * f))
    for i in range(W):
        J[i * m:(i + 1) * m, :P] = Jq[i]
        J[i * m:(i + 1) * m, P + i * f:P + (i + 1) * f] = Js[i]
    A, g = J.T @ J, J.T @ r.ravel()
    D = np.diag(A).copy()
    D[P:] *= np.repeat(damping, f)
    dense = np.linalg.solve(A + lam * np.diag(D) + 1e-12 * (1 + lam) * np.eye(A.shape[0]), -g)
    np.testing.assert_allclose(np.concatenate([dq, ds.ravel()]), dense, rtol=1e-9, atol=1e-12)
    damping[2] = 1e15
    dq, ds = block_arrow_step(Ass, Asq, Aqq, gs, gq, lam, (), damping)
    assert np.max(np.abs(ds[2])) < 1e-12
    keep = np.r_[0:P + 2 * f, P + 3 * f:P + W * f]  # window 2's states fixed
    A2, g2 = A[np.ix_(keep, keep)], g[keep]
    fixed = np.linalg.solve(A2 + lam * np.diag(D[keep]) + 1e-12 * (1 + lam) * np.eye(keep.size), -g2)
    np.testing.assert_allclose(dq, fixed[:P], rtol=1e-6)


def test_window_loss_is_each_windows_part_of_the_cost():
    r = np.random.default_rng(4).normal(size=(6, 10))
    keep = np.array([1, 1, 0.5, 1, 1e-8, 1])
    for loss in LOSSES:
        total, _ = loss_and_weights(r, loss, 0.7, keep)
        parts = window_loss(r, loss, 0.7, keep)
        assert parts.shape == (6,) and np.sum(parts) == pytest.approx(total, rel=1e-12)
    np.testing.assert_allclose(window_loss(r, "linear", 1.0), 0.5 * np.sum(r * r, axis=1))


def linear_problem(W=6, f=2, P=3, m=15, seed=5):
    """Residuals ``A_w q + B_w s_w - y_w`` with a known exact solution."""
    rng = np.random.default_rng(seed)
    A, B = rng.normal(size=(W, m, P)), rng.normal(size=(W, m, f))
    q_true, s_true = rng.normal(size=P), rng.normal(size=(W, f))
    y = np.einsum("wmp,p->wm", A, q_true) + np.einsum("wmf,wf->wm", B, s_true)

    def residuals(q, s):
        return np.einsum("wmp,p->wm", A, q) + np.einsum("wmf,wf->wm", B, s) - y

    def jacobian(q, s, r):
        return A, B

    return residuals, jacobian, q_true, s_true


def test_a_linear_problem_is_solved_exactly_with_globals_and_states():
    residuals, jacobian, q_true, s_true = linear_problem()
    out = levenberg_marquardt(residuals, jacobian, np.zeros(3), np.zeros((6, 2)), ftol=1e-14, xtol=1e-14,
                              gtol=1e-14, max_nfev=50)
    np.testing.assert_allclose(out.q, q_true, atol=1e-9)
    np.testing.assert_allclose(out.s, s_true, atol=1e-9)
    assert out.converged and out.cost < 1e-20
    assert out.nfev <= 50 and out.njev >= 1


def test_without_globals_every_window_is_fitted_on_its_own():
    """P = 0 (the window-state fit): each window's nonlinear problem reaches its own answer."""
    rng = np.random.default_rng(7)
    W, m = 5, 30
    t = np.linspace(0.0, 1.0, m)
    true = np.column_stack([rng.uniform(0.5, 2.0, W), rng.uniform(-1.0, 1.0, W)])  # rate, offset
    y = np.exp(-true[:, :1] * t) + true[:, 1:]

    def residuals(q, s):
        return np.exp(-s[:, :1] * t) + s[:, 1:] - y

    def jacobian(q, s, r):
        e = np.exp(-s[:, :1] * t)
        return np.zeros((W, m, 0)), np.stack([-t * e, np.ones_like(e)], axis=-1)

    out = levenberg_marquardt(residuals, jacobian, np.zeros(0), np.ones((W, 2)), max_nfev=40)
    assert out.converged, out.verdict
    np.testing.assert_allclose(out.s, true, atol=1e-6)


def test_the_budget_and_the_prior_are_honoured():
    residuals, jacobian, q_true, _ = linear_problem()
    out = levenberg_marquardt(residuals, jacobian, np.zeros(3), np.zeros((6, 2)), max_nfev=2)
    assert out.nfev == 2 and not out.converged
    assert out.verdict == "stopped at max evaluations (2) before converging"
    # A prior far stronger than the data holds its globals at the prior's mean.
    mean = q_true + 1.0
    held = levenberg_marquardt(residuals, jacobian, np.zeros(3), np.zeros((6, 2)), prior=(mean, 1e12 * np.eye(3)),
                               max_nfev=50)
    np.testing.assert_allclose(held.q, mean, atol=1e-6)


def test_frozen_globals_keep_their_value_and_clip_bounds_them():
    residuals, jacobian, q_true, _ = linear_problem()
    out = levenberg_marquardt(residuals, jacobian, np.zeros(3), np.zeros((6, 2)), max_nfev=50,
                              frozen=lambda q, g: [1], clip=lambda q: np.minimum(q, 0.1))
    assert out.q[1] == 0.0
    assert np.all(out.q <= 0.1)

"""The refinement's Jacobian blocks: forward differences, all perturbed copies in one batch.

:func:`jacobian_blocks` differentiates the angle errors of a
:class:`rip_cli.identify.refine.OutputErrorRefiner` at its globals ``q`` and window states
``s``: every simulated global and every free window state perturbed at once, all the
perturbed windows stepped together by :func:`rip_cli.identify.windows.simulate_windows`.
Both of the refiner's solvers use it (:mod:`rip_cli.identify.refine_scipy` flattens it),
and so does the covariance of the fit (:mod:`rip_cli.identify.refine_information`).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rip_cli.identify.windows import REFINE_MAX_DELAY, Windows, simulate_windows
from rip_cli.plant.physical import theta_to_rho

#: The forward-difference step of the delay [samples].
DELAY_STEP = 1e-4


def jacobian_blocks(refiner, q, s, win: Windows, base: np.ndarray):
    """Jacobian blocks by forward differences, all perturbed copies in one batch.

    Copies ``0 … n_sim - 1`` perturb one simulated global each (all windows at
    once); copy ``n_sim + j`` perturbs free state ``j`` of *every* window at once,
    which is exact because a window's initial state affects only that window's
    residuals. The offset's column is exact (1 on every beta residual).

    Parameters
    ----------
    refiner : rip_cli.identify.refine.OutputErrorRefiner
        Whose globals, free states and simulation these are.
    q : ndarray (P,)
        The globals.
    s : ndarray (W, f)
        The windows' free states.
    win : Windows
        The windows.
    base : ndarray (W, 2 L)
        The angle errors at ``(q, s)`` [rad].

    Returns
    -------
    Jq, Js : ndarray (W, 2 L, P), (W, 2 L, f)
        Their derivatives by the globals and by each window's own states (non-finite
        entries 0).
    """
    free = refiner._free()
    W, L, f = win.count, win.length, len(free)
    n_sim = refiner._n_sim
    copies = n_sim + f
    h = np.full(n_sim, 1e-7)
    if refiner.fit_delay:
        h[7] = -DELAY_STEP if q[7] + DELAY_STEP > REFINE_MAX_DELAY else DELAY_STEP
    qs = np.repeat(q[None, :], copies, axis=0)
    qs[np.arange(n_sim), np.arange(n_sim)] += h
    rho = np.repeat(theta_to_rho(qs[:, :7]), W, axis=0)
    delay = np.repeat(qs[:, 7], W) if refiner.fit_delay else refiner._delay_of(q)
    h_state = 1e-6 * np.maximum(1.0, np.abs(s))
    x0 = np.tile(refiner._states(q, s, win), (copies, 1))
    for j, i in enumerate(free):
        x0[(n_sim + j) * W:(n_sim + 1 + j) * W, i] += h_state[:, j]
    if refiner.fit_feedback:
        batch, delay, idx = _hidden_batch(refiner, qs, win)
        sim = simulate_windows(rho, x0, batch, delay=delay, idx=idx).reshape(copies, W, 2 * L)
    else:
        sim = simulate_windows(rho, x0, win, delay=delay).reshape(copies, W, 2 * L)
    sim[..., 1::2] -= refiner._offset_of(q)
    with np.errstate(all="ignore"):
        d = (sim - win.y.reshape(1, W, 2 * L)) - base[None]
        Jq = np.moveaxis(d[:n_sim] / h[:, None, None], 0, -1)
        Js = np.moveaxis(d[n_sim:] / h_state.T[:, :, None], 0, -1)
    if refiner.fit_beta_offset:
        column = np.broadcast_to(np.tile([0.0, -1.0], L), (W, 2 * L))[..., None]
        Jq = np.concatenate([Jq, column], axis=-1)
    return np.where(np.isfinite(Jq), Jq, 0.0), np.where(np.isfinite(Js), Js, 0.0)


def _hidden_batch(refiner, qs, win: Windows):
    """``(windows, delay, idx)`` of :func:`simulate_windows` for the copies ``qs`` (C, P), each with
    the input its own hidden controller rebuilds (copies that share it share the arrays)."""
    inputs = [refiner._hidden.inputs(q, win.logged) for q in qs]
    batch = replace(win, v=np.concatenate([v for v, _ in inputs], axis=1),
                    history=np.concatenate([h for _, h in inputs], axis=1))
    delay = np.repeat(qs[:, 7], win.count) if refiner.fit_delay else refiner._delay_of(qs[0])
    return batch, delay, np.arange(qs.shape[0] * win.count)

"""The refinement's reference: SciPy's ``least_squares`` on the same residuals and Jacobian.

:class:`rip_cli.identify.refine.OutputErrorRefiner` with ``solver="scipy"`` (no prior, no
trimming; not a command-line option) runs here; the benchmarks and tests check rip's own
Levenberg–Marquardt solver against it. Each function takes the refiner whose
residuals and Jacobian blocks it flattens: the flat parameter vector is ``p = [q, s.ravel()]``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix

from rip_cli.identify.levenberg_marquardt import loss_and_weights
from rip_cli.identify.refine_jacobian import jacobian_blocks
from rip_cli.identify.windows import REFINE_MAX_DELAY, Windows


def n_global(refiner) -> int:
    """The refiner's globals: the simulated ones and the offset (when fitted)."""
    return refiner._n_sim + bool(refiner.fit_beta_offset)


def split(refiner, p: np.ndarray, win: Windows):
    """The flat parameter vector ``p = [q, s.ravel()]`` as the globals ``q`` (P,) and the window states ``s`` (W, f)."""
    P = n_global(refiner)
    return p[:P], p[P:].reshape(win.count, len(refiner._free()))


def flat_residuals(refiner, p: np.ndarray, win: Windows) -> np.ndarray:
    """Flat residuals of the flat parameter vector ``p = [q, s.ravel()]`` (SciPy's view)."""
    q, s = split(refiner, p, win)
    return refiner._window_residuals(q, s, win).ravel()


def sparse_jacobian(refiner, p: np.ndarray, win: Windows, base: np.ndarray):
    """The batch Jacobian as SciPy's sparse matrix (rows: windows' residuals in order)."""
    q, s = split(refiner, p, win)
    Jq, Js = jacobian_blocks(refiner, q, s, win, base.reshape(win.count, -1))
    pattern = sparsity(refiner, win)
    # The pattern lists, row by row, the globals then the window's f states.
    data = np.concatenate([Jq, Js], axis=-1).ravel()
    return csr_matrix((data, pattern.indices, pattern.indptr), shape=pattern.shape)


def sparsity(refiner, win: Windows):
    """Non-zero pattern of the Jacobian: globals everywhere, a window's state on its own rows."""
    f, P = len(refiner._free()), n_global(refiner)
    rows = win.count * win.length * 2
    window_of_row = np.arange(rows) // (win.length * 2)
    cols = np.concatenate(
        [np.broadcast_to(np.arange(P), (rows, P)), (P + f * window_of_row)[:, None] + np.arange(f)], axis=1
    ).ravel()
    indptr = np.arange(0, rows * (P + f) + 1, P + f)
    return csr_matrix((np.ones(cols.size), cols, indptr), shape=(rows, P + f * win.count))


def solve(refiner, q, s, win: Windows, f_scale: float, budget: int) -> dict:
    """``scipy.optimize.least_squares`` (trf) from ``(q, s)``: the outcome as the refiner's own solver gives it."""
    p0 = np.concatenate([q, s.ravel()])
    cache: dict = {}

    def fun(p):
        r = flat_residuals(refiner, p, win)
        cache["p"], cache["r"] = p.copy(), r
        return r

    def jac(p):
        base = cache["r"] if "p" in cache and np.array_equal(cache["p"], p) else fun(p)
        return sparse_jacobian(refiner, p, win, base)

    if refiner.jacobian == "batch":
        options: dict = dict(jac=jac)
    elif refiner.jacobian == "2-point-sparse":
        options = dict(jac="2-point", jac_sparsity=sparsity(refiner, win))
    else:
        options = dict(jac="2-point")
    lower = np.full(p0.size, -np.inf)
    upper = np.full(p0.size, np.inf)
    if refiner.fit_delay:
        lower[7], upper[7] = 0.0, REFINE_MAX_DELAY
        p0[7] = min(max(p0[7], 0.0), REFINE_MAX_DELAY)
    result = least_squares(
        fun, p0, method="trf", x_scale="jac", max_nfev=budget, ftol=refiner.ftol, xtol=refiner.xtol,
        gtol=refiner.gtol, bounds=(lower, upper), loss=refiner.loss, f_scale=f_scale, **options,
    )
    q, s = split(refiner, result.x, win)
    r = refiner._window_residuals(q, s, win)
    verdicts = {-1: "stopped: improper input", 0: f"stopped at max evaluations ({budget}) before converging",
                1: "converged: gradient below gtol", 2: "converged: cost decrease below ftol",
                3: "converged: step below xtol", 4: "converged: cost decrease below ftol and step below xtol"}
    return dict(q=q, s=s, r=r, cost=loss_and_weights(r, refiner.loss, f_scale)[0], nfev=int(result.nfev),
                njev=int(result.njev or 0), verdict=verdicts.get(result.status, result.message),
                converged=result.status > 0)

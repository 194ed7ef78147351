"""Output-error refinement of rho by multiple shooting, and validation by windowed prediction.

The least squares of the notes, (9-8)…(9-13), regresses on estimated second derivatives of
quantized angles, which biases it. The output-error fit here compares *simulated* angles
with the measured ones instead, so no derivative of the data enters the cost:

* each segment is cut into consecutive windows of ``window`` seconds;
* each window is simulated with (9-6)/(9-7) from its own initial state: its two
  initial velocities are free parameters, and so (by default) are its initial angles,
  started at the measured ones — a quantized start is up to half a count off, which
  biased rho by up to 0.6 % when held fixed (multiple shooting: short windows keep
  the cost smooth even when the pendulum swings chaotically, and need no continuity
  constraints because each window carries its own initial state);
* all windows — and, for the finite-difference Jacobian, every perturbed copy of them —
  are stepped together as one batch by :func:`rip_cli.simulate.integrate_batch`;
* ``scipy.optimize.least_squares`` minimises the angle errors (the measurement is the
  quantized angle; no weighting) over ``theta`` (the physical reparametrisation
  below) and the window states, with a sparse Jacobian: a window's initial state
  touches only its own residuals.

Physical reparametrisation (docs/contract.md: positive, ``rho1 > rho2^2``)::

    rho2 = exp(theta2), rho1 = rho2^2 + exp(theta1), rho_k = exp(theta_k) (k = 3…7)

so every iterate is a pendulum. Intervals come from the Jacobian at the optimum,
``s^2 (J^T J)^-1`` for ``theta`` (window states marginalised), mapped to rho by the
delta method through ``d rho / d theta``. They treat the quantization errors as
independent; on simulated logs the actual errors were within about 3 standard errors.

:func:`validate` scores a model on data not used for fitting: it simulates every window of
a log from its measured state and reports the NRMSE of each angle.

Normalised error used throughout (NRMSE): RMSE of an angle divided by the RMS of that
angle's motion *within* the windows, ``y(t) - y(t_window_start)``, pooled over all
windows. 0 is a perfect fit; 1 is no better than predicting that nothing moves. Pooling
the normaliser keeps a quiet window from dividing by zero and makes an arm that drifts
over several turns no easier to "fit" than one that stays put.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .defaults import REFINE_WINDOW_S
from .errors import EstimationError, InputError
from .model import RHO_NAMES, consistency_problems
from .simulate import default_substeps, integrate_batch
from .validation import check_segments, check_window, finite_or_none as _number, spans_window, window_steps

#: Fewest samples a window may hold: below this the two free velocities of a window
#: are fitted to almost nothing.
MIN_WINDOW_SAMPLES = 10
ANGLES = ("alpha", "beta")
#: ``rho1 / rho2^2 = (J_M + J0 + m1 L0^2)(J1 + m1 l1^2) / (m1 L0 l1)^2`` is at least
#: 4/3 for a uniform rod on a massless arm (J1 = m1 l1^2 / 3), and more for any real
#: rig (3.1 QUBE, 2.6 SRV02): where an unphysical rho0 must be moved, rho1 goes
#: there, not just above rho2^2, where the inertia matrix is nearly singular and the
#: simulation stiff.
RHO1_FLOOR = 4.0 / 3.0
#: Largest angle error [rad] a residual may report (see ``_residuals``).
MAX_RESIDUAL = 1e3
#: Ways to get the refinement's Jacobian (see :class:`OutputErrorRefiner`).
JACOBIANS = ("batch", "2-point-sparse", "2-point")


# --------------------------------------------------------------------------------------
# The physical reparametrisation


def rho_to_theta(rho) -> np.ndarray:
    """Unconstrained coordinates of a physical ``rho``.

    Parameters
    ----------
    rho : array_like, shape (..., 7)
        Must satisfy ``rho1 > rho2^2`` and ``rho2…rho7 > 0``.

    Returns
    -------
    ndarray, shape (..., 7)
        ``[log(rho1 - rho2^2), log rho2, …, log rho7]``.
    """
    rho = np.asarray(rho, dtype=float)
    theta = np.empty_like(rho)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta[..., 0] = np.log(rho[..., 0] - rho[..., 1] ** 2)
        theta[..., 1:] = np.log(rho[..., 1:])
    return theta


def theta_to_rho(theta) -> np.ndarray:
    """Inverse of :func:`rho_to_theta`; any finite ``theta`` (..., 7) gives a physical rho."""
    theta = np.asarray(theta, dtype=float)
    with np.errstate(over="ignore"):
        rho = np.exp(theta)
        rho[..., 0] = rho[..., 1] ** 2 + rho[..., 0]
    return rho


def theta_jacobian(theta) -> np.ndarray:
    """``d rho / d theta`` at ``theta`` (7,), shape (7, 7), for the delta method."""
    theta = np.asarray(theta, dtype=float).reshape(7)
    e = np.exp(theta)
    G = np.diag(e)
    G[0, 1] = 2.0 * e[1] ** 2
    return G


def physical_start(rho0) -> tuple[np.ndarray, list[str]]:
    """A physical starting point near ``rho0`` and notes on what had to change.

    The least squares can land outside the physical set (the bias this refinement is
    there to remove); the fit then starts from the nearest sensible pendulum: entries
    that are not positive are raised to 1 % of their magnitude (or of rho's scale), and
    ``rho1`` to :data:`RHO1_FLOOR` ``* rho2^2``.

    Raises
    ------
    InputError
        ``rho0`` is not 7 finite numbers.
    """
    rho = np.asarray(rho0, dtype=float)
    if rho.shape != (7,) or not np.all(np.isfinite(rho)):
        raise InputError(f"the starting rho must be 7 finite numbers, got {np.array2string(np.asarray(rho0))}")
    problems = consistency_problems(rho)
    if not problems:
        return rho.copy(), []
    start = rho.copy()
    scale = float(np.max(np.abs(rho))) or 1.0
    for k in range(1, 7):
        if not start[k] > 0:
            start[k] = 0.01 * (abs(start[k]) or 0.01 * scale)
    if not start[0] > start[1] ** 2:
        start[0] = RHO1_FLOOR * start[1] ** 2
    notes = [f"the starting rho was not physical ({p}); the fit started from a projected rho" for p in problems]
    return start, notes


# --------------------------------------------------------------------------------------
# Windows of the logs


@dataclass
class _Windows:
    """All windows of some segments, laid out for one batch.

    ``x0`` (W, 4) initial states (angles measured, velocities estimated); ``v`` (L, W)
    voltage over each window; ``y`` (W, L, 2) measured angles at the L samples after
    each start; ``motion`` (2,) pooled RMS of ``y - y(start)`` per angle.
    """

    dt: float
    length: int
    substeps: int
    x0: np.ndarray
    v: np.ndarray
    y: np.ndarray
    motion: np.ndarray
    names: list = field(default_factory=list)
    starts: np.ndarray = field(default_factory=lambda: np.zeros(0, int))

    @property
    def count(self) -> int:
        return self.x0.shape[0]

    @property
    def samples(self) -> int:
        """Angle samples compared (per angle)."""
        return self.count * self.length


def _check_segments(segments, purpose: str) -> float:
    """Validate the segments once; return their common sample time [s]."""
    segments = check_segments(segments, purpose)
    dts = [seg.dt for seg in segments]
    dt = dts[0]
    for seg, other in zip(segments, dts):
        if abs(other - dt) > 1e-9 * dt:
            raise InputError(
                f"{seg.name}: sample time {other:g} s differs from {segments[0].name}'s {dt:g} s; "
                f"{purpose} pools segments of one sample time (resample, or run them separately)"
            )
    return dt


def _window_samples(window: float, dt: float, purpose: str) -> int:
    window = check_window(window, f"{purpose}: the window")
    length = window_steps(window, dt)
    if length < MIN_WINDOW_SAMPLES:
        raise InputError(
            f"{purpose}: a window of {window:g} s holds {length} samples of {dt:g} s; "
            f"it needs at least {MIN_WINDOW_SAMPLES}"
        )
    return length


def _cut_windows(segments, window: float, substeps, purpose: str) -> _Windows:
    """Cut every segment into consecutive windows of ``window`` seconds.

    The windows cover every sample: ``ceil((n - 1) / L)`` windows of ``L`` steps, their
    starts spread evenly from the first sample to the last start that fits, so
    neighbours share a boundary sample or overlap by a few samples. Initial velocities
    are a Savitzky–Golay estimate, only a starting point for the fits that follow.
    """
    from .differentiate import SavitzkyGolay

    segments = list(segments) if segments is not None else []
    dt = _check_segments(segments, purpose)
    length = _window_samples(window, dt, purpose)
    if substeps is None:
        substeps = default_substeps(dt)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise InputError(f"{purpose}: substeps must be a whole number >= 1, got {substeps!r}")
    diff = SavitzkyGolay.for_signal(dt)
    x0, v, y, names, starts = [], [], [], [], []
    for seg in segments:
        n = len(seg.alpha)
        if not spans_window(n, window, dt):
            raise InputError(
                f"{seg.name}: {n} samples ({n * dt:.4g} s) are shorter than one window of {window:g} s "
                f"({length + 1} samples) for {purpose}; use a shorter window or a longer log"
            )
        angles = np.stack([seg.alpha, seg.beta], axis=-1)
        # Enough windows to cover the whole segment, spread evenly: neighbours overlap
        # by less than a window / count instead of a tail of up to a window being lost.
        count = -(-(n - 1) // length)
        begin = np.round(np.linspace(0, n - 1 - length, count)).astype(int) if count > 1 else np.zeros(1, int)
        if n >= 2 * diff.edge(dt) + 1:
            rates = diff.d(angles, dt, 1)[begin]
        else:
            rates = (angles[begin + 1] - angles[begin]) / dt
        x0.append(np.concatenate([angles[begin], rates], axis=1))
        idx = begin[:, None] + np.arange(length)[None, :]
        v.append(np.asarray(seg.v, dtype=float)[idx].T)
        y.append(angles[idx + 1])
        names += [seg.name] * count
        starts.append(begin)
    x0 = np.concatenate(x0)
    y = np.concatenate(y)
    motion = np.sqrt(np.mean((y - x0[:, None, :2]) ** 2, axis=(0, 1)))
    return _Windows(
        dt=dt, length=length, substeps=int(substeps), x0=x0, v=np.concatenate(v, axis=1), y=y,
        motion=motion, names=names, starts=np.concatenate(starts),
    )


def _angles(rho, x0, v, win: _Windows, steps: int | None = None) -> np.ndarray:
    """Simulated angles (N, L, 2) of a batch of N window copies (rho (N, 7) or (7,))."""
    steps = win.length if steps is None else steps
    with np.errstate(all="ignore"):
        out = integrate_batch(rho, x0, v[:steps], win.dt, win.substeps)
    return np.transpose(out[1:, :, :2], (1, 0, 2))


def _fit_initial(rho, win: _Windows, x0: np.ndarray, steps: int, free=(2, 3), iterations: int = 12) -> np.ndarray:
    """Least-squares initial states of every window, rho held fixed.

    A small Levenberg–Marquardt per window, all windows in one batch: each iteration
    integrates the trial point and one perturbed copy per free state (``(1 + f) W``
    plants) over the first ``steps`` samples, and the ``f × f`` normal equations of all
    windows are solved at once.

    Parameters
    ----------
    rho : ndarray (7,)
    win : _Windows
    x0 : ndarray (W, 4)
        Starting states.
    steps : int
        Samples of each window the states are fitted to.
    free : tuple of int
        Indices of the state entries fitted (2, 3 = the velocities).

    Returns
    -------
    ndarray, shape (W, 4)
        ``x0`` with its free entries fitted.
    """
    W, f = win.count, len(free)
    free = list(free)
    copies = 1 + f
    v = np.tile(win.v[:steps], (1, copies))
    y = win.y[:, :steps].reshape(W, -1)
    x = x0.copy()
    lam = np.full(W, 1e-3)
    cost = np.full(W, np.inf)
    J = np.zeros((W, steps * 2, f))
    r = np.zeros((W, steps * 2))
    trial = x.copy()
    eye = np.eye(f)
    for _ in range(iterations + 1):
        h = 1e-6 * np.maximum(1.0, np.abs(trial[:, free]))
        batch = np.tile(trial, (copies, 1))
        for j, i in enumerate(free):
            batch[(1 + j) * W:(2 + j) * W, i] += h[:, j]
        sim = _angles(rho, batch, v, win, steps).reshape(copies, W, steps * 2)
        with np.errstate(all="ignore"):
            r_new = sim[0] - y
            cost_new = np.sum(r_new**2, axis=1)
        cost_new = np.where(np.isfinite(cost_new), cost_new, np.inf)
        better = cost_new < cost
        # Converged when no window gains more than a part in 1e8: finite-difference
        # noise is all that is left to fit.
        with np.errstate(all="ignore"):
            gain = np.where(better, (cost - cost_new) / np.maximum(cost_new, 1e-300), 0.0)
        done = bool(np.all(np.isfinite(cost)) and np.all(gain < 1e-8))
        x[better] = trial[better]
        cost[better] = cost_new[better]
        r[better] = r_new[better]
        with np.errstate(all="ignore"):
            J_new = np.stack([(sim[1 + j] - sim[0]) / h[:, j:j + 1] for j in range(f)], axis=-1)
        J[better] = J_new[better]
        lam = np.where(better, lam / 3.0, lam * 8.0)
        if done:
            break
        A = np.einsum("wki,wkj->wij", J, J)
        g = np.einsum("wki,wk->wi", J, r)
        A, g = np.nan_to_num(A, posinf=0.0, neginf=0.0), np.nan_to_num(g, posinf=0.0, neginf=0.0)
        A_damped = A + lam[:, None, None] * (np.einsum("wii->wi", A)[:, :, None] * eye + 1e-12 * eye)
        with np.errstate(all="ignore"):
            step = -np.linalg.solve(A_damped, g[..., None])[..., 0]
        step = np.where(np.isfinite(step), step, 0.0)
        trial = x.copy()
        trial[:, free] += step
    return x


def _window_rmse(residual: np.ndarray) -> np.ndarray:
    """RMSE of each window and angle, shape (W, 2); inf where the simulation diverged."""
    with np.errstate(all="ignore"):
        rmse = np.sqrt(np.mean(residual**2, axis=1))
    return np.where(np.isfinite(rmse), rmse, np.inf)


def _nrmse(rmse: np.ndarray, win: _Windows) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.where(win.motion > 0, rmse / win.motion, np.inf)


def _fit_stats(residual: np.ndarray, win: _Windows) -> dict:
    """RMSE [rad] and NRMSE of each angle pooled over all windows; residual (W, L, 2)."""
    rmse = np.sqrt(np.mean(_window_rmse(residual) ** 2, axis=0))
    nrmse = _nrmse(rmse, win)
    out = {}
    for i, angle in enumerate(ANGLES):
        out[f"{angle}_rmse"] = _number(rmse[i])
        out[f"{angle}_nrmse"] = _number(nrmse[i])
    return out


# --------------------------------------------------------------------------------------
# The refinement


class OutputErrorRefiner:
    """Output-error refinement of rho by multiple shooting over short windows of the logs.

    Parameters
    ----------
    window : float
        Window length [s]. Short enough that a simulation from a slightly wrong state
        stays near the data (0.5 s is a few swings of a lab pendulum), long enough that
        the dynamics, not the initial velocities, explain the angles.
    substeps : int, optional
        RK4 steps per sample (default :func:`rip_cli.simulate.default_substeps`, i.e.
        steps of at most 1 ms).
    max_nfev : int
        Most residual evaluations ``least_squares`` may spend.
    ftol, xtol, gtol : float
        Tolerances of ``scipy.optimize.least_squares``.
    jacobian : {"batch", "2-point-sparse", "2-point"}
        ``"batch"`` (default): forward differences of all parameters at once, all
        perturbed windows in one batch, assembled into a sparse Jacobian.
        ``"2-point-sparse"``: SciPy's finite differences told the sparsity pattern
        (one residual evaluation per group of independent columns);
        ``"2-point"``: SciPy's default, one residual evaluation per column. The last
        two are the references of ``bench/bench_refine.py``.
    free_angles : bool
        Fit each window's initial angles too (default), starting from the measured
        ones. With False they stay at the measured, quantized values: up to half a
        count off, which biased rho by up to 0.6 % (20 standard errors) on a 20 s,
        2048-count SRV02 log where freeing them left < 0.02 % (bench_refine.py).

    Attributes
    ----------
    rho_ : ndarray (7,)
        Refined rho1…rho7.
    rho_cov_ : ndarray (7, 7)
        Covariance of ``rho_``: ``s^2 (J^T J)^-1`` through the reparametrisation.
    std_ : ndarray (7,)
        Standard errors.
    ci95_ : ndarray (7, 2)
        95 % intervals ``rho_ ± 1.96 std_``.
    rho0_ : ndarray (7,)
        The (physical) starting point.
    fit_before_, fit_after_ : dict
        Simulation fit of rho0_ and of rho_, each with the window states that fit it
        best: ``alpha_rmse``, ``beta_rmse`` [rad], ``alpha_nrmse``, ``beta_nrmse``
        (``None`` for infinite).
    windows_ : int
        Windows fitted.
    samples_ : int
        Angle samples compared per angle.
    nfev_, njev_ : int
        Residual and Jacobian evaluations of ``least_squares`` (with the batch
        Jacobian, each is one batch integration).
    x0_ : ndarray (windows_, 4)
        Fitted initial state of each window.
    warnings_ : list of str
    """

    def __init__(self, window: float = REFINE_WINDOW_S, substeps: int | None = None, max_nfev: int = 100,
                 ftol: float = 1e-8, xtol: float = 1e-8, gtol: float = 1e-8, jacobian: str = "batch",
                 free_angles: bool = True):
        self.window = window
        self.free_angles = free_angles
        self.substeps = substeps
        self.max_nfev = max_nfev
        self.ftol = ftol
        self.xtol = xtol
        self.gtol = gtol
        self.jacobian = jacobian

    # -- the problem ------------------------------------------------------------------

    def _free(self) -> list[int]:
        return [0, 1, 2, 3] if self.free_angles else [2, 3]

    def _residuals(self, p: np.ndarray, win: _Windows) -> np.ndarray:
        free = self._free()
        x0 = win.x0.copy()
        x0[:, free] = p[7:].reshape(win.count, len(free))
        sim = _angles(theta_to_rho(p[:7]), x0, win.v, win)
        r = (sim - win.y).ravel()
        # A diverging trial (a wild step) must give a large but finite cost, so that
        # least_squares shrinks its trust region instead of overflowing.
        return np.clip(np.where(np.isfinite(r), r, MAX_RESIDUAL), -MAX_RESIDUAL, MAX_RESIDUAL)

    def _jacobian(self, p: np.ndarray, win: _Windows, base: np.ndarray):
        """Sparse Jacobian by forward differences, all perturbed copies in one batch.

        Copies 0…6 perturb one theta each (all windows at once); copy ``7 + j``
        perturbs free state ``j`` of *every* window at once, which is exact because a
        window's initial state affects only that window's residuals.
        """
        from scipy.sparse import csr_matrix

        free = self._free()
        W, L, f = win.count, win.length, len(free)
        copies = 7 + f
        theta = p[:7]
        state = p[7:].reshape(W, f)
        h_theta = 1e-7
        h_state = 1e-6 * np.maximum(1.0, np.abs(state))
        thetas = np.repeat(theta[None, :], copies, axis=0)
        thetas[np.arange(7), np.arange(7)] += h_theta
        rho = np.repeat(theta_to_rho(thetas), W, axis=0)
        x0 = win.x0.copy()
        x0[:, free] = state
        x0 = np.tile(x0, (copies, 1))
        for j, i in enumerate(free):
            x0[(7 + j) * W:(8 + j) * W, i] += h_state[:, j]
        sim = _angles(rho, x0, np.tile(win.v, (1, copies)), win).reshape(copies, W * L * 2)
        with np.errstate(all="ignore"):
            d = (sim - win.y.reshape(1, -1)) - base[None, :]
        d[:7] /= h_theta
        d[7:] /= np.repeat(h_state.T, L * 2, axis=1)
        d = np.where(np.isfinite(d), d, 0.0)
        pattern = self._sparsity(win)
        # The pattern lists, row by row, the 7 theta columns then the window's f states:
        # exactly the order of the copies.
        return csr_matrix((d.T.ravel(), pattern.indices, pattern.indptr), shape=pattern.shape)

    def _sparsity(self, win: _Windows):
        """Non-zero pattern of the Jacobian: theta everywhere, a window's state on its own rows."""
        from scipy.sparse import csr_matrix

        f = len(self._free())
        rows = win.count * win.length * 2
        window_of_row = np.arange(rows) // (win.length * 2)
        cols = np.concatenate(
            [np.broadcast_to(np.arange(7), (rows, 7)), (7 + f * window_of_row)[:, None] + np.arange(f)], axis=1
        ).ravel()
        indptr = np.arange(0, rows * (7 + f) + 1, 7 + f)
        return csr_matrix((np.ones(cols.size), cols, indptr), shape=(rows, 7 + f * win.count))

    # -- fitting ----------------------------------------------------------------------

    def fit(self, segments, rho0) -> "OutputErrorRefiner":
        """Refine ``rho0`` on ``segments``.

        Parameters
        ----------
        segments : list of rip_cli.logs.Segment
            Angles [rad] (beta 0 upright, unwrapped) and the applied voltage [V].
        rho0 : array_like (7,)
            Starting point, typically the least-squares estimate.

        Returns
        -------
        self

        Raises
        ------
        InputError
            No segments, a segment shorter than one window, mixed sample times,
            non-finite data or rho0.
        EstimationError
            The fit's Jacobian is rank deficient (the data do not determine rho).
        """
        from scipy.optimize import least_squares

        if self.jacobian not in JACOBIANS:
            raise InputError(
                f"unknown refinement Jacobian {self.jacobian!r} (expected one of: {', '.join(JACOBIANS)})"
            )
        if not (isinstance(self.max_nfev, (int, np.integer)) and self.max_nfev >= 1):
            raise InputError(f"max_nfev must be a whole number >= 1, got {self.max_nfev!r}")
        start, warnings = physical_start(rho0)
        win = _cut_windows(segments, self.window, self.substeps, "the refinement")
        W, L = win.count, win.length

        # Velocities that fit rho0 best: a fair "before", and a start the joint fit
        # need not waste iterations on.
        free = self._free()
        x_start = _fit_initial(start, win, win.x0, L, free)
        before = _angles(start, x_start, win.v, win) - win.y
        self.fit_before_ = _fit_stats(before, win)

        p0 = np.concatenate([rho_to_theta(start), x_start[:, free].ravel()])
        cache: dict = {}

        def fun(p):
            r = self._residuals(p, win)
            cache["p"], cache["r"] = p.copy(), r
            return r

        def jac(p):
            base = cache["r"] if "p" in cache and np.array_equal(cache["p"], p) else fun(p)
            return self._jacobian(p, win, base)

        if self.jacobian == "batch":
            options = dict(jac=jac)
        elif self.jacobian == "2-point-sparse":
            options = dict(jac="2-point", jac_sparsity=self._sparsity(win))
        else:
            options = dict(jac="2-point")
        result = least_squares(
            fun, p0, method="trf", x_scale="jac", max_nfev=self.max_nfev,
            ftol=self.ftol, xtol=self.xtol, gtol=self.gtol, **options,
        )
        p = result.x
        self.rho0_ = start
        self.rho_ = theta_to_rho(p[:7])
        self.x0_ = win.x0.copy()
        self.x0_[:, free] = p[7:].reshape(W, len(free))
        residual = result.fun.reshape(W, L, 2)
        self.fit_after_ = _fit_stats(residual, win)
        self.nfev_ = int(result.nfev)
        self.njev_ = int(result.njev or 0)
        self.status_ = int(result.status)
        self.message_ = str(result.message)
        self.windows_ = W
        self.samples_ = win.samples
        self.window_s_ = L * win.dt

        J = result.jac
        JtJ = (J.T @ J).toarray() if hasattr(J, "toarray") else J.T @ J
        m, n = result.fun.size, p.size
        dof = max(m - n, 1)
        s2 = 2.0 * result.cost / dof
        # Scale columns before inverting: theta and velocities differ by orders of magnitude.
        d = np.sqrt(np.diag(JtJ))
        if not np.all(d > 0):
            bad = [RHO_NAMES[i] for i in range(7) if not d[i] > 0]
            raise EstimationError(
                "the refinement's Jacobian is rank deficient: the logs do not move "
                + (", ".join(bad) if bad else "some window's velocities")
                + "; excite the rig more (swing the pendulum, drive the arm)"
            )
        scaled = JtJ / np.outer(d, d)
        cond = np.linalg.cond(scaled)
        if not np.isfinite(cond) or cond > 1e14:
            raise EstimationError(
                f"the refinement's Jacobian is rank deficient (condition number {cond:.3g}): the logs do "
                "not determine rho; excite the rig more (swing the pendulum, drive the arm)"
            )
        cov_p = np.linalg.inv(scaled) / np.outer(d, d) * s2
        G = theta_jacobian(p[:7])
        self.rho_cov_ = G @ cov_p[:7, :7] @ G.T
        self.std_ = np.sqrt(np.diag(self.rho_cov_))
        self.ci95_ = np.stack([self.rho_ - 1.96 * self.std_, self.rho_ + 1.96 * self.std_], axis=1)
        self.condition_ = float(cond)
        if result.status == 0:
            warnings.append(
                f"the refinement stopped after {self.nfev_} evaluations before converging; "
                "raise max_nfev or start from a better rho"
            )
        worst = max((value if value is not None else math.inf) for key, value in self.fit_after_.items()
                    if key.endswith("_nrmse"))
        if worst > 0.2:
            warnings.append(
                "the refined model still misses the data (NRMSE alpha {:.3g}, beta {:.3g}): check the input "
                "delay, the sign of the voltage and the angle conventions, or use a shorter window".format(
                    *(self.fit_after_[f"{a}_nrmse"] or math.inf for a in ANGLES))
            )
        self.warnings_ = warnings
        return self

    def to_dict(self) -> dict:
        """The refinement as JSON-ready data (the ``refine`` object of ``identify --json``)."""
        names = RHO_NAMES
        return {
            "method": "output-error, multiple shooting",
            "rho": {k: float(v) for k, v in zip(names, self.rho_)},
            "std": {k: _number(v) for k, v in zip(names, self.std_)},
            "ci95": {k: [_number(lo), _number(hi)] for k, (lo, hi) in zip(names, self.ci95_)},
            "rho0": {k: float(v) for k, v in zip(names, self.rho0_)},
            "fit_before": dict(self.fit_before_),
            "fit_after": dict(self.fit_after_),
            "windows": int(self.windows_),
            "window_s": float(self.window_s_),
            "samples": int(self.samples_),
            "nfev": int(self.nfev_),
            "njev": int(self.njev_),
            "converged": self.status_ > 0,
            "condition": float(self.condition_),
            "consistent": not consistency_problems(self.rho_),
            "warnings": list(self.warnings_),
        }


# --------------------------------------------------------------------------------------
# Validation


@dataclass
class Validation:
    """Prediction fit of a model on logs it was not fitted to.

    Attributes
    ----------
    window_s : float
        Window length [s].
    head_s : float
        Leading part of each window the initial velocities are fitted to [s].
    windows, samples : int
        Windows scored, and angle samples per angle.
    rmse : ndarray (W, 2)
        RMSE of alpha and beta in each window [rad] (inf: the simulation diverged).
    nrmse : ndarray (W, 2)
        ``rmse`` over the pooled motion of each angle (see the module notes).
    pooled_rmse, pooled_nrmse : ndarray (2,)
        The same over all windows together.
    names : list of str
        Segment of each window.
    t_start : ndarray (W,)
        Start of each window in its segment [s].
    measured, predicted : ndarray (W, L, 2) or None
        alpha and beta at the L samples after each window's start [rad]: logged, and
        simulated by the model (for pictures of the fit).
    """

    window_s: float
    head_s: float
    windows: int
    samples: int
    rmse: np.ndarray
    nrmse: np.ndarray
    pooled_rmse: np.ndarray
    pooled_nrmse: np.ndarray
    names: list
    t_start: np.ndarray
    measured: np.ndarray | None = None
    predicted: np.ndarray | None = None

    @property
    def diverged(self) -> int:
        """Windows whose simulation left the finite numbers."""
        return int(np.sum(~np.all(np.isfinite(self.rmse), axis=1)))

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``validation`` object of ``identify --json``).

        Per angle: ``<angle>_nrmse_mean``, ``<angle>_nrmse_worst`` over windows,
        ``<angle>_nrmse`` and ``<angle>_rmse`` [rad] pooled, and where the worst window
        starts. ``null`` stands for infinity (a diverged window, or an angle that never
        moved).
        """
        out = {
            "window_s": float(self.window_s),
            "initial_velocity": f"fitted to the first {self.head_s:.4g} s of each window (angles measured)",
            "head_s": float(self.head_s),
            "windows": int(self.windows),
            "samples": int(self.samples),
            "diverged_windows": self.diverged,
        }
        for i, angle in enumerate(ANGLES):
            worst = int(np.argmax(self.nrmse[:, i]))
            out[f"{angle}_nrmse_mean"] = _number(np.mean(self.nrmse[:, i]))
            out[f"{angle}_nrmse_worst"] = _number(self.nrmse[worst, i])
            out[f"{angle}_nrmse"] = _number(self.pooled_nrmse[i])
            out[f"{angle}_rmse"] = _number(self.pooled_rmse[i])
            out[f"{angle}_worst_window"] = {"segment": self.names[worst], "t_start": float(self.t_start[worst])}
        return out


def validate(rho, segments, window: float, substeps: int | None = None, head: float = 0.2) -> Validation:
    """Score ``rho`` by simulating every window of ``segments`` from its measured state.

    Each segment is cut into consecutive windows of ``window`` seconds; the model runs
    open loop through each window under the logged voltage, from the measured angles at
    the window's start. The encoders give no velocities, and a smoothing differentiator's
    estimate at a single instant is too coarse for a simulation (an error of 1 % of the
    rate grows into the angles over the window), so the two initial velocities of each
    window are fitted by least squares to the angles of the window's first
    ``head`` fraction, ``rho`` held fixed — all windows in one batch, started from a
    Savitzky–Golay estimate. The rest of the window is pure prediction; the error is
    scored over the whole window.

    Parameters
    ----------
    rho : array_like (7,)
        The model to score (need not be physical; a diverging simulation scores inf).
    segments : list of rip_cli.logs.Segment
        Logs *not* used for fitting ``rho``.
    window : float
        Window length [s].
    substeps : int, optional
        RK4 steps per sample (default: steps of at most 1 ms).
    head : float
        Fraction of each window, in (0, 1], the initial velocities are fitted to.

    Returns
    -------
    Validation

    Raises
    ------
    InputError
        Bad rho, window or head; no segments; a segment shorter than one window.
    """
    rho = np.asarray(rho, dtype=float)
    if rho.shape != (7,) or not np.all(np.isfinite(rho)):
        raise InputError(f"validation needs rho as 7 finite numbers, got {np.array2string(rho)}")
    if not (isinstance(head, (int, float)) and 0 < head <= 1):
        raise InputError(f"validation: the velocity-fit head must be a fraction in (0, 1], got {head!r}")
    win = _cut_windows(segments, window, substeps, "validation")
    steps = max(MIN_WINDOW_SAMPLES // 2, min(win.length, int(round(head * win.length))))
    x0 = _fit_initial(rho, win, win.x0, steps, free=(2, 3))
    predicted = _angles(rho, x0, win.v, win)
    residual = predicted - win.y
    rmse = _window_rmse(residual)
    pooled = np.sqrt(np.mean(rmse**2, axis=0))
    return Validation(
        window_s=win.length * win.dt,
        head_s=steps * win.dt,
        windows=win.count,
        samples=win.samples,
        rmse=rmse,
        nrmse=_nrmse(rmse, win),
        pooled_rmse=pooled,
        pooled_nrmse=_nrmse(pooled, win),
        names=list(win.names),
        t_start=win.starts * win.dt,
        measured=win.y,
        predicted=predicted,
    )

"""Output-error refinement of rho by multiple shooting over short windows of the logs.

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
  are stepped together as one batch (:func:`rip_cli.identify.windows.simulate_windows`);
* the one Levenberg-Marquardt solver (:func:`rip_cli.identify.levenberg_marquardt.levenberg_marquardt`)
  minimises the angle errors (the measurement is the quantized angle; no weighting) over
  ``theta`` (the physical reparametrisation, :mod:`rip_cli.plant.physical`) and the window states, the window
  states eliminated window by window: a window's initial state touches only its own
  residuals. ``scipy.optimize.least_squares`` (``solver="scipy"``,
  :mod:`rip_cli.identify.refine_scipy`) is the reference it is checked against.

The search runs over the physical reparametrisation ``theta`` of :mod:`rip_cli.plant.physical`,
so every iterate is a pendulum. Intervals come from the Jacobian at the optimum,
``s^2 (J^T J)^-1`` for ``theta`` (window states marginalised), mapped to rho by the
delta method through ``d rho / d theta``. They treat the quantization errors as
independent; on simulated logs the actual errors were within about 3 standard errors.

The windows and their NRMSE are :mod:`rip_cli.identify.windows`'s; the validation of a model by
prediction on held-out logs is :mod:`rip_cli.identify.prediction`'s. A hidden controller estimated
with rho is :mod:`rip_cli.identify.hidden`; the Jacobian :mod:`rip_cli.identify.refine_jacobian`; the prior
and the covariance of the globals :mod:`rip_cli.identify.refine_information`; the warnings and the JSON
:mod:`rip_cli.identify.refine_report`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import cast

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.core.defaults import REFINE_LOSS, REFINE_MAX_NFEV, REFINE_WINDOW_S, VELOCITY_CUTOFF_HZ
from rip_cli.core.errors import EstimationError, InputError
from rip_cli.identify import refine_scipy
from rip_cli.identify.hidden import SETTLE_FRACTION, HiddenGlobals
from rip_cli.identify.levenberg_marquardt import LOSSES, levenberg_marquardt, loss_and_weights
from rip_cli.identify.refine_information import prior_in_theta, record_covariance
from rip_cli.identify.refine_jacobian import jacobian_blocks
from rip_cli.identify.refine_report import fit_warnings, refinement_dict
from rip_cli.identify.refine_robust import outlying_windows, robust_scale
from rip_cli.identify.windows import (
    REFINE_MAX_DELAY,
    Windows,
    common_sample_time,
    cut_windows,
    finite_residuals,
    fit_stats,
    fit_window_states,
    refine_substeps,
    simulate_windows,
)
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.model import UNIFORM_ROD_RHO3
from rip_cli.plant.physical import physical_start, rho_to_theta, theta_to_rho

#: Ways to get the refinement's Jacobian and to solve it (see :class:`OutputErrorRefiner`).
JACOBIANS = ("batch", "2-point-sparse", "2-point")
SOLVERS = ("schur", "scipy")
#: The windows the delay's half-sample grid is scored on.
DELAY_GRID_WINDOWS = 128
#: Iterations of the window-state fit at each start (the joint fit finishes the job).
START_ITERATIONS = 6
#: Floor of the dampings rho4, rho5 in the refinement [1/s]: a time constant of 10^4 s,
#: no damping on any log's time scale.
DAMPING_FLOOR = 1e-4
LOG_DAMPING_FLOOR = math.log(DAMPING_FLOOR)
DAMPINGS = [3, 4]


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
        RK4 steps per sample (default :func:`refine_substeps`: steps of at most 2 ms,
        at least two per sample).
    max_nfev : int
        Most cost evaluations (each one batch integration of all windows) per start.
    ftol, xtol, gtol : float
        Convergence: relative cost decrease, relative step, scaled gradient.
    jacobian : {"batch", "2-point-sparse", "2-point"}
        ``"batch"`` (default): forward differences of all parameters at once, all
        perturbed windows in one batch. With ``solver="scipy"`` also SciPy's own
        finite differences: ``"2-point-sparse"`` told the sparsity pattern (one
        residual evaluation per group of independent columns), ``"2-point"`` one per
        column; these are the references of the benchmarks.
    solver : {"schur", "scipy"}
        ``"schur"`` (default): rip's one Levenberg–Marquardt solver
        (:func:`rip_cli.identify.levenberg_marquardt.levenberg_marquardt`) on the block-arrow normal
        equations, the window states eliminated window by window (Schur complement), so a
        step costs a few small dense solves whatever the number of windows.
        ``"scipy"``: ``scipy.optimize.least_squares`` (trf, sparse lsmr steps), the
        reference of the benchmarks and tests (no prior, no trimming); not a command-line
        option.
    free_angles : bool
        Fit each window's initial angles too (default), starting from the measured
        ones. With False they stay at the measured, quantized values: up to half a
        count off, which biased rho by up to 0.6 % (20 standard errors) on a 20 s,
        2048-count SRV02 log where freeing them left < 0.02 % (bench_refine.py).
    feedback : rip_cli.loop.law.LinearLaw, optional
        A feedback (:meth:`~rip_cli.loop.law.LinearLaw.from_feedback`, known or the least
        squares' estimate) that acted on the motor. It acted on what the logging
        controller computed from its readings, which the log holds: the motor saw
        ``v - K (x_hat - x_ref) - v0`` with ``x_hat`` the readings and their filtered
        differences (``velocity_cutoff``), so that voltage drives each window. (Acting on
        the simulated state instead leaves out the filter's lag: with a hanging LQR's
        velocity gains at 125 Hz that biased rho5 by 20 % and the delay by 0.3 sample.)
    velocity_cutoff : Hz
        The logging controller's velocity filter (``identify --feedback-velocity-cutoff``);
        ``inf`` for plain first differences.
    law : rip_cli.loop.law.LinearLaw, optional
        The controller that ran, a controller file's law (its own rates' filter; the same
        type as ``feedback``, which it excludes; the two are kept apart as settings because
        the model's meta records each under its name): each window replays the closed loop,
        the law acting on the simulated angles; the windows start at the logged state and
        their states are not fitted (docs/contract.md, "Identifying under the lab's
        controller"); rho3 is held when the pendulum never left the top.
    prior : (rho (7,), rho_cov (7, 7)), optional
        An estimate the fit is regularised towards, weighted by its covariance (the
        least squares under a law): ``0.5 (theta - theta_p)' s^2 C^-1 (theta - theta_p)``
        joins the cost, ``s^2`` the start's residual variance, ``C`` the prior's
        covariance mapped to theta; ignored when it is not a pendulum.
    v_max : float, optional
        The amplifier's clamp [V] on what the motor sees (matters with a feedback).
    delay : float
        Input delay [samples, >= 0] beyond the whole samples the segments are already
        shifted by; the start of the estimate when ``fit_delay``.
    fit_delay : bool
        Estimate that delay (fractional, 0 … ``REFINE_MAX_DELAY`` samples) with rho: first on
        a grid of half samples, then jointly.
    beta_offset : float
        Pendulum zero offset [rad]: true beta = logged beta + offset (the least
        squares' ``beta_offset_``); the start of the estimate when ``fit_beta_offset``.
    fit_beta_offset : bool
        Estimate that offset with rho.
    fit_feedback : bool
        Estimate the ``feedback`` (a hidden controller, acting on the logged readings through
        its rates' filter at ``velocity_cutoff``) with rho: its gains including the alpha-rate
        gain ``k3``, its offset ``v0`` and its filter's pole, started at the given ones
        (:mod:`rip_cli.identify.hidden`; docs/contract.md, "closed-loop logs"). The filter's lag
        tells ``rho6 k3`` on the filtered rate from ``rho4`` on the true one, which the least
        squares folds together.
    loss : {"linear", "soft_l1"}
        ``linear`` (default): the squared angle errors, whose optimum is the
        output-error fit (with ``trim``, robust to the few windows a dropped sample
        ruins). ``soft_l1``: SciPy's soft-L1, its knee ``f_scale`` ``ROBUST_SCALE`` MADs
        of the residuals (:mod:`rip_cli.identify.refine_robust`; set again after the first convergence): bounded pull of every
        large error, but on an inexact model its optimum predicts held-out logs worse
        (7 % on the beta error of tests/scenarios/test_refine_reallogs.py's unmodelled case).
    f_scale : float, optional
        Fixed soft-L1 knee [rad] instead.
    trim : bool
        After a first convergence, leave out the windows whose RMS error is far beyond
        the others' (``TRIM_RATIO`` times the median and ``TRIM_Z`` robust standard
        deviations above it: a dropped sample, a bump) and finish without them.

    Attributes
    ----------
    rho_ : ndarray (7,)
        Refined rho1…rho7.
    rho_cov_ : ndarray (7, 7)
        Covariance of ``rho_``: ``s^2`` times the rho block of ``(J^T W J)^-1``
        (window states marginalised by the Schur complement), through the
        reparametrisation.
    std_, ci95_ : ndarray (7,), (7, 2)
        Standard errors and 95 % intervals ``rho_ ± 1.96 std_``.
    delay_, delay_std_ : float or None
        Input delay [samples, beyond the segments' own shift] and its standard error
        (the given delay and None when not fitted; both None without a delay).
    beta_offset_, beta_offset_std_ : float or None
        Pendulum zero offset [rad], true beta = logged beta + offset, and its standard
        error (None when not fitted).
    feedback_ : LinearLaw or None
        With ``fit_feedback`` the estimated controller, its ``cov`` (5, 5) that of
        ``[k1, k2, k3, k4, v0]``; ``velocity_cutoff_``, ``velocity_cutoff_std_`` [Hz] and
        ``pole_``, ``pole_std_`` its rates' filter; ``hidden_`` the JSON-ready record with
        the joint covariance of the gains, offset, pole and delay. None otherwise.
    hidden_problem_ : str or None
        With ``fit_feedback``, why the estimate is no estimate of the controller (unconverged,
        a pole with nothing to act on or at a bound of its range), else None.
    converged_ : bool
        The fit met a convergence test; ``verdict_`` (str) says which, or why it stopped.
    rho0_ : ndarray (7,)
        The (physical) start the kept fit came from; ``start_`` its name and
        ``starts_`` every start tried: ``{"name", "cost_before", "cost", "verdict"}``.
    fit_before_, fit_after_ : dict
        Simulation fit of rho0_ and of rho_, each with the window states that fit it
        best: ``alpha_rmse``, ``beta_rmse`` [rad], ``alpha_nrmse``, ``beta_nrmse``
        (``None`` for infinite).
    windows_, samples_ : int
        Windows fitted; angle samples compared per angle.
    nfev_, njev_ : int
        Cost and Jacobian evaluations of the kept fit (each one batch integration).
    x0_ : ndarray (windows_, 4)
        Fitted initial state of each window.
    f_scale_ : float or None
        The soft-L1 knee used [rad].
    warnings_ : list of str
    """

    std_: np.ndarray  # set with the covariance's other attributes by refine_information.record_covariance

    def __init__(self, window: float = REFINE_WINDOW_S, substeps: int | None = None, max_nfev: int = REFINE_MAX_NFEV,
                 ftol: float = 1e-8, xtol: float = 1e-8, gtol: float = 1e-8, jacobian: str = "batch",
                 free_angles: bool = True, solver: str = "schur", feedback=None, delay: float = 0.0,
                 fit_delay: bool = False, beta_offset: float = 0.0, fit_beta_offset: bool = False,
                 loss: str = REFINE_LOSS, fit_feedback: bool = False,
                 f_scale: float | None = None, trim: bool = True, v_max: float | None = None,
                 velocity_cutoff: float = VELOCITY_CUTOFF_HZ, law=None, prior=None):
        self.window = window
        self.free_angles = free_angles
        self.substeps = substeps
        self.max_nfev = max_nfev
        self.ftol = ftol
        self.xtol = xtol
        self.gtol = gtol
        self.jacobian = jacobian
        self.solver = solver
        self.feedback = feedback
        self.delay = delay
        self.fit_delay = fit_delay
        self.beta_offset = beta_offset
        self.fit_beta_offset = fit_beta_offset
        self.fit_feedback = fit_feedback
        self.loss = loss
        self.f_scale = f_scale
        self.trim = trim
        self.v_max = v_max
        self.velocity_cutoff = velocity_cutoff
        self.law = law
        self.prior = prior

    # -- the parameters ---------------------------------------------------------------
    # Globals q = [theta (7), delay (if fitted), hidden controller (6, if fitted), eps (if fitted)];
    # window states s (W, f).

    @property
    def controlled(self) -> bool:
        """Whether a controller acted on the motor during the logs: a law or a feedback, known or estimated."""
        return self.law is not None or self.feedback is not None

    def _free(self) -> list[int]:
        # In a replayed closed loop an error in a window's start decays instead of
        # growing, so the windows start at the logged state, as closed-loop validation
        # does; free states there let the arm's inertia run off along a valley (rho1 and
        # rho6 growing together) that the loop's response does not see.
        if self.law is not None:
            return []
        return [0, 1, 2, 3] if self.free_angles else [2, 3]

    def _held(self) -> list[int]:
        """Globals held at their start: rho3 when the pendulum never left the top (set in :meth:`fit`)."""
        return list(getattr(self, "held_", []))

    @property
    def _n_sim(self) -> int:
        """Globals that change the simulation (theta and the delay), by finite differences."""
        return 7 + bool(self.fit_delay) + (6 if self.fit_feedback else 0)

    def _delay_of(self, q):
        """The simulation's delay argument: None for none at all (the fast path)."""
        if self.fit_delay:
            return float(q[7])
        return float(self.delay) if self.delay else None

    def _offset_of(self, q) -> float:
        return float(q[-1]) if self.fit_beta_offset else float(self.beta_offset)

    def _globals(self, rho, delay: float) -> np.ndarray:
        q = list(rho_to_theta(rho))
        if self.fit_delay:
            q.append(delay)
        if self.fit_feedback:
            q += list(self._hidden.start)
        if self.fit_beta_offset:
            q.append(float(self.beta_offset))
        return np.array(q)

    def _win(self, q, win: Windows) -> Windows:
        """The windows under the hidden controller of ``q`` (``win`` itself when it is not fitted)."""
        if not self.fit_feedback:
            return win
        v, history = self._hidden.inputs(q, win.logged)
        return replace(win, v=v, history=history)

    # -- the problem ------------------------------------------------------------------

    def _states(self, q, s, win: Windows) -> np.ndarray:
        """Initial states (W, 4) in the model's frame: measured (beta corrected by the offset), free entries ``s``."""
        x0 = win.x0.copy()
        x0[:, 1] += self._offset_of(q)
        x0[:, self._free()] = s
        return x0

    def _window_residuals(self, q, s, win: Windows) -> np.ndarray:
        """Angle errors (W, 2 L) of globals ``q`` and window states ``s`` (W, f)."""
        sim = simulate_windows(theta_to_rho(q[:7]), self._states(q, s, win), self._win(q, win),
                               delay=self._delay_of(q))
        # The model's beta is the true one; the log reads it less the offset.
        sim[..., 1] -= self._offset_of(q)
        return finite_residuals((sim - win.y).reshape(win.count, -1))

    # -- the solver ---------------------------------------------------------------------

    def _at_bound(self, q, gq) -> list[int]:
        """Globals held (:meth:`_held`) or at a bound the descent direction pushes further
        out (the delay at 0 or REFINE_MAX_DELAY)."""
        frozen = self._held() + [i for i in self._floored(q) if gq[i] > 0]
        if self.fit_delay and ((q[7] <= 0.0 and gq[7] > 0) or (q[7] >= REFINE_MAX_DELAY and gq[7] < 0)):
            frozen.append(7)
        return frozen

    def _clip(self, q):
        q = q.copy()
        if self.fit_delay:
            q[7] = min(max(q[7], 0.0), REFINE_MAX_DELAY)
        # A damping the fit drives towards zero stops at its floor rather than running to
        # exp(-inf) (a vanishing column: no curvature, no standard error).
        q[DAMPINGS] = np.maximum(q[DAMPINGS], LOG_DAMPING_FLOOR)
        return self._hidden.clip(q) if self.fit_feedback else q

    def _floored(self, q) -> list[int]:
        """The dampings at their floor (:data:`DAMPING_FLOOR`)."""
        return [i for i in DAMPINGS if q[i] <= LOG_DAMPING_FLOOR + 1e-9]

    def _solve_schur(self, q, s, win: Windows, f_scale: float, budget: int, count: list, keep=None):
        """Minimise the (robust) cost from ``(q, s)`` with the one solver; returns a dict of the outcome."""

        def evaluated():
            count[0] += 1
            if self._progress is not None:
                self._progress(min(count[0], count[1]), count[1])

        solution = levenberg_marquardt(
            lambda q, s: self._window_residuals(q, s, win), lambda q, s, r: jacobian_blocks(self, q, s, win, r), q, s,
            loss=self.loss, f_scale=f_scale, keep=keep, prior=self._prior, clip=self._clip, frozen=self._at_bound,
            ftol=self.ftol, xtol=self.xtol, gtol=self.gtol, max_nfev=budget, on_evaluation=evaluated,
        )
        return vars(solution).copy()

    def _delay_grid(self, rho, win: Windows, x0: np.ndarray) -> float:
        """The delay on a grid of half samples whose window fits (velocities only) cost least."""
        grid = np.arange(0.0, REFINE_MAX_DELAY + 1e-9, 0.5)
        chosen = np.unique(np.linspace(0, win.count - 1, min(win.count, DELAY_GRID_WINDOWS)).round().astype(int))
        idx = np.tile(chosen, grid.size)
        delay = np.repeat(grid, chosen.size)
        x = fit_window_states(rho, win, x0[idx], win.length, (2, 3), iterations=4, delay=delay, idx=idx)
        sim = simulate_windows(rho, x, win, delay=delay, idx=idx)
        with np.errstate(all="ignore"):
            cost = np.sum(((sim - win.y[idx]) ** 2).reshape(grid.size, -1), axis=1)
        cost = np.where(np.isfinite(cost), cost, np.inf)
        return float(grid[int(np.argmin(cost))])

    # -- fitting ----------------------------------------------------------------------

    def _check_settings(self) -> None:
        if self.jacobian not in JACOBIANS:
            raise InputError(
                f"unknown refinement Jacobian {self.jacobian!r} (expected one of: {', '.join(JACOBIANS)})"
            )
        if self.solver not in SOLVERS:
            raise InputError(f"unknown refinement solver {self.solver!r} (expected one of: {', '.join(SOLVERS)})")
        if self.solver == "schur" and self.jacobian != "batch":
            raise InputError(f"the Jacobian {self.jacobian!r} is SciPy's: use it with solver='scipy'")
        if self.loss not in LOSSES:
            raise InputError(f"unknown refinement loss {self.loss!r} (expected one of: {', '.join(LOSSES)})")
        if isinstance(self.max_nfev, bool) or not (isinstance(self.max_nfev, (int, np.integer)) and self.max_nfev >= 1):
            raise InputError(f"max_nfev must be a whole number >= 1, got {self.max_nfev!r}")
        if not (isinstance(self.delay, (int, float)) and math.isfinite(self.delay) and 0 <= self.delay <= REFINE_MAX_DELAY):
            raise InputError(f"the refinement's input delay must be 0 to {REFINE_MAX_DELAY:g} samples, got {self.delay!r}")
        if not (isinstance(self.beta_offset, (int, float)) and math.isfinite(self.beta_offset)):
            raise InputError(f"the refinement's pendulum offset must be a finite angle, got {self.beta_offset!r}")
        if self.prior is not None and self.solver != "schur":
            raise InputError("a prior on rho needs the refinement's own solver (solver='schur')")
        if self.f_scale is not None and not (math.isfinite(self.f_scale) and self.f_scale > 0):
            raise InputError(f"f_scale must be a positive angle in rad, got {self.f_scale!r}")
        if self.fit_feedback and (self.feedback is None or self.law is not None or self.solver != "schur"
                                  or not math.isfinite(self.velocity_cutoff)):
            raise InputError("estimating the hidden controller in the refinement needs its start (a feedback with a "
                             "finite velocity cut-off), no controller file, and the refinement's own solver")

    def fit(self, segments, rho0, starts=(), progress=None) -> "OutputErrorRefiner":
        """Refine ``rho0`` (and the other ``starts``) on ``segments``; keep the best fit.

        Parameters
        ----------
        segments : list of rip_cli.identify.logs.Segment
            Angles [rad] (beta 0 upright, unwrapped) and the logged voltage [V].
        rho0 : array_like (7,)
            Starting point, typically the least-squares estimate (projected onto the
            physical set when it is not a pendulum).
        starts : sequence of (name, rho) or of rho
            More starts (e.g. a rig file's nominal rho); each is fitted and the one
            with the lowest final cost kept.
        progress : callable, optional
            ``progress(done, total)`` after each cost evaluation (a bar on a terminal).

        Returns
        -------
        self

        Raises
        ------
        InputError
            No segments, a segment shorter than one window, mixed sample times,
            non-finite data or rho0, bad settings.
        EstimationError
            The fit's Jacobian is rank deficient (the data do not determine rho), or
            no start gives a finite fit.
        """
        self._check_settings()
        self._progress = progress
        self._prior = None
        named = [("start", rho0)] + [item if isinstance(item, tuple) else (f"start {i + 2}", item)
                                     for i, item in enumerate(starts)]
        prepared, warnings = [], []
        for name, rho in named:
            start, notes = physical_start(rho)
            prepared.append((name, start))
            warnings += notes if name == "start" else [f"{name}: {note}" for note in notes]
        win = self._cut(segments, warnings)
        self.held_: list = []
        self._law_starts(prepared, warnings)
        budget = int(self.max_nfev)
        count = [0, budget * len(prepared)]

        begun = self._begin(prepared, win, budget, count)
        outcomes = [self._solve_start(b, win, budget, count) for b in begun]
        if progress is not None:
            progress(count[1], count[1])
        finite = [o for o in outcomes if math.isfinite(o["cost"])]
        if not finite:
            raise EstimationError("the refinement diverged from every start; check the logs and the starting rho")
        # Compare starts on one scale: the plain squared error of their fits.
        best = min(finite, key=lambda o: float(np.sum(o["r"] ** 2)))

        q, s, keep = self._keep(best, outcomes, win, warnings)
        self.hidden_problem_: str | None = None
        record_covariance(self, q, s, best["r"], win, best["f_scale"], keep)
        warnings += fit_warnings(self, q, DAMPING_FLOOR)
        self.warnings_ = warnings
        return self

    def _cut(self, segments, warnings: list) -> Windows:
        """The windows of ``segments`` (:func:`cut_windows`), the pieces too short named in ``warnings``."""
        segments = list(segments) if segments is not None else []
        substeps = self.substeps
        if substeps is None and segments:
            substeps = refine_substeps(common_sample_time(segments, "the refinement"))
        win = cut_windows(segments, self.window, substeps, "the refinement", controller=self.law or self.feedback,
                           v_max=self.v_max, logged_feedback=self.velocity_cutoff,
                           settle_cutoff=SETTLE_FRACTION * self.velocity_cutoff if self.fit_feedback else None)
        if self.fit_feedback:
            self._hidden = HiddenGlobals(cast(LinearLaw, self.feedback), self.velocity_cutoff, win.dt, 7 + bool(self.fit_delay))
        if win.skipped:
            warnings.append(f"{len(win.skipped)} experiment(s) or piece(s) shorter than one window once the "
                            "controller's velocity filter settled were not refined: " + ", ".join(win.skipped[:6])
                            + (" …" if len(win.skipped) > 6 else ""))
        return win

    def _law_starts(self, prepared: list, warnings: list) -> None:
        """Under a controller file, starts whose rho3 no pendulum can have moved (in place)."""
        if self.law is not None:
            # rho3 acts through sin(beta)^2 alone, which a balancing loop hardly moves: the
            # prior on it (the caller's, docs/contract.md "At the top") weighs against the
            # logs, whatever their tilt; a start that no pendulum can have is moved.
            for i, (name, start) in enumerate(prepared):
                # rho3 = m1 l1^2 / (J1 + m1 l1^2) lies in (0, 1); a start outside (the least
                # squares cannot see it either) holds a uniform rod's 3/4 instead.
                if not 0.0 < start[2] < 1.0:
                    prepared[i] = (name, np.concatenate([start[:2], [UNIFORM_ROD_RHO3], start[3:]]))
                    warnings.append(f"{name}: rho3 = {start[2]:.3g} is outside (0, 1), which m1 l1^2 / "
                                    f"(J1 + m1 l1^2) cannot leave; started at a uniform rod's {UNIFORM_ROD_RHO3:g}")

    def _begin(self, prepared, win: Windows, budget: int, count: list) -> list:
        """Each start's globals, window states fitted to it, and residuals: ``(name, start, q0, s0, before)``."""
        free, L = self._free(), win.length
        begun = []
        for name, start in prepared:
            delay = float(self.delay)
            q0 = self._globals(start, delay)
            if self.fit_delay:
                q0[7] = delay = self._delay_grid(start, self._win(q0, win), win.x0)
            # States that fit the start best: a fair "before", and a start the joint fit
            # need not waste evaluations on.
            shift = np.array([0.0, self._offset_of(q0)])
            in_model_frame = replace(self._win(q0, win), y=win.y + shift, x0=win.x0 + np.concatenate([shift, [0.0, 0.0]]))
            x_start = fit_window_states(start, in_model_frame, in_model_frame.x0, L, free, iterations=START_ITERATIONS,
                                   delay=self._delay_of(q0))
            s0 = x_start[:, free]
            begun.append((name, start, q0, s0, self._window_residuals(q0, s0, win)))
        if self.law is not None and len(begun) > 1:
            # A replayed closed loop is smooth in rho: the start that fits best already is
            # the one to refine (each start costs a whole fit of hundreds of windows).
            begun = [min(begun, key=lambda b: float(np.sum(np.where(np.isfinite(b[4]), b[4], np.inf) ** 2)))]
        count[1] = budget * len(begun)
        # The cost is in squared radians: the prior's information is scaled by the residual
        # variance of the best start's fit, as the data's own weight would be.
        self._prior = prior_in_theta(self.prior, self._held(), min(float(np.mean(b[4] ** 2)) for b in begun))
        return begun

    def _solve_start(self, begun, win: Windows, budget: int, count: list) -> dict:
        """The fit from one start, trimmed and finished again when windows are far off: its outcome."""
        name, start, q0, s0, before = begun
        W = win.count
        f_scale = self.f_scale if self.f_scale is not None else robust_scale(before)
        solve = self._solve_schur if self.solver == "schur" else (
            lambda q, s, w, f, b, c, keep=None: refine_scipy.solve(self, q, s, w, f, b))
        out = solve(q0, s0, win, f_scale, budget, count)
        keep = None
        if (self.trim or self.loss != "linear") and self.solver == "schur" and out["converged"]:
            # Soft-L1 bounds a ruined window's pull but does not remove it: windows far
            # beyond the rest are trimmed (kept at a token weight, so their states stay
            # fitted), and the knee set from the start's errors, too wide once the
            # model fits, is set again from the fitted ones; then finish from there.
            outlying = outlying_windows(out["r"]) if self.trim else np.zeros(W, bool)
            tight = f_scale if self.f_scale is not None or self.loss == "linear" else robust_scale(
                out["r"][~outlying])
            if outlying.any() or tight < 0.5 * f_scale:
                f_scale = tight
                keep = np.where(outlying, 1e-8, 1.0)
                second = solve(out["q"], out["s"], win, f_scale, budget, count, keep)
                second["nfev"] += out["nfev"]
                second["njev"] += out["njev"]
                out = second
        out.update(name=name, start=start, before=before, f_scale=f_scale, keep=keep,
                   cost_before=loss_and_weights(before, self.loss, f_scale)[0])
        return out

    def _keep(self, best: dict, outcomes: list, win: Windows, warnings: list):
        """Record the kept fit ``best`` (attributes of the class); returns its ``(q, s, keep)``."""
        q, s = best["q"], best["s"]
        W, L = win.count, win.length
        self.rho0_ = best["start"]
        self.start_ = best["name"]
        self.starts_ = [{"name": o["name"], "cost_before": finite_or_none(0.5 * np.sum(o["before"] ** 2)),
                         "cost": finite_or_none(0.5 * np.sum(o["r"] ** 2)), "verdict": o["verdict"]} for o in outcomes]
        self.fit_before_ = fit_stats(best["before"].reshape(W, L, 2), win)
        self.rho_ = theta_to_rho(q[:7])
        self.x0_ = self._states(q, s, win)
        self.fit_after_ = fit_stats(best["r"].reshape(W, L, 2), win)
        self.nfev_, self.njev_ = int(best["nfev"]), int(best["njev"])
        self.converged_ = bool(best["converged"])
        self.verdict_ = str(best["verdict"])
        self.windows_ = W
        self.samples_ = win.samples
        self.window_s_ = L * win.dt
        self.f_scale_ = None if self.loss == "linear" else float(best["f_scale"])
        keep = best["keep"]
        self.trimmed_ = [] if keep is None else [
            {"segment": win.names[i], "t_start": float(win.starts[i] * win.dt)} for i in np.flatnonzero(keep < 1)]
        if self.trimmed_:
            places = ", ".join(f"{t['segment']} at {t['t_start']:.3g} s" for t in self.trimmed_[:5])
            more = f" and {len(self.trimmed_) - 5} more" if len(self.trimmed_) > 5 else ""
            warnings.append(f"{len(self.trimmed_)} of {W} windows fit far worse than the rest and were left out "
                            f"(a dropped sample or a bump?): {places}{more}")
        return q, s, keep

    def to_dict(self) -> dict:
        """The refinement as JSON-ready data (the ``refine`` object of ``identify --json``)."""
        return refinement_dict(self)

"""Windows of the logs, and their simulation as one batch.

The output-error refinement (:mod:`rip_cli.identify.refine`) and the validation by prediction
(:mod:`rip_cli.identify.prediction`) both cut each log segment into consecutive windows of a few
tenths of a second and simulate every window from its own initial state with (9-6)/(9-7):

* :func:`cut_windows` lays the windows of all segments out for one batch
  (:class:`Windows`): initial states (angles measured, velocities a Savitzky-Golay
  estimate), the voltage over each window, the commands before it that an input delay
  reaches back to, and the measured angles to compare with;
* :func:`simulate_windows` steps any number of copies of those windows together, each
  with its own rho, initial state and delay;
* :func:`fit_window_states` fits each window's initial state (the model held fixed) with
  the one Levenberg-Marquardt solver (:mod:`rip_cli.identify.levenberg_marquardt`).

Normalised error used throughout (NRMSE): RMSE of an angle divided by the RMS of that
angle's motion *within* the windows, ``y(t) - y(t_window_start)``, pooled over all
windows. 0 is a perfect fit; 1 is no better than predicting that nothing moves. Pooling
the normaliser keeps a quiet window from dividing by zero and makes an arm that drifts
over several turns no easier to "fit" than one that stays put.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np

from rip_cli.core.checks import check_segments, check_window, finite_or_none, spans_window, window_steps
from rip_cli.core.errors import InputError
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.identify.differentiate import SavitzkyGolay
from rip_cli.identify.levenberg_marquardt import levenberg_marquardt
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controllers import Controller
from rip_cli.loop.feedback import ExcitedFeedback, controller_estimate
from rip_cli.loop.integrate import default_substeps
from rip_cli.loop.law import LawReplay, LinearLaw, law_or_feedback
from rip_cli.loop.registry import feedback_controller, known_input_controller

#: Fewest samples a window may hold: below this the two free velocities of a window
#: are fitted to almost nothing.
MIN_WINDOW_SAMPLES = 10
ANGLES = ("alpha", "beta")
#: Largest input delay the refinement estimates and the validation accepts [samples
#: beyond the segments' shift], and the commands before each window kept (one more).
REFINE_MAX_DELAY = 4.0
HISTORY = int(REFINE_MAX_DELAY) + 1
#: Longest RK4 step of the refinement [s] and its fewest substeps per sample (so the
#: switch of a fractional delay's split hold falls inside a sample). Over its 0.5 s
#: windows of QUBE logs at 125 Hz, 2 ms steps differ from 0.25 ms ones by 6e-5 rad RMS
#: (1.7e-3 rad at worst), far below an encoder count (3.1e-3 rad), and move the refined
#: rho by under 1 % of its standard error, at half the cost of 1 ms steps.
REFINE_MAX_STEP = 2e-3
REFINE_MIN_SUBSTEPS = 2
#: Largest angle error [rad] a residual may report (see :func:`finite_residuals`).
MAX_RESIDUAL = 1e3


@dataclass
class Windows:
    """All windows of some segments, laid out for one batch.

    ``x0`` (W, 4) initial states (angles measured, velocities estimated); ``v`` (L, W)
    logged voltage over each window; ``history`` (H, W) the commands the motor saw in
    the H samples before each window (what a delay reaches back to; with a feedback,
    ``v - K (x - x_ref) - v0`` on the estimated states); ``y`` (W, L, 2) measured angles
    at the L samples after each start; ``motion`` (2,) pooled RMS of ``y - y(start)``
    per angle.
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
    history: np.ndarray | None = None
    #: The logged controller acting inside the simulated windows, one interface for both
    #: kinds (``take(idx, steps)`` gives the batch's controller): a controller file's law
    #: replayed (:class:`~rip_cli.loop.law.LawReplay`) or a feedback on the simulated state
    #: (:class:`FeedbackWindows`); None: the logged voltage drives the windows open loop.
    #: It holds its own inputs, as cut: only windows with none inside have their ``v``
    #: rebuilt (the hidden controller's, :class:`LoggedInputs`).
    inside: "LawReplay | FeedbackWindows | None" = None
    v_max: float | None = None
    skipped: list = field(default_factory=list)
    logged: LoggedInputs | None = None

    @property
    def count(self) -> int:
        return self.x0.shape[0]

    @property
    def samples(self) -> int:
        """Angle samples compared (per angle)."""
        return self.count * self.length


@dataclass(frozen=True)
class FeedbackWindows:
    """A feedback acting on the simulated state of every window, the logged voltage its excitation.

    As :meth:`rip_cli.loop.law.LawReplay.take`, :meth:`take` gives the controller of a
    batch of window copies: ``v[k] - K (x - x_ref) - v0`` on the true state
    (:class:`~rip_cli.loop.feedback.ExcitedFeedback`, ``reads = "state"``).

    Attributes
    ----------
    feedback : LinearLaw
    v : ndarray, shape (L, W)
        The logged voltage over each window [V].
    """

    feedback: LinearLaw
    v: np.ndarray

    def take(self, idx, steps: int | None = None) -> ExcitedFeedback:
        steps = self.v.shape[0] if steps is None else steps
        return cast(ExcitedFeedback, feedback_controller(self.feedback, self.v[:steps][:, idx], reads="state").controller)


class LoggedInputs:
    """What rebuilds the windows' input for any hidden controller (``cut_windows`` with ``logged_feedback``).

    Under a controller that acted on its readings, the voltage the motor saw is a function
    of the log and of the controller alone: ``v - K (x_hat - x_ref) - v0`` clamped to
    ``v_max``, ``x_hat`` the readings with their rates filtered at the cut-off
    (:func:`rip_cli.loop.feedback.controller_estimate`). The refinement that estimates that
    controller (docs/contract.md, "closed-loop logs") rebuilds the windows' voltage and
    history from here for each trial of its gains, offset and cut-off.

    Parameters
    ----------
    used : list of (Segment, ndarray of int)
        Each windowed segment and its windows' first samples.
    length : int
        Samples per window.
    dt : float
        Sample time [s].
    about : str
        The controller's reference (``upright`` or ``hanging``).
    v_max : float, optional
        The amplifier's clamp [V].
    """

    def __init__(self, used, length: int, dt: float, about: str, v_max: float | None):
        self.used = list(used)
        self.length = int(length)
        self.dt = float(dt)
        self.about = about
        self.v_max = v_max
        self._rates: dict = {}

    def _estimates(self, cutoff: float) -> list:
        # The filter is the costly part and a Jacobian asks for one cut-off many times.
        if cutoff not in self._rates:
            if len(self._rates) > 4:
                self._rates.clear()
            self._rates[cutoff] = [controller_estimate(seg.alpha, seg.beta, self.dt, cutoff) for seg, _ in self.used]
        return self._rates[cutoff]

    def inputs(self, K, v0: float, cutoff: float) -> tuple[np.ndarray, np.ndarray]:
        """The windows' voltage ``v`` (L, W) and ``history`` (H, W) [V] under gains ``K`` (4,) [V/rad,
        V s/rad], offset ``v0`` [V] and rates' cut-off ``cutoff`` [Hz]."""
        feedback = LinearLaw.from_feedback(np.asarray(K, float), about=self.about, v0=float(v0))
        v, history = [], []
        for (seg, begin), x_hat in zip(self.used, self._estimates(float(cutoff))):
            seen = feedback.applied(np.asarray(seg.v, dtype=float), x_hat)
            if self.v_max is not None:
                seen = np.clip(seen, -self.v_max, self.v_max)
            v.append(seen[begin[:, None] + np.arange(self.length)[None, :]].T)
            history.append(seen[np.clip(begin[:, None] + np.arange(-HISTORY, 0)[None, :], 0, None)].T)
        return np.concatenate(v, axis=1), np.concatenate(history, axis=1)


def common_sample_time(segments, purpose: str) -> float:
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


def refine_substeps(dt: float) -> int:
    """RK4 substeps per sample of the refinement: steps of at most :data:`REFINE_MAX_STEP`,
    at least :data:`REFINE_MIN_SUBSTEPS`."""
    return max(REFINE_MIN_SUBSTEPS, math.ceil(dt / REFINE_MAX_STEP - 1e-9))


def _window_samples(window: float, dt: float, purpose: str) -> int:
    window = check_window(window, f"{purpose}: the window")
    length = window_steps(window, dt)
    if length < MIN_WINDOW_SAMPLES:
        raise InputError(
            f"{purpose}: a window of {window:g} s holds {length} samples of {dt:g} s; "
            f"it needs at least {MIN_WINDOW_SAMPLES}"
        )
    return length


def cut_windows(segments, window: float, substeps, purpose: str, controller: LinearLaw | None = None, v_max=None,
                 logged_feedback: float | None = None, settle_cutoff: float | None = None) -> Windows:
    """Cut every segment into consecutive windows of ``window`` seconds.

    The windows cover every sample: ``ceil((n - 1) / L)`` windows of ``L`` steps, their
    starts spread evenly from the first sample to the last start that fits, so
    neighbours share a boundary sample or overlap by a few samples. Initial velocities
    are a Savitzky–Golay estimate, only a starting point for the fits that follow.

    ``controller`` is the controller that ran (one type for every kind,
    :class:`rip_cli.loop.law.LinearLaw`). A feedback (no rates' filter of its own) acts on
    a state. With ``logged_feedback`` (the logging controller's velocity cut-off [Hz]) it
    acted on what that controller computed from the logged readings
    (:func:`rip_cli.loop.feedback.controller_estimate`): the voltage the motor saw is then
    known from the log, ``v - K (x_hat - x_ref) - v0`` clamped to ``v_max``, and is the
    windows' input (no feedback inside the simulation). The first
    :meth:`~rip_cli.core.velocity_filter.VelocityFilter.settle_samples` of each segment, while the filter's unknown
    start decays, are not windowed; a segment left shorter than a window is skipped
    (named in ``skipped``). Without it, the feedback acts on the simulated state.

    A controller with its own rates' filter (a controller file's law) makes each window
    replay the closed loop: the law acts on the simulated angles with the logged
    references and feedforward, its rates' filter started from the logged past
    (:meth:`~rip_cli.loop.law.LinearLaw.replay`); the logged voltage is only the history a
    delay reaches back to. Windows start once that filter has settled from the log's start.

    ``settle_cutoff`` [Hz] (default ``logged_feedback``) sets how long the filter is given to
    settle: lower when that cut-off is only the start of its estimate. With
    ``logged_feedback`` the windows keep what rebuilds their input for another controller
    (``logged``, :class:`LoggedInputs`).
    """
    segments = list(segments) if segments is not None else []
    dt = common_sample_time(segments, purpose)
    length = _window_samples(window, dt, purpose)
    if substeps is None:
        substeps = default_substeps(dt)
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise InputError(f"{purpose}: substeps must be a whole number >= 1, got {substeps!r}")
    diff = SavitzkyGolay.for_signal(dt)
    law, _ = law_or_feedback(controller)
    logged = controller is not None and logged_feedback is not None and law is None
    first = 0
    if law is not None:
        first = law.settle_samples()
    if logged:
        first = VelocityFilter.from_cutoff(cast(float, logged_feedback if settle_cutoff is None else settle_cutoff),
                                           dt).settle_samples()
    x0: Any  # the windows' starts and angles: lists, then arrays
    y: Any
    x0, v, y, names, starts, history, skipped, used = [], [], [], [], [], [], [], []
    for seg in segments:
        n = len(seg.alpha)
        if (logged or law is not None) and not spans_window(n - first, window, dt):
            skipped.append(seg.name)
            continue
        if not spans_window(n, window, dt):
            raise InputError(
                f"{seg.name}: {n} samples ({n * dt:.4g} s) are shorter than one window of {window:g} s "
                f"({length + 1} samples) for {purpose}; use a shorter window or a longer log"
            )
        angles = np.stack([seg.alpha, seg.beta], axis=-1)
        # Enough windows to cover the whole segment, spread evenly: neighbours overlap
        # by less than a window / count instead of a tail of up to a window being lost.
        count = -(-(n - 1 - first) // length)
        begin = first + (np.round(np.linspace(0, n - 1 - first - length, count)).astype(int) if count > 1
                         else np.zeros(1, int))
        if n >= 2 * diff.edge(dt) + 1:
            rates = diff.d(angles, dt, 1)
        else:
            rates = np.concatenate([np.diff(angles, axis=0), np.diff(angles, axis=0)[-1:]]) / dt
        states = np.concatenate([angles, rates], axis=1)
        x0.append(states[begin])
        volts = np.asarray(seg.v, dtype=float)
        # What the motor saw: a delay reaches back before each window. Before the log
        # began, its first command is taken to have been held.
        seen = _motor_voltage(seg, dt, states, controller, logged_feedback if logged else None, v_max)
        idx = begin[:, None] + np.arange(length)[None, :]
        v.append((seen if logged else volts)[idx].T)
        y.append(angles[idx + 1])
        back = np.clip(begin[:, None] + np.arange(-HISTORY, 0)[None, :], 0, None)
        history.append(seen[back].T)
        names += [seg.name] * count
        starts.append(begin)
        used.append((seg, begin))
    if not x0:
        raise InputError(f"{purpose}: no segment spans one window of {window:g} s after the first {first} samples "
                         "(the controller's velocity filter settling); use a shorter window or longer logs")
    x0 = np.concatenate(x0)
    y = np.concatenate(y)
    motion = np.sqrt(np.mean((y - x0[:, None, :2]) ** 2, axis=(0, 1)))
    volts_all = np.concatenate(v, axis=1)
    inside: LawReplay | FeedbackWindows | None = None
    if law is not None:
        inside = law.replay(used, length)
    elif controller is not None and not logged:
        inside = FeedbackWindows(controller, volts_all)
    return Windows(
        dt=dt, length=length, substeps=int(substeps), x0=x0, v=volts_all, y=y,
        motion=motion, names=names, starts=np.concatenate(starts), history=np.concatenate(history, axis=1),
        inside=inside, v_max=None if logged else v_max, skipped=skipped,
        logged=LoggedInputs(used, length, dt, cast(LinearLaw, controller).about, v_max) if logged else None,
    )


def _motor_voltage(seg, dt: float, states, controller: LinearLaw | None, logged_cutoff: float | None,
                   v_max: float | None) -> np.ndarray:
    """The voltage (n,) [V] the motor saw during ``seg`` (sampled every ``dt`` s), clamped to ``v_max`` when given.

    A controller with its own rates' filter (a controller file's law) rebuilds it from the
    readings (or the log holds it); a feedback acted on the controller's estimate at
    ``logged_cutoff`` [Hz] (:func:`rip_cli.loop.feedback.controller_estimate`) when that is
    given, else on ``states`` (n, 4); with no controller, the log's voltage is what the motor saw.
    """
    volts = np.asarray(seg.v, dtype=float)
    if controller is None:
        seen = volts
    elif controller.own_filter:
        seen = volts if controller.voltage == "applied" else controller.commanded(seg)
    else:
        x = states if logged_cutoff is None else controller_estimate(seg.alpha, seg.beta, dt, logged_cutoff)
        seen = controller.applied(volts, x)
    return seen if v_max is None else np.clip(seen, -v_max, v_max)


def simulate_windows(rho, x0, win: Windows, steps: int | None = None, delay=None, idx=None) -> np.ndarray:
    """Simulated angles (N, steps, 2) of a batch of N window copies.

    Copy ``i`` is window ``idx[i]`` (default: the windows in order, repeated) started
    from ``x0[i]`` with ``rho`` (N, 7) or (7,) and input delay ``delay`` (N,), a float
    or None (none) [samples]; the window's feedback, if any, acts on the simulated state.
    """
    steps = win.length if steps is None else steps
    x0 = np.atleast_2d(x0)
    if idx is None:
        idx = np.arange(x0.shape[0]) % win.count
    controller: Controller = (known_input_controller(win.v[:steps][:, idx]).controller if win.inside is None
                              else win.inside.take(idx, steps))
    plain = delay is None and win.inside is None and win.v_max is None
    loop = ClosedLoop.ideal(win.dt, controller, v_max=win.v_max, substeps=win.substeps)
    history = None if plain else cast(np.ndarray, win.history)[:, idx]
    if getattr(controller, "reads", None) == "nothing":
        # Driven in one go: the run's trajectory is the states themselves, not a copy.
        out = loop.run(rho, x0, steps, delay=delay, history=history).states()
        return np.transpose(out[1:, :, :2], (1, 0, 2))
    # A law in the loop: keep the two angles of every sample as it runs, not the states,
    # readings, commands and saturation of every copy (all a recorded run keeps, then
    # copies again into its states): a fifth of the memory for a Jacobian's batch.
    angles = np.empty((steps + 1, x0.shape[0], 2))

    def keep(k, x, *_):
        angles[k] = x[:, :2]

    run = loop.run(rho, x0, steps, delay=delay, history=history, record=False, monitor=keep)
    angles[steps] = cast(np.ndarray, run.x_end)[:, :2]
    if run.diverged.any():  # as LoopResult.states: NaN from where a copy diverged
        diverged_at = cast(np.ndarray, run.diverged_at)
        angles[(np.arange(steps + 1)[:, None] >= diverged_at[None, :]) & run.diverged[None, :]] = np.nan
    return np.transpose(angles[1:], (1, 0, 2))


def finite_residuals(r: np.ndarray) -> np.ndarray:
    """Angle errors ``r`` [rad] bounded by :data:`MAX_RESIDUAL`, non-finite ones at the bound.

    A diverging trial (a wild step, a model that runs off) must give a large but finite
    cost, so that the solver shrinks its step instead of overflowing.
    """
    return np.clip(np.where(np.isfinite(r), r, MAX_RESIDUAL), -MAX_RESIDUAL, MAX_RESIDUAL)


def fit_window_states(rho, win: Windows, x0: np.ndarray, steps: int, free=(2, 3), iterations: int = 12,
                      delay=None, idx=None) -> np.ndarray:
    """Least-squares initial states of every window copy, the model held fixed.

    The one Levenberg-Marquardt solver (:func:`rip_cli.identify.levenberg_marquardt.levenberg_marquardt`)
    on the windows' angle errors over the first ``steps`` samples, with no globals: the
    windows' ``f × f`` problems are solved together, their Jacobian by forward differences
    with one perturbed copy of every window per free state (``f N`` plants in one batch).

    Parameters
    ----------
    rho : ndarray (7,) or (N, 7)
    win : Windows
    x0 : ndarray (N, 4)
        Starting states.
    steps : int
        Samples of each window the states are fitted to.
    free : tuple of int
        Indices of the state entries fitted (2, 3 = the velocities).
    iterations : int
        Most steps tried (each one batch simulation of the N copies).
    delay : float or ndarray (N,), optional
        Input delay of each copy [samples].
    idx : ndarray (N,) of int, optional
        Window of each copy (default: all windows, in order).

    Returns
    -------
    ndarray, shape (N, 4)
        ``x0`` with its free entries fitted.
    """
    N, f = x0.shape[0], len(free)
    x = np.array(x0, dtype=float)
    if f == 0:
        return x
    idx = np.arange(N) % win.count if idx is None else np.asarray(idx)
    free = list(free)
    rho = np.asarray(rho, dtype=float)
    rho_f = rho if rho.ndim == 1 else np.tile(rho, (f, 1))
    delay_f = delay if delay is None or np.ndim(delay) == 0 else np.tile(np.asarray(delay, float), f)
    idx_f = np.tile(idx, f)
    y = win.y[idx, :steps].reshape(N, -1)

    def states(s):
        out = x.copy()
        out[:, free] = s
        return out

    def residuals(q, s):
        sim = simulate_windows(rho, states(s), win, steps, delay, idx).reshape(N, -1)
        with np.errstate(all="ignore"):
            return finite_residuals(sim - y)

    def jacobian(q, s, r):
        h = 1e-6 * np.maximum(1.0, np.abs(s))
        batch = np.tile(states(s), (f, 1))
        for j, i in enumerate(free):
            batch[j * N:(j + 1) * N, i] += h[:, j]
        sim = simulate_windows(rho_f, batch, win, steps, delay_f, idx_f).reshape(f, N, -1)
        with np.errstate(all="ignore"):
            Js = np.moveaxis((finite_residuals(sim - y[None]) - r[None]) / h.T[:, :, None], 0, -1)
        return np.zeros((N, Js.shape[1], 0)), np.where(np.isfinite(Js), Js, 0.0)

    solution = levenberg_marquardt(residuals, jacobian, np.zeros(0), x[:, free], max_nfev=iterations + 1)
    return states(solution.s)


def window_rmse(residual: np.ndarray) -> np.ndarray:
    """RMSE of each window and angle, shape (W, 2); inf where the simulation diverged."""
    with np.errstate(all="ignore"):
        rmse = np.sqrt(np.mean(residual**2, axis=1))
    return np.where(np.isfinite(rmse), rmse, np.inf)


def nrmse_of(rmse: np.ndarray, win: Windows) -> np.ndarray:
    with np.errstate(all="ignore"):
        return np.where(win.motion > 0, rmse / win.motion, np.inf)


def fit_stats(residual: np.ndarray, win: Windows) -> dict:
    """RMSE [rad] and NRMSE of each angle pooled over all windows; residual (W, L, 2)."""
    rmse = np.sqrt(np.mean(window_rmse(residual) ** 2, axis=0))
    nrmse = nrmse_of(rmse, win)
    out = {}
    for i, angle in enumerate(ANGLES):
        out[f"{angle}_rmse"] = finite_or_none(rmse[i])
        out[f"{angle}_nrmse"] = finite_or_none(nrmse[i])
    return out

"""Effects beyond the seed's seven rho, fitted and judged by closed-loop replay.

The seed's model (9-6)/(9-7) has seven rho. A real QUBE-Servo 2 has more: dry friction on
the arm, an amplifier and motor whose voltage lags the command, a command that reaches the
motor a fraction of a sample late, encoders that read whole counts. This module replays a
controller's closed loop over windows of logs (as :func:`rip_cli.identify.replay.replay_fit`
does, docs/contract.md, "Closed-loop validation") on a model with any of these effects, so
that each can be fitted by the same replay and judged on held-out windows:

* ``coulomb_v`` [V]: Coulomb friction on the arm in volts of motor input, the smoothed
  sign of :func:`rip_cli.loop.integrate.rk4_step`;
* ``lag_ms`` [ms]: a first-order lag between the voltage commanded and the voltage that
  drives the motor (its electrical time constant, or the amplifier's), integrated exactly
  over each RK4 substep, so any lag (0 included) is stable;
* ``delay`` [samples]: a fractional input delay (the substep schedule of
  :func:`rip_cli.loop.integrate.substep_weights`);
* ``bias_v`` [V]: a constant voltage added to the motor's (the amplifier's offset, or a
  constant torque on the arm in volts: a cable's, a tilted base's);
* ``spring_v`` [V/rad]: a torque on the arm restoring it to alpha = 0, in volts of motor
  input per radian (a cable's stiffness: the ``a31``, ``a41`` that (9-18) holds at zero);
* ``quantized``: the controller reads the simulated angles in whole encoder counts, as the
  rig's did (no parameter);

and a free linear plant: ``A``'s rows 3 and 4 and ``B``'s (the companion structure of
(9-18)), ten numbers, sampled by zero-order hold.

:func:`fit_replay` fits any of these by least squares on the replay's residuals
(``(y_sim - y) / |y - mean y|`` per angle, every sample of every window), the Jacobian by
forward differences, every perturbed model stepped in the same batch as the others.

It lives beside :file:`bench_fidelity.py`, its one user: these effects are what the bench
measures, not options of ``rip identify`` (tests/bench/test_fidelity_effects.py checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from rip_cli.core.errors import InputError
from rip_cli.identify.differentiate import SavitzkyGolay
from rip_cli.identify.replay import REPLAY_START_S
from rip_cli.loop.integrate import DIVERGED_RATE, default_substeps, rk4_step, split_delay, substep_weights

#: Commands before a window a delay may reach back to [samples].
HISTORY = 4


@dataclass(eq=False)
class ReplayWindows:
    """Windows of logs cut for closed-loop replay, to simulate many models on.

    Attributes
    ----------
    dt : float
        Sample time [s].
    length : int
        Samples per window.
    x0 : ndarray (W, 4)
        Logged state at each window's start (angles as logged, Savitzky-Golay rates).
    y : ndarray (W, L, 2)
        Logged angles at the L samples after each start [rad].
    history : ndarray (HISTORY, W)
        Voltage the motor saw over the samples before each start, the last one just before [V].
    replay : rip_cli.loop.law.LawReplay
        The law with each window's references, feedforward and filter state.
    names : list of str
        Log of each window.
    step : ndarray (2,)
        Encoder resolution of each angle [rad] (for ``quantized``).
    zero : ndarray (W,)
        Pendulum zero offset of each window's log [rad], added to a model's own
        ``beta_offset`` (default 0; :func:`log_zeros` estimates one per log).
    """

    dt: float
    length: int
    x0: np.ndarray
    y: np.ndarray
    history: np.ndarray
    replay: object
    names: list
    step: np.ndarray
    zero: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        self.zero = np.asarray(self.zero, dtype=float)
        if self.zero.size == 0:
            self.zero = np.zeros(self.count)

    @property
    def count(self) -> int:
        return int(self.x0.shape[0])

    @property
    def spread(self) -> np.ndarray:
        """RMS of ``y - mean y`` of each angle over all windows (2,) [rad]: the fit's scale."""
        return np.sqrt(np.mean((self.y - self.y.mean(axis=(0, 1))) ** 2, axis=(0, 1)))

    @classmethod
    def cut(cls, segments, law, window: float, start: float = REPLAY_START_S, cpr: float = 2048.0,
            zeros=None) -> "ReplayWindows":
        """Consecutive windows of ``window`` s from ``start`` in each segment, as :func:`replay_fit` cuts them.

        ``zeros`` (one per segment, [rad]) are the logs' own pendulum zero offsets (:func:`log_zeros`).

        Raises
        ------
        InputError
            No segment holds a window.
        """
        segments = list(segments)
        if not segments:
            raise InputError("closed-loop replay needs at least one log")
        dt = segments[0].dt
        length = int(round(window / dt))
        first = max(int(round(start / dt)), HISTORY)
        zeros = np.zeros(len(segments)) if zeros is None else np.asarray(zeros, dtype=float)
        cuts, zero = [], []
        for seg, offset in zip(segments, zeros, strict=True):
            if (starts := np.arange(first, len(seg) - length, length)).size:
                cuts.append((seg, starts))
                zero.append(np.full(starts.size, offset))
        if not cuts:
            raise InputError(f"closed-loop replay: no log holds a window of {window:g} s after {start:g} s")
        x0, y, history = [], [], []
        for seg, starts in cuts:
            rates = SavitzkyGolay.for_signal(dt).d(seg.angles, dt, 1)
            x0.append(np.concatenate([seg.angles, rates], axis=1)[starts])
            y.append(seg.angles[starts[:, None] + np.arange(1, length + 1)[None, :]])
            seen = np.asarray(seg.v, float) if law.voltage == "applied" else law.commanded(seg)
            history.append(seen[starts[:, None] + np.arange(-HISTORY, 0)[None, :]].T)
        steps = [seg.alpha_step for seg, _ in cuts[:1]] + [seg.beta_step for seg, _ in cuts[:1]]
        step = np.array([s if s else 2 * math.pi / cpr for s in steps])
        return cls(dt=dt, length=length, x0=np.concatenate(x0), y=np.concatenate(y),
                   history=np.concatenate(history, axis=1), replay=law.replay(cuts, length),
                   names=[seg.name for seg, starts in cuts for _ in starts], step=step, zero=np.concatenate(zero))

    def score(self, predicted: np.ndarray) -> np.ndarray:
        """Fit [%] of each angle (2,) of ``predicted`` (W, L, 2), pooled over windows (as :func:`replay_fit`)."""
        predicted = np.where(np.isfinite(predicted), predicted, 1e3)
        err = np.sqrt(np.sum((predicted - self.y) ** 2, axis=(0, 1)))
        return 100.0 * (1.0 - err / np.sqrt(np.sum((self.y - self.y.mean(axis=(0, 1))) ** 2, axis=(0, 1))))


def simulate_effects(rho, win: ReplayWindows, *, coulomb_v=0.0, lag_ms=0.0, delay=0.0, bias_v=0.0, spring_v=0.0,
                     beta_offset=0.0, quantized: bool = False, substeps: int | None = None) -> np.ndarray:
    """Replay the closed loop on ``P`` models with effects over every window of ``win``.

    Parameters
    ----------
    rho : array_like (P, 7) or (7,)
        (P is the largest count of models any argument gives; the others broadcast.)
    win : ReplayWindows
    coulomb_v, lag_ms, delay, bias_v, spring_v : float or array_like (P,)
        The effects of each model (see the module) [V, ms, samples, V, V/rad].
    beta_offset : float or array_like (P,)
        Pendulum zero offset of each model [rad]: true beta = logged beta + offset (the
        model's, as identify estimates it; :func:`rip_cli.identify.replay.replay_windows`).
    quantized : bool
        The law reads the simulated angles in whole counts of ``win.step``.
    substeps : int, optional
        RK4 steps per sample (default: steps of at most 1 ms).

    Returns
    -------
    ndarray (P, W, L, 2)
        Simulated angles at the samples of ``win.y``, in the log's frame (offset taken
        off) [rad]; a plant whose rates pass
        :data:`~rip_cli.loop.integrate.DIVERGED_RATE` is frozen where it was.
    """
    rho = np.atleast_2d(np.asarray(rho, dtype=float))
    n_models = max(rho.shape[0], *(np.size(p) for p in (coulomb_v, lag_ms, delay, bias_v, spring_v, beta_offset)))
    rho = np.broadcast_to(rho, (n_models, 7))
    n_win, length = win.count, win.length
    n = n_models * n_win
    substeps = default_substeps(win.dt) if substeps is None else int(substeps)
    h = win.dt / substeps

    def per_plant(value):
        return np.repeat(np.broadcast_to(np.asarray(value, dtype=float), (n_models,)), n_win)

    r = tuple(per_plant(rho[:, k]) for k in range(7))
    coulomb = per_plant(coulomb_v)
    bias = per_plant(bias_v)
    spring = per_plant(spring_v)
    tau = np.maximum(per_plant(lag_ms) * 1e-3, 1e-12)
    decay = np.exp(-h / tau)
    share = tau / h * (1.0 - decay)  # the lagged voltage's mean over a substep, per unit of its gap
    whole, fraction = split_delay(per_plant(delay))
    if whole.max() >= HISTORY - 1:
        raise InputError(f"closed-loop replay: an input delay below {HISTORY - 1} samples, got {whole.max()}")
    weights = substep_weights(fraction, substeps)  # (substeps, n)
    idx = np.tile(np.arange(n_win), n_models)
    law = win.replay.take(idx)  # type: ignore[attr-defined]  # a LawReplay
    offset = per_plant(beta_offset) + np.tile(win.zero, n_models)
    # The controller read the logged angle, true - offset: its error is the true angle's
    # against the reference moved by the offset.
    law.r = law.r + np.stack([np.zeros(n), offset], axis=-1)[None]
    seen = np.empty((HISTORY + length, n))
    seen[:HISTORY] = win.history[:, idx]
    columns = np.arange(n)
    state = tuple(win.x0[idx, i] + (offset if i == 1 else 0.0) for i in range(4))
    motor = seen[HISTORY - 1].copy()  # the lagged voltage starts where the logged one was
    friction = (coulomb, np.tanh) if np.any(coulomb) else None
    mode = law.initial_mode(win.x0[idx])
    out = np.empty((length, n, 2))
    with np.errstate(all="ignore"):
        for k in range(length):
            reading = np.stack(state, axis=-1)
            if quantized:
                # Whole counts of the logged angles (true - offset).
                reading[:, 0] = np.round(reading[:, 0] / win.step[0]) * win.step[0]
                reading[:, 1] = np.round((reading[:, 1] - offset) / win.step[1]) * win.step[1] + offset
            u, mode = law.command(k, reading, mode)
            seen[HISTORY + k] = np.where(np.isnan(u), 0.0, u)
            new = seen[HISTORY + k - whole, columns]
            old = seen[HISTORY + k - whole - 1, columns]
            before = state
            for j in range(substeps):
                drive = weights[j] * old + (1.0 - weights[j]) * new
                # The spring's torque held at the substep's start (it moves by ~1e-4 of itself in 1 ms).
                applied = drive + (motor - drive) * share + bias - spring * state[0]
                motor = drive + (motor - drive) * decay
                a, b, ad, bd = state
                state = rk4_step(r, a, b, ad, bd, applied, h, np.sin, np.cos, friction)
            bad = ~(np.maximum(np.abs(state[2]), np.abs(state[3])) <= DIVERGED_RATE)
            if bad.any():
                state = (np.where(bad, before[0], state[0]), np.where(bad, before[1], state[1]),
                         np.where(bad, 0.0, state[2]), np.where(bad, 0.0, state[3]))
            out[k, :, 0], out[k, :, 1] = state[0], state[1] - offset
    return np.transpose(out.reshape(length, n_models, n_win, 2), (1, 2, 0, 3))


def log_zeros(segments, head: tuple = (2.0, REPLAY_START_S)) -> np.ndarray:
    """Each log's own pendulum zero offset [rad] (S,), from its balancing-only head.

    An encoder's zero is read anew in every experiment (on the DECAR logs, the hanging rest at
    start, plus half a turn), so it moves from experiment to experiment by counts. Over the head
    ``head`` [s] (after the start's transient, before the closed-loop replay's first
    window at :data:`~rip_cli.identify.replay.REPLAY_START_S`, so nothing scored is used)
    the references and feedforward are zero and the loop balances about the true
    upright: the logged pendulum angle's mean is minus the offset (true beta = logged +
    offset).

    Raises
    ------
    InputError
        A log shorter than ``head``.
    """
    out = []
    for seg in segments:
        first, last = (int(round(t / seg.dt)) for t in head)
        if len(seg) < last or last <= first:
            raise InputError(f"{seg.name}: its pendulum zero is read from {head[0]:g} to {head[1]:g} s, "
                             f"but it holds {len(seg) * seg.dt:g} s")
        out.append(-float(np.mean(seg.beta[first:last])))
    return np.array(out)


def linear_matrices(theta) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (4, 4) and ``B`` (4,) of a free linear plant from its ten numbers.

    ``theta = [a31, a32, a33, a34, a41, a42, a43, a44, b3, b4]``: rows 3 and 4 of the
    companion structure of (9-18), rows 1 and 2 the kinematics.
    """
    theta = np.asarray(theta, dtype=float)
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2], A[3] = theta[0:4], theta[4:8]
    return A, np.array([0.0, 0.0, theta[8], theta[9]])


def simulate_linear(theta, win: ReplayWindows, beta_offset=0.0) -> np.ndarray:
    """Replay the closed loop on ``P`` free linear plants (P, 10) over every window of ``win``.

    Each plant is sampled by zero-order hold at the windows' sample time; the voltage is
    the law's, held over each sample. ``beta_offset`` (float or (P,)) [rad] is each
    plant's pendulum zero offset, as in :func:`simulate_effects`.

    Returns
    -------
    ndarray (P, W, L, 2)
        Simulated angles at the samples of ``win.y`` [rad].
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    n_models, n_win, length = theta.shape[0], win.count, win.length
    Ad = np.empty((n_models, 4, 4))
    Bd = np.empty((n_models, 4))
    for m in range(n_models):
        A, B = linear_matrices(theta[m])
        block = np.zeros((5, 5))
        block[:4, :4], block[:4, 4] = A, B
        sampled = expm(block * win.dt)
        Ad[m], Bd[m] = sampled[:4, :4], sampled[:4, 4]
    idx = np.tile(np.arange(n_win), n_models)
    Ad_plant, Bd_plant = np.repeat(Ad, n_win, axis=0), np.repeat(Bd, n_win, axis=0)
    law = win.replay.take(idx)  # type: ignore[attr-defined]  # a LawReplay
    offset = np.repeat(np.broadcast_to(np.asarray(beta_offset, dtype=float), (n_models,)), n_win) + np.tile(win.zero, n_models)
    law.r = law.r + np.stack([np.zeros(offset.size), offset], axis=-1)[None]
    x = win.x0[idx].copy()
    x[:, 1] += offset
    mode = law.initial_mode(x)
    out = np.empty((length, x.shape[0], 2))
    with np.errstate(all="ignore"):
        for k in range(length):
            u, mode = law.command(k, x, mode)
            x = np.einsum("nij,nj->ni", Ad_plant, x) + Bd_plant * np.where(np.isnan(u), 0.0, u)[:, None]
            x = np.where(np.isfinite(x) & (np.abs(x) < DIVERGED_RATE), x, 1e3)
            out[k, :, 0], out[k, :, 1] = x[:, 0], x[:, 1] - offset
    return np.transpose(out.reshape(length, n_models, n_win, 2), (1, 2, 0, 3))


@dataclass
class ReplayFitResult:
    """A model fitted by closed-loop replay (:func:`fit_replay`).

    Attributes
    ----------
    theta : ndarray (n,)
        The fitted parameters.
    fit : ndarray (2,)
        Fit [%] of alpha and beta on the fitted windows.
    nfev : int
        Batch simulations of the fitted windows (each of one model, or of all of a Jacobian's).
    converged : bool
        The least squares stopped on a tolerance, not on ``max_nfev``.
    message : str
    """

    theta: np.ndarray
    fit: np.ndarray
    nfev: int
    converged: bool
    message: str


def fit_replay(simulate, theta0, win: ReplayWindows, *, lower=None, upper=None, scale=None,
               max_nfev: int = 30) -> ReplayFitResult:
    """Fit ``theta`` so that ``simulate(theta, win)`` replays ``win``'s logged angles best.

    Parameters
    ----------
    simulate : callable
        ``simulate(theta (P, n), win) -> (P, W, L, 2)``: the replayed angles of P models.
    theta0 : array_like (n,)
        The start.
    win : ReplayWindows
        The fitted windows.
    lower, upper : array_like (n,), optional
        Bounds (default none).
    scale : array_like (n,), optional
        Typical size of each parameter: its forward-difference step is 1e-4 of it, and the
        trust region is measured in it (default ``|theta0|``, or 1 where that is 0).
    max_nfev : int
        Most evaluations of the cost.

    Returns
    -------
    ReplayFitResult
    """
    theta0 = np.asarray(theta0, dtype=float)
    scale = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0) if scale is None else np.asarray(scale, dtype=float)
    lower = np.full(theta0.shape, -np.inf) if lower is None else np.asarray(lower, dtype=float)
    upper = np.full(theta0.shape, np.inf) if upper is None else np.asarray(upper, dtype=float)
    spread = win.spread
    count = [0]
    cache: dict = {}

    def residuals(batch: np.ndarray) -> np.ndarray:
        count[0] += 1
        predicted = np.where(np.isfinite(out := simulate(batch, win)), out, 1e3)
        return ((predicted - win.y[None]) / spread).reshape(batch.shape[0], -1)

    def fun(theta):
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = residuals(theta[None])[0]
        return cache[key]

    def jac(theta):
        base = fun(theta)
        step = 1e-4 * scale
        # A step that would cross a bound goes the other way.
        step = np.where(theta + step > upper, -step, step)
        res = residuals(theta[None] + np.diag(step))
        return ((res - base[None]) / step[:, None]).T

    start = np.clip(theta0, lower, upper)
    done = least_squares(fun, start, jac=jac, bounds=(lower, upper), x_scale=scale, max_nfev=max_nfev,
                         method="trf", ftol=1e-6, xtol=1e-6, gtol=1e-8)
    best = np.asarray(done.x, dtype=float)
    predicted = simulate(best[None], win)[0]
    return ReplayFitResult(theta=best, fit=win.score(predicted), nfev=count[0], converged=bool(done.status > 0),
                           message=str(done.message))

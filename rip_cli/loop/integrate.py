"""The integrator: fixed-step RK4 of (9-6)/(9-7), the input-delay schedule, the encoders.

Every simulated run steps the same RK4 (:func:`rk4_step`), written once for floats and
for arrays, through one stepper (:class:`Stepper`: the substeps and the input-delay
schedule, per substep with :func:`substep_weights`), below the one closed loop
(:class:`rip_cli.loop.closed_loop.ClosedLoop`) through which every simulation goes: open loop
(a known input), the refinement's windows, swing-up, sweep and verify.
"""

from __future__ import annotations

import math

import numpy as np

from rip_cli.core import options
from rip_cli.plant.model import rho_accelerations

#: Longest integration step the default substeps allow [s]; at 1 ms RK4 tracks
#: DOP853 to ~1e-8 rad over 10 s of full swings of the QUBE pendulum.
MAX_DEFAULT_STEP = 1e-3


def default_substeps(sample_time: float) -> int:
    """Substeps per sample that keep the RK4 step at or below 1 ms."""
    return max(1, math.ceil(sample_time / MAX_DEFAULT_STEP - 1e-9))


def check_run_options(sample_time: float, substeps: int | None = None, velocity_cutoff: float | None = None,
                      noise_std: float = 0.0) -> int:
    """Check the options of a simulation once; return the substeps to use.

    Raises :class:`~rip_cli.core.errors.OptionError` naming the option (``substeps``,
    ``velocity_cutoff``, ``noise_std``; their flags on the command line).
    """
    substeps = default_substeps(sample_time) if substeps is None else substeps
    if velocity_cutoff is not None:
        options.VELOCITY_CUTOFF.check(velocity_cutoff)
    options.NOISE_STD.check(noise_std)
    return options.SUBSTEPS.check(substeps)


#: Velocity over which the smoothed Coulomb friction ``tanh(alpha_dot / width)`` turns [rad/s]:
#: sharp enough to act as dry friction, smooth enough for RK4 at 1 ms steps.
COULOMB_WIDTH = 0.05


def rk4_step(r, a, b, ad, bd, u, h, sin=np.sin, cos=np.cos, coulomb=None):
    """One classical RK4 step of (9-6)/(9-7) with the input ``u`` held.

    Parameters
    ----------
    r : sequence of 7 floats or arrays
        rho1…rho7.
    a, b, ad, bd : float or ndarray
        ``alpha, beta, alpha_dot, beta_dot``.
    u : float or ndarray
        Voltage held over the step [V].
    h : float
        Step [s].
    sin, cos : callables
        ``math`` functions for floats, NumPy ufuncs for arrays.
    coulomb : tuple (c, tanh) or None
        Coulomb friction on the arm, in volts of motor input: the motor's input is
        ``u - c tanh(alpha_dot / COULOMB_WIDTH)`` at every stage (a smooth sign, so the
        step stays fourth-order accurate); ``tanh`` is ``math.tanh`` or ``np.tanh``.

    Returns
    -------
    tuple of 4
        The state after the step.
    """
    hh = 0.5 * h
    if coulomb is None:
        u1 = u2 = u3 = u4 = u
    else:
        c, tanh = coulomb
        u1 = u - c * tanh(ad / COULOMB_WIDTH)
    k1a, k1b = rho_accelerations(r, b, ad, bd, u1, sin, cos)
    ad2, bd2 = ad + hh * k1a, bd + hh * k1b
    if coulomb is not None:
        u2 = u - c * tanh(ad2 / COULOMB_WIDTH)
    k2a, k2b = rho_accelerations(r, b + hh * bd, ad2, bd2, u2, sin, cos)
    ad3, bd3 = ad + hh * k2a, bd + hh * k2b
    if coulomb is not None:
        u3 = u - c * tanh(ad3 / COULOMB_WIDTH)
    k3a, k3b = rho_accelerations(r, b + hh * bd2, ad3, bd3, u3, sin, cos)
    ad4, bd4 = ad + h * k3a, bd + h * k3b
    if coulomb is not None:
        u4 = u - c * tanh(ad4 / COULOMB_WIDTH)
    k4a, k4b = rho_accelerations(r, b + h * bd3, ad4, bd4, u4, sin, cos)
    h6 = h / 6.0
    return (
        a + h6 * (ad + 2.0 * (ad2 + ad3) + ad4),
        b + h6 * (bd + 2.0 * (bd2 + bd3) + bd4),
        ad + h6 * (k1a + 2.0 * (k2a + k3a) + k4a),
        bd + h6 * (k1b + 2.0 * (k2b + k3b) + k4b),
    )


def substep_weights(fraction, substeps: int) -> np.ndarray:
    """Share of each RK4 substep during which the *previous* command still acts.

    A fractional input delay ``d = n + f`` (``0 <= f < 1``) makes the motor see the
    command of sample ``k - n - 1`` for the first ``f dt`` of sample ``k`` and that of
    sample ``k - n`` for the rest. Over substep ``j`` of ``substeps`` the input is held
    at its mean, ``w_j u_old + (1 - w_j) u_new`` with ``w_j = clip(f S - j, 0, 1)``: exact
    when ``f S`` is whole, and continuous in ``f`` (the refinement differentiates it).

    Parameters
    ----------
    fraction : float or ndarray (n_plants,)
        ``f`` in [0, 1).
    substeps : int

    Returns
    -------
    ndarray, shape (substeps,) or (substeps, n_plants)
    """
    f = np.asarray(fraction, dtype=float)
    j = np.arange(substeps, dtype=float).reshape((substeps,) + (1,) * f.ndim)
    return np.clip(f * substeps - j, 0.0, 1.0)


def split_delay(delay) -> tuple[np.ndarray, np.ndarray]:
    """Whole samples and fraction ``(n, f)`` of an input delay ``d = n + f`` in samples (>= 0)."""
    d = np.asarray(delay, dtype=float)
    whole = np.floor(d + 1e-12)
    return whole.astype(int), np.clip(d - whole, 0.0, 1.0)


def check_input_delay(delay) -> tuple[int, float]:
    """An input delay in samples (``options.INPUT_DELAY``) as ``(whole, fraction)``, or an InputError."""
    options.INPUT_DELAY.check(delay)
    whole, fraction = split_delay(delay)
    return int(whole), float(fraction)


#: Rate beyond which a plant has left the physical range [rad/s]: it is frozen (held at
#: rest where it was) rather than allowed to overflow and poison its batch.
DIVERGED_RATE = 1e4
#: Most samples between two calls of a run's progress callback (see :func:`progress_stride`).
PROGRESS_EVERY = 250


def progress_stride(n: int) -> int:
    """Samples between two progress calls in a run of ``n``: at most :data:`PROGRESS_EVERY`,
    and at least twenty calls a run, so the ~10 % progress lines of docs/contract.md
    (Every command) all appear on a short run too."""
    return max(1, min(PROGRESS_EVERY, n // 20))


class Stepper:
    """A batch of plants (9-6)/(9-7) behind one amplifier's input delay: the one stepper.

    Every run rip makes goes through :meth:`rip_cli.loop.closed_loop.ClosedLoop.run`, which steps its
    plants here: the delay schedule, the RK4 substeps and the divergence guard are
    written once.

    Each sample the loop hands over the command it issued (:meth:`step`, or all of them
    at once to :meth:`drive` when they are known in advance); with an input delay
    ``d = n + f`` (per plant, fractional) the motor sees, over sample ``k``, the command
    issued at ``k - n - 1`` for the first ``f dt`` and that of ``k - n`` after (per
    substep, :func:`substep_weights`). Commands before the first sample are ``history``
    (default 0 V: nothing was commanded before the run).

    A single plant is stepped in plain Python floats (``math.sin``), which beats NumPy on
    one state by an order of magnitude; a batch as arrays. A plant whose rates pass
    :data:`DIVERGED_RATE` (or overflow) is frozen at rest where it was, and
    :attr:`diverged_at` says from which sample.

    Parameters
    ----------
    rho : array_like, shape (n_plants, 7) or (7,)
    x0 : array_like, shape (n_plants, 4)
        True states at the first sample.
    dt : float
        Sample time [s].
    substeps : int
        RK4 steps per sample.
    delay : float or array_like (n_plants,)
        Input delay [samples, >= 0, fractional].
    history : array_like, shape (H, n_plants) or (H,), optional
        Commands issued before the first sample, the last one just before it [V].
    coulomb_v : float
        Coulomb friction on the arm in volts of motor input (see :func:`rk4_step`).

    Attributes
    ----------
    k : int
        Samples stepped so far.
    diverged_at : ndarray (n_plants,) int
        The sample from which each plant was frozen; -1 while it has not diverged.
    """

    def __init__(self, rho, x0, dt: float, substeps: int, *, delay=0.0, history=None, coulomb_v: float = 0.0):
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        n = x0.shape[0]
        rho = np.broadcast_to(np.asarray(rho, dtype=float), (n, 7))
        self.n_plants = n
        self.scalar = n == 1
        self.h = dt / substeps
        self.substeps = int(substeps)
        self.k = 0
        self.diverged_at = np.full(n, -1)
        # One plant runs on floats and math's functions, a batch on arrays and NumPy's.
        self.r: tuple
        self.state: tuple
        self._trig: tuple
        self._coulomb: tuple | None
        if self.scalar:
            self.r = tuple(float(value) for value in rho[0])
            self.state = tuple(float(value) for value in x0[0])
            self._trig = (math.sin, math.cos)
            self._coulomb = (float(coulomb_v), math.tanh) if coulomb_v else None
        else:
            self.r = tuple(np.ascontiguousarray(rho[:, k]) for k in range(7))
            self.state = tuple(x0[:, i].copy() for i in range(4))
            self._trig = (np.sin, np.cos)
            self._coulomb = (float(coulomb_v), np.tanh) if coulomb_v else None
        whole, fraction = split_delay(np.broadcast_to(np.asarray(delay, dtype=float), (n,)))
        uniform = bool(np.all(whole == whole[0]) and np.all(fraction == fraction[0]))
        self._whole = int(whole[0]) if uniform else whole
        self._plants = None if uniform else np.arange(n)
        self._depth = int(whole.max()) + 1
        # The issued commands c[k - depth] … c[k - 1]; step() appends c[k].
        past = np.zeros((self._depth, n))
        if history is not None:
            history = np.asarray(history, dtype=float)
            history = np.broadcast_to(history.reshape(history.shape[0], -1), (history.shape[0], n))
            known = min(self._depth, history.shape[0])
            if known:
                past[self._depth - known:] = history[history.shape[0] - known:]
        self._issued = [float(row[0]) for row in past] if self.scalar else list(past)
        if uniform:
            self._weights = [float(w) for w in substep_weights(float(fraction[0]), self.substeps)] if fraction[0] else None
        else:
            self._weights = list(substep_weights(fraction, self.substeps))

    @property
    def x(self) -> np.ndarray:
        """The true states now, shape (n_plants, 4)."""
        return np.reshape(np.stack(self.state, axis=-1), (self.n_plants, 4))

    def step(self, issued) -> None:
        """Advance one sample with the command issued now, ``issued`` (n_plants,) [V]."""
        issued = float(np.reshape(issued, -1)[0]) if self.scalar else np.asarray(issued, dtype=float)
        with np.errstate(all="ignore"):
            self._advance(issued)

    def drive(self, issued: np.ndarray, progress=None) -> np.ndarray:
        """Advance through commands known in advance, ``issued`` (n, n_plants) [V].

        ``progress(done, n)`` is called every :func:`progress_stride` samples and at the end.

        Returns
        -------
        ndarray, shape (n + 1, n_plants, 4)
            The states at each sample before its step, and the last one after.
        """
        n = issued.shape[0]
        every = progress_stride(n)
        out = np.empty((n + 1, self.n_plants, 4))
        with np.errstate(all="ignore"):
            if self.scalar:
                # The commands are known: the schedule reads them from one list (the
                # past ones, then these) instead of a window shifted every sample.
                past, whole = len(self._issued), self._whole
                seen = self._issued + issued[:, 0].tolist()
                rows = [self.state]
                for k in range(n):
                    i = past + k - whole
                    self._integrate(seen[i], seen[i - 1])
                    rows.append(self.state)
                    if progress is not None and k % every == 0:
                        progress(k + 1, n)
                self._issued = seen[len(seen) - self._depth:]
                out[:, 0] = rows
            else:
                out[0] = self.x
                for k in range(n):
                    self._advance(issued[k])
                    out[k + 1] = self.x
                    if progress is not None and k % every == 0:
                        progress(k + 1, n)
        if progress is not None:
            progress(n, n)
        return out

    def _advance(self, issued) -> None:
        """One sample with ``issued`` the command issued now: the motor sees the one issued
        ``whole`` samples ago (``new``), and for the fraction's share the one before (``old``)."""
        issued_list = self._issued
        issued_list.append(issued)
        if len(issued_list) > self._depth + 1:
            del issued_list[0]
        if self._plants is None:
            new, old = issued_list[-1 - self._whole], issued_list[-2 - self._whole]
        else:
            stack = np.stack(issued_list)
            new = stack[-1 - self._whole, self._plants]
            old = stack[-2 - self._whole, self._plants]
        self._integrate(new, old)

    def _integrate(self, new, old) -> None:
        """The RK4 substeps of one sample under the commands ``new`` and ``old`` (the
        fractional delay's share, :func:`substep_weights`), then the divergence guard."""
        r, h, (sin, cos), coulomb = self.r, self.h, self._trig, self._coulomb
        before = state = self.state
        try:
            if self._weights is None:
                for _ in range(self.substeps):
                    state = rk4_step(r, *state, new, h, sin, cos, coulomb)  # type: ignore[call-arg]  # state holds a, b, ad, bd
            else:
                for w in self._weights:
                    state = rk4_step(r, *state, w * old + (1.0 - w) * new, h, sin, cos, coulomb)  # type: ignore[call-arg]  # the same
        except (ValueError, OverflowError, ZeroDivisionError):
            # math.sin(inf) and float overflow raise where NumPy would return inf/nan.
            state = (math.nan,) * 4
        self.k += 1
        if self.scalar:
            if not (abs(state[2]) <= DIVERGED_RATE and abs(state[3]) <= DIVERGED_RATE):
                if self.diverged_at[0] < 0:
                    self.diverged_at[0] = self.k
                state = (before[0], before[1], 0.0, 0.0)
        elif not (np.maximum(np.abs(state[2]), np.abs(state[3])) <= DIVERGED_RATE).all():
            bad = ~(np.maximum(np.abs(state[2]), np.abs(state[3])) <= DIVERGED_RATE)
            self.diverged_at[bad & (self.diverged_at < 0)] = self.k
            state = (np.where(bad, before[0], state[0]), np.where(bad, before[1], state[1]),
                     np.where(bad, 0.0, state[2]), np.where(bad, 0.0, state[3]))
        self.state = state


def quantize(angle: np.ndarray, step: float | None) -> np.ndarray:
    """Encoder reading of ``angle``: the nearest whole count of ``step`` rad."""
    if step is None:
        return angle
    return np.round(angle / step) * step

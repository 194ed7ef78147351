"""The integrator: fixed-step RK4 of (9-6)/(9-7), the input-delay schedule, the encoders.

Every simulated run steps the same RK4 (:func:`rk4_step`), written once for floats and
for arrays, below the closed loop (:mod:`rip_cli.loop`) and the experiments
(:mod:`rip_cli.simulate`) that use it:

* :func:`integrate` — one plant, an input sequence known in advance (open loop), in
  plain Python floats, which beats NumPy on a single state by an order of magnitude;
* :func:`integrate_batch` — many plants stepped together as arrays (refinement
  windows, candidate plants);
* :meth:`rip_cli.loop.ClosedLoop.run` — many plants under a digital controller.

A fractional input delay is scheduled per substep (:func:`substep_weights`). Time is
the first axis of every result: ``(n_samples, 4)`` or ``(n_samples, n_plants, 4)``.
"""

from __future__ import annotations

import math

import numpy as np

from . import options
from .errors import SimulationDiverged
from .model import rho_accelerations

#: Longest integration step the default substeps allow [s]; at 1 ms RK4 tracks
#: DOP853 to ~1e-8 rad over 10 s of full swings of the QUBE pendulum.
MAX_DEFAULT_STEP = 1e-3


def default_substeps(sample_time: float) -> int:
    """Substeps per sample that keep the RK4 step at or below 1 ms."""
    return max(1, math.ceil(sample_time / MAX_DEFAULT_STEP - 1e-9))


def check_run_options(sample_time: float, substeps: int | None = None, velocity_cutoff: float | None = None,
                      noise_std: float = 0.0) -> int:
    """Validate the options of a simulated run once; return the substeps to use.

    Raises :class:`~rip_cli.errors.OptionError` naming the option (``substeps``,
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


def integrate(rho, x0, v, dt: float, substeps: int, delay_fraction: float = 0.0, v_before: float = 0.0,
              coulomb_v: float = 0.0) -> np.ndarray:
    """Integrate one plant over an input sequence held constant over each sample.

    Parameters
    ----------
    rho : array_like, shape (7,)
    x0 : array_like, shape (4,)
        State at ``t = 0``.
    v : array_like, shape (n,)
        Voltage the motor sees from ``[k dt, (k+1) dt)`` on [V] (whole samples of delay
        already applied).
    dt : float
        Sample time [s].
    substeps : int
        RK4 steps per sample.
    delay_fraction : float
        Fractional part of the input delay [samples, 0 <= f < 1]: ``v[k]`` only takes
        over ``f dt`` into its sample, ``v[k-1]`` acting until then (see
        :func:`substep_weights`).
    v_before : float
        The command acting before ``t = 0`` (what ``v[-1]`` would be) [V].
    coulomb_v : float
        Coulomb friction on the arm in volts of motor input (see :func:`rk4_step`).

    Returns
    -------
    ndarray, shape (n + 1, 4)
        The state at ``t = 0, dt, …, n dt``.
    """
    coulomb = (float(coulomb_v), math.tanh) if coulomb_v else None
    r = tuple(float(value) for value in np.asarray(rho, dtype=float).reshape(7))
    a, b, ad, bd = (float(value) for value in np.asarray(x0, dtype=float).reshape(4))
    h = dt / substeps
    sin, cos = math.sin, math.cos
    out = np.empty((len(v) + 1, 4))
    out[0] = a, b, ad, bd
    rows = [None] * len(v)
    weights = [float(w) for w in substep_weights(float(delay_fraction), substeps)]
    delayed = any(weights)
    previous = float(v_before)
    k = 0
    try:
        for k, u in enumerate(np.asarray(v, dtype=float).tolist()):
            if delayed:
                for w in weights:
                    a, b, ad, bd = rk4_step(r, a, b, ad, bd, w * previous + (1.0 - w) * u, h, sin, cos, coulomb)
                previous = u
            else:
                for _ in range(substeps):
                    a, b, ad, bd = rk4_step(r, a, b, ad, bd, u, h, sin, cos, coulomb)
            rows[k] = (a, b, ad, bd)
    except (ValueError, OverflowError, ZeroDivisionError):
        # math.sin(inf) and float overflow raise instead of returning inf/nan.
        raise SimulationDiverged(k * dt) from None
    if rows:
        out[1:] = rows
    if not np.all(np.isfinite(out)):
        raise SimulationDiverged(float(np.argmax(~np.isfinite(out).all(axis=1))) * dt)
    return out


def integrate_batch(rho, x0, v, dt: float, substeps: int, *, delay=None, history=None, feedback=None,
                    v_max: float | None = None, law=None) -> np.ndarray:
    """Integrate a batch of plants together, each with its own held input.

    Parameters
    ----------
    rho : array_like, shape (n_plants, 7) or (7,)
    x0 : array_like, shape (n_plants, 4)
    v : array_like, shape (n, n_plants) or (n,)
        Voltage over each sample [V]; a 1-D sequence is shared by all plants. With
        ``feedback`` it is the logged excitation, the motor seeing
        ``c[k] = v[k] - K (x[k] - x_ref) - v0`` from the *simulated* state ``x[k]``.
    dt : float
    substeps : int
    delay : float or array_like (n_plants,), optional
        Input delay [samples, >= 0, fractional]: over sample ``k`` the motor sees
        ``c[k - n - 1]`` for the first fraction ``f`` and ``c[k - n]`` after
        (``d = n + f``; per substep, see :func:`substep_weights`).
    history : array_like, shape (H, n_plants) or (H,), optional
        Commands ``c[-H] … c[-1]`` before the first sample, which a delay reaches back
        to (default: ``c[0]`` held). Needs ``H >= floor(max delay) + 1``.
    feedback : rip_cli.feedback.Feedback, optional
        An inner loop acting on the plant (see above).
    v_max : float, optional
        The amplifier's clamp [V] on the commands ``c`` (with a feedback, what the inner
        loop adds can saturate it).
    law : rip_cli.law.LawReplay, optional
        The controller that ran, replayed: ``c[k]`` is its command from the simulated
        angles (its own rates' filter, started from the logged past, and the logged
        references and feedforward); ``v`` is then unused.

    Returns
    -------
    ndarray, shape (n + 1, n_plants, 4)
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n_plants = x0.shape[0]
    rho = np.broadcast_to(np.asarray(rho, dtype=float), (n_plants, 7))
    r = tuple(np.ascontiguousarray(rho[:, k]) for k in range(7))
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:
        v = np.broadcast_to(v[:, None], (v.shape[0], n_plants))
    h = dt / substeps
    n = v.shape[0]
    out = np.empty((n + 1, n_plants, 4))
    out[0] = x0
    state = tuple(x0[:, i].copy() for i in range(4))
    if delay is None and feedback is None and v_max is None and law is None:
        for k in range(n):
            u = v[k]
            for _ in range(substeps):
                state = rk4_step(r, *state, u, h)
            out[k + 1] = np.stack(state, axis=-1)
        return out

    whole, fraction = split_delay(np.zeros(n_plants) if delay is None else np.broadcast_to(delay, (n_plants,)))
    depth = int(whole.max()) + 1
    if history is None:
        history = np.zeros((0, n_plants))
    history = np.asarray(history, dtype=float)
    if history.ndim == 1:
        history = np.broadcast_to(history[:, None], (history.shape[0], n_plants))
    # Commands c[-depth] … c[n-1] as issued (index depth + k is sample k); before the
    # history given, the first known command is taken to have been held.
    commands = np.empty((depth + n, n_plants))
    known = min(depth, history.shape[0])
    commands[depth - known:depth] = history[history.shape[0] - known:]
    weights = substep_weights(fraction, substeps)  # (substeps, n_plants)
    uniform = bool(np.all(whole == whole[0]))
    plants = np.arange(n_plants)
    if feedback is not None:
        K, x_ref, v0 = feedback.K, feedback.x_ref, feedback.v0
    if law is not None:
        filt = law.start()
    for k in range(n):
        if law is not None:
            with np.errstate(all="ignore"):
                c, filt = law.step(k, state, filt)
        elif feedback is None:
            c = v[k]
        else:
            with np.errstate(all="ignore"):
                wrapped = np.remainder(state[1] - x_ref[1] + np.pi, 2 * np.pi) - np.pi
                c = v[k] - (K[0] * (state[0] - x_ref[0]) + K[1] * wrapped + K[2] * (state[2] - x_ref[2])
                            + K[3] * (state[3] - x_ref[3])) - v0
        if v_max is not None:
            c = np.clip(c, -v_max, v_max)
        commands[depth + k] = c
        if k == 0 and known < depth:
            commands[:depth - known] = commands[depth - known] if known else c
        if uniform:
            new = commands[depth + k - whole[0]]
            old = commands[depth + k - whole[0] - 1]
        else:
            new = commands[depth + k - whole, plants]
            old = commands[depth + k - whole - 1, plants]
        for j in range(substeps):
            w = weights[j]
            state = rk4_step(r, *state, w * old + (1.0 - w) * new, h)
        out[k + 1] = np.stack(state, axis=-1)
    return out


def quantize(angle: np.ndarray, step: float | None) -> np.ndarray:
    """Encoder reading of ``angle``: the nearest whole count of ``step`` rad."""
    if step is None:
        return angle
    return np.round(angle / step) * step

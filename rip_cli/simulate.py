"""Simulation of the rig: fixed-step RK4, zero-order-hold input, actuator and encoders.

Three entry points share one RK4 step (:func:`rk4_step`), written once for floats and
for arrays:

* :func:`integrate` — one plant, an input sequence known in advance (open loop), in
  plain Python floats, which beats NumPy on a single state by an order of magnitude;
* :func:`integrate_batch` — many plants stepped together as arrays (refinement
  windows, candidate plants);
* :meth:`rip_cli.loop.ClosedLoop.run` — many plants under a digital controller as it
  runs on hardware: quantized encoders, velocities from filtered differences, a
  sample-and-hold controller, saturation and input delay.

Time is the first axis of every result: ``(n_samples, 4)`` or ``(n_samples, n_plants, 4)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .defaults import AMPLITUDE_V, BAND_HZ, EXCITATION, HANGING_REST, NOISE_STD, SEED, SIMULATE_DURATION_S, SQUARE_FREQUENCY_HZ
from .errors import InputError, SimulationDiverged
from .loop import VELOCITY_CUTOFF_HZ, LoopResult, velocity_filter_coefficient  # noqa: F401  (importable from here)
from .model import rho_accelerations
from .rig import Actuator, Rig, Sensors
from .validation import parse_state  # noqa: F401  (kept importable from here)

EXCITATIONS = ("multisine", "chirp", "prbs", "step", "square", "zero")
#: Longest integration step the default substeps allow [s]; at 1 ms RK4 tracks
#: DOP853 to ~1e-8 rad over 10 s of full swings of the QUBE pendulum.
MAX_DEFAULT_STEP = 1e-3
#: Most samples in one run (a day at 1 kHz is 8.6e7).
MAX_SAMPLES = 100_000_000


def default_substeps(sample_time: float) -> int:
    """Substeps per sample that keep the RK4 step at or below 1 ms."""
    return max(1, math.ceil(sample_time / MAX_DEFAULT_STEP - 1e-9))


#: Most RK4 steps per sample: beyond it a run costs hours and gains no accuracy.
MAX_SUBSTEPS = 1000


def check_run_options(sample_time: float, substeps: int | None = None, velocity_cutoff: float | None = None,
                      noise_std: float = 0.0) -> int:
    """Validate the options of a simulated run once; return the substeps to use.

    Raises :class:`InputError` naming the option (``--substeps``, ``--velocity-cutoff``,
    ``--noise-std``).
    """
    substeps = default_substeps(sample_time) if substeps is None else substeps
    if isinstance(substeps, bool) or int(substeps) != substeps or not 1 <= substeps <= MAX_SUBSTEPS:
        raise InputError(f"--substeps must be at least 1 and at most {MAX_SUBSTEPS}, got {substeps}")
    if velocity_cutoff is not None and not (math.isfinite(velocity_cutoff) and velocity_cutoff > 0):
        raise InputError(f"--velocity-cutoff must be a positive frequency (Hz), got {velocity_cutoff:g}")
    if not (math.isfinite(noise_std) and noise_std >= 0):
        raise InputError(f"--noise-std must be zero or positive, got {noise_std:g}")
    return int(substeps)


def rk4_step(r, a, b, ad, bd, u, h, sin=np.sin, cos=np.cos):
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

    Returns
    -------
    tuple of 4
        The state after the step.
    """
    hh = 0.5 * h
    k1a, k1b = rho_accelerations(r, b, ad, bd, u, sin, cos)
    ad2, bd2 = ad + hh * k1a, bd + hh * k1b
    k2a, k2b = rho_accelerations(r, b + hh * bd, ad2, bd2, u, sin, cos)
    ad3, bd3 = ad + hh * k2a, bd + hh * k2b
    k3a, k3b = rho_accelerations(r, b + hh * bd2, ad3, bd3, u, sin, cos)
    ad4, bd4 = ad + h * k3a, bd + h * k3b
    k4a, k4b = rho_accelerations(r, b + h * bd3, ad4, bd4, u, sin, cos)
    h6 = h / 6.0
    return (
        a + h6 * (ad + 2.0 * (ad2 + ad3) + ad4),
        b + h6 * (bd + 2.0 * (bd2 + bd3) + bd4),
        ad + h6 * (k1a + 2.0 * (k2a + k3a) + k4a),
        bd + h6 * (k1b + 2.0 * (k2b + k3b) + k4b),
    )


def integrate(rho, x0, v, dt: float, substeps: int) -> np.ndarray:
    """Integrate one plant over an input sequence held constant over each sample.

    Parameters
    ----------
    rho : array_like, shape (7,)
    x0 : array_like, shape (4,)
        State at ``t = 0``.
    v : array_like, shape (n,)
        Voltage applied over ``[k dt, (k+1) dt)`` [V].
    dt : float
        Sample time [s].
    substeps : int
        RK4 steps per sample.

    Returns
    -------
    ndarray, shape (n + 1, 4)
        The state at ``t = 0, dt, …, n dt``.
    """
    r = tuple(float(value) for value in np.asarray(rho, dtype=float).reshape(7))
    a, b, ad, bd = (float(value) for value in np.asarray(x0, dtype=float).reshape(4))
    h = dt / substeps
    sin, cos = math.sin, math.cos
    out = np.empty((len(v) + 1, 4))
    out[0] = a, b, ad, bd
    rows = [None] * len(v)
    k = 0
    try:
        for k, u in enumerate(np.asarray(v, dtype=float).tolist()):
            for _ in range(substeps):
                a, b, ad, bd = rk4_step(r, a, b, ad, bd, u, h, sin, cos)
            rows[k] = (a, b, ad, bd)
    except (ValueError, OverflowError, ZeroDivisionError):
        # math.sin(inf) and float overflow raise instead of returning inf/nan.
        raise SimulationDiverged(k * dt) from None
    if rows:
        out[1:] = rows
    if not np.all(np.isfinite(out)):
        raise SimulationDiverged(float(np.argmax(~np.isfinite(out).all(axis=1))) * dt)
    return out


def integrate_batch(rho, x0, v, dt: float, substeps: int) -> np.ndarray:
    """Integrate a batch of plants together, each with its own held input.

    Parameters
    ----------
    rho : array_like, shape (n_plants, 7) or (7,)
    x0 : array_like, shape (n_plants, 4)
    v : array_like, shape (n, n_plants) or (n,)
        Voltage over each sample [V]; a 1-D sequence is shared by all plants.
    dt : float
    substeps : int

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
    out = np.empty((v.shape[0] + 1, n_plants, 4))
    out[0] = x0
    state = tuple(x0[:, i].copy() for i in range(4))
    for k in range(v.shape[0]):
        u = v[k]
        for _ in range(substeps):
            state = rk4_step(r, *state, u, h)
        out[k + 1] = np.stack(state, axis=-1)
    return out


# --------------------------------------------------------------------------------------
# Excitation signals


def excitation(
    kind: str,
    n: int,
    dt: float,
    amplitude: float = AMPLITUDE_V,
    seed: int = SEED,
    band: tuple[float, float] = BAND_HZ,
    frequency: float = SQUARE_FREQUENCY_HZ,
) -> np.ndarray:
    """An open-loop voltage sequence, shape ``(n,)`` [V].

    Parameters
    ----------
    kind : {"multisine", "chirp", "prbs", "step", "square", "zero"}
        ``multisine``: random-phase sines on the grid ``1/(n dt)`` inside ``band``,
        scaled to peak ``amplitude``; ``chirp``: logarithmic sweep across ``band``;
        ``prbs``: maximum-length sequence, each bit held for ``1/(2 band[1])``;
        ``step``: ``amplitude`` from 10 % of the run (at most 1 s) on; ``square``:
        square wave at ``frequency``; ``zero``: nothing.
    n, dt : number of samples and sample time [s].
    amplitude : peak voltage [V].
    seed : random seed for the multisine phases and the PRBS.
    band : (f_low, f_high) [Hz].
    frequency : square-wave frequency [Hz].
    """
    if not (math.isfinite(amplitude) and 0 <= amplitude <= 1e3):
        raise InputError(f"--amplitude must be a voltage from 0 to 1000 V, got {amplitude:g}")
    t = np.arange(n) * dt
    duration = n * dt
    f_lo, f_hi = band
    if not (0 < f_lo < f_hi):
        raise InputError(f"--band must be two frequencies 0 < low < high, got {f_lo:g},{f_hi:g}")
    rng = np.random.default_rng(seed)
    if kind == "zero":
        return np.zeros(n)
    if kind == "step":
        return np.where(t >= min(1.0, 0.1 * duration), amplitude, 0.0)
    if kind == "square":
        if not frequency > 0:
            raise InputError(f"--frequency must be positive, got {frequency:g}")
        return amplitude * np.where(np.floor(2 * frequency * t) % 2 == 0, 1.0, -1.0)
    if kind == "chirp":
        from scipy.signal import chirp

        return amplitude * chirp(t, f0=f_lo, t1=max(duration, dt), f1=f_hi, method="logarithmic")
    if kind == "multisine":
        f0 = 1.0 / duration
        harmonics = np.arange(max(1, math.ceil(f_lo / f0)), math.floor(f_hi / f0) + 1)
        if harmonics.size == 0:
            harmonics = np.array([max(1, round(f_lo / f0))])
        # Thin the grid to at most 40 lines so each carries real power.
        harmonics = harmonics[np.unique(np.linspace(0, harmonics.size - 1, min(40, harmonics.size)).round().astype(int))]
        phases = rng.uniform(0, 2 * np.pi, harmonics.size)
        signal = np.sin(2 * np.pi * f0 * np.outer(t, harmonics) + phases).sum(axis=1)
        peak = np.max(np.abs(signal))
        return amplitude * signal / peak if peak > 0 else signal
    if kind == "prbs":
        from scipy.signal import max_len_seq

        hold = max(1, round(1.0 / (2 * f_hi * dt)))
        bits = math.ceil(n / hold)
        nbits = max(4, min(20, math.ceil(math.log2(bits + 1))))
        state = rng.integers(0, 2, nbits)
        state[0] = 1  # an all-zero register would emit zeros forever
        seq = max_len_seq(nbits, state=state)[0]
        seq = np.resize(seq, bits)
        return amplitude * (2.0 * np.repeat(seq, hold)[:n] - 1.0)
    raise InputError(f"unknown excitation '{kind}' (expected one of: {', '.join(EXCITATIONS)}, or a CSV file of t,v)")


def replay(data: bytes, where: str, n: int | None, dt: float) -> np.ndarray:
    """Resample a ``t,v`` CSV onto the sample grid by zero-order hold.

    ``n`` is the number of samples wanted (``None``: as long as the file).
    """
    from .logs import check_time, numeric_column, read_csv_bytes

    frame = read_csv_bytes(data, where)
    t = numeric_column(frame, "t", where)
    v = numeric_column(frame, "v", where)
    check_time(t, where, rel_tol=np.inf)
    if n is None:
        n = max(1, int(round((t[-1] - t[0]) / dt)) + 1)
    grid = t[0] + np.arange(n) * dt
    index = np.clip(np.searchsorted(t, grid + 1e-9 * dt, side="right") - 1, 0, t.size - 1)
    return v[index]


# --------------------------------------------------------------------------------------
# Sensors and actuator


def quantize(angle: np.ndarray, step: float | None) -> np.ndarray:
    """Encoder reading of ``angle``: the nearest whole count of ``step`` rad."""
    if step is None:
        return angle
    return np.round(angle / step) * step


# --------------------------------------------------------------------------------------
# One simulated experiment, as `rip simulate` runs it


@dataclass
class Simulation:
    """A simulated encoder log and what produced it."""

    t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    v: np.ndarray
    saturated: np.ndarray
    x: np.ndarray
    rig_name: str
    excitation: str
    closed_loop: bool
    #: What the run found worth saying (e.g. gains designed for another sample time).
    warnings: list[str] = field(default_factory=list)
    #: (n,) int8: the controller's mode at each sample, for a controller with modes.
    mode: np.ndarray | None = None

    def columns(self) -> dict[str, np.ndarray]:
        """The log's columns in the order of docs/contract.md: ``t, alpha, beta, v``, then ``mode``
        for a controller with modes (a swing-up)."""
        columns = {"t": self.t, "alpha": self.alpha, "beta": self.beta, "v": self.v}
        if self.mode is not None:
            columns["mode"] = self.mode
        return columns

    def to_dict(self) -> dict:
        dt = float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0
        return {
            "rig": self.rig_name,
            "excitation": self.excitation,
            "closed_loop": self.closed_loop,
            "samples": int(self.t.size),
            "sample_time": dt,
            "duration": float(self.t.size * dt),
            "alpha_range": [float(self.alpha.min()), float(self.alpha.max())],
            "beta_range": [float(self.beta.min()), float(self.beta.max())],
            "v_range": [float(self.v.min()), float(self.v.max())],
            "saturation_time": float(self.saturated.sum() * dt),
            "saturation_fraction": float(self.saturated.mean()),
            **({} if self.mode is None else _mode_summary(self.mode, dt)),
        }


def _mode_summary(mode: np.ndarray, dt: float) -> dict:
    """Time in each mode, the switches, and when the last mode began [s]."""
    changes = np.flatnonzero(np.diff(mode.astype(np.int16)) != 0) + 1
    return {
        "modes": {str(int(m)): float((mode == m).sum() * dt) for m in np.unique(mode)},
        "mode_switches": [[float(k * dt), int(mode[k])] for k in changes],
        "final_mode": int(mode[-1]) if mode.size else None,
        "final_mode_since": float(changes[-1] * dt) if changes.size else 0.0,
    }


def n_samples(duration: float, dt: float) -> int:
    """Samples in a run of ``duration`` seconds at ``dt``; at least two, or an error."""
    if not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration must be a positive number of seconds, got {duration:g}")
    n = int(round(duration / dt))
    if n < 2:
        raise InputError(f"--duration {duration:g} s is shorter than two samples of {dt:g} s")
    if n > MAX_SAMPLES:
        raise InputError(
            f"--duration {duration:g} s at {dt:g} s per sample is {n:.3g} samples; rip runs at most {MAX_SAMPLES:.0e}"
        )
    return n


def simulate_rig(
    rig: Rig,
    duration: float = SIMULATE_DURATION_S,
    v: np.ndarray | None = None,
    excitation_name: str = EXCITATION,
    x0=HANGING_REST,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = NOISE_STD,
    seed: int = SEED,
    K=None,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    progress: Callable[[int, int], None] | None = None,
    *,
    controller=None,
    gains_dt: float | None = None,
    gains_delay: int | None = None,
) -> Simulation:
    """Simulate one experiment on ``rig`` and read it through its encoders.

    Open loop (``K`` and ``controller`` None): ``v`` is the commanded voltage, shape
    ``(n,)``; the amplifier clamps it to ``±v_max`` and delays it. Closed loop: the
    :class:`~rip_cli.loop.ClosedLoop` of the rig with ``controller`` (default
    ``u = -K x_hat``), and ``v`` is ignored; ``gains_dt``/``gains_delay`` (what the gains
    were designed for) are checked against the rig, and a mismatch lands in
    ``Simulation.warnings``.

    Returns
    -------
    Simulation
        ``n = round(duration / sample_time)`` samples at ``t = 0, dt, …``.
    """
    sensors: Sensors = rig.require("sensors", "simulate")
    actuator: Actuator = rig.actuator or Actuator()
    dt = sensors.sample_time
    n = n_samples(duration, dt)
    rho = rig.plant.rho()
    x0 = np.asarray(x0, dtype=float)
    rng = np.random.default_rng(seed)

    if K is not None or controller is not None:
        from .loop import ClosedLoop

        loop = ClosedLoop.from_rig(
            rig, K if controller is None else controller, gains_dt=gains_dt, gains_delay=gains_delay,
            velocity_cutoff=velocity_cutoff, substeps=substeps, quantized=quantized, noise_std=noise_std,
            purpose="simulate", require_actuator=False,
        )
        result = loop.run(rho, x0[None, :], n, seed=seed, progress=progress)
        return Simulation(
            t=result.t, alpha=result.measured[:, 0, 0], beta=result.measured[:, 0, 1], v=result.v[:, 0],
            saturated=result.saturated[:, 0], x=result.x[:, 0], rig_name=rig.name,
            excitation="closed-loop", closed_loop=True, warnings=list(loop.warnings),
            mode=None if result.mode is None else result.mode[:, 0],
        )

    substeps = check_run_options(dt, substeps, velocity_cutoff, noise_std)

    v = np.asarray(v, dtype=float)[:n]
    if v.size < n:
        v = np.concatenate([v, np.full(n - v.size, v[-1] if v.size else 0.0)])
    command = np.clip(v, -actuator.v_max, actuator.v_max)
    applied = np.concatenate([np.zeros(actuator.delay), command])[:n]
    x = integrate(rho, x0, applied[:-1], dt, substeps)
    angles = x[:, :2]
    if noise_std > 0:
        angles = angles + rng.normal(0.0, noise_std, angles.shape)
    steps = (sensors.alpha_step, sensors.beta_step) if quantized else (None, None)
    return Simulation(
        t=np.arange(n) * dt,
        alpha=quantize(angles[:, 0], steps[0]),
        beta=quantize(angles[:, 1], steps[1]),
        v=command,
        saturated=command != v,
        x=x,
        rig_name=rig.name,
        excitation=excitation_name,
        closed_loop=False,
    )


def simulate_experiment(
    rig: Rig,
    *,
    duration: float = SIMULATE_DURATION_S,
    excitation_name: str = EXCITATION,
    amplitude: float = AMPLITUDE_V,
    band: tuple[float, float] = BAND_HZ,
    frequency: float = SQUARE_FREQUENCY_HZ,
    seed: int = SEED,
    x0=HANGING_REST,
    substeps: int | None = None,
    gains=None,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    quantized: bool = True,
    noise_std: float = NOISE_STD,
    progress: Callable[[int, int], None] | None = None,
) -> Simulation:
    """The experiment ``rip simulate`` runs: the command's one core call.

    Parameters
    ----------
    rig : Rig
    excitation_name : str
        One of :data:`EXCITATIONS`, or a CSV file of ``t,v`` to replay (zero-order hold).
    amplitude, band, frequency, seed
        Of the excitation (:func:`excitation`).
    gains : path, optional
        A ``rip.gains/1`` artefact: the loop is closed with its ``K`` (the excitation is
        not used) and the gains' sample time and delay are checked against the rig. Gains
        with a swing-up (``design --swing-up``) run the whole swing-up controller, and the
        log gets a ``mode`` column.
    x0, substeps, velocity_cutoff, quantized, noise_std, progress
        As in :func:`simulate_rig`.

    Raises
    ------
    InputError
        An unknown excitation, an unreadable replay file or gains artefact, options out of range.
    """
    from pathlib import Path

    from .artefacts import load_gains, read_input_bytes
    from .loop import gains_timing

    sensors: Sensors = rig.require("sensors", "simulate")
    dt = sensors.sample_time
    n = n_samples(duration, dt)
    K = gains_dt = gains_delay = v = controller = None
    if gains is not None:
        K, _, artefact = load_gains(gains)
        gains_dt, gains_delay = gains_timing(artefact)
        from .swingup import load_swingup

        found = load_swingup(artefact)
        if found is not None:
            # Gains with a swing-up run the whole controller: swing, catch and balance.
            from .swingup import SwingUpController

            controller = SwingUpController(K, *found)
    elif excitation_name in EXCITATIONS:
        v = excitation(excitation_name, n, dt, amplitude, seed, tuple(band), frequency)
    elif excitation_name.lower().endswith(".csv") or Path(excitation_name).is_file():
        v = replay(read_input_bytes(excitation_name, "replay file"), f"replay file {excitation_name}", n, dt)
    else:
        raise InputError(
            f"--excitation: unknown excitation '{excitation_name}' "
            f"(expected one of: {', '.join(EXCITATIONS)}, or a CSV file of t,v)"
        )
    return simulate_rig(
        rig, duration, v=v, excitation_name=excitation_name, x0=x0, substeps=substeps, quantized=quantized,
        noise_std=noise_std, seed=seed, K=K, velocity_cutoff=velocity_cutoff, progress=progress,
        controller=controller, gains_dt=gains_dt, gains_delay=gains_delay,
    )

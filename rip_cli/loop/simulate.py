"""Simulation of the rig: excitations, the open-loop experiment, encoders and dropouts.

The integrator (RK4, the delay schedule, the encoders' quantization) is
:mod:`rip_cli.loop.integrate`; the closed loop is :class:`rip_cli.loop.closed_loop.ClosedLoop`.
Time is the first axis of every result: ``(n_samples, 4)`` or ``(n_samples, n_plants, 4)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, cast

import numpy as np

from rip_cli.artefacts.gains import gains_argument
from rip_cli.artefacts.rho import load_rho_artefact, loop_input_delay
from rip_cli.core import options
from rip_cli.core.defaults import (
    AMPLITUDE_V,
    BAND_HZ,
    COULOMB_NM,
    DROPOUTS,
    EXCITATION,
    FEEDBACK_V0_V,
    HANGING_REST,
    NOISE_STD,
    SEED,
    SIMULATE_DURATION_S,
    SIMULATED_FEEDBACK_ABOUT,
    SQUARE_FREQUENCY_HZ,
    VELOCITY_CUTOFF_HZ,
)
from rip_cli.core.errors import InputError, SimulationDiverged
from rip_cli.core.inputs import read_input_bytes
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.feedback import from_artefact
from rip_cli.loop.law import LinearLaw
from rip_cli.loop.registry import LoopController, feedback_controller, known_input_controller, load_controller_source
from rip_cli.plant.rig import Rig, Sensors

EXCITATIONS = ("multisine", "chirp", "prbs", "step", "square", "zero")
#: Most samples in one run (a day at 1 kHz is 8.6e7).
MAX_SAMPLES = 100_000_000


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
    amplitude = options.AMPLITUDE.check(amplitude)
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
        frequency = options.SQUARE_FREQUENCY.check(frequency)
        return amplitude * np.where(np.floor(2 * frequency * t) % 2 == 0, 1.0, -1.0)
    # scipy.signal is imported only by the two excitations that use it: it costs 0.9 s and
    # 75 MiB of start-up that every other simulate would pay (README, "Import policy").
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
        hold = max(1, round(1.0 / (2 * f_hi * dt)))
        bits = math.ceil(n / hold)
        nbits = max(4, min(20, math.ceil(math.log2(bits + 1))))
        state = rng.integers(0, 2, nbits)
        state[0] = 1  # an all-zero register would emit zeros forever
        from scipy.signal import max_len_seq

        seq = max_len_seq(nbits, state=state)[0]
        seq = np.resize(seq, bits)
        return amplitude * (2.0 * np.repeat(seq, hold)[:n] - 1.0)
    raise InputError(f"unknown excitation '{kind}' (expected one of: {', '.join(EXCITATIONS)}, or a CSV file of t,v)")


def read_excitation(data: bytes, where: str, n: int | None, dt: float) -> np.ndarray:
    """An excitation file: resample a ``t,v`` CSV onto the sample grid by zero-order hold.

    ``n`` is the number of samples wanted (``None``: as long as the file).
    """
    # Imported here: the CSV reader brings pandas (0.25 s), which verify, importing
    # this module for its sample counts, never needs (README, "Import policy").
    from rip_cli.core.csvtable import check_time, numeric_column, read_csv_bytes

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
# One simulated experiment, as `rip simulate` runs it


@dataclass(frozen=True)
class DropoutPlan:
    """Runs of samples a logger lost, its time column left regular.

    Attributes
    ----------
    at : ndarray of int, shape (count,)
        Index in the written log of the first sample after each gap (ascending).
    lengths : ndarray of int, shape (count,)
        Samples lost in each gap.
    """

    at: np.ndarray
    lengths: np.ndarray

    @property
    def total(self) -> int:
        return int(np.sum(self.lengths))

    def keep(self, n_run: int) -> np.ndarray:
        """Mask (n_run,) of the simulated samples the log keeps."""
        keep = np.ones(n_run, dtype=bool)
        before = np.concatenate([[0], np.cumsum(self.lengths)[:-1]]).astype(int)
        for at, lost, earlier in zip(self.at, self.lengths, before):
            keep[at + earlier: at + earlier + lost] = False
        return keep

    def to_list(self) -> list[dict]:
        return [{"at_sample": int(a), "lost": int(m)} for a, m in zip(self.at, self.lengths)]


#: Samples lost in one simulated dropout: "about ten" on the real logger.
DROPOUT_LENGTHS = (5, 12)


def plan_dropouts(n: int, count: int, seed: int = 0, lengths: tuple[int, int] = DROPOUT_LENGTHS) -> DropoutPlan:
    """``count`` gaps at random places of an ``n``-sample log (none within 5 % of its ends).

    Raises :class:`InputError` (``--dropouts``) when the log is too short for them.
    """
    count = options.DROPOUTS.check(count)
    if count == 0:
        return DropoutPlan(np.zeros(0, int), np.zeros(0, int))
    margin = max(2, n // 20)
    room = n - 2 * margin
    spacing = 2 * lengths[1]
    if room < count * spacing:
        raise InputError(
            f"--dropouts {count}: a log of {n} samples has room for at most {max(room // spacing, 0)} gaps "
            f"(each at least {spacing} samples from the next)"
        )
    rng = np.random.default_rng([seed, 9])
    # Sorted draws with a fixed spacing added: distinct, ordered, never adjacent.
    slots = np.sort(rng.choice(room - count * spacing + count, count, replace=False))
    at = margin + slots + spacing * np.arange(count) - np.arange(count)
    return DropoutPlan(at.astype(int), rng.integers(lengths[0], lengths[1] + 1, count))


def random_state(seed: int = 0, n: int | None = None) -> np.ndarray:
    """A state mid-swing: ``alpha`` within ±1 rad, ``beta`` anywhere, rates of a few rad/s.

    ``beta_dot`` up to ±12 rad/s sends a QUBE pendulum over the top now and then, as on
    a real log that starts without waiting for rest. Shape (4,), or (n, 4) for ``n`` states.
    """
    rng = np.random.default_rng([seed, 4])
    size = 1 if n is None else n
    x = np.stack([rng.uniform(-1.0, 1.0, size), rng.uniform(-math.pi, math.pi, size),
                  rng.normal(0.0, 2.0, size), rng.uniform(-12.0, 12.0, size)], axis=-1)
    return x[0] if n is None else x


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
    dropouts: DropoutPlan | None = None
    #: The feedback acting on the motor (``--feedback``, or a model's inner loop).
    feedback: LinearLaw | None = None
    coulomb: float = COULOMB_NM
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
            "x0": [float(value) for value in self.x[0]],
            "dropouts": self.dropouts.to_list() if self.dropouts is not None else [],
            "hidden_feedback": None if self.feedback is None else {
                "K": [float(k) for k in self.feedback.K], "about": self.feedback.about, "v0": self.feedback.v0},
            "coulomb_nm": float(self.coulomb),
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
    options.DURATION.check(duration)
    if duration / dt > 10 * MAX_SAMPLES:  # before int(): 1e308 s is no integer count of samples
        raise InputError(
            f"--duration {duration:g} s at {dt:g} s per sample is {duration / dt:.3g} samples; rip runs at most "
            f"{MAX_SAMPLES:.0e}"
        )
    n = int(round(duration / dt))
    if n < 2:
        raise InputError(f"--duration {duration:g} s is shorter than two samples of {dt:g} s")
    if n > MAX_SAMPLES:
        raise InputError(
            f"--duration {duration:g} s at {dt:g} s per sample is {n:.3g} samples; rip runs at most {MAX_SAMPLES:.0e}"
        )
    return n


#: How a log is described by the kind of controller that ran (rip_cli.loop.registry).
RUN_NAMES = {"known input": "{excitation}", "feedback": "{excitation} + hidden feedback",
             "inner loop": "closed-loop + inner loop"}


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
    controller: LoopController | None = None,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    progress: Callable[[int, int], None] | None = None,
    *,
    input_delay: float | None = None,
    coulomb: float = COULOMB_NM,
    dropouts: DropoutPlan | None = None,
    rho=None,
) -> Simulation:
    """Simulate one experiment on ``rig`` and read it through its encoders.

    Every run is the rig's :class:`~rip_cli.loop.closed_loop.ClosedLoop`. Open loop (``controller``
    None) replays ``v``, the commanded voltage of shape ``(n,)``, through the amplifier's
    clamp and delay. Otherwise ``controller`` (from :mod:`rip_cli.loop.registry`) runs, and a
    ``feedback`` adds ``v`` (the log then holds ``v`` only); the timing it was designed
    for is checked against the rig, and a mismatch lands in ``Simulation.warnings``.

    ``input_delay`` [samples, fractional] replaces the rig's ``actuator.delay``: with
    ``d = n + f`` the motor sees the command of sample ``k - n - 1`` for the first
    ``f dt`` of sample ``k`` and that of ``k - n`` after (per RK4 substep, see
    :func:`rip_cli.loop.integrate.substep_weights`).
    Real-log effects (see docs/contract.md, "closed-loop logs"):

    coulomb : float
        Coulomb friction torque on the arm [N m] (smoothed, see
        :func:`rip_cli.loop.integrate.rk4_step`).
    dropouts : DropoutPlan, optional
        Samples the logger loses; the time column stays regular. The run is
        ``dropouts.total`` samples longer so that ``n`` samples are written, and ``v``
        should cover them.
    rho : array_like (7,), optional
        The plant to simulate (an identified one); default the rig's.

    Returns
    -------
    Simulation
        ``n = round(duration / sample_time)`` samples at ``t = 0, dt, …``.

    Raises
    ------
    SimulationDiverged
        The plant left the physical range.
    """
    sensors: Sensors = rig.require("sensors", "simulate")
    dt = sensors.sample_time
    n = n_samples(duration, dt)
    rho = rig.plant.rho() if rho is None else np.asarray(rho, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    coulomb = options.COULOMB.check(coulomb)
    # A torque in (9-3) is a voltage k/R times smaller in (9-6): c = T_c R / k.
    coulomb_v = coulomb * rig.plant.R / rig.plant.k if coulomb else 0.0
    n_run = n + (dropouts.total if dropouts is not None else 0)
    keep = dropouts.keep(n_run) if dropouts is not None else slice(None)
    if controller is None:
        controller = known_input_controller(_held(v, n_run))
    loop = ClosedLoop.from_rig(
        rig, controller.controller, gains_dt=controller.gains_dt, gains_delay=controller.gains_delay,
        velocity_cutoff=controller.velocity_cutoff(dt, velocity_cutoff), substeps=substeps, quantized=quantized,
        noise_std=noise_std, purpose="simulate", require_actuator=False, input_delay=input_delay,
        coulomb_v=coulomb_v,
    )
    result = loop.run(rho, x0[None, :], n_run, seed=seed, progress=progress)
    if result.diverged[0]:
        raise SimulationDiverged(float(cast(np.ndarray, result.diverged_at)[0]) * dt)
    # A feedback adding an excitation logs the excitation only; every other run its commands.
    logged_v = _held(cast(Any, controller.controller).v, n_run) if controller.kind == "feedback" else result.v[:, 0]
    return Simulation(
        t=np.arange(n) * dt, alpha=result.measured[keep, 0, 0], beta=result.measured[keep, 0, 1],
        v=logged_v[keep], saturated=result.saturated[keep, 0], x=result.x[keep, 0], rig_name=rig.name,
        excitation=RUN_NAMES.get(controller.kind, "closed-loop").format(excitation=excitation_name),
        closed_loop=controller.kind != "known input", warnings=list(loop.warnings),
        mode=None if result.mode is None else result.mode[keep, 0], dropouts=dropouts,
        feedback=controller.feedback, coulomb=coulomb,
    )


def _held(v, n: int) -> np.ndarray:
    """``v`` cut or held at its last value to ``n`` samples."""
    v = np.asarray(v if v is not None else np.zeros(0), dtype=float)[:n]
    if v.size < n:
        v = np.concatenate([v, np.full(n - v.size, v[-1] if v.size else 0.0)])
    return v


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
    input_delay: float | None = None,
    feedback: str | None = None,
    feedback_about: str = SIMULATED_FEEDBACK_ABOUT,
    feedback_v0: float = FEEDBACK_V0_V,
    coulomb: float = COULOMB_NM,
    dropouts: int = DROPOUTS,
    model=None,
    inner_loop: bool = False,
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
        A ``rip.gains/1`` artefact, or the lab's controller file (docs/contract.md,
        "Controller file"): the loop is closed with it (the excitation is not used;
        :func:`rip_cli.loop.registry.load_controller_source`) and the sample time and delay it
        was designed for are checked against the rig. Gains with a swing-up
        (``design --swing-up``) run the whole swing-up controller, and the log gets a
        ``mode`` column.
    x0, substeps, velocity_cutoff, quantized, noise_std, progress, input_delay
        As in :func:`simulate_rig`; ``x0`` may be ``"random"`` (:func:`random_state` of ``seed``).
    feedback : str, optional
        ``k1,k2,k3,k4`` or a gains artefact: a controller on the motor about
        ``feedback_about`` with offset ``feedback_v0`` that adds the excitation (only the
        excitation is logged).
    coulomb : float
        Coulomb friction on the arm [N m].
    dropouts : int
        Runs of samples the logger loses (:func:`plan_dropouts`).
    model : path, optional
        A ``rip.rho/1`` artefact: simulate the identified plant through the rig's sensors
        and actuator, with the input delay it identified (unless ``input_delay`` is given;
        :func:`rip_cli.artefacts.rho.loop_input_delay`, said in the warnings); with ``inner_loop``
        its inner loop acts too (under ``gains``, or adding the excitation).

    Raises
    ------
    InputError
        An unknown excitation, an unreadable excitation file or gains artefact, options out of range.
    """

    sensors: Sensors = rig.require("sensors", "simulate")
    dt = sensors.sample_time
    n = n_samples(duration, dt)
    seed = options.SEED.check(seed)
    if isinstance(x0, str):
        if x0.strip().lower() != "random":
            raise InputError(f"--x0 must be 4 numbers or 'random', got {x0!r}")
        x0 = random_state(seed)
    plan = plan_dropouts(n, dropouts, seed)
    n_run = n + plan.total
    law, identified = _feedback_and_model(feedback, feedback_about, feedback_v0, model, inner_loop, gains)
    rho = None if identified is None else identified.rho
    input_delay, delay_note = loop_input_delay(identified, input_delay)
    v = controller = None
    if gains is not None:
        controller = load_controller_source(gains, feedback=law, rig=rig)
    elif excitation_name in EXCITATIONS:
        v = excitation(excitation_name, n_run, dt, amplitude, seed, cast(tuple[float, float], tuple(band)), frequency)
    elif excitation_name.lower().endswith((".csv", ".csv.gz", ".csv.bz2", ".csv.xz")) or Path(excitation_name).is_file():
        v = read_excitation(read_input_bytes(excitation_name, "excitation file"), f"excitation file {excitation_name}",
                            n_run, dt)
    else:
        raise InputError(
            f"--excitation: unknown excitation '{excitation_name}' "
            f"(expected one of: {', '.join(EXCITATIONS)}, or a CSV file of t,v)"
        )
    if controller is None and law is not None:
        controller = feedback_controller(law, _held(v, n_run))
    simulation = simulate_rig(
        rig, duration, v=v, excitation_name=excitation_name, x0=x0, substeps=substeps, quantized=quantized,
        noise_std=noise_std, seed=seed, controller=controller, velocity_cutoff=velocity_cutoff, progress=progress,
        input_delay=input_delay, coulomb=coulomb, dropouts=plan if dropouts else None, rho=rho,
    )
    if delay_note:
        simulation.warnings.append(delay_note)
    return simulation


def _feedback_and_model(gains_text, about, v0, model, inner_loop, gains):
    """The feedback on the motor (hidden from the log) and the identified plant
    (a :class:`~rip_cli.artefacts.rho.RhoArtefact`, or None for the rig's) of ``simulate_experiment``."""
    feedback = identified = None
    if model is not None:
        identified = load_rho_artefact(model)
        if inner_loop:
            feedback = from_artefact(identified)
            if feedback is None:
                raise InputError(f"--inner-loop: {model} holds no inner loop (identify with --feedback or "
                                 "--estimate-feedback to get one)")
    elif inner_loop:
        raise InputError("--inner-loop needs --model rho.npz (an identified plant with its inner loop)")
    if gains_text is not None:
        if gains is not None:
            raise InputError("--gains closes the loop u = -K x with no excitation; --feedback adds the excitation "
                             "to a controller: give one of them")
        if feedback is not None:
            raise InputError("--feedback and --inner-loop both put a controller on the motor: give one of them")
        K, _ = gains_argument(str(gains_text), "--feedback")
        feedback = LinearLaw.from_feedback(K, about=about, v0=v0)
    return feedback, identified

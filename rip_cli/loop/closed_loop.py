"""The digital closed loop as it runs on the rig: one object, used by every command.

``rip simulate --gains``, ``rip verify``, ``rip report`` and the C header all run (or
describe) the same loop: the nonlinear plant (9-6)/(9-7) read through quantized
encoders, velocities from filtered differences, a sample-and-hold controller, the
amplifier's clamp at ``±v_max`` and the input delay. :class:`ClosedLoop` holds that
loop's settings once; :meth:`ClosedLoop.from_rig` builds it from a rig file and checks,
in one place and with one tolerance, that the gains were designed for the rig's
sample time and delay (:func:`timing_mismatches`); :meth:`ClosedLoop.run` steps a batch
of plants together.

The controller is a strategy behind a small protocol (:class:`~rip_cli.loop.controllers.Controller`), so the
balance controller (:class:`~rip_cli.loop.controllers.StateFeedback`, ``u = -K x_hat``) and a swing-up controller
with modes plug into the same loop. Every array is vectorised over plants, time first.

The sample ``k`` of a run, for every plant at once:

1. the encoders read the true angles (plus optional Gaussian noise), quantized to
   whole counts;
2. the velocities are the differences of successive readings through a first-order
   low-pass at ``velocity_cutoff`` Hz (:meth:`rip_cli.core.velocity_filter.VelocityFilter.from_cutoff`);
3. the controller sees ``x_hat = [alpha, beta wrapped to [-pi, pi), alpha_dot,
   beta_dot]`` and returns ``u`` and its next mode;
4. the amplifier clamps ``u`` to ``±v_max`` (NaN, from a frozen diverged plant, is 0 V);
   a sample is *saturated* where the voltage was clamped, by the amplifier or by the
   controller's own clamp (its ``v_max``: a controller file's law, the swing-up's bound),
   counted in one place (:meth:`ClosedLoop._clamp`);
5. the motor sees the command ``delay`` samples later, held for one sample (RK4,
   ``substeps`` steps per sample).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, cast

import numpy as np

from rip_cli.core.defaults import NOISE_STD, SEED, VELOCITY_CUTOFF_HZ
from rip_cli.core.errors import InputError
from rip_cli.core.frame import wrap
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.controllers import OWN_CLAMP_RTOL, Controller, own_clamp
from rip_cli.loop.integrate import Stepper, check_input_delay, check_run_options, progress_stride, quantize
from rip_cli.loop.registry import gains_controller, known_input_controller
from rip_cli.plant.rig import Actuator, Rig, Sensors

#: Relative tolerance on the gains' sample time against the rig's, and absolute one on
#: their input delay [samples].
DT_RTOL = 1e-9
DELAY_ATOL = 1e-9


# --------------------------------------------------------------------------------------
# The gains' timing against the rig's


def timing_mismatches(sample_time: float, delay: int | float, gains_dt: float | None,
                      gains_delay: int | float | None, where: str = "the rig") -> list[str]:
    """Warnings when gains were designed for another sample time or delay than the loop's.

    The one place rip compares them (tolerance :data:`DT_RTOL`, relative).

    Parameters
    ----------
    sample_time : s
        The rig's ``sensors.sample_time``.
    delay : int or float
        The loop's input delay [samples]: the rig's ``actuator.delay``, or an identified
        fractional one that replaces it.
    gains_dt : s or None
        Sample time the gains were designed (or checked) for; 0 or None: a continuous
        design, nothing to compare.
    gains_delay : int, float or None
        Input delay the gains were designed for [samples, possibly fractional], when known.
    where : str
        How the messages name the rig (e.g. ``"rig configs/qube.yaml"``).
    """
    warnings = []
    if gains_dt and abs(gains_dt - sample_time) > DT_RTOL * sample_time:
        warnings.append(f"the gains were designed for dt = {gains_dt:g} s but {where} samples at {sample_time:g} s; "
                        f"the loop runs at {sample_time:g} s")
    if gains_dt and gains_delay is not None and abs(gains_delay - delay) > DELAY_ATOL:
        warnings.append(f"the gains were designed for an input delay of {gains_delay:g} sample(s) but {where} has "
                        f"{'actuator.delay' if float(delay).is_integer() else 'an input delay'} = {delay:g}; "
                        f"the loop runs with {delay:g}")
    return warnings


# --------------------------------------------------------------------------------------
# A run's samples


@dataclass
class LoopResult:
    """Samples of a run, time first.

    Attributes
    ----------
    t : (n,) s
    x : (n, n_plants, 4) true state at the sample times
    measured : (n, n_plants, 2) encoder readings of alpha, beta [rad]
    v : (n, n_plants) command sent (after the amplifier's clamp) [V]
    saturated : (n, n_plants) bool, the command was clamped
    diverged : (n_plants,) bool, the plant left the physical range and was frozen
    mode : (n, n_plants) int8, the controller's mode at each sample; ``None`` for a
        controller with one mode
    x_end : (n_plants, 4) true state one sample after the last
    diverged_at : (n_plants,) int, the sample from which each plant was frozen (``n``:
        never); the state there had left the physical range
    trajectory : (n + 1, n_plants, 4) or None, ``x`` then ``x_end`` in one array, when the
        run kept them so (an open-loop run: :meth:`states` then copies nothing)
    """

    t: np.ndarray
    x: np.ndarray
    measured: np.ndarray
    v: np.ndarray
    saturated: np.ndarray
    diverged: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    mode: np.ndarray | None = None
    x_end: np.ndarray | None = None
    diverged_at: np.ndarray | None = None
    trajectory: np.ndarray | None = field(default=None, repr=False)

    def states(self) -> np.ndarray:
        """The true states at the samples and one after, ``(n + 1, n_plants, 4)``: ``x``
        then ``x_end``, NaN from where a plant diverged (a recorded run)."""
        n = self.x.shape[0]
        diverged = self.diverged.any()
        if self.trajectory is not None and not diverged:
            return self.trajectory
        assert self.x_end is not None and self.diverged_at is not None  # a recorded run has both
        out = np.concatenate([self.x, self.x_end[None]], axis=0)
        if diverged:
            out[(np.arange(n + 1)[:, None] >= self.diverged_at[None, :]) & self.diverged[None, :]] = np.nan
        return out


Monitor = Callable[[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


# --------------------------------------------------------------------------------------
# The loop


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The digital closed loop: rig sections, controller and the controller's settings.

    Every run rip makes goes through it (open loop is a :class:`~rip_cli.loop.controllers.KnownInput` controller).
    The settings are checked when it is made, and so is the gains' timing against the
    loop's (:func:`timing_mismatches`, the one check): build it from a rig file with
    :meth:`from_rig`, or from its sections.

    Attributes
    ----------
    sensors : Sensors
        Sample time and encoder resolution.
    actuator : Actuator
        ``v_max`` and the input delay [samples].
    controller : Controller
        E.g. :class:`~rip_cli.loop.controllers.StateFeedback`.
    velocity_cutoff : Hz
        Cut-off of the velocity filter.
    substeps : int or None
        RK4 steps per sample; ``None``: steps of at most 1 ms (resolved on creation).
    quantized : bool
        False for ideal encoders.
    noise_std : rad
        Gaussian noise added to the angles before quantization.
    coulomb_v : V
        Coulomb friction on the arm, in volts of motor input (``rip simulate --coulomb``;
        see :func:`rip_cli.loop.integrate.rk4_step`).
    delay_fraction : float
        Fractional part ``f`` of the input delay ``actuator.delay + f`` [samples, 0 <= f < 1]:
        each command takes over ``f dt`` into its sample, the previous one acting until
        then (per RK4 substep, :func:`rip_cli.loop.integrate.substep_weights`).
    gains_dt, gains_delay
        What the controller's gains were designed for (a
        :class:`~rip_cli.artefacts.gains.GainsArtefact`'s ``dt`` and ``delay``); a mismatch with the
        loop's sample time or delay is a warning in :attr:`warnings`.
    where : str
        How those warnings name the rig.
    warnings : tuple of str
        What the timing check found (set on creation, never printed here).
    """

    sensors: Sensors
    actuator: Actuator
    controller: Controller
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ
    substeps: int | None = None
    quantized: bool = True
    noise_std: float = NOISE_STD
    delay_fraction: float = 0.0
    coulomb_v: float = 0.0
    gains_dt: float | None = None
    gains_delay: int | float | None = None
    where: str = "the rig"
    warnings: tuple[str, ...] = field(default=(), init=False)

    def __post_init__(self):
        substeps = check_run_options(self.sensors.sample_time, self.substeps, self.velocity_cutoff, self.noise_std)
        object.__setattr__(self, "substeps", substeps)
        object.__setattr__(self, "velocity_cutoff", float(self.velocity_cutoff))
        object.__setattr__(self, "noise_std", float(self.noise_std))
        if not isinstance(self.controller, Controller):
            object.__setattr__(self, "controller", gains_controller(self.controller).controller)
        if not (math.isfinite(self.delay_fraction) and 0 <= self.delay_fraction < 1):
            raise InputError(f"the fractional part of the input delay must be in [0, 1), got {self.delay_fraction!r}")
        object.__setattr__(self, "delay_fraction", float(self.delay_fraction))
        object.__setattr__(self, "warnings", tuple(timing_mismatches(
            self.dt, self.input_delay, self.gains_dt, self.gains_delay, self.where)))

    @classmethod
    def from_rig(
        cls,
        rig: Rig,
        controller: Controller | np.ndarray,
        *,
        gains_dt: float | None = None,
        gains_delay: int | float | None = None,
        velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
        substeps: int | None = None,
        quantized: bool = True,
        noise_std: float = NOISE_STD,
        purpose: str = "the closed loop",
        require_actuator: bool = True,
        input_delay: float | None = None,
        coulomb_v: float = 0.0,
    ) -> "ClosedLoop":
        """The loop on ``rig``, with the gains' timing checked against the rig's.

        Parameters
        ----------
        rig : Rig
            Its ``sensors`` are required; its ``actuator`` too unless
            ``require_actuator`` is False (an ideal amplifier is then assumed).
        controller : Controller, or array_like gains K for :class:`~rip_cli.loop.controllers.StateFeedback`
        gains_dt, gains_delay
            What the gains were designed for (a :class:`~rip_cli.artefacts.gains.GainsArtefact`'s
            ``dt`` and ``delay``); a mismatch is a warning in :attr:`warnings`, never printed here.
        velocity_cutoff, substeps, quantized, noise_std
            As the attributes.
        purpose : str
            Named in the error when the rig lacks a section.
        input_delay : float, optional
            Input delay [samples, fractional, e.g. an identified 1.5] replacing the
            rig's ``actuator.delay``.

        Raises
        ------
        InputError
            A missing rig section, bad gains, or a setting out of range (named by its option).
        """
        sensors: Sensors = rig.require("sensors", purpose)
        actuator: Actuator = rig.require("actuator", purpose) if require_actuator else (rig.actuator or Actuator())
        fraction = 0.0
        if input_delay is not None:
            whole, fraction = check_input_delay(input_delay)
            actuator = replace(actuator, delay=whole)
        where = f"rig {rig.source}" if getattr(rig, "source", None) else "the rig"
        # Gains become a StateFeedback in __post_init__.
        return cls(sensors=sensors, actuator=actuator, controller=cast(Controller, controller), velocity_cutoff=velocity_cutoff,
                   substeps=substeps, quantized=quantized, noise_std=noise_std, delay_fraction=fraction,
                   coulomb_v=coulomb_v, gains_dt=gains_dt, gains_delay=gains_delay, where=where)

    @classmethod
    def ideal(cls, dt: float, controller: Controller, *, v_max: float | None = None, substeps: int | None = None,
              delay: float = 0.0, coulomb_v: float = 0.0) -> "ClosedLoop":
        """The loop on ideal sensors (no quantization, no noise) sampling at ``dt``.

        What the refinement and the closed-loop validation simulate a log's windows
        with (the true states are compared with the logged angles), and
        :func:`open_loop` a plant under a known input.
        """
        whole, fraction = check_input_delay(delay)
        actuator = Actuator(v_max=math.inf if v_max is None else float(v_max), delay=whole)
        return cls(sensors=Sensors(sample_time=dt), actuator=actuator, controller=controller, substeps=substeps,
                   quantized=False, delay_fraction=fraction, coulomb_v=coulomb_v)

    @property
    def dt(self) -> float:
        """Sample time [s]."""
        return self.sensors.sample_time

    @property
    def delay(self) -> int:
        """Whole samples of input delay."""
        return self.actuator.delay

    @property
    def input_delay(self) -> int | float:
        """The whole input delay [samples]: an int, or a float when it has a fraction."""
        return self.actuator.delay + self.delay_fraction if self.delay_fraction else self.actuator.delay

    def settings(self) -> dict:
        """The loop's settings as plain values (for reports and the ``--json`` output)."""
        return {
            "sample_time": self.dt,
            "substeps": self.substeps,
            "velocity_cutoff": self.velocity_cutoff,
            "delay": self.input_delay,
            "v_max": float(self.actuator.v_max) if math.isfinite(self.actuator.v_max) else None,
            "quantized": self.quantized,
            "alpha_cpr": self.sensors.alpha_cpr,
            "beta_cpr": self.sensors.beta_cpr,
            "noise_std": self.noise_std,
        }

    def run(
        self,
        rho,
        x0,
        n: int,
        *,
        seed: int = SEED,
        record: bool = True,
        monitor: Monitor | None = None,
        progress: Callable[[int, int], None] | None = None,
        delay=None,
        history=None,
    ) -> LoopResult:
        """Run the loop on a batch of plants for ``n`` samples.

        Parameters
        ----------
        rho : array_like, shape (n_plants, 7) or (7,)
        x0 : array_like, shape (n_plants, 4) or (4,)
            True initial states.
        n : int
            Samples to run.
        seed : int
            Seed of the encoder noise.
        record : bool
            False keeps no traces: ``x``, ``measured``, ``v``, ``saturated`` (and
            ``mode``) of the result have length 0 in time, so a batch of thousands of
            long runs needs memory for its states only (use ``monitor``).
        monitor : callable, optional
            Called as ``monitor(k, x, v, saturated, mode)`` at every sample with the
            true state ``x`` (n_plants, 4), the clamped command ``v`` (n_plants,),
            whether it was clamped (n_plants,) and the controller's mode (n_plants,)
            int8, to reduce a run on the fly (e.g. peaks of |beta|).
        progress : callable, optional
            Called as ``progress(done, total)`` every :func:`~rip_cli.loop.integrate.progress_stride` samples.
        delay : float or array_like (n_plants,), optional
            Input delay of this run [samples, fractional], per plant, replacing the
            loop's (the refinement fits it).
        history : array_like, shape (H, n_plants) or (H,), optional
            Commands issued before the first sample [V] (default 0 V), which a delay
            reaches back to.

        Returns
        -------
        LoopResult
        """
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        n_plants = x0.shape[0]
        controller = self.controller
        dt = self.dt
        plants = Stepper(rho, x0, dt, cast(int, self.substeps), delay=self.input_delay if delay is None else delay,
                        history=history, coulomb_v=self.coulomb_v)
        rng = np.random.default_rng(seed)
        reads = getattr(controller, "reads", "estimate")
        if reads == "nothing":
            return self._run_open(plants, controller, n, rng, record, monitor, progress)
        rates = VelocityFilter.from_cutoff(self.velocity_cutoff, dt)
        own = own_clamp(controller)
        modes = controller.n_modes > 1
        estimate = reads == "estimate"

        n_kept = n if record else 0
        xs = np.empty((n_kept, n_plants, 4))
        measured = np.empty((n_kept, n_plants, 2))
        v_log = np.empty((n_kept, n_plants))
        saturated = np.empty((n_kept, n_plants), dtype=bool)
        mode_log = np.empty((n_kept, n_plants), dtype=np.int8) if modes else None
        last = None
        velocity = np.zeros((n_plants, 2))
        mode = None
        x_now = plants.x
        every = progress_stride(n)
        for k in range(n):
            reading = self._read(x_now[:, :2], rng)
            if estimate:
                if last is not None:
                    velocity = rates.step(velocity, reading, last)
                last = reading
                beta_wrapped = wrap(reading[:, 1])
                x_hat = np.stack([reading[:, 0], beta_wrapped, velocity[:, 0], velocity[:, 1]], axis=-1)
            else:
                x_hat = x_now
            if mode is None:
                mode = np.asarray(controller.initial_mode(x_hat), dtype=np.int8)
            with np.errstate(over="ignore", invalid="ignore"):
                u, mode = controller.command(k, x_hat, mode)
            clipped, clamped = self._clamp(u, own)
            if record:
                xs[k], measured[k], v_log[k], saturated[k] = x_now, reading, clipped, clamped
                if mode_log is not None:  # a controller with modes
                    mode_log[k] = mode
            if monitor is not None:
                monitor(k, x_now, clipped, clamped, mode)
            plants.step(clipped)
            x_now = plants.x
            if progress is not None and (k % every == 0 or k == n - 1):
                progress(k + 1, n)
        return self._result(plants, n, xs, measured, v_log, saturated, mode_log, x_now)

    def _read(self, angles: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The encoders' readings of true ``angles`` (..., 2): noise, then whole counts."""
        if self.noise_std > 0:
            angles = angles + rng.normal(0.0, self.noise_std, angles.shape)
        if not self.quantized:
            return angles
        return np.stack([quantize(angles[..., 0], self.sensors.alpha_step),
                         quantize(angles[..., 1], self.sensors.beta_step)], axis=-1)

    def _clamp(self, u, own: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The amplifier: ``u`` clipped to ``±v_max``, and where the voltage was clamped.

        ``own`` is the controller's own clamp [V] (:func:`own_clamp`), None without one: a
        command at it was clamped before the amplifier, and is saturated too. The one place
        a run's saturation is counted.
        """
        # An overflowing command saturates the amplifier (inf is clipped to ±v_max); only
        # an undefined one (NaN, from a frozen diverged plant) is taken as 0 V.
        undefined = np.isnan(u)
        if undefined.any():
            u = np.where(undefined, 0.0, u)
        if math.isinf(self.actuator.v_max):  # an ideal amplifier (open_loop): nothing to clip
            clipped, clamped = u, np.zeros(np.shape(u), dtype=bool)
        else:
            clipped = np.clip(u, -self.actuator.v_max, self.actuator.v_max)
            clamped = clipped != u
        if own is not None:
            # The controller's clamp leaves |u| at its limit (to rounding, where it bounds a
            # quantity the voltage is computed from, as the swing-up's acceleration).
            clamped = clamped | (np.abs(u) >= own * (1.0 - OWN_CLAMP_RTOL))
        return clipped, clamped

    def _run_open(self, plants: Stepper, controller, n: int, rng, record: bool, monitor, progress) -> LoopResult:
        """A controller that reads nothing (a :class:`KnownInput`): its commands are known in
        advance, so the plants are driven through them in one go and read afterwards
        (the same numbers, noise included, as sample by sample)."""
        clipped, clamped = self._clamp(controller.commands(n, plants.n_plants))
        states = plants.drive(clipped, progress)
        x = states[:n]
        if monitor is not None:
            mode = np.zeros(plants.n_plants, dtype=np.int8)
            for k in range(n):
                monitor(k, x[k], clipped[k], clamped[k], mode)
        if not record:
            x, clipped, clamped = x[:0], clipped[:0], clamped[:0]
        return self._result(plants, n, x, self._read(x[:, :, :2], rng), clipped, clamped, None, states[n],
                            states if record else None)

    def _result(self, plants: Stepper, n: int, x, measured, v, saturated, mode, x_end,
                trajectory=None) -> LoopResult:
        diverged_at = np.where(plants.diverged_at < 0, n, plants.diverged_at)
        return LoopResult(t=np.arange(n) * self.dt, x=x, measured=measured, v=v, saturated=saturated,
                          diverged=diverged_at < n, mode=mode, x_end=x_end, diverged_at=diverged_at,
                          trajectory=trajectory)


def open_loop(rho, x0, v, dt: float, substeps: int | None = None, *, delay=0.0, history=None,
              coulomb_v: float = 0.0) -> np.ndarray:
    """The true states of plants driven by a known input: the loop with a :class:`~rip_cli.loop.controllers.KnownInput`.

    Parameters
    ----------
    rho : array_like, shape (7,) or (n_plants, 7)
    x0 : array_like, shape (4,) or (n_plants, 4)
    v : array_like, shape (n,) or (n, n_plants)
        The command of each sample [V], held over the sample (no clamp).
    dt : float
        Sample time [s].
    substeps : int, optional
        RK4 steps per sample (default: steps of at most 1 ms).
    delay, history
        Input delay [samples, fractional; per plant or one] and the commands before the
        first sample (see :meth:`ClosedLoop.run`).
    coulomb_v : float
        Coulomb friction on the arm in volts of motor input.

    Returns
    -------
    ndarray, shape (n + 1, 4) for one plant given as (4,), else (n + 1, n_plants, 4)
        The states at ``t = 0, dt, …, n dt``; NaN from where a plant diverged.
    """
    v = np.asarray(v, dtype=float)
    first = np.asarray(delay, dtype=float).reshape(-1)[0] if np.ndim(delay) else float(delay)
    loop = ClosedLoop.ideal(dt, known_input_controller(v).controller, substeps=substeps, delay=float(first), coulomb_v=coulomb_v)
    states = loop.run(rho, x0, v.shape[0], delay=delay, history=history).states()
    return states[:, 0] if np.ndim(x0) == 1 else states

"""The swing-up's design: its parameters from ``rho`` and the rig, the catch region, its C modes.

:func:`swingup_for` is what ``rip design --swing-up`` runs: :func:`design_swingup` derives
every parameter of :class:`~rip_cli.loop.swingup_law.SwingUpParams` from ``rho`` and the rig
(``v_max``, arm travel; the user may override any of them), :func:`fit_catch_region`
shrinks the catch region until the balance loop holds its edge, and
:func:`screen_tunings` picks the pump's tuning on a small Monte Carlo. :func:`c_modes`
writes the controller as modes of the exported C file (:mod:`rip_cli.control.export`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rip_cli.artefacts.rho import load_rho_artefact
from rip_cli.control.export import CMode, balance_mode, c_double
from rip_cli.control.sampled_loop import SampledPlant
from rip_cli.core import defaults as D
from rip_cli.core.errors import DesignError, InputError
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.registry import gains_controller
from rip_cli.loop.swingup_law import (
    ARM_PD_DIVISOR,
    ARM_SHARE,
    ARM_SOFT,
    CATCH_ANGLE,
    CATCH_ARM,
    CATCH_HORIZON_MIN,
    CATCH_HORIZON_TAU,
    DEFAULT_ARM_LIMIT,
    ENERGY_SHARE,
    KICK_SHARE,
    LOWER_MARGIN,
    PARAM_NAMES,
    PARAM_UNITS,
    RAMP_SHARE,
    REMOVE_MARGIN,
    TRIM_COS,
    VOLTAGE_SHARE,
    SwingUpParams,
    arm_prediction,
    catch_timing,
    option_flag,
)
from rip_cli.plant.model import consistency_problems
from rip_cli.swingup.checks import BALANCE_TIME, SwingUpLimits, hold_region
from rip_cli.swingup.screen import SCREEN_PLANTS, SCREEN_SPREAD, screen_tunings
from rip_cli.verify.engine import Setup, set_up


@dataclass
class SwingUpDesign:
    """What :func:`design_swingup` returns: the parameters and how they were chosen.

    ``dt`` [s] and ``delay`` [samples] are the sampled balance loop its catch test predicts
    the arm on (the rig's: :func:`rip_cli.loop.swingup_law.catch_timing`; 0 without a
    balance gain, when there is no prediction).
    """

    params: SwingUpParams
    rho: np.ndarray
    settings: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    dt: float = 0.0
    delay: int | float = 0

    @property
    def timing(self) -> tuple[float, int | float]:
        """``(dt, delay)``: the sampled loop of the catch test."""
        return self.dt, self.delay

    def arrays(self) -> dict[str, np.ndarray]:
        """The optional arrays it adds to ``rip.gains/1``."""
        return {
            "swingup_params": self.params.as_array(),
            "swingup_names": np.array(PARAM_NAMES),
            "swingup_rho": np.asarray(self.rho, dtype=float),
        }

    def header_modes(self, K) -> dict:
        """``modes`` and ``initial_mode`` for :meth:`rip_cli.chain.design.DesignMade.header` (:func:`c_modes`)."""
        modes, initial = c_modes(K, self.params, self.rho, *self.timing)
        return {"modes": modes, "initial_mode": initial}

    def to_dict(self) -> dict:
        return {
            "params": self.params.to_dict(),
            "units": dict(PARAM_UNITS),
            "rho": [float(v) for v in self.rho],
            "energy_hanging": float(-2.0 * self.rho[6]),
            "energy_upright": 0.0,
            "settings": self.settings,
            "notes": list(self.notes),
        }


def design_swingup(
    rho,
    K=None,
    *,
    v_max: float,
    arm_limit: float | None = None,
    energy_gain: float | None = None,
    max_accel: float | None = None,
    catch_angle: float | None = None,
    catch_energy: float | None = None,
    catch_rate: float | None = None,
    fall_angle: float | None = None,
    arm_kp: float | None = None,
    arm_kd: float | None = None,
    energy_target: float | None = None,
    voltage_share: float = VOLTAGE_SHARE,
    pd_divisor: float = ARM_PD_DIVISOR,
    pd_fade: float = 0.0,
    velocity_lag: float = 0.0,
    sampled: SampledPlant | None = None,
) -> SwingUpDesign:
    """Swing-up parameters from the identified ``rho`` and the rig's limits.

    Parameters
    ----------
    rho : array_like (7,)
        The model the balance gain was designed from.
    K : array_like (1, 4), optional
        The balance gain: the catch test predicts the arm's excursion under it for
        ``catch_horizon`` (:data:`CATCH_HORIZON_TAU` time constants of the slowest mode of
        the sampled loop ``sampled``, at least :data:`CATCH_HORIZON_MIN` s); without it only
        ``|alpha|`` counts.
    v_max : V
        The amplifier's saturation voltage.
    arm_limit : rad, optional
        Arm travel (default :data:`DEFAULT_ARM_LIMIT`).
    energy_gain, max_accel, catch_angle, catch_energy, catch_rate, fall_angle, arm_kp, arm_kd, energy_target : optional
        Overrides of the defaults below.
    voltage_share, pd_divisor, pd_fade : the tunings :func:`swingup_for` screens.
    velocity_lag : s
        The delay of the loop's velocity estimate (:attr:`rip_cli.core.velocity_filter.VelocityFilter.lag`).
    sampled : SampledPlant
        (9-18) of ``rho`` at the rig's sample time with its input delay
        (:class:`rip_cli.control.sampled_loop.SampledPlant`): the loop the balance gain
        runs in, whose slowest pole sets the catch horizon; required with ``K``.

    Notes
    -----
    With ``w0 = sqrt(rho7)`` the hanging pendulum's frequency [rad/s] and ``T0 = 2 pi / w0``:

    * ``max_accel = min(voltage_share rho6 v_max / rho1, ARM_SHARE · 32 / T0² · arm_limit)``:
      a square wave of arm acceleration ``a`` at the pendulum's period swings the arm by
      ``a T0² / 32``;
    * ``energy_gain = max_accel / (ENERGY_SHARE rho7)``: the pump saturates until the
      energy is within ``ENERGY_SHARE / 2`` of the hanging-to-upright gap (a stiff energy
      loop: the pendulum's friction, which the model knows only roughly, leaves a smaller
      shortfall at the top);
    * arm PD at ``w0 / pd_divisor`` with damping 0.7;
    * ``energy_target = 0.06 rho7`` (a little above the upright's 0);
    * the catch region: ``catch_angle = CATCH_ANGLE``, energy within ``-0.03 rho7`` …
      ``0.15 rho7``, ``catch_rate = 3 rad/s``, ``catch_arm = CATCH_ARM arm_limit``
      for the predicted arm excursion over ``catch_horizon``; ``fall_angle = 2
      catch_angle`` capped at 1 rad (:func:`fit_catch_region` then shrinks the region
      until the balance loop holds it).

    Raises
    ------
    InputError
        An override out of range, a ``rho`` that is not a pendulum, no finite ``v_max``.
    """
    rho = np.asarray(rho, dtype=float).reshape(7)
    problems = consistency_problems(rho)
    if problems:
        raise DesignError(f"swing-up: rho is not a model of a pendulum: {problems[0]}")
    if not (math.isfinite(v_max) and v_max > 0):
        raise InputError(
            f"--swing-up needs the amplifier's finite v_max (rig file 'actuator.v_max'), got {v_max:g}"
        )
    notes: list[str] = []
    if arm_limit is None:
        arm_limit = DEFAULT_ARM_LIMIT
        notes.append(f"arm limit ±{arm_limit:.4g} rad (default; set it with --arm-limit)")
    r1, r6, r7 = rho[0], rho[5], rho[6]
    w0 = math.sqrt(r7)
    period = 2 * math.pi / w0
    a_voltage = voltage_share * r6 * v_max / r1
    a_arm = ARM_SHARE * 32.0 / period**2 * arm_limit
    if max_accel is None:
        max_accel = min(a_voltage, a_arm)
        notes.append(
            f"max arm acceleration {max_accel:.4g} rad/s² ("
            + ("voltage-limited" if a_voltage <= a_arm else "arm-travel-limited")
            + f": {a_voltage:.4g} from v_max, {a_arm:.4g} from the arm limit)"
        )
    if energy_gain is None:
        energy_gain = max_accel / (ENERGY_SHARE * r7)
    wa = w0 / pd_divisor
    catch_angle = CATCH_ANGLE if catch_angle is None else catch_angle
    params = SwingUpParams(
        energy_gain=float(energy_gain),
        max_accel=float(max_accel),
        arm_kp=float(wa * wa if arm_kp is None else arm_kp),
        arm_kd=float(2 * 0.7 * wa if arm_kd is None else arm_kd),
        arm_limit=float(arm_limit),
        catch_angle=float(catch_angle),
        catch_energy=float(0.15 * r7 if catch_energy is None else catch_energy),
        catch_rate=float(3.0 if catch_rate is None else catch_rate),
        fall_angle=float(min(2 * catch_angle, 1.0) if fall_angle is None else fall_angle),
        energy_target=float(0.06 * r7 if energy_target is None else energy_target),
        catch_arm=float(CATCH_ARM * arm_limit),
        catch_horizon=_catch_horizon(sampled, K),
        catch_energy_below=float(0.03 * r7),
        v_max=float(v_max),
        pd_fade=float(pd_fade),
        velocity_lag=float(velocity_lag),
    ).check()
    settings = {"v_max": float(v_max), "w0": w0, "accel_from_voltage": a_voltage, "accel_from_arm": a_arm,
                "voltage_share": voltage_share, "pd_divisor": pd_divisor}
    return SwingUpDesign(params=params, rho=rho, settings=settings, notes=notes,
                         dt=0.0 if sampled is None else sampled.dt, delay=0 if sampled is None else sampled.delay)


def _catch_horizon(sampled: SampledPlant | None, K) -> float:
    """How far ahead the catch test predicts the arm [s]: :data:`CATCH_HORIZON_TAU` times the
    time constant of the slowest pole of the sampled loop closed by ``K`` (``-dt / ln |z|``,
    the fractional delay's states included), at least :data:`CATCH_HORIZON_MIN`; 0 without
    ``K`` (or with a loop that does not decay)."""
    if K is None:
        return 0.0
    if sampled is None:
        raise InputError("swing-up: the catch horizon needs the sampled loop (the rig's sample time and delay)")
    radius = float(np.abs(sampled.poles(K)).max())
    if not 0.0 < radius < 1.0:
        return 0.0 if radius >= 1.0 else CATCH_HORIZON_MIN
    slowest = -math.log(radius) / sampled.dt
    return max(CATCH_HORIZON_MIN, CATCH_HORIZON_TAU / slowest)

#: holds its edge, largest first; at each, the arm bounds tried (shares of the arm limit
#: the predicted excursion may reach), largest first.
REGION_SCALES = (1.0, 0.8, 0.64, 0.5, 0.4, 0.3)
ARM_SHARES = (CATCH_ARM, 0.85, 0.75, 0.65)


def fit_catch_region(design: SwingUpDesign, K, loop: ClosedLoop) -> SwingUpDesign:
    """Shrink the catch region until the balance loop holds every state on its edge.

    The region's angle, energy band and arm rate are scaled by :data:`REGION_SCALES`,
    largest first; at each scale the arm bounds of :data:`ARM_SHARES` run as one batch
    on the design's own model (:func:`hold_region`), and the first region held is kept:
    a tighter bound on the arm costs the swing fewer catches than a smaller angle or
    energy band. ``verify --x0 hanging`` checks the same edge again on the plant it
    verifies against (check ``catch_region``).

    When not even the smallest is held, that one is kept with a note saying so (``verify
    --x0 hanging`` then fails its ``catch_region`` check and says why). ``loop`` is the
    design's (:func:`design_setup`): the rig's sensors, actuator and delay.
    """
    base = design.params
    for f in REGION_SCALES:
        trials = [dataclasses.replace(base, catch_angle=base.catch_angle * f, catch_energy=base.catch_energy * f,
                                      catch_energy_below=base.catch_energy_below * f,
                                      catch_rate=base.catch_rate * f, catch_arm=share * base.arm_limit)
                  for share in ARM_SHARES]
        held = hold_region(K, trials, design.rho, design.rho, loop, timing=design.timing)
        for share, p, hold in zip(ARM_SHARES, trials, held):
            if hold.held.all():
                notes = list(design.notes)
                if f < 1.0 or share < ARM_SHARES[0]:
                    notes.append(f"catch region shrunk to {f:g} of its default, the arm's predicted excursion "
                                 f"to {share:g} of its limit, so the balance loop holds its edge")
                return dataclasses.replace(design, params=p, notes=notes,
                                           settings={**design.settings, "catch_region_scale": f, "catch_arm_share": share})
    # Not even the smallest region is held: keep it, say so; verify's catch_region check
    # fails on it, naming the state and what went wrong.
    notes = list(design.notes) + [
        f"the balance gain does not hold even the smallest catch region tried ({REGION_SCALES[-1]:g} of the "
        f"default: |beta| < {p.catch_angle:.3g} rad): {hold.why(p, base.arm_limit)}"
    ]
    return dataclasses.replace(design, params=p, notes=notes,
                               settings={**design.settings, "catch_region_scale": REGION_SCALES[-1],
                                         "catch_arm_share": ARM_SHARES[-1]})


#: The tunings :func:`swingup_for` screens, gentlest first: (share of v_max for the pump,
#: arm PD at w0 / divisor, the PD's fade [s/rad]: halved where the lever is 1 / fade).
TUNINGS = ((0.2, 4.0, 0.0), (0.35, 4.0, 0.5), (0.35, 8.0, 0.0), (0.2, 8.0, 0.5))
#: A tuning within this share of the best screen result counts as good as the best.
SCREEN_TOLERANCE = 0.005


def design_setup(rig, K, seed: int = D.SEED) -> Setup:
    """The verification set-up every loop of the design runs in (:func:`rip_cli.verify.engine.set_up`).

    The rig's sensors, actuator and input delay (the gains are designed for the rig's
    loop: never a model's identified delay, even with ``design --swing-up --model``),
    the balance gain for its controller, verify's default run from hanging, and the
    screen's physical draws (:data:`SCREEN_PLANTS` within ±:data:`SCREEN_SPREAD`).
    """
    limits = SwingUpLimits()
    return set_up(rig, None, gains_controller(K).controller, duration=limits.catch_time + BALANCE_TIME, monte_carlo=SCREEN_PLANTS,
                  spread=SCREEN_SPREAD, seed=seed, purpose="--swing-up (the loop's sample time, encoders and v_max)")


def swingup_for(K, rho, rig, *, arm_limit: float | None = None, energy_gain: float | None = None,
                catch_angle: float | None = None, progress=None, executor=None) -> SwingUpDesign:
    """What ``rip design --swing-up`` runs: parameters from ``rho`` and the rig, catch region fitted.

    The catch region is fitted to what the balance loop holds (:func:`fit_catch_region`);
    then the pump's tunings of :data:`TUNINGS` are screened on a Monte Carlo around the
    design model (:func:`screen_tunings`) and the best kept.

    Parameters
    ----------
    K : (1, 4) the balance gain just designed.
    rho : (7,) the model it was designed from.
    rig : Rig with ``sensors`` (the loop's sample time and encoders) and ``actuator``
        (``v_max``, the delay).
    arm_limit, energy_gain, catch_angle : the user's overrides (the arm limit defaults to
        the rig's ``actuator.arm_limit``, else :data:`DEFAULT_ARM_LIMIT`). A catch angle given by
        the user is kept as it is (a note says when the balance loop does not hold the
        region's edge; ``verify --x0 hanging`` then fails its ``catch_region`` check).
    progress : ``progress(done, total)``, optional, over the screen's samples.
    executor : where the screen's chunks run (:func:`rip_cli.verify.montecarlo.run`; here by default).

    Raises
    ------
    InputError
        The rig lacks sensors or a finite ``v_max``; an override out of range.
    DesignError
        No catch region the balance loop holds.
    """
    sensors = rig.require("sensors", "--swing-up (the loop's sample time and encoders)")
    actuator = rig.require("actuator", "--swing-up (the voltage limit v_max)")
    if not math.isfinite(actuator.v_max):
        raise InputError(f"rig file {rig.source}: 'actuator.v_max' is not set; --swing-up needs the voltage limit")
    if arm_limit is not None and not (math.isfinite(arm_limit) and 0 < arm_limit <= 2 * math.pi):
        raise InputError(f"--arm-limit must be an angle in (0, 2 pi] rad, got {arm_limit:g}")
    rig_arm = arm_limit is None and actuator.arm_limit is not None
    if rig_arm:
        arm_limit = actuator.arm_limit
    # One set-up for every loop of the design: the region's hold, the screen (the rig's delay).
    setup = design_setup(rig, K)
    lag = VelocityFilter.from_cutoff(D.VELOCITY_CUTOFF_HZ, sensors.sample_time).lag
    # The loop the catch test predicts and its horizon is set by: the rig's (design_setup's).
    sampled = SampledPlant.of_rho(rho, *catch_timing(rig))
    designs = [design_swingup(rho, K, v_max=actuator.v_max, arm_limit=arm_limit, energy_gain=energy_gain,
                              catch_angle=catch_angle, voltage_share=share, pd_divisor=divisor, pd_fade=fade,
                              velocity_lag=lag, sampled=sampled)
               for share, divisor, fade in TUNINGS]
    if rig_arm:
        for d in designs:
            d.notes.append(f"arm limit ±{arm_limit:.4g} rad (the rig file's actuator.arm_limit)")
    region = designs[0]
    if catch_angle is None:
        region = fit_catch_region(region, K, setup.loop)
    else:
        hold = hold_region(K, [region.params], region.rho, region.rho, setup.loop, timing=region.timing)[0]
        why = hold.why(region.params, region.params.arm_limit)
        if why:
            region.notes.append(f"--catch-angle {catch_angle:g} rad: {why}")
    catch = {name: getattr(region.params, name) for name in
             ("catch_angle", "catch_energy", "catch_energy_below", "catch_rate", "catch_arm")}
    designs = [dataclasses.replace(d, params=dataclasses.replace(d.params, **catch)) for d in designs]
    # The long part: its samples are the progress.
    scores = screen_tunings(designs, K, setup, progress=progress, executor=executor)
    # The first (gentlest) tuning that does as well as the best, to within a plant or so.
    best = int(np.flatnonzero(scores >= scores.max() - SCREEN_TOLERANCE)[0])
    chosen = designs[best]
    share, divisor, fade = TUNINGS[best]
    notes = [note for note in region.notes if not note.startswith("max arm acceleration")] + [
        note for note in chosen.notes if note.startswith("max arm acceleration")]
    notes.append(f"pump tuning {best + 1} of {len(TUNINGS)} (v_max share {share:g}, arm PD at w0/{divisor:g}, "
                 f"PD fade {fade:g} s/rad) passed {scores[best]:.1%} of a {SCREEN_PLANTS + 1}-plant screen "
                 f"(the rig's parameters within ±{SCREEN_SPREAD:.0%}); the others: "
                 + ", ".join(f"{v:.1%}" for i, v in enumerate(scores) if i != best))
    settings = {**chosen.settings, **{k: v for k, v in region.settings.items() if k.startswith("catch_")},
                "screen": [float(v) for v in scores], "tuning": best}
    return dataclasses.replace(chosen, notes=notes, settings=settings)

# --------------------------------------------------------------------------------------
# From files: what ``rip design --swing-up`` and ``rip verify --x0 hanging`` run


@dataclass(frozen=True, kw_only=True)
class SwingUpOptions:
    """``rip design --swing-up``'s shape: each ``None`` is the design's own choice.

    Attributes
    ----------
    arm_limit : float, optional
        The arm's travel limit [rad] (default: the rig's, else pi/2).
    energy_gain : float, optional
        Arm acceleration per unit of energy error (default from rho).
    catch_angle : float, optional
        ``|beta|`` [rad] below which the balance loop takes over.
    model : path, optional
        A ``rip.rho/1`` artefact to take rho from when the linear artefact carries none.
    """

    arm_limit: float | None = None
    energy_gain: float | None = None
    catch_angle: float | None = None
    model: Path | None = None

    def check(self, swing_up: bool, rig_file) -> None:
        """The swing-up's options need ``--swing-up``, and ``--swing-up`` needs ``--rig``."""
        if not swing_up:
            for f in dataclasses.fields(self):
                if getattr(self, f.name) is not None:
                    raise InputError(f"--{option_flag(f.name)} shapes the swing-up: give it with --swing-up")
        elif rig_file is None:
            raise InputError("--swing-up needs --rig RIG.yaml: the swing-up is tuned to the rig's v_max and sample time")

    def design(self, job, progress=None) -> SwingUpDesign:
        """``--swing-up`` on a :class:`~rip_cli.chain.design.DesignMade`: its balance gain, rho and rig.

        ``rho`` is the linear artefact's (``rip linearize`` stores it), or that of ``model``
        (a ``rip.rho/1`` artefact, recorded in the provenance) when given.
        """
        rho = job.linear.rho
        if self.model is not None:
            identified = load_rho_artefact(self.model)
            rho = identified.rho
            job.provenance.add_artefact(identified.artefact)
        elif rho is None:
            raise InputError(
                f"{job.linear.path} carries no rho (the nonlinear model the swing-up needs): give the identified "
                "model with --model rho.npz"
            )
        return swingup_for(job.design.K, rho, job.rig, arm_limit=self.arm_limit, energy_gain=self.energy_gain,
                           catch_angle=self.catch_angle, progress=progress)

# --------------------------------------------------------------------------------------
# The firmware: the swing-up's modes in the exported C controller (rip_cli.control.export)


def c_modes(K, params: SwingUpParams, rho, dt: float, delay: float):
    """The swing-up as modes of the exported C controller: ``(modes, initial_mode)``.

    Mode ``SWING`` (0) and ``BALANCE`` (1), numbered as :data:`SWING` and :data:`BALANCE`;
    every expression is written in the order :class:`SwingUpController` evaluates it,
    with its constants computed here exactly as the Python products are, so the C
    commands are the Python loop's to rounding of ``sin``/``cos``. ``rip_voltage()`` of
    the file stays the balance law alone. The catch test's arm prediction is the sampled
    balance loop at ``dt`` [s] with ``delay`` [samples] (:func:`arm_prediction`), the
    same rows :class:`SwingUpController` tests with.

    Returns
    -------
    modes : tuple of rip_cli.control.export.CMode
    initial_mode : str, the C body of ``rip_initial_mode``.
    """
    p = params
    M = arm_prediction(rho, K, p.catch_horizon, dt, delay)
    if not np.all(np.isfinite(M)):
        raise InputError("--export-c: the balance loop's arm prediction is not finite")
    constants = _c_constants(p, rho)
    swing = "\n".join([
        balance_mode(K).definitions,
        "",
        "/* Swing-up (rip_cli/loop/swingup_law.py): energy pumping in the units of (9-7), then u = -K x. */",
        *[f"#define {name} {c_double(value)}" for name, value in constants],
        "",
        *_C_CLIP_AND_ENERGY,
        "/* The arm angle of the sampled balance loop (9-18) at RIP_SU_PREDICTION sample instants",
        f" * over the next {c_double(p.catch_horizon)} s (dt {c_double(dt)} s, input delay {c_double(float(delay))}"
        " samples, the commands on their way taken as -K x):",
        " * alpha(t_i) = rip_su_arm[i] . x (rip_cli.loop.swingup_law.arm_prediction). */",
        f"#define RIP_SU_PREDICTION {M.shape[0]}",
        "static const double rip_su_arm[RIP_SU_PREDICTION][RIP_N_STATES] = {",
        *[f"    {{{', '.join(c_double(v) for v in row)}}}," for row in M],
        "};",
        "",
        *_C_SWING,
    ])
    hold = "\n".join(_C_HOLD)
    initial = "\n".join([
        "    return rip_catchable(x) ? RIP_MODE_BALANCE : RIP_MODE_SWING;",
    ])
    return (CMode("SWING", "rip_command_swing", swing), CMode("BALANCE", "rip_command_hold", hold)), initial


def _c_constants(p: SwingUpParams, rho) -> list[tuple[str, float]]:
    """The swing-up's ``#define`` names and values: rho, the parameters, and the products the
    Python controller forms from the same floats, formed the same way; each checked finite."""
    r1, r2, r3, r4, r5, r6, r7 = (float(v) for v in np.asarray(rho, dtype=float).reshape(7))
    constants = [
        ("RIP_RHO1", r1), ("RIP_RHO2", r2), ("RIP_RHO3", r3), ("RIP_RHO4", r4), ("RIP_RHO5", r5), ("RIP_RHO6", r6),
        ("RIP_RHO7", r7),
        ("RIP_SU_ENERGY_GAIN", p.energy_gain), ("RIP_SU_ENERGY_TARGET", p.energy_target),
        ("RIP_SU_MAX_ACCEL", p.max_accel), ("RIP_SU_ARM_KP", p.arm_kp), ("RIP_SU_ARM_KD", p.arm_kd),
        ("RIP_SU_PD_FADE", p.pd_fade), ("RIP_SU_V_MAX", p.v_max),
        ("RIP_SU_CATCH_ANGLE", p.catch_angle), ("RIP_SU_CATCH_ENERGY", p.catch_energy),
        ("RIP_SU_CATCH_ENERGY_BELOW", p.catch_energy_below), ("RIP_SU_CATCH_RATE", p.catch_rate),
        ("RIP_SU_CATCH_ARM", p.catch_arm), ("RIP_SU_FALL_ANGLE", p.fall_angle),
        ("RIP_SU_VELOCITY_LAG", p.velocity_lag),
        # Products the Python controller forms from the same floats, formed the same way.
        ("RIP_SU_REMOVE", REMOVE_MARGIN * r7), ("RIP_SU_LOWER", LOWER_MARGIN * r7), ("RIP_SU_TRIM_COS", TRIM_COS),
        ("RIP_SU_RAMP", RAMP_SHARE * 2.0 * r7), ("RIP_SU_TWO_RHO7", 2.0 * r7), ("RIP_SU_KICK", KICK_SHARE),
        ("RIP_SU_FRICTION", r5 / r2), ("RIP_SU_BRAKE", 2.0 * p.max_accel), ("RIP_SU_SOFT", ARM_SOFT * p.arm_limit),
    ]
    for name, value in constants:
        if not math.isfinite(value):
            raise InputError(f"--export-c: swing-up parameter {name} is not finite ({value!r})")
    return constants


#: The C swing-up's clip and pendulum energy (rip_energy): the same text for every design.
_C_CLIP_AND_ENERGY = (
    "static double rip_clip(double v, double lo, double hi)",
    "{",
    "    return v < lo ? lo : (v > hi ? hi : v);",
    "}",
    "",
    "/* E = 1/2 beta_dot^2 + rho7 (cos beta - 1): 0 upright at rest, -2 rho7 hanging. */",
    "static double rip_energy(const double x[RIP_N_STATES], double cos_b)",
    "{",
    "    return 0.5 * x[3] * x[3] + RIP_RHO7 * (cos_b - 1.0);",
    "}",
    "",
)


#: The catch test, the pump's voltage and the swing mode, as SwingUpController evaluates them.
_C_SWING = (
    "/* Inside the catch region, approaching the top, the arm predicted within its bound; the",
    " * energy and the prediction of the state RIP_SU_VELOCITY_LAG back, the velocities' own. */",
    "static int rip_catchable(const double x[RIP_N_STATES])",
    "{",
    "    int i;",
    "    const double a = x[0] - RIP_SU_VELOCITY_LAG * x[2], b = x[1] - RIP_SU_VELOCITY_LAG * x[3];",
    "    const double e = 0.5 * x[3] * x[3] + RIP_RHO7 * (cos(b) - 1.0);",
    "    if (!(fabs(x[1]) < RIP_SU_CATCH_ANGLE && x[1] * x[3] <= 0.0 && fabs(b) < RIP_SU_CATCH_ANGLE",
    "          && b * x[3] <= 0.0 && e < RIP_SU_CATCH_ENERGY && e > -RIP_SU_CATCH_ENERGY_BELOW",
    "          && fabs(x[2]) < RIP_SU_CATCH_RATE)) {",
    "        return 0;",
    "    }",
    "    for (i = 0; i < RIP_SU_PREDICTION; ++i) {",
    "        const double *m = rip_su_arm[i];",
    "        if (!(fabs(m[0] * a + m[1] * b + m[2] * x[2] + m[3] * x[3]) < RIP_SU_CATCH_ARM)) {",
    "            return 0;",
    "        }",
    "    }",
    "    return 1;",
    "}",
    "",
    "/* The pump's command [V]: the desired arm acceleration through (9-6) with (9-7) substituted. */",
    "static double rip_swing_voltage(const double x[RIP_N_STATES], double sin_b, double cos_b, double e)",
    "{",
    "    const double a = x[0], ad = x[2], bd = x[3];",
    "    double error = RIP_SU_ENERGY_TARGET - e, outside, lever, direction, cap, pump, stop, accel, sc, v0, gain;",
    "    if (error < -RIP_SU_REMOVE) {",
    "        outside = error + RIP_SU_REMOVE;",
    "    } else {",
    "        outside = error + (cos_b < 0.0 ? RIP_SU_LOWER : 0.0);",
    "        outside = outside > 0.0 ? outside : 0.0;",
    "    }",
    "    error = cos_b > RIP_SU_TRIM_COS ? error : outside;",
    "    lever = bd * cos_b;",
    "    direction = lever >= 0.0 ? 1.0 : -1.0; /* sign(0) = +1: the kick from rest */",
    "    cap = RIP_SU_MAX_ACCEL * rip_clip((e + RIP_SU_TWO_RHO7) / RIP_SU_RAMP, RIP_SU_KICK, 1.0);",
    "    pump = rip_clip(RIP_SU_ENERGY_GAIN * error * direction + (error >= 0.0 ? RIP_SU_FRICTION * lever : 0.0),",
    "                    -cap, cap);",
    "    stop = a + ad * fabs(ad) / RIP_SU_BRAKE;",
    "    if (fabs(stop) > RIP_SU_SOFT) {",
    "        pump = -(stop > 0.0 ? 1.0 : (stop < 0.0 ? -1.0 : 0.0)) * RIP_SU_MAX_ACCEL;",
    "    }",
    "    accel = pump - (RIP_SU_ARM_KP * a + RIP_SU_ARM_KD * ad) / (1.0 + RIP_SU_PD_FADE * fabs(RIP_RHO2 * lever));",
    "    sc = sin_b * cos_b;",
    "    v0 = (-RIP_RHO2 * cos_b * (RIP_RHO7 * sin_b + RIP_RHO3 * ad * ad * sc - RIP_RHO5 * bd) + RIP_RHO4 * ad",
    "          + 2.0 * RIP_RHO3 * ad * bd * sc + RIP_RHO2 * bd * bd * sin_b) / RIP_RHO6;",
    "    gain = (RIP_RHO1 + RIP_RHO3 * sin_b * sin_b - RIP_RHO2 * RIP_RHO2 * cos_b * cos_b) / RIP_RHO6;",
    "    accel = rip_clip(accel, (-RIP_SU_V_MAX - v0) / gain, (RIP_SU_V_MAX - v0) / gain);",
    "    return v0 + gain * accel;",
    "}",
    "",
    "/* Swing mode: pump, or hand over to the balance loop inside the catch region. */",
    "static double rip_command_swing(long k, const double x[RIP_N_STATES], int *mode)",
    "{",
    "    const double sin_b = sin(x[1]), cos_b = cos(x[1]);",
    "    const double e = rip_energy(x, cos_b);",
    "    if (rip_catchable(x)) {",
    "        *mode = RIP_MODE_BALANCE;",
    "        return rip_command_balance(k, x, mode);",
    "    }",
    "    return rip_swing_voltage(x, sin_b, cos_b, e);",
    "}",
)


#: The swing-up's balance mode: u = -K x until the pendulum falls past the fall angle.
_C_HOLD = (
    "/* Balance mode of the swing-up: u = -K x until |beta| passes the fall angle. */",
    "static double rip_command_hold(long k, const double x[RIP_N_STATES], int *mode)",
    "{",
    "    if (fabs(x[1]) > RIP_SU_FALL_ANGLE) {",
    "        const double sin_b = sin(x[1]), cos_b = cos(x[1]);",
    "        *mode = RIP_MODE_SWING;",
    "        return rip_swing_voltage(x, sin_b, cos_b, rip_energy(x, cos_b));",
    "    }",
    "    return rip_command_balance(k, x, mode);",
    "}",
)

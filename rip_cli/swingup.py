"""Swing-up and catch: from the hanging rest to ``u = -K x`` balancing at the upright.

The controller has two modes, switched per plant inside a vectorised batch:

* ``SWING`` (0): energy pumping after Åström and Furuta. In the normalized units of
  (9-7) the pendulum's energy is ``E = ½ beta_dot² + rho7 (cos beta − 1)``: 0 at the
  upright rest, ``−2 rho7`` hanging. With the arm's acceleration ``a`` as the input,
  (9-7) gives ``dE/dt = beta_dot (rho2 cos beta · a + rho3 alpha_dot² sin beta cos beta
  − rho5 beta_dot)``, so the desired arm acceleration

      a = sat(k_E (E_target − E) · sign(beta_dot cos beta) + friction, a_max) − kp alpha − kd alpha_dot

  (the friction term only while energy is being added)

  raises the energy towards ``E_target`` a little above ``E_up = 0`` (``sign(0) = +1``:
  from exact rest the first command is a kick); the PD term keeps the arm near 0 and a
  travel guard brakes it before half its limit. The desired acceleration becomes
  a voltage through the arm equation (9-6) with (9-7) substituted for ``beta_ddot``
  (the model's own inverse dynamics, in the identified ``rho``).
* ``BALANCE`` (1): ``u = -K x_hat`` with beta wrapped to [-pi, pi).

``SWING`` hands over to ``BALANCE`` inside the catch region (``|beta| < catch_angle``,
the energy within a band around ``E_up``, the arm slow, the pendulum approaching the
top, and the balance loop predicted to keep the arm inside its travel: the linear
closed loop (9-18) with ``K``, run from the catch state for ``catch_horizon`` seconds,
keeps ``|alpha|`` below ``catch_arm``); ``BALANCE`` gives up and swings again once
``|beta|`` exceeds ``fall_angle`` (> ``catch_angle``: hysteresis). ``rip verify --x0
hanging`` checks that the balance loop holds the whole catch region.

:func:`design_swingup` derives every parameter from ``rho`` and the rig (``v_max``,
arm travel); the user may override any of them. :class:`SwingUpController` implements
the closed-loop controller protocol (``n_modes``, ``initial_mode``, ``command``) of
:mod:`rip_cli.simulate` and the project's loop; everything is arrays over plants.
The gains artefact stores the parameters as ``swingup_params`` (values) with
``swingup_names`` (their names, :data:`PARAM_NAMES`) and ``swingup_rho``, the model
they were designed from (docs/contract.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import defaults as D
from .errors import DesignError, InputError
from .montecarlo import clopper_pearson
from .validation import finite_or_none as _num
from .verify import Verification as _Verification

SWING, BALANCE = 0, 1
MODE_NAMES = ("swing", "balance")
#: Arm travel assumed when neither the user nor the rig gives one [rad].
DEFAULT_ARM_LIMIT = D.SWINGUP_ARM_LIMIT
#: Share of the zero-speed acceleration at ``v_max`` the pump may ask for: the rest of
#: the voltage is left for the back-emf, the PD term and the coupling.
VOLTAGE_SHARE = 0.2
#: Energy error (share of rho7) beyond which the pump asks for all of max_accel.
ENERGY_SHARE = 0.125
#: Arm swing, as a share of the travel limit, that the pump alone may cause.
ARM_SHARE = 0.4
#: Share of the travel limit beyond which the pump may not push the arm further out.
ARM_SOFT = 0.5
#: cos(beta) above which the pump may take energy out (within ~45° of the top).
TRIM_COS = 0.85
#: Extra energy (share of rho7) the pump aims for below the horizontal.
LOWER_MARGIN = 0.1
#: Excess energy (share of rho7) beyond which the pump takes energy out anywhere.
REMOVE_MARGIN = 0.25
#: Share of the travel limit the balance loop may be predicted to swing the arm to, from
#: a catch state, and the prediction's horizon in time constants of its slowest mode
#: (at least CATCH_HORIZON_MIN seconds), sampled at PREDICTION_POINTS instants.
CATCH_ARM = 0.95
CATCH_HORIZON_TAU = 6.0
CATCH_HORIZON_MIN = 2.0
PREDICTION_POINTS = 80
#: Largest catch angle tried [rad] (the fit shrinks it until the balance loop holds it).
CATCH_ANGLE = 0.6
#: The pump's bound at rest (the kick), as a share of ``max_accel``, and the share of
#: the hanging-to-upright energy gap after which the pump may use all of ``max_accel``.
KICK_SHARE = 0.3
#: The arm PD is tuned to w0 / ARM_PD_DIVISOR with damping 0.7: slow beside the swing.
ARM_PD_DIVISOR = 4.0
RAMP_SHARE = 0.25


@dataclass(frozen=True)
class SwingUpParams:
    """Parameters of the swing-up controller (normalized units of (9-6)/(9-7)).

    Attributes
    ----------
    energy_gain : 1/rad
        ``k_E``: desired arm acceleration [rad/s²] per unit of energy error [rad²/s²].
    max_accel : rad/s²
        ``a_max``: bound on the pump's arm acceleration (also the kick from rest).
    arm_kp : 1/s²
        Arm position gain of the PD term.
    arm_kd : 1/s
        Arm rate gain of the PD term.
    arm_limit : rad
        Travel limit of the arm; the pump does not push beyond ``ARM_SOFT`` of it.
    catch_angle : rad
        ``|beta|`` below which the balance loop may take over.
    catch_energy : rad²/s²
        ``|E − E_up|`` below which the balance loop may take over.
    catch_rate : rad/s
        ``|alpha_dot|`` below which the balance loop may take over.
    fall_angle : rad
        ``|beta|`` beyond which the balance loop gives up and the pump resumes.
    energy_target : rad²/s²
        Energy the pump aims for, a little above ``E_up = 0``: an identified ``rho7``
        that is off by a few per cent would otherwise leave the swing short of the top.
    catch_arm : rad
        Bound on the arm's excursion predicted for the balance loop from a catch state:
        ``max |alpha(t)|`` over ``0 <= t <= catch_horizon`` of the linear closed loop
        (9-18) with ``K`` (:func:`arm_prediction`), below which it may take over.
        Where the arm is and where it heads both count, each with the weight the
        balance loop gives it.
    catch_horizon : s
        How far ahead that prediction looks (0: the arm's position alone).
    catch_energy_below : rad²/s²
        How far below ``E_up`` the energy may be for a catch (the band is
        ``-catch_energy_below < E < catch_energy``): a pendulum creeping up short of the
        top is harder to hold (the arm must sweep under it) than one arriving with speed.
    v_max : V
        The amplifier's limit: the swing asks only for arm accelerations (9-6) can give
        within it, so the pump's energy bookkeeping holds even when the pendulum's
        reaction on the arm is large.
    pd_fade : s/rad
        The arm's PD is scaled by ``1 / (1 + pd_fade |rho2 cos(beta) beta_dot|)``: faded
        where it would disturb the swing's energy most (0: never faded).
    velocity_lag : s
        How far behind the controller's filtered-difference velocities are
        (:func:`velocity_lag`). The catch test takes the angles that far back with them,
        so its energy and arm prediction are of one consistent (if slightly old) state:
        a pendulum slowing on its way up reads faster than it is, and its energy high.
    """

    energy_gain: float
    max_accel: float
    arm_kp: float
    arm_kd: float
    arm_limit: float
    catch_angle: float
    catch_energy: float
    catch_rate: float
    fall_angle: float
    energy_target: float = 0.0
    catch_arm: float = math.inf
    catch_horizon: float = 0.0
    catch_energy_below: float = math.inf
    v_max: float = math.inf
    pd_fade: float = 0.0
    velocity_lag: float = 0.0

    def validate(self) -> "SwingUpParams":
        """Raise InputError naming the first parameter out of range; return self."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and (math.isfinite(value) or f.name in _MAY_BE_INF)):
                raise InputError(f"swing-up parameter {f.name} must be a finite number, got {value!r}")
            if f.name in ("arm_kp", "arm_kd", "energy_target", "catch_horizon", "pd_fade", "velocity_lag"):
                if value < 0:
                    raise InputError(f"swing-up parameter {f.name} must be zero or positive, got {value:g}")
            elif not value > 0:
                raise InputError(f"--{_option(f.name)} must be positive, got {value:g}")
        if not self.catch_angle < self.fall_angle:
            raise InputError(
                f"--catch-angle {self.catch_angle:g} rad must be below the fall angle {self.fall_angle:g} rad "
                "(the hysteresis between catching and giving up)"
            )
        if self.fall_angle >= math.pi / 2:
            raise InputError(f"--fall-angle must be below pi/2 rad (past the horizontal), got {self.fall_angle:g}")
        if self.arm_limit > 2 * math.pi:
            raise InputError(f"--arm-limit must be at most 2 pi rad, got {self.arm_limit:g}")
        return self

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in PARAM_NAMES], dtype=float)

    def to_dict(self) -> dict:
        return {name: float(getattr(self, name)) for name in PARAM_NAMES}

    @classmethod
    def from_arrays(cls, names, values, where: str = "gains") -> "SwingUpParams":
        """Rebuild from the artefact's ``swingup_names`` and ``swingup_params``.

        Raises InputError naming what is missing or malformed.
        """
        names = [str(n) for n in np.atleast_1d(names)]
        values = np.atleast_1d(np.asarray(values, dtype=float))
        if len(names) != values.size:
            raise InputError(
                f"{where}: 'swingup_names' has {len(names)} entries but 'swingup_params' {values.size}"
            )
        given = dict(zip(names, values.tolist()))
        missing = [name for name in PARAM_NAMES if name not in given]
        if missing:
            raise InputError(f"{where}: swing-up parameter '{missing[0]}' is missing from 'swingup_names' "
                             "(a swing-up designed by an earlier rip? design it again with design --swing-up)")
        try:
            return cls(**{name: float(given[name]) for name in PARAM_NAMES}).validate()
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None


_MAY_BE_INF = ("catch_arm", "catch_energy_below", "v_max")
PARAM_NAMES = tuple(f.name for f in dataclasses.fields(SwingUpParams))
PARAM_UNITS = {
    "energy_gain": "1/rad", "max_accel": "rad/s^2", "arm_kp": "1/s^2", "arm_kd": "1/s",
    "arm_limit": "rad", "catch_angle": "rad", "catch_energy": "rad^2/s^2", "catch_rate": "rad/s",
    "fall_angle": "rad", "energy_target": "rad^2/s^2", "catch_arm": "rad", "catch_horizon": "s", "catch_energy_below": "rad^2/s^2", "v_max": "V", "pd_fade": "s/rad", "velocity_lag": "s",
}


def _option(name: str) -> str:
    return name.replace("_", "-")


def energy(rho, beta, beta_dot):
    """Pendulum energy ``½ beta_dot² + rho7 (cos beta − 1)`` of (9-7) [rad²/s²]; 0 upright at rest."""
    r7 = np.asarray(rho, dtype=float)[..., 6]
    return 0.5 * np.asarray(beta_dot) ** 2 + r7 * (np.cos(beta) - 1.0)


def voltage_for_acceleration(r, beta, alpha_dot, beta_dot, accel):
    """Voltage that gives the arm the acceleration ``accel`` by (9-6) with (9-7) substituted.

    Parameters
    ----------
    r : sequence of 7 floats or arrays, rho1…rho7
    beta, alpha_dot, beta_dot, accel : arrays (n_plants,) [rad, rad/s, rad/s, rad/s²]

    Returns
    -------
    ndarray (n_plants,) [V], before any clamp.
    """
    r1, r2, r3, r4, r5, r6, r7 = r
    s, c = np.sin(beta), np.cos(beta)
    sc = s * c
    # beta_ddot from (9-7) with alpha_ddot = accel; then (9-6) solved for v.
    beta_ddot = r7 * s + r2 * c * accel + r3 * alpha_dot * alpha_dot * sc - r5 * beta_dot
    return ((r1 + r3 * s * s) * accel - r2 * c * beta_ddot + r4 * alpha_dot
            + 2.0 * r3 * alpha_dot * beta_dot * sc + r2 * beta_dot * beta_dot * s) / r6


@dataclass
class SwingUpDesign:
    """What :func:`design_swingup` returns: the parameters and how they were chosen."""

    params: SwingUpParams
    rho: np.ndarray
    settings: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        """The optional arrays it adds to ``rip.gains/1``."""
        return {
            "swingup_params": self.params.as_array(),
            "swingup_names": np.array(PARAM_NAMES),
            "swingup_rho": np.asarray(self.rho, dtype=float),
        }

    def header_modes(self, K) -> dict:
        """``modes`` and ``initial_mode`` for :meth:`rip_cli.design.DesignRun.header` (:func:`c_modes`)."""
        modes, initial = c_modes(K, self.params, self.rho)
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
) -> SwingUpDesign:
    """Swing-up parameters from the identified ``rho`` and the rig's limits.

    Parameters
    ----------
    rho : array_like (7,)
        The model the balance gain was designed from.
    K : array_like (1, 4), optional
        The balance gain: the catch test predicts the arm's excursion under it for
        ``catch_horizon`` (:data:`CATCH_HORIZON_TAU` time constants of its slowest mode on
        (9-18), at least :data:`CATCH_HORIZON_MIN` s); without it only ``|alpha|`` counts.
    v_max : V
        The amplifier's saturation voltage.
    arm_limit : rad, optional
        Arm travel (default :data:`DEFAULT_ARM_LIMIT`).
    energy_gain, max_accel, catch_angle, catch_energy, catch_rate, fall_angle, arm_kp, arm_kd, energy_target : optional
        Overrides of the defaults below.
    voltage_share, pd_divisor, pd_fade : the tunings :func:`swingup_for` screens.
    velocity_lag : s
        The delay of the loop's velocity estimate (:func:`rip_cli.loop.velocity_lag`).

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
    from .model import consistency_problems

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
        catch_horizon=_catch_horizon(rho, K),
        catch_energy_below=float(0.03 * r7),
        v_max=float(v_max),
        pd_fade=float(pd_fade),
        velocity_lag=float(velocity_lag),
    ).validate()
    settings = {"v_max": float(v_max), "w0": w0, "accel_from_voltage": a_voltage, "accel_from_arm": a_arm,
                "voltage_share": voltage_share, "pd_divisor": pd_divisor}
    return SwingUpDesign(params=params, rho=rho, settings=settings, notes=notes)


def _catch_horizon(rho, K) -> float:
    """How far ahead the catch test predicts the arm [s]: :data:`CATCH_HORIZON_TAU` times
    ``1 / min |Re p|`` over the poles of (9-18) closed by ``K``, at least
    :data:`CATCH_HORIZON_MIN`; 0 without ``K`` (or with a loop that does not decay)."""
    if K is None:
        return 0.0
    from .linearize import state_matrices

    A, B = state_matrices(rho)
    poles = np.linalg.eigvals(A - B @ np.asarray(K, dtype=float).reshape(1, 4))
    slowest = float(np.min(-poles.real))
    return max(CATCH_HORIZON_MIN, CATCH_HORIZON_TAU / slowest) if slowest > 0 else 0.0


def arm_prediction(rho, K, horizon: float, points: int = PREDICTION_POINTS) -> np.ndarray:
    """Rows ``c e^{(A - B K) t_i}``, ``c = [1, 0, 0, 0]``: the arm angle of the linear balance loop.

    ``alpha(t_i) = M[i] @ x`` from the state ``x`` at ``t = 0``, for ``t_i`` evenly spaced
    over ``[0, horizon]``, with ``A``, ``B`` of (9-18) at ``rho``.

    Parameters
    ----------
    rho : (7,)
    K : (1, 4) [V/rad, V/rad, V s/rad, V s/rad]
    horizon : s; 0 gives the single row ``[1, 0, 0, 0]`` (the arm's position alone).
    points : number of instants.

    Returns
    -------
    ndarray (points, 4), or (1, 4) for a zero horizon [rad per unit of state].
    """
    if not horizon > 0:
        return np.array([[1.0, 0.0, 0.0, 0.0]])
    from scipy.linalg import expm

    from .linearize import state_matrices

    A, B = state_matrices(np.asarray(rho, dtype=float))
    step = expm((A - B @ np.asarray(K, dtype=float).reshape(1, 4)) * (horizon / (points - 1)))
    rows = [np.array([1.0, 0.0, 0.0, 0.0])]
    for _ in range(points - 1):
        rows.append(rows[-1] @ step)
    return np.array(rows)


def predicted_arm_peak(M: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``max_i |M[i] @ x|`` per state, term by term in a fixed order (as the C header).

    Parameters
    ----------
    M : (points, 4) from :func:`arm_prediction`.
    x : (n, 4) states.

    Returns
    -------
    ndarray (n,) [rad]
    """
    alpha = (M[:, 0] * x[:, :1] + M[:, 1] * x[:, 1:2]) + M[:, 2] * x[:, 2:3]
    return np.abs(alpha + M[:, 3] * x[:, 3:4]).max(axis=1)


class SwingUpController:
    """Energy swing-up, catch and balance, for a batch of plants.

    Implements the closed-loop controller protocol: ``n_modes``,
    ``initial_mode(x_hat) -> (n_plants,) int8`` and ``command(k, x_hat, mode) -> (u, mode)``
    with ``x_hat`` (n_plants, 4) = [alpha, beta wrapped to [-pi, pi), alpha_dot,
    beta_dot] as the controller estimates them and ``u`` (n_plants,) [V] before the
    amplifier's clamp.

    Parameters
    ----------
    K : array_like (1, 4)
        Balance gain for ``u = -K x``.
    params : SwingUpParams
    rho : array_like (7,)
        The model the controller inverts (the one it was designed from, not the plant's).
    """

    n_modes = 2

    def __init__(self, K, params: SwingUpParams, rho):
        self.K = np.asarray(K, dtype=float).reshape(1, 4)
        self.params = params
        self.rho = np.asarray(rho, dtype=float)
        if self.rho.shape[-1:] != (7,) or self.rho.ndim > 2:
            raise InputError(f"swing-up: rho must have shape (7,) or (n_plants, 7), got {self.rho.shape}")
        # rho1…rho7 as floats, or as (n_plants,) arrays for a controller per plant.
        self._r = tuple(self.rho[..., k] for k in range(7))
        horizon = np.unique(np.asarray(params.catch_horizon, dtype=float))
        if horizon.size != 1:
            raise InputError("swing-up: every plant of a batch must share one catch_horizon")
        if self.rho.ndim == 2 and not np.all(self.rho == self.rho[0]):
            raise InputError("swing-up: the catch test predicts the arm on one design model; "
                             "a batch of controllers must share rho")
        #: The balance loop's arm prediction the catch test uses (:func:`arm_prediction`).
        self.prediction = arm_prediction(self.rho.reshape(-1, 7)[0], self.K, float(horizon[0]))

    def catchable(self, x_hat: np.ndarray) -> np.ndarray:
        """(n_plants,) bool: ``x_hat`` is inside the catch region.

        ``|beta|`` and the approach are judged on ``x_hat``; the energy, the arm's rate
        and its predicted excursion on the state ``velocity_lag`` back (the angles moved
        back along the velocities), which the filtered velocities belong to.
        """
        p = self.params
        lag = np.asarray(p.velocity_lag, dtype=float)
        x = x_hat.copy()
        x[:, 0] -= lag * x_hat[:, 2]
        x[:, 1] -= lag * x_hat[:, 3]
        alpha, beta, alpha_dot, beta_dot = x.T
        e = energy(self.rho, beta, beta_dot)
        # Approaching (or at rest): a pendulum leaving the top is left to swing once more.
        near = ((np.abs(x_hat[:, 1]) < p.catch_angle) & (x_hat[:, 1] * beta_dot <= 0.0)
                & (np.abs(beta) < p.catch_angle) & (beta * beta_dot <= 0.0)
                & (e < p.catch_energy) & (e > -p.catch_energy_below) & (np.abs(alpha_dot) < p.catch_rate))
        # The arm's predicted excursion is costly: only for the few states near the top.
        candidates = np.flatnonzero(near)
        if candidates.size:
            arm = np.broadcast_to(np.asarray(p.catch_arm, dtype=float), near.shape)[candidates]
            near[candidates] = predicted_arm_peak(self.prediction, x[candidates]) < arm
        return near

    def initial_mode(self, x_hat: np.ndarray) -> np.ndarray:
        return np.where(self.catchable(x_hat), BALANCE, SWING).astype(np.int8)

    def swing_voltage(self, x_hat: np.ndarray, sin_b=None, cos_b=None, e=None) -> np.ndarray:
        """(n_plants,) [V]: the pump's command (``sin_b``, ``cos_b``, ``e`` of ``x_hat`` if known)."""
        p = self.params
        alpha, beta, alpha_dot, beta_dot = x_hat.T
        r1, r2, r3, r4, r5, r6, r7 = self._r
        if sin_b is None:
            sin_b, cos_b = np.sin(beta), np.cos(beta)
            e = 0.5 * beta_dot * beta_dot + r7 * (cos_b - 1.0)
        # Energy is only taken out near the top (cos beta > TRIM_COS), where the estimate
        # is good whatever rho7's error: it errs by (rho7 - rho7_true)(cos beta - 1), up
        # to twice that at the bottom, where a wrong rho7 would make the pump fight
        # itself. Elsewhere it is only added, aiming LOWER_MARGIN rho7 higher below the
        # horizontal, or taken out when there is clearly too much (more than the estimate
        # can err by there, REMOVE_MARGIN rho7): a pendulum circling over the top, which the
        # top alone could only slow by pushing the arm the same way on every pass.
        error = p.energy_target - e
        outside = np.where(error < -REMOVE_MARGIN * r7, error + REMOVE_MARGIN * r7,
                           np.maximum(error + np.where(cos_b < 0.0, LOWER_MARGIN * r7, 0.0), 0.0))
        error = np.where(cos_b > TRIM_COS, error, outside)
        # Åström–Furuta: sat(k_E (E_target - E) sign(beta_dot cos beta)), sign(0) = +1 (the
        # kick from exact rest), plus (while adding energy) the share cos²(beta) of the
        # pendulum's friction rho5 beta_dot² that the arm can return where its lever
        # rho2 cos(beta) is good.
        # The bound grows with the energy already in the swing, from a kick of KICK_SHARE
        # a_max at rest to a_max RAMP_SHARE of the way up: pushed at full strength from
        # rest, the arm would drift by a_max T0 / 4 in the first half swing.
        lever = beta_dot * cos_b
        direction = np.where(lever >= 0.0, 1.0, -1.0)
        cap = p.max_accel * np.clip((e + 2.0 * r7) / (RAMP_SHARE * 2.0 * r7), KICK_SHARE, 1.0)
        # The friction compensation only while energy is being added: a pendulum with
        # too much energy is left to its friction.
        friction = np.where(error >= 0.0, (r5 / r2) * lever, 0.0)
        pump = np.clip(p.energy_gain * error * direction + friction, -cap, cap)
        # Travel guard: where the arm, braked at max_accel, would stop beyond ARM_SOFT of
        # its limit, the pump gives way to braking back towards the middle.
        stop = alpha + alpha_dot * np.abs(alpha_dot) / (2.0 * p.max_accel)
        pump = np.where(np.abs(stop) > ARM_SOFT * p.arm_limit, -np.sign(stop) * p.max_accel, pump)
        # The arm's PD acts on the pendulum's energy through the same lever as the pump;
        # pd_fade fades it where the lever rho2 cos(beta) beta_dot is strong.
        accel = pump - (p.arm_kp * alpha + p.arm_kd * alpha_dot) / (1.0 + p.pd_fade * np.abs(r2 * lever))
        # (9-6) with (9-7) substituted is affine in the arm acceleration: v = v0 + gain a.
        # Only what ±v_max allows is asked for, so the energy bookkeeping stays true.
        sc = sin_b * cos_b
        v0 = (-r2 * cos_b * (r7 * sin_b + r3 * alpha_dot * alpha_dot * sc - r5 * beta_dot) + r4 * alpha_dot
              + 2.0 * r3 * alpha_dot * beta_dot * sc + r2 * beta_dot * beta_dot * sin_b) / r6
        gain = (r1 + r3 * sin_b * sin_b - r2 * r2 * cos_b * cos_b) / r6
        accel = np.clip(accel, (-p.v_max - v0) / gain, (p.v_max - v0) / gain)
        return v0 + gain * accel

    def balance_voltage(self, x_hat: np.ndarray) -> np.ndarray:
        """``-K x_hat``, term by term in a fixed order (as the C header computes it): no BLAS
        summation order, so a plant gets the same command alone or in any batch."""
        k = self.K[0]
        return -(k[0] * x_hat[:, 0] + k[1] * x_hat[:, 1] + k[2] * x_hat[:, 2] + k[3] * x_hat[:, 3])

    def command(self, k: int, x_hat: np.ndarray, mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        beta, beta_dot = x_hat[:, 1], x_hat[:, 3]
        sin_b, cos_b = np.sin(beta), np.cos(beta)
        e = 0.5 * beta_dot * beta_dot + self._r[6] * (cos_b - 1.0)
        fallen = np.abs(beta) > self.params.fall_angle
        mode = np.where(mode == BALANCE, np.where(fallen, SWING, BALANCE),
                        np.where(self.catchable(x_hat), BALANCE, SWING)).astype(np.int8)
        u = np.where(mode == BALANCE, self.balance_voltage(x_hat), self.swing_voltage(x_hat, sin_b, cos_b, e))
        return u, mode


def load_swingup(artefact) -> tuple[SwingUpParams, np.ndarray] | None:
    """The swing-up parameters and design rho of a loaded gains artefact, or None if it has none."""
    if "swingup_params" not in artefact.arrays:
        return None
    where = f"artefact {artefact.path}"
    if "swingup_names" not in artefact.arrays or artefact.arrays["swingup_names"].dtype.kind != "U":
        raise InputError(f"{where}: has 'swingup_params' but no 'swingup_names' naming them")
    values = artefact.arrays["swingup_params"]
    if values.dtype.kind not in "fiu" or values.ndim != 1:
        raise InputError(f"{where}: 'swingup_params' must be a 1-D array of numbers, got shape {values.shape}")
    params = SwingUpParams.from_arrays(artefact.arrays["swingup_names"], values, where)
    rho = artefact.array("swingup_rho", (7,))
    return params, rho


# --------------------------------------------------------------------------------------
# Verification from the hanging rest

#: The hanging rest, the pendulum straight down.
HANGING = (0.0, math.pi, 0.0, 0.0)
#: Monte Carlo initial states: uniform within these of the hanging rest (alpha, beta
#: [rad], alpha_dot, beta_dot [rad/s]).
HANGING_SPREAD = (0.05, 0.05, 0.1, 0.1)
#: Default time limit to be caught [s], and how long the balance must then be seen.
CATCH_TIME = D.SWINGUP_CATCH_TIME_S
BALANCE_TIME = D.SWINGUP_BALANCE_S
#: Checks on a swing-up run: name, metric, limit field, comparison, unit, description.
SWINGUP_CHECKS = (
    ("caught", "catch_time", "catch_time", "<=", "s", "time of the last catch (inf: never balanced at the end)"),
    ("balanced", "max_beta_after", "max_beta", "<=", "rad", "max |beta| from the last catch on"),
    ("settled", "settled_beta", "settle_band", "<=", "rad", "max |beta| from settle_time after the last catch on"),
    ("arm_travel", "max_abs_alpha", "arm_limit", "<=", "rad", "max |alpha| over the whole run"),
    ("voltage", "saturation", "max_saturation", "<=", "fraction", "share of samples with the command clamped at ±v_max"),
    ("catch_attempts", "attempts", "max_attempts", "<=", "", "switches from swing-up to balance"),
)


@dataclass(frozen=True)
class SwingUpLimits:
    """Pass/fail limits of a swing-up verification.

    Attributes
    ----------
    catch_time : s, caught (finally) by then.
    max_beta : rad, bound on |beta| from the last catch on (default: the fall angle).
    settle_band : rad, band |beta| must be inside from ``settle_time`` after the catch.
    settle_time : s after the catch.
    arm_limit : rad, bound on |alpha| over the run (default: the design's arm limit).
    max_saturation : fraction of samples clamped at ±v_max.
    max_attempts : catches allowed (a fall and a new catch count twice).
    min_success : fraction of Monte Carlo plants that must pass.
    """

    catch_time: float = D.SWINGUP_LIMITS["catch_time"]
    max_beta: float | None = D.SWINGUP_LIMITS["max_beta"]
    settle_band: float = D.SWINGUP_LIMITS["settle_band"]
    settle_time: float = D.SWINGUP_LIMITS["settle_time"]
    arm_limit: float | None = D.SWINGUP_LIMITS["arm_limit"]
    max_saturation: float = D.SWINGUP_LIMITS["max_saturation"]
    max_attempts: int = D.SWINGUP_LIMITS["max_attempts"]
    min_success: float = D.SWINGUP_LIMITS["min_success"]

    def resolved(self, params: SwingUpParams) -> "SwingUpLimits":
        return dataclasses.replace(
            self,
            max_beta=params.fall_angle if self.max_beta is None else self.max_beta,
            arm_limit=params.arm_limit if self.arm_limit is None else self.arm_limit,
        )

    def validate(self, duration: float) -> None:
        for name in ("catch_time", "settle_band", "settle_time", "max_beta", "arm_limit"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"--{_option(name)} must be a positive number, got {value:g}")
        if not (0 < self.max_saturation <= 1):
            raise InputError(f"--max-saturation must be a fraction in (0, 1], got {self.max_saturation:g}")
        if not (0 <= self.min_success <= 1):
            raise InputError(f"--min-success must be a fraction in [0, 1], got {self.min_success:g}")
        if not self.max_attempts >= 1:
            raise InputError(f"--max-attempts must be at least 1, got {self.max_attempts}")
        if self.catch_time + self.settle_time >= duration:
            raise InputError(
                f"--duration {duration:g} s leaves no time to see the balance: it must exceed the catch "
                f"time limit {self.catch_time:g} s plus the settle time {self.settle_time:g} s"
            )


@dataclass
class SwingUpMetrics:
    """Per-run reductions of a swing-up batch, each ``(n_runs,)``."""

    catch_time: np.ndarray
    max_beta_after: np.ndarray
    settled_beta: np.ndarray
    max_abs_alpha: np.ndarray
    saturation: np.ndarray
    attempts: np.ndarray
    peak_energy: np.ndarray
    diverged: np.ndarray

    def values(self) -> np.ndarray:
        return np.stack([getattr(self, metric).astype(float) for _, metric, *_ in SWINGUP_CHECKS], axis=-1)

    def ratios(self, limits: SwingUpLimits) -> np.ndarray:
        bounds = np.array([float(getattr(limits, bound)) for _, _, bound, *_ in SWINGUP_CHECKS])
        with np.errstate(invalid="ignore"):
            return np.nan_to_num(self.values() / bounds, nan=np.inf)

    def passed(self, limits: SwingUpLimits) -> np.ndarray:
        """(n_runs, n_checks) bool."""
        return self.ratios(limits) <= 1.0

    def take(self, index) -> "SwingUpMetrics":
        return SwingUpMetrics(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

    def run(self, i: int) -> dict:
        out = {metric: _num(getattr(self, metric)[i]) for _, metric, *_ in SWINGUP_CHECKS}
        out["attempts"] = int(self.attempts[i])
        out["peak_energy"] = _num(self.peak_energy[i])
        out["diverged"] = bool(self.diverged[i])
        return out


class _SwingPeaks:
    """Monitor reducing a swing-up batch on the fly (and keeping the first ``keep`` runs whole)."""

    def __init__(self, rho, n_runs: int, n: int, settle_samples: int, keep: int = 0):
        self.r7 = np.broadcast_to(np.asarray(rho, dtype=float), (n_runs, 7))[:, 6]
        self.settle = settle_samples
        self.max_alpha = np.zeros(n_runs)
        self.max_beta_after = np.full(n_runs, np.inf)
        self.settled = np.full(n_runs, np.inf)
        self.clamped = np.zeros(n_runs, dtype=np.int64)
        self.attempts = np.zeros(n_runs, dtype=np.int64)
        self.caught_at = np.full(n_runs, -1, dtype=np.int64)
        self.peak_energy = np.full(n_runs, -np.inf)
        self.previous = np.zeros(n_runs, dtype=np.int8)
        self.keep = keep
        self.x = np.empty((n, keep, 4))
        self.v = np.empty((n, keep))
        self.mode = np.empty((n, keep), dtype=np.int8)

    def __call__(self, k, x, v, saturated, mode):
        if self.keep:
            self.x[k], self.v[k], self.mode[k] = x[: self.keep], v[: self.keep], mode[: self.keep]
        beta = np.abs(np.remainder(x[:, 1] + np.pi, 2 * np.pi) - np.pi)
        np.maximum(self.max_alpha, np.abs(x[:, 0]), out=self.max_alpha)
        np.maximum(self.peak_energy, 0.5 * x[:, 3] ** 2 + self.r7 * (np.cos(x[:, 1]) - 1.0), out=self.peak_energy)
        self.clamped += saturated
        balancing = mode == BALANCE
        new = balancing & (self.previous != BALANCE)
        self.attempts += new
        self.caught_at = np.where(new, k, np.where(balancing, self.caught_at, -1))
        # Peaks since the latest catch: reset at every new catch, void while swinging.
        self.max_beta_after = np.where(new, beta, np.where(balancing, np.maximum(self.max_beta_after, beta), np.inf))
        late = balancing & (k - self.caught_at >= self.settle)
        self.settled = np.where(new, 0.0, np.where(late, np.maximum(self.settled, beta),
                                                   np.where(balancing, self.settled, np.inf)))
        self.previous = mode

    def metrics(self, n: int, dt: float, diverged: np.ndarray) -> SwingUpMetrics:
        caught = (self.caught_at >= 0) & ~diverged
        bad = np.where(caught, 0.0, np.inf)
        return SwingUpMetrics(
            catch_time=np.where(caught, self.caught_at * dt, np.inf),
            max_beta_after=self.max_beta_after + bad,
            settled_beta=np.where(caught & (n - 1 - self.caught_at >= self.settle), self.settled, np.inf),
            max_abs_alpha=np.where(diverged, np.inf, self.max_alpha),
            saturation=self.clamped / n,
            attempts=self.attempts,
            peak_energy=self.peak_energy,
            diverged=diverged.copy(),
        )


#: The arm's position and rate are gridded this finely over their box to find the catch
#: region's edge in them (:func:`catch_region_states`).
ARM_GRID = 9


def catch_region_states(params: SwingUpParams, rho, K) -> np.ndarray:
    """States on the edge of the catch region, approaching the upright, shape (n, 4).

    Both sides and the energy at either end of its band; for each, the arm's position
    and rate on a grid over ``|alpha| <= catch_arm``, ``|alpha_dot| <= catch_rate``
    (:data:`ARM_GRID` points a side), keeping the points inside the region (the balance
    loop predicted to keep the arm within ``catch_arm``, :func:`arm_prediction`) that
    lie on its edge: on the box's edge or beside a point outside. The balance loop must
    hold every one.

    Parameters
    ----------
    params : SwingUpParams
    rho : (7,) the design model (the energy and the prediction are measured in it).
    K : (1, 4) the balance gain.
    """
    rho = np.asarray(rho, dtype=float)
    edge = 0.98  # inside by more than an encoder count
    theta = edge * params.catch_angle
    # The slowest entry: at rest on the edge, if the band reaches that low; the fastest:
    # the top of the band.
    speeds = sorted({math.sqrt(max(0.0, 2.0 * (e - rho[6] * (math.cos(theta) - 1.0))))
                     for e in (-edge * min(params.catch_energy_below, params.catch_energy), edge * params.catch_energy)})
    arm = edge * min(params.catch_arm, params.arm_limit)
    a, ad = np.meshgrid(np.linspace(-arm, arm, ARM_GRID), np.linspace(-edge * params.catch_rate,
                                                                     edge * params.catch_rate, ARM_GRID), indexing="ij")
    M = arm_prediction(rho, K, params.catch_horizon)
    rows = []
    for side in (1.0, -1.0):
        for speed in speeds:
            x = np.column_stack([a.ravel(), np.full(a.size, side * theta), ad.ravel(), np.full(a.size, -side * speed)])
            inside = (predicted_arm_peak(M, x) <= edge * params.catch_arm).reshape(a.shape)
            padded = np.pad(inside, 1, constant_values=False)
            interior = padded[:-2, 1:-1] & padded[2:, 1:-1] & padded[1:-1, :-2] & padded[1:-1, 2:]
            keep = (inside & ~interior).ravel()
            if not keep.any():  # no arm state at all: the arm at rest in the middle stands
                keep[a.size // 2] = True  # for the entry (and is not held)
            rows.append(x[keep])
    return np.concatenate(rows)


#: How long the balance loop is run from each state on the catch region's edge [s],
#: and from when |beta| must be inside the band.
REGION_SECONDS = 4.0
REGION_SETTLE = 2.0


@dataclass
class RegionHold:
    """The balance loop alone, run from the catch region's edge (:func:`catch_region_states`)."""

    states: np.ndarray
    held: np.ndarray
    max_abs_alpha: np.ndarray
    max_abs_beta: np.ndarray
    settled_beta: np.ndarray

    def why(self, params: SwingUpParams, arm_limit: float) -> str | None:
        """One sentence on the first state not held; None when all are."""
        if self.held.all():
            return None
        i = int(np.argmin(self.held))
        state = ", ".join(f"{v:.3g}" for v in self.states[i])
        if self.max_abs_beta[i] > params.fall_angle:
            what = f"the pendulum falls past the fall angle {params.fall_angle:g} rad"
        elif self.max_abs_alpha[i] > arm_limit:
            what = f"the arm swings to {self.max_abs_alpha[i]:.3g} rad, beyond the arm limit {arm_limit:g} rad"
        else:
            what = f"|beta| does not settle (still {self.settled_beta[i]:.3g} rad after {REGION_SETTLE:g} s)"
        return (f"the balance loop alone does not hold the catch region's edge state ({state}): {what}; "
                "give a smaller --catch-angle or design a stiffer balance gain")

    def to_dict(self) -> dict:
        return {
            "states": int(self.states.shape[0]),
            "held": int(self.held.sum()),
            "worst_state": None if self.held.all() else self.states[int(np.argmin(self.held))].tolist(),
            "worst_max_abs_alpha": _num(self.max_abs_alpha.max()),
            "worst_max_abs_beta": _num(self.max_abs_beta.max()),
        }


def hold_region(K, params_list, design_rho, rho, loop, settle_band: float = 0.05,
                arm_limit: float | None = None) -> list[RegionHold]:
    """Run ``u = -K x`` alone from the edge of each catch region in ``params_list``, one batch.

    Held: |beta| never past the fall angle, |alpha| within the arm limit, |beta| inside
    ``settle_band`` from :data:`REGION_SETTLE` s on. The velocity filter starts from
    zero, as in every run; that only makes the test stricter.

    Parameters
    ----------
    K : (1, 4)
    params_list : sequence of SwingUpParams
    design_rho : (7,) the model the regions' energy is measured in.
    rho : (7,) the plant run.
    loop : ClosedLoop whose sensors, actuator and settings are used (not its controller).
    settle_band : rad
    arm_limit : rad, default each region's own.
    """
    from .loop import ClosedLoop, StateFeedback

    balance = ClosedLoop(sensors=loop.sensors, actuator=loop.actuator, controller=StateFeedback(K),
                         velocity_cutoff=loop.velocity_cutoff, substeps=loop.substeps, quantized=loop.quantized,
                         noise_std=loop.noise_std)
    dt = loop.sensors.sample_time
    n = int(round(REGION_SECONDS / dt))
    settle = int(round(REGION_SETTLE / dt))
    states = [catch_region_states(p, design_rho, K) for p in params_list]
    x0 = np.concatenate(states)
    peak_alpha = np.zeros(x0.shape[0])
    peak_beta = np.zeros(x0.shape[0])
    settled = np.zeros(x0.shape[0])

    def monitor(k, x, v, saturated, mode):
        beta = np.abs(np.remainder(x[:, 1] + np.pi, 2 * np.pi) - np.pi)
        np.maximum(peak_alpha, np.abs(x[:, 0]), out=peak_alpha)
        np.maximum(peak_beta, beta, out=peak_beta)
        if k >= settle:
            np.maximum(settled, beta, out=settled)

    result = balance.run(rho, x0, n, record=False, monitor=monitor)
    bad = np.where(result.diverged, np.inf, 0.0)
    out, start = [], 0
    for p, block in zip(params_list, states):
        sl = slice(start, start + block.shape[0])
        start += block.shape[0]
        limit = p.arm_limit if arm_limit is None else arm_limit
        a, b, c = peak_alpha[sl] + bad[sl], peak_beta[sl] + bad[sl], settled[sl] + bad[sl]
        out.append(RegionHold(states=block, held=(b <= p.fall_angle) & (a <= limit) & (c <= settle_band),
                              max_abs_alpha=a, max_abs_beta=b, settled_beta=c))
    return out


#: Scales tried on the catch region (angle, energy band, arm rate) until the balance loop
#: holds its edge, largest first; at each, the arm bounds tried (shares of the arm limit
#: the predicted excursion may reach), largest first.
REGION_SCALES = (1.0, 0.8, 0.64, 0.5, 0.4, 0.3)
ARM_SHARES = (CATCH_ARM, 0.85, 0.75, 0.65)


def fit_catch_region(design: SwingUpDesign, K, sensors, actuator) -> SwingUpDesign:
    """Shrink the catch region until the balance loop holds every state on its edge.

    The region's angle, energy band and arm rate are scaled by :data:`REGION_SCALES`,
    largest first; at each scale the arm bounds of :data:`ARM_SHARES` run as one batch
    on the design's own model (:func:`hold_region`), and the first region held is kept:
    a tighter bound on the arm costs the swing fewer catches than a smaller angle or
    energy band. ``verify --x0 hanging`` checks the same edge again on the plant it
    verifies against (check ``catch_region``).

    When not even the smallest is held, that one is kept with a note saying so (``verify
    --x0 hanging`` then fails its ``catch_region`` check and says why).
    """
    from .loop import ClosedLoop, StateFeedback

    loop = ClosedLoop(sensors=sensors, actuator=actuator, controller=StateFeedback(K))
    base = design.params
    for f in REGION_SCALES:
        trials = [dataclasses.replace(base, catch_angle=base.catch_angle * f, catch_energy=base.catch_energy * f,
                                      catch_energy_below=base.catch_energy_below * f,
                                      catch_rate=base.catch_rate * f, catch_arm=share * base.arm_limit)
                  for share in ARM_SHARES]
        for share, p, hold in zip(ARM_SHARES, trials, hold_region(K, trials, design.rho, design.rho, loop)):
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
#: The screen: SCREEN_PLANTS plants besides the design model, each with the rig's
#: physical parameters scaled within ±SCREEN_SPREAD (verify's default uncertainty), from
#: near the hanging rest; their own seed stream (SCREEN_STREAM under the seed).
SCREEN_PLANTS = 150
SCREEN_SPREAD = D.SPREAD
SCREEN_STREAM = 7
#: A tuning within this share of the best screen result counts as good as the best.
SCREEN_TOLERANCE = 0.005


def screen_tunings(designs: list[SwingUpDesign], K, rig, *, seed: int = 0, progress=None) -> np.ndarray:
    """Share of a Monte Carlo each design swings up and holds, shape (len(designs),).

    Every design runs on the same plants from the same states, all in one batch (the
    parameters are arrays over the batch): the design model from the hanging rest, then
    ``SCREEN_PLANTS`` plants near it from states near the hanging rest. A plant is the
    design model times the change of ``rho`` that scaling the rig's physical parameters
    within ±:data:`SCREEN_SPREAD` makes (``verify --x0 hanging``'s default Monte Carlo,
    around the model the swing-up was designed from). Success: verify's checks at their
    default limits (:class:`SwingUpLimits`) over a run of verify's default length. Ties
    are broken by the median catch time (returned as a small penalty).
    """
    from .loop import ClosedLoop
    from .verify import draw_physical

    rho = designs[0].rho
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SCREEN_STREAM,)))
    draws, _, _ = draw_physical(rig.plant, SCREEN_PLANTS, SCREEN_SPREAD, rng)
    draws = np.vstack([rho, rho * draws / rig.plant.rho()])
    x0 = np.vstack([HANGING, hanging_states(SCREEN_PLANTS, rng)])
    m, c = draws.shape[0], len(designs)
    stacked = {f.name: np.repeat([getattr(d.params, f.name) for d in designs], m) for f in dataclasses.fields(SwingUpParams)}
    params = SwingUpParams(**stacked)  # arrays over the batch: not validated, never stored
    loop = ClosedLoop(sensors=rig.sensors, actuator=rig.actuator, controller=SwingUpController(K, params, rho))
    dt = rig.sensors.sample_time
    limits = SwingUpLimits().resolved(designs[0].params)  # the designs share their catch and arm limits
    n = int(round((limits.catch_time + BALANCE_TIME) / dt))
    peaks = _SwingPeaks(rho, m * c, n, int(math.ceil(limits.settle_time / dt - 1e-9)))
    result = loop.run(np.tile(draws, (c, 1)), np.tile(x0, (c, 1)), n, record=False, monitor=peaks, progress=progress)
    metrics = peaks.metrics(n, dt, result.diverged)
    ok = metrics.passed(limits).all(axis=1).reshape(c, m)
    times = np.where(np.isfinite(metrics.catch_time), metrics.catch_time, 2 * limits.catch_time).reshape(c, m)
    return ok.mean(axis=1) - 1e-3 * np.median(times, axis=1) / limits.catch_time


def swingup_for(K, rho, rig, *, arm_limit: float | None = None, energy_gain: float | None = None,
                catch_angle: float | None = None, progress=None) -> SwingUpDesign:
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
    from .loop import VELOCITY_CUTOFF_HZ, velocity_lag

    lag = velocity_lag(VELOCITY_CUTOFF_HZ, sensors.sample_time)
    designs = [design_swingup(rho, K, v_max=actuator.v_max, arm_limit=arm_limit, energy_gain=energy_gain,
                              catch_angle=catch_angle, voltage_share=share, pd_divisor=divisor, pd_fade=fade,
                              velocity_lag=lag)
               for share, divisor, fade in TUNINGS]
    if rig_arm:
        for d in designs:
            d.notes.append(f"arm limit ±{arm_limit:.4g} rad (the rig file's actuator.arm_limit)")
    region = designs[0]
    if catch_angle is None:
        region = fit_catch_region(region, K, sensors, actuator)
    else:
        from .loop import ClosedLoop, StateFeedback

        hold = hold_region(K, [region.params], region.rho, region.rho,
                           ClosedLoop(sensors=sensors, actuator=actuator, controller=StateFeedback(K)))[0]
        why = hold.why(region.params, region.params.arm_limit)
        if why:
            region.notes.append(f"--catch-angle {catch_angle:g} rad: {why}")
    catch = {name: getattr(region.params, name) for name in
             ("catch_angle", "catch_energy", "catch_energy_below", "catch_rate", "catch_arm")}
    designs = [dataclasses.replace(d, params=dataclasses.replace(d.params, **catch)) for d in designs]
    scores = screen_tunings(designs, K, rig, progress=progress)  # the long part: its samples are the progress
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


def hanging_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states drawn uniformly within :data:`HANGING_SPREAD` of the hanging rest."""
    return np.asarray(HANGING) + rng.uniform(-1.0, 1.0, (n, 4)) * np.asarray(HANGING_SPREAD)


@dataclass
class SwingUpMonteCarlo:
    """Plants drawn around the nominal, each swung up from its own state near the hanging rest."""

    source: str
    spread: float | None
    seed: int
    rho: np.ndarray
    x0: np.ndarray
    parameter_names: tuple[str, ...]
    parameters: np.ndarray
    metrics: SwingUpMetrics
    limits: SwingUpLimits
    rejected: int = 0

    @property
    def passed(self) -> np.ndarray:
        return self.metrics.passed(self.limits).all(axis=1)

    @property
    def success_rate(self) -> float:
        return float(self.passed.mean())

    def worst(self, count: int = 3) -> list[dict]:
        """The ``count`` plants that failed worst, or came closest to failing."""
        ratios = self.metrics.ratios(self.limits)
        order = np.lexsort((-self.metrics.catch_time, -ratios.max(axis=1)))[:count]
        out = []
        for i in order:
            c = int(np.argmax(ratios[i]))
            entry = {
                "plant": int(i), "passed": bool(self.passed[i]), "check": SWINGUP_CHECKS[c][0],
                "x0": self.x0[i].tolist(), **self.metrics.run(int(i)),
            }
            if self.source == "physical":
                entry["factors"] = {k: float(v) for k, v in zip(self.parameter_names, self.parameters[i])}
            else:
                entry["rho"] = {k: float(v) for k, v in zip(self.parameter_names, self.parameters[i])}
            out.append(entry)
        return out

    def to_dict(self) -> dict:
        passed = int(self.passed.sum())
        low, high = clopper_pearson(passed, self.rho.shape[0])
        caught = self.metrics.catch_time[np.isfinite(self.metrics.catch_time)]
        failed = ~self.metrics.passed(self.limits)
        return {
            "plants": int(self.rho.shape[0]),
            "source": self.source,
            "spread": self.spread,
            "seed": self.seed,
            "initial_states": {"around": list(HANGING), "uniform_halfwidth": list(HANGING_SPREAD)},
            "rejected_draws": int(self.rejected),
            "success_rate": self.success_rate,
            "success_interval": [low, high],
            "passed_plants": passed,
            "failures": {name: int(failed[:, c].sum()) for c, (name, *_) in enumerate(SWINGUP_CHECKS)},
            "catch_time": {
                "caught": int(caught.size),
                "percentiles": {str(q): float(np.percentile(caught, q)) for q in (5, 50, 95)} if caught.size else {},
                "max": float(caught.max()) if caught.size else None,
                "histogram": np.histogram(caught, bins=10, range=(0.0, self.limits.catch_time))[0].tolist()
                if caught.size else [],
            },
            "attempts": np.bincount(self.metrics.attempts, minlength=2).tolist(),
            "diverged_runs": int(self.metrics.diverged.sum()),
            "worst": self.worst(),
        }


@dataclass
class SwingUpVerification:
    """A verification from the hanging rest; :meth:`to_dict` is the ``--json`` output."""

    checks: list
    K: np.ndarray
    params: SwingUpParams
    rho: np.ndarray
    plant: dict
    x0: np.ndarray
    limits: SwingUpLimits
    loop: dict
    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    mode: np.ndarray
    nominal_metrics: SwingUpMetrics
    region: dict
    monte_carlo: SwingUpMonteCarlo | None = None
    envelope: dict | None = None
    warnings: list[str] = field(default_factory=list)

    # A verification's verdict, as verify's: every check passed; the names of those that did not.
    passed = _Verification.passed
    failed = _Verification.failed
    verdict_dict = _Verification.verdict_dict

    def to_dict(self) -> dict:
        passed_runs = self.nominal_metrics.passed(self.limits).all(axis=1)
        return {
            **self.verdict_dict(),
            "mode": "swing-up",
            "swingup": self.params.to_dict(),
            "loop": self.loop,
            "limits": dataclasses.asdict(self.limits),
            "nominal": [
                {"x0": self.x0[j].tolist(), "passed": bool(passed_runs[j]), **self.nominal_metrics.run(j)}
                for j in range(self.x0.shape[0])
            ],
            "catch_region": self.region,
            "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
            "warnings": list(self.warnings),
        }


def verify_swingup(
    K,
    params: SwingUpParams,
    design_rho,
    rig,
    model=None,
    *,
    x0=None,
    duration: float | None = None,
    velocity_cutoff: float | None = None,
    limits: SwingUpLimits | None = None,
    monte_carlo: int = 0,
    spread: float | None = None,
    seed: int = 0,
    gains_dt: float | None = None,
    gains_delay: int | None = None,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = 0.0,
    progress=None,
) -> SwingUpVerification:
    """Swing up from the hanging rest on the realistic loop, and check the whole experiment.

    Parameters
    ----------
    K : (1, 4) balance gain.
    params : SwingUpParams
    design_rho : (7,) the model the controller was designed from (and inverts).
    rig : Rig with sensors and actuator; its plant is the nominal one unless ``model``.
    model : verify.IdentifiedModel, optional; Monte Carlo then draws from its ``rho_cov``.
    x0 : (n, 4), optional; default the exact hanging rest.
    duration : s; default ``limits.catch_time + BALANCE_TIME``.
    limits : SwingUpLimits
    monte_carlo : plants drawn around the nominal, each from its own state near hanging.
    spread : ±fraction of each physical parameter (default 0.1; ignored with ``model``).
    seed : seeds the draws, the initial states and any noise.
    gains_dt, gains_delay : what the gains were designed for (:func:`rip_cli.loop.gains_timing`).
    substeps, quantized, noise_std, velocity_cutoff, progress : as in :class:`~rip_cli.loop.ClosedLoop`.

    Returns
    -------
    SwingUpVerification
        Checks (SWINGUP_CHECKS on the nominal runs, ``catch_region``,
        ``discrete_stability``, ``monte_carlo_success``), the nominal traces with their
        mode, and the Monte Carlo envelope.
    """
    from .loop import VELOCITY_CUTOFF_HZ, ClosedLoop
    from .simulate import n_samples
    from .validation import check_gains
    from .verify import _seeds, discrete_loop_poles, draw_physical, draw_rho, make_check

    K = check_gains(K)
    velocity_cutoff = VELOCITY_CUTOFF_HZ if velocity_cutoff is None else velocity_cutoff
    loop = ClosedLoop.from_rig(
        rig, SwingUpController(K, params, design_rho), gains_dt=gains_dt, gains_delay=gains_delay,
        velocity_cutoff=velocity_cutoff, substeps=substeps, quantized=quantized, noise_std=noise_std,
        purpose="verify",
    )
    sensors, actuator = loop.sensors, loop.actuator
    dt = sensors.sample_time
    limits = (limits or SwingUpLimits()).resolved(params)
    duration = limits.catch_time + BALANCE_TIME if duration is None else duration
    n = n_samples(duration, dt)
    limits.validate((n - 1) * dt)
    if isinstance(monte_carlo, bool) or int(monte_carlo) != monte_carlo or monte_carlo < 0:
        raise InputError(f"--monte-carlo must be a whole number of plants >= 0, got {monte_carlo!r}")
    monte_carlo = int(monte_carlo)
    warnings: list[str] = list(loop.warnings)
    if model is None:
        spread = 0.1 if spread is None else float(spread)
        if not (math.isfinite(spread) and 0 <= spread < 1):
            raise InputError(f"--spread must be a fraction in [0, 1), got {spread:g}")
        rho = rig.plant.rho()
        plant_info = {"kind": "physical", "rig": rig.name, "rig_file": rig.source}
    else:
        if spread is not None and monte_carlo:
            warnings.append(f"--spread is ignored with --model: Monte Carlo plants are drawn from {model.source}'s rho_cov")
        spread = None
        rho = np.asarray(model.rho, dtype=float)
        plant_info = {"kind": "identified", "model": model.source, "rig": rig.name, "rig_file": rig.source}
    x0 = np.atleast_2d(np.asarray(HANGING if x0 is None else x0, dtype=float))
    if x0.shape[1] != 4 or not np.all(np.isfinite(x0)):
        raise InputError(f"--x0: expected states of 4 finite numbers, got shape {x0.shape}")
    if not math.isfinite(actuator.v_max):
        warnings.append("the rig's actuator has no v_max: the swing-up runs without a voltage limit")

    draw_seed, batch_seed, state_seed = _seeds(seed)
    draws = np.zeros((0, 7))
    mc_x0 = np.zeros((0, 4))
    names: tuple[str, ...] = ()
    parameters = np.zeros((0, 0))
    rejected = 0
    source = "physical"
    if monte_carlo:
        rng = np.random.default_rng(draw_seed)
        if model is None:
            draws, names, parameters = draw_physical(rig.plant, monte_carlo, spread, rng)
        else:
            draws, rejected = draw_rho(model, monte_carlo, rng)
            names, parameters, source = tuple(f"rho{k}" for k in range(1, 8)), draws, "rho_cov"
        mc_x0 = hanging_states(monte_carlo, np.random.default_rng(state_seed))
    n_x0 = x0.shape[0]
    batch_rho = np.concatenate([np.tile(rho, (n_x0, 1)), draws])
    batch_x0 = np.concatenate([x0, mc_x0])
    settle = int(math.ceil(limits.settle_time / dt - 1e-9))
    # Every run is kept whole only for the nominal ones; the Monte Carlo envelope is
    # reduced to quantiles over plants at every sample, on the fly.
    peaks = _SwingPeaks(batch_rho, batch_x0.shape[0], n, settle, keep=n_x0)
    envelope = _Envelope(n, slice(n_x0, n_x0 + monte_carlo), design_rho) if monte_carlo else None

    def monitor(k, x, v, saturated, mode):
        peaks(k, x, v, saturated, mode)
        if envelope is not None:
            envelope(k, x, v, mode)

    result = loop.run(batch_rho, batch_x0, n, seed=batch_seed, record=False, monitor=monitor, progress=progress)
    everything = peaks.metrics(n, dt, result.diverged)
    nominal = everything.take(slice(0, n_x0))

    checks = []
    values = nominal.values()
    for c, (name, metric, bound, comparison, unit, description) in enumerate(SWINGUP_CHECKS):
        worst = int(np.argmax(values[:, c]))
        detail = {"worst_x0": x0[worst].tolist(), "runs": n_x0}
        if name == "caught" and not np.isfinite(values[worst, c]):
            detail["why"] = _why_not_caught(nominal, worst, params, design_rho, actuator.v_max)
        if name == "settled":
            description = f"max |beta| from {limits.settle_time:g} s after the last catch on"
        checks.append(make_check(name, values[worst, c], getattr(limits, bound), comparison, unit, description, **detail))

    hold = hold_region(K, [params], design_rho, rho, loop, limits.settle_band, limits.arm_limit)[0]
    region_info = {**hold.to_dict(), "catch_angle": params.catch_angle, "catch_energy": params.catch_energy,
                   "catch_energy_below": params.catch_energy_below, "catch_rate": params.catch_rate,
                   "catch_arm": params.catch_arm, "catch_horizon": params.catch_horizon}
    why = hold.why(params, limits.arm_limit)
    checks.append(make_check(
        "catch_region", hold.held.mean(), 1.0, ">=", "fraction",
        f"share of {hold.states.shape[0]} states on the catch region's edge the balance loop alone holds",
        **({"why": why} if why else {}),
    ))
    poles = discrete_loop_poles(rho, K, dt, actuator.delay)
    checks.append(make_check("discrete_stability", np.abs(poles).max(), 1.0, "<", "",
                             f"max |z| of the sampled linear balance loop (dt {dt:g} s, delay {actuator.delay})"))
    mc = None
    if monte_carlo:
        mc = SwingUpMonteCarlo(
            source=source, spread=spread, seed=seed, rho=draws, x0=mc_x0, parameter_names=names,
            parameters=parameters, metrics=everything.take(slice(n_x0, n_x0 + monte_carlo)), limits=limits,
            rejected=rejected,
        )
        low, high = clopper_pearson(int(mc.passed.sum()), monte_carlo)
        checks.append(make_check(
            "monte_carlo_success", mc.success_rate, limits.min_success, ">=", "fraction",
            f"share of {monte_carlo} plants ({_mc_label(mc)}) swung up and balanced from near hanging",
            plants=monte_carlo, ci95=[low, high], worst_plant=mc.worst(1)[0]["plant"],
            worst_check=mc.worst(1)[0]["check"],
        ))
    settings = {**loop.settings(), "duration": n * dt, "samples": n, "seed": seed}
    return SwingUpVerification(
        checks=checks, K=K, params=params, rho=rho, plant=plant_info, x0=x0, limits=limits, loop=settings,
        t=np.arange(n) * dt, x=peaks.x, v=peaks.v, mode=peaks.mode, nominal_metrics=nominal, region=region_info,
        monte_carlo=mc, envelope=None if envelope is None else envelope.result(), warnings=warnings,
    )


def _mc_label(mc: SwingUpMonteCarlo) -> str:
    return f"±{mc.spread:.0%} parameters" if mc.source == "physical" else "rho from rho_cov"


def _why_not_caught(metrics: SwingUpMetrics, i: int, params: SwingUpParams, rho, v_max: float) -> str:
    """One sentence on why run ``i`` was never caught."""
    gap = 2.0 * float(rho[6])
    reached = float(metrics.peak_energy[i]) + gap
    share = reached / gap
    if share < 0.9:
        return (f"the swing reached only {share:.0%} of the energy of the upright; the pump is too weak: "
                f"v_max {v_max:g} V or the arm limit {params.arm_limit:g} rad leaves too little arm acceleration")
    return ("the swing reached the upright's energy but never entered the catch region "
            f"(|beta| < {params.catch_angle:g} rad, |E| < {params.catch_energy:.3g}, |alpha_dot| < "
            f"{params.catch_rate:g} rad/s, the arm predicted within {params.catch_arm:.3g} rad)")


class _Envelope:
    """Quantiles over the Monte Carlo runs at every sample: beta, alpha, v, energy, share balancing."""

    QUANTILES = (0.05, 0.5, 0.95)

    def __init__(self, n: int, runs: slice, rho):
        self.runs = runs
        self.r7 = float(np.asarray(rho)[6])
        self.beta = np.empty((n, 3))
        self.alpha = np.empty((n, 3))
        self.v = np.empty((n, 3))
        self.energy = np.empty((n, 3))
        self.balancing = np.empty(n)

    def __call__(self, k, x, v, mode):
        self.balancing[k] = np.mean(mode[self.runs] == BALANCE)
        x = x[self.runs]
        beta = np.remainder(x[:, 1] + np.pi, 2 * np.pi) - np.pi
        self.beta[k] = np.quantile(np.abs(beta), self.QUANTILES)
        self.alpha[k] = np.quantile(x[:, 0], self.QUANTILES)
        self.v[k] = np.quantile(v[self.runs], self.QUANTILES)
        self.energy[k] = np.quantile(0.5 * x[:, 3] ** 2 + self.r7 * (np.cos(x[:, 1]) - 1.0), self.QUANTILES)

    def result(self) -> dict:
        return {"quantiles": self.QUANTILES, "abs_beta": self.beta, "alpha": self.alpha, "v": self.v,
                "energy": self.energy, "balancing": self.balancing}


# --------------------------------------------------------------------------------------
# The plot


def plot_swingup(result: SwingUpVerification, path) -> None:
    """Write :func:`swingup_figure` to ``path`` (.png, .pdf or .svg), atomically."""
    from .artefacts import atomic_write
    from .verify import plot_format

    fmt = plot_format(path)
    fig = swingup_figure(result)
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110))


def swingup_figure(result: SwingUpVerification):
    """A matplotlib Figure (no pyplot state): |beta|, alpha, v, energy and mode against time.

    The nominal runs are lines; with a Monte Carlo the 5–95 % band over its plants is
    shaded behind them (and the share of plants balancing is drawn with the mode).
    """
    from matplotlib.figure import Figure

    t = result.t
    p = result.params
    env = result.envelope
    fig = Figure(figsize=(9.0, 10.0), layout="constrained")
    ax_beta, ax_alpha, ax_v, ax_e, ax_mode = fig.subplots(5, 1, sharex=True)
    r7 = float(result.rho[6])
    if env is not None:
        for ax, key in ((ax_beta, "abs_beta"), (ax_alpha, "alpha"), (ax_v, "v"), (ax_e, "energy")):
            ax.fill_between(t, env[key][:, 0], env[key][:, 2], color="tab:gray", alpha=0.3, lw=0,
                            label="Monte Carlo 5–95 %")
        ax_mode.plot(t, env["balancing"], color="tab:gray", lw=1.0, label="share of MC plants balancing")
    for j, state in enumerate(result.x0):
        x = result.x[:, j]
        beta = np.abs(np.remainder(x[:, 1] + np.pi, 2 * np.pi) - np.pi)
        label = "nominal from " + ",".join(f"{v:.3g}" for v in state)
        ax_beta.plot(t, beta, lw=1.0, label=label)
        ax_alpha.plot(t, x[:, 0], lw=1.0)
        ax_v.step(t, result.v[:, j], where="post", lw=0.6)
        ax_e.plot(t, 0.5 * x[:, 3] ** 2 + r7 * (np.cos(x[:, 1]) - 1.0), lw=1.0)
        ax_mode.step(t, result.mode[:, j], where="post", lw=1.2, label=f"mode ({', '.join(MODE_NAMES)})")
    ax_beta.axhline(p.catch_angle, color="tab:green", ls="--", lw=1.0, label=f"catch angle {p.catch_angle:.3g} rad")
    ax_beta.axhline(p.fall_angle, color="tab:red", ls=":", lw=1.0, label=f"fall angle {p.fall_angle:.3g} rad")
    limit = result.limits.arm_limit
    for sign in (1, -1):
        ax_alpha.axhline(sign * limit, color="tab:red", ls="--", lw=1.0, label="arm limit" if sign > 0 else None)
    v_max = result.loop.get("v_max")
    if v_max is not None:
        for sign in (1, -1):
            ax_v.axhline(sign * v_max, color="tab:red", ls="--", lw=1.0, label="±v_max" if sign > 0 else None)
    ax_e.axhline(0.0, color="tab:green", ls="--", lw=1.0, label="upright (E = 0)")
    ax_e.axhline(p.energy_target, color="tab:olive", ls=":", lw=1.0, label="pump target")
    ax_beta.set_ylabel("|beta| [rad] (0 = upright)")
    ax_alpha.set_ylabel("alpha (arm) [rad]")
    ax_v.set_ylabel("v [V]")
    ax_e.set_ylabel("E [rad²/s²] (9-7)")
    ax_mode.set_ylabel("mode")
    ax_mode.set_yticks(range(len(MODE_NAMES)), MODE_NAMES)
    ax_mode.set_xlabel("time [s]")
    catch = result.limits.catch_time
    for ax in (ax_beta, ax_alpha, ax_v, ax_e, ax_mode):
        ax.axvline(catch, color="tab:purple", ls=":", lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=7)
    verdict = "PASSED" if result.passed else "FAILED: " + ", ".join(result.failed)
    name = result.plant.get("model") or result.plant.get("rig")
    mc = result.monte_carlo
    extra = f", Monte Carlo {mc.success_rate:.1%} of {mc.rho.shape[0]} plants" if mc is not None else ""
    fig.suptitle(f"rip verify --x0 hanging, {name}: {verdict}{extra}\n"
                 f"catch by {catch:g} s (dotted), dt = {result.loop['sample_time']:g} s, "
                 f"delay {result.loop['delay']}", fontsize=10)
    return fig


# --------------------------------------------------------------------------------------
# From files: what ``rip design --swing-up`` and ``rip verify --x0 hanging`` run


def check_swingup_options(swing_up: bool, rig_file, **given) -> None:
    """The swing-up's options need ``--swing-up``, and ``--swing-up`` needs ``--rig``."""
    if not swing_up:
        for name, value in given.items():
            if value is not None:
                raise InputError(f"--{_option(name)} shapes the swing-up: give it with --swing-up")
    elif rig_file is None:
        raise InputError("--swing-up needs --rig RIG.yaml: the swing-up is tuned to the rig's v_max and sample time")


def swingup_for_run(job, *, arm_limit=None, energy_gain=None, catch_angle=None, model=None,
                    progress=None) -> SwingUpDesign:
    """``--swing-up`` on a :class:`~rip_cli.design.DesignRun`: its balance gain, rho and rig.

    ``rho`` is the linear artefact's (``rip linearize`` stores it), or that of ``model``
    (a ``rip.rho/1`` artefact, recorded in the provenance) when given.
    """
    rho = job.linear.arrays.get("rho")
    if model is not None:
        from .artefacts import load_rho

        rho, _, rho_artefact = load_rho(model)
        job.provenance.add_artefact(rho_artefact)
    elif rho is None:
        raise InputError(
            f"{job.linear.path} carries no rho (the nonlinear model the swing-up needs): give the identified "
            "model with --model rho.npz"
        )
    else:
        rho = job.linear.array("rho", (7,))
    return swingup_for(job.design.K, rho, job.rig, arm_limit=arm_limit, energy_gain=energy_gain,
                       catch_angle=catch_angle, progress=progress)


def verify_hanging_files(gains, rig_file, model=None, **options) -> SwingUpVerification:
    """Load the gains (with their swing-up), the rig and the model; :func:`verify_swingup`.

    Raises
    ------
    InputError
        Gains without a swing-up (``design --swing-up`` makes one), or bad files.
    """
    from .artefacts import load_artefact, provenance_mismatch, read_input_bytes, sha256_bytes
    from .loop import gains_timing
    from .rig import load_rig
    from .verify import IdentifiedModel

    rig = load_rig(rig_file)
    artefact = load_artefact(gains, "rip.gains/1")
    found = load_swingup(artefact)
    if found is None:
        raise InputError(
            f"gains {gains} have no swing-up (no 'swingup_params'): design them with "
            "rip design linear.npz --swing-up --rig RIG.yaml"
        )
    params, design_rho = found
    gains_dt, gains_delay = gains_timing(artefact)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    result = verify_swingup(artefact.array("K", (1, 4)), params, design_rho, rig, identified, gains_dt=gains_dt,
                            gains_delay=gains_delay, **options)
    if identified is not None:
        mismatch = provenance_mismatch(artefact, identified.sha256, str(model))
    else:
        mismatch = provenance_mismatch(artefact, sha256_bytes(read_input_bytes(rig_file, "rig file")), str(rig_file))
    if mismatch:
        result.warnings.append(mismatch)
    return result


# --------------------------------------------------------------------------------------
# The firmware: the swing-up's modes in the exported C controller (rip_cli.export)


def c_modes(K, params: SwingUpParams, rho):
    """The swing-up as modes of the exported C controller: ``(modes, initial_mode)``.

    Mode ``SWING`` (0) and ``BALANCE`` (1), numbered as :data:`SWING` and :data:`BALANCE`;
    every expression is written in the order :class:`SwingUpController` evaluates it,
    with its constants computed here exactly as the Python products are, so the C
    commands are the Python loop's to rounding of ``sin``/``cos``. ``rip_voltage()`` of
    the file stays the balance law alone.

    Returns
    -------
    modes : tuple of rip_cli.export.CMode
    initial_mode : str, the C body of ``rip_initial_mode``.
    """
    from .export import CMode, _num, balance_mode

    p = params
    r1, r2, r3, r4, r5, r6, r7 = (float(v) for v in np.asarray(rho, dtype=float).reshape(7))
    M = arm_prediction(rho, K, p.catch_horizon)
    if not np.all(np.isfinite(M)):
        raise InputError("--export-c: the balance loop's arm prediction is not finite")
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
    swing = "\n".join([
        balance_mode(K).definitions,
        "",
        "/* Swing-up (rip_cli/swingup.py): energy pumping in the units of (9-7), then u = -K x. */",
        *[f"#define {name} {_num(value)}" for name, value in constants],
        "",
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
        "/* The arm angle of the linear balance loop (9-18) at RIP_SU_PREDICTION instants over",
        f" * the next {_num(p.catch_horizon)} s: alpha(t_i) = rip_su_arm[i] . x (rip_cli.swingup.arm_prediction). */",
        f"#define RIP_SU_PREDICTION {M.shape[0]}",
        "static const double rip_su_arm[RIP_SU_PREDICTION][RIP_N_STATES] = {",
        *[f"    {{{', '.join(_num(v) for v in row)}}}," for row in M],
        "};",
        "",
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
    ])
    hold = "\n".join([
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
    ])
    initial = "\n".join([
        "    return rip_catchable(x) ? RIP_MODE_BALANCE : RIP_MODE_SWING;",
    ])
    return (CMode("SWING", "rip_command_swing", swing), CMode("BALANCE", "rip_command_hold", hold)), initial


# --------------------------------------------------------------------------------------
# The report's section (rip report)


@dataclass
class ReportSection:
    """What ``rip report`` shows of a swing-up: an HTML table and the figure."""

    html: str
    figure: object
    result: SwingUpVerification


def report_section(K, gains_artefact, rig, model=None, *, monte_carlo: int = 20, seed: int = 0) -> ReportSection | None:
    """The swing-up verified from hanging for the report, or None for gains without one.

    Runs :func:`verify_swingup` (the nominal plant from the exact hanging rest and
    ``monte_carlo`` plants near it) and returns its checks as an HTML table and
    :func:`swingup_figure` (nominal and the Monte Carlo envelope).
    """
    from html import escape

    found = load_swingup(gains_artefact)
    if found is None:
        return None
    params, design_rho = found
    result = verify_swingup(K, params, design_rho, rig, model, monte_carlo=monte_carlo, seed=seed)
    rows = "".join(
        f"<tr><td>{escape(c.name)}</td><td>{'' if not math.isfinite(c.value) else f'{c.value:.4g}'}</td>"
        f"<td>{c.comparison} {c.limit:.4g}</td><td class='{'pass' if c.passed else 'fail'}'>"
        f"{'pass' if c.passed else 'FAIL'}</td><td>{escape(c.detail.get('why', c.description))}</td></tr>"
        for c in result.checks
    )
    mc = result.monte_carlo
    extra = ""
    if mc is not None:
        low, high = clopper_pearson(int(mc.passed.sum()), mc.rho.shape[0])
        extra = (f"<p>Monte Carlo: {mc.success_rate:.1%} of {mc.rho.shape[0]} plants swung up and balanced from near "
                 f"the hanging rest (95 % interval {low:.1%} … {high:.1%}).</p>")
    html = (f"<p>The whole controller from the hanging rest: swing-up, catch inside the catch region "
            f"(|beta| &lt; {params.catch_angle:.3g} rad), then u = -K x; verdict "
            f"<b>{'PASSED' if result.passed else 'FAILED'}</b>.</p>{extra}"
            "<table><tr><th>check</th><th>value</th><th>limit</th><th>result</th><th>what / why</th></tr>"
            f"{rows}</table>")
    return ReportSection(html=html, figure=swingup_figure(result), result=result)

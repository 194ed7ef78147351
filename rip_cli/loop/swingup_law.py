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
top, and the balance loop predicted to keep the arm inside its travel: the sampled
linear loop (9-18) with ``K``, at the rig's sample time with its input delay
(:func:`catch_timing`), run from the catch state for ``catch_horizon`` seconds, keeps
``|alpha|`` below ``catch_arm``: :func:`arm_prediction`); ``BALANCE`` gives up and swings
again once ``|beta|`` exceeds ``fall_angle`` (> ``catch_angle``: hysteresis). ``rip verify
--x0 hanging`` checks that the balance loop holds the whole catch region.

:class:`SwingUpController` implements the closed-loop controller protocol (``n_modes``,
``initial_mode``, ``command``) of :mod:`rip_cli.loop.closed_loop`; everything is arrays over plants.
The swing-up lives in three more modules, by idea: :mod:`rip_cli.swingup.design` derives
every parameter from ``rho`` and the rig (``v_max``, arm travel; the user may override
any of them) and writes its C modes; :mod:`rip_cli.swingup.checks` holds what a run
from hanging is checked by (limits, per-run metrics, the catch region's hold);
:mod:`rip_cli.swingup.verify` is ``rip verify --x0 hanging``.
The gains artefact stores the parameters as ``swingup_params`` (values) with
``swingup_names`` (their names, :data:`PARAM_NAMES`) and ``swingup_rho``, the model
they were designed from (docs/contract.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rip_cli.artefacts.gains import GainsArtefact
from rip_cli.core import defaults as D
from rip_cli.core.errors import InputError
from rip_cli.plant.linearize import discretize, sampled_closed_loop, state_matrices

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
        ``max |alpha(t_k)|`` over the sample instants ``0 <= t_k <= catch_horizon`` of the
        sampled linear loop (9-18) with ``K`` and the input delay (:func:`arm_prediction`),
        below which it may take over.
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
        (:attr:`rip_cli.core.velocity_filter.VelocityFilter.lag`). The catch test takes the angles that far back with them,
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

    def check(self) -> "SwingUpParams":
        """Raise InputError naming the first parameter out of range; return self."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and (math.isfinite(value) or f.name in _MAY_BE_INF)):
                raise InputError(f"swing-up parameter {f.name} must be a finite number, got {value!r}")
            if f.name in ("arm_kp", "arm_kd", "energy_target", "catch_horizon", "pd_fade", "velocity_lag"):
                if value < 0:
                    raise InputError(f"swing-up parameter {f.name} must be zero or positive, got {value:g}")
            elif not value > 0:
                raise InputError(f"--{option_flag(f.name)} must be positive, got {value:g}")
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
            return cls(**{name: float(given[name]) for name in PARAM_NAMES}).check()
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None


_MAY_BE_INF = ("catch_arm", "catch_energy_below", "v_max")
PARAM_NAMES = tuple(f.name for f in dataclasses.fields(SwingUpParams))
PARAM_UNITS = {
    "energy_gain": "1/rad", "max_accel": "rad/s^2", "arm_kp": "1/s^2", "arm_kd": "1/s",
    "arm_limit": "rad", "catch_angle": "rad", "catch_energy": "rad^2/s^2", "catch_rate": "rad/s",
    "fall_angle": "rad", "energy_target": "rad^2/s^2", "catch_arm": "rad", "catch_horizon": "s",
    "catch_energy_below": "rad^2/s^2", "v_max": "V", "pd_fade": "s/rad", "velocity_lag": "s",
}


def option_flag(name: str) -> str:
    """The command-line flag of a parameter or limit: ``catch_angle`` -> ``catch-angle``."""
    return name.replace("_", "-")


def energy(rho, beta, beta_dot):
    """Pendulum energy ``½ beta_dot² + rho7 (cos beta − 1)`` of (9-7) [rad²/s²]; 0 upright at rest."""
    r7 = np.asarray(rho, dtype=float)[..., 6]
    return 0.5 * np.asarray(beta_dot) ** 2 + r7 * (np.cos(beta) - 1.0)


def arm_prediction(rho, K, horizon: float, dt: float, delay: float = 0,
                   points: int = PREDICTION_POINTS) -> np.ndarray:
    """Rows ``M[i]`` with ``alpha(t_i) = M[i] @ x``: the arm angle of the sampled balance loop.

    The balance loop runs sampled, as every other analysis of it in rip
    (docs/contract.md, "Swing-up and catch"): (9-18) at ``rho``, sampled with a zero-order
    hold at ``dt`` with ``delay`` samples of input delay, whole or fractional
    (:func:`rip_cli.plant.linearize.discretize`), closed by ``u = -K x``:
    ``z[k+1] = (Ad - Bd [K, 0…0]) z[k]`` (:func:`rip_cli.plant.linearize.sampled_closed_loop`),
    ``z = [x, the commands still on their way]``, from the state ``x`` at the catch (``k = 0``).

    The commands on their way at the catch are taken to be the balance law's ``-K x``: as if
    the balance loop had held the pendulum at ``x`` for the delay. The controller did issue
    other (swing) commands, and could remember them, but neither the controller protocol
    (:class:`SwingUpController` sees the state only) nor the exported C header's catch test
    (``rip_catchable(x)``) carries a command history; with this choice the prediction stays a
    function of the state alone (4 numbers a row, the same rows in Python and C), and it is
    exact without delay (and with a delay, when the commands on their way were ``-K x``).

    The instants are the sample instants ``t_k = k dt``, ``0 <= k <= floor(horizon / dt)``:
    all of them when they are at most ``points``; else ``points`` of them evenly spread by
    index (``k_j = round(j floor(horizon / dt) / (points - 1))``), the first (the arm where it
    is) and the last among them.

    Parameters
    ----------
    rho : (7,)
    K : (1, 4) [V/rad, V/rad, V s/rad, V s/rad]
    horizon : s; 0 (or below one sample) gives the single row ``[1, 0, 0, 0]`` (the arm's position alone).
    dt : s, the balance loop's sample time.
    delay : samples, its input delay (an int, or a float when fractional).
    points : largest number of instants.

    Returns
    -------
    ndarray (m, 4), ``m = min(points, floor(horizon / dt) + 1)``, or (1, 4) for a zero
    horizon [rad per unit of state].
    """
    if not horizon > 0:
        return np.array([[1.0, 0.0, 0.0, 0.0]])
    A, B = state_matrices(np.asarray(rho, dtype=float))
    Ad, Bd = discretize(A, B, dt, delay=delay)
    K = np.asarray(K, dtype=float).reshape(1, 4)
    F = sampled_closed_loop(Ad, Bd, K)
    n = F.shape[0]
    # z[0] = start @ x: the plant's state, and -K x for each command on its way.
    start = np.zeros((n, 4))
    start[:4] = np.eye(4)
    start[4:] = -K
    last = int(math.floor(horizon / dt + 1e-9))  # the last sample inside the horizon
    keep = np.arange(last + 1) if last + 1 <= points else np.round(np.linspace(0.0, last, points)).astype(int)
    rows = np.empty((last + 1, n))
    row = np.zeros(n)
    row[0] = 1.0
    for k in range(last + 1):
        rows[k] = row
        row = row @ F
    return rows[keep] @ start


def catch_timing(rig, purpose: str = "the swing-up's catch test (the loop's sample time)") -> tuple[float, int]:
    """The sampled loop the catch test predicts on ``rig``: its sample time [s] and input delay [samples].

    The rig's ``sensors.sample_time`` and its ``actuator.delay`` (0 without an actuator): the
    loop the swing-up is designed for (:func:`rip_cli.swingup.design.design_setup`) and the
    exported controller runs in. A model's identified delay, which a verification may run the
    plant with, is the plant's, not the controller's: the firmware cannot know it.
    """
    sensors = rig.require("sensors", purpose)
    actuator = rig.actuator
    return float(sensors.sample_time), int(actuator.delay) if actuator is not None else 0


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
    dt : s
        The balance loop's sample time, and
    delay : samples
        its input delay (whole or fractional): the sampled loop the catch test predicts the
        arm on (:func:`arm_prediction`; from a rig, :func:`catch_timing`).
    """

    n_modes = 2

    @property
    def v_max(self):
        """The swing's own bound on the voltage [V] (``params.v_max``): a swing command held
        at it was clamped, and is saturated (:meth:`rip_cli.loop.closed_loop.ClosedLoop._clamp`)."""
        return self.params.v_max

    def __init__(self, K, params: SwingUpParams, rho, *, dt: float, delay: float):
        self.K = np.asarray(K, dtype=float).reshape(1, 4)
        self.dt = float(dt)
        self.delay = delay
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
        self.prediction = arm_prediction(self.rho.reshape(-1, 7)[0], self.K, float(horizon[0]), self.dt, delay)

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


def load_swingup(gains: GainsArtefact) -> tuple[SwingUpParams, np.ndarray] | None:
    """The swing-up parameters and design rho of loaded gains, or None if they have none."""
    if gains.swingup is None:
        return None
    record = gains.swingup
    return SwingUpParams.from_arrays(record.names, record.values, f"artefact {gains.path}"), record.rho

"""What a swing-up run from hanging is checked by: limits, per-run metrics, the catch region's hold.

Shared by the design (which screens its tunings on these checks and fits the catch
region to what the balance loop holds, :mod:`rip_cli.swingup.design`) and by ``rip
verify --x0 hanging`` (:mod:`rip_cli.swingup.verify`). The checks are
:data:`SWINGUP_CHECKS`; a batch of runs is reduced on the fly by :class:`SwingPeaks`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core import defaults as D
from rip_cli.core.checks import finite_or_none
from rip_cli.core.errors import InputError
from rip_cli.core.frame import wrap
from rip_cli.loop.registry import gains_controller
from rip_cli.loop.swingup_law import BALANCE, SwingUpParams, arm_prediction, option_flag, predicted_arm_peak
from rip_cli.verify.engine import CheckSpec, Metrics

#: The hanging rest, the pendulum straight down.
HANGING = (0.0, math.pi, 0.0, 0.0)
#: Monte Carlo initial states: uniform within these of the hanging rest (alpha, beta
#: [rad], alpha_dot, beta_dot [rad/s]).
HANGING_SPREAD = (0.05, 0.05, 0.1, 0.1)
#: How long the balance must be seen once caught [s].
BALANCE_TIME = D.SWINGUP_BALANCE_S
#: Checks on a swing-up run: name, metric, limit field, comparison, unit, description.
SWINGUP_CHECKS = (
    CheckSpec("caught", "catch_time", "catch_time", "<=", "s", "time of the last catch (inf: never balanced at the end)"),
    CheckSpec("balanced", "max_beta_after", "max_beta", "<=", "rad", "max |beta| from the last catch on"),
    CheckSpec("settled", "settled_beta", "settle_band", "<=", "rad", "max |beta| from settle_time after the last catch on"),
    CheckSpec("arm_travel", "max_abs_alpha", "arm_limit", "<=", "rad", "max |alpha| over the whole run"),
    CheckSpec("voltage", "saturation", "max_saturation", "<=", "fraction",
              "share of samples with the command clamped at ±v_max"),
    CheckSpec("catch_attempts", "attempts", "max_attempts", "<=", "", "switches from swing-up to balance"),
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

    def check(self, duration: float) -> None:
        for name in ("catch_time", "settle_band", "settle_time", "max_beta", "arm_limit"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise InputError(f"--{option_flag(name)} must be a positive number, got {value:g}")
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
class SwingUpMetrics(Metrics):
    """Per-run reductions of a swing-up batch, each ``(n_runs,)``."""

    checks = SWINGUP_CHECKS

    catch_time: np.ndarray
    max_beta_after: np.ndarray
    settled_beta: np.ndarray
    max_abs_alpha: np.ndarray
    saturation: np.ndarray
    attempts: np.ndarray
    peak_energy: np.ndarray
    diverged: np.ndarray

    def ratios(self, limits: SwingUpLimits) -> np.ndarray:
        """``(n_runs, n_checks)`` value over limit, NaN counted as a failure (infinite)."""
        with np.errstate(invalid="ignore"):
            return np.nan_to_num(self.values() / self.bounds(limits), nan=np.inf)

    def run(self, i: int) -> dict:
        out = {metric: finite_or_none(getattr(self, metric)[i]) for _, metric, *_ in SWINGUP_CHECKS}
        out["attempts"] = int(self.attempts[i])
        out["peak_energy"] = finite_or_none(self.peak_energy[i])
        out["diverged"] = bool(self.diverged[i])
        return out


class SwingPeaks:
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
        beta = np.abs(wrap(x[:, 1]))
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


def hanging_states(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` states drawn uniformly within :data:`HANGING_SPREAD` of the hanging rest."""
    return np.asarray(HANGING) + rng.uniform(-1.0, 1.0, (n, 4)) * np.asarray(HANGING_SPREAD)




#: The arm's position and rate are gridded this finely over their box to find the catch
#: region's edge in them (:func:`catch_region_states`).
ARM_GRID = 9


def catch_region_states(params: SwingUpParams, rho, K, dt: float, delay: float) -> np.ndarray:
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
    dt, delay : s, samples: the sampled loop the catch test predicts
        (:func:`rip_cli.loop.swingup_law.catch_timing`).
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
    M = arm_prediction(rho, K, params.catch_horizon, dt, delay)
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
            "worst_max_abs_alpha": finite_or_none(self.max_abs_alpha.max()),
            "worst_max_abs_beta": finite_or_none(self.max_abs_beta.max()),
        }


def hold_region(K, params_list, design_rho, rho, loop, settle_band: float = 0.05,
                arm_limit: float | None = None, *, timing: tuple[float, float]) -> list[RegionHold]:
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
    loop : ClosedLoop (made by :meth:`~rip_cli.loop.closed_loop.ClosedLoop.from_rig`) whose sensors, actuator
        and settings are used (not its controller).
    settle_band : rad
    arm_limit : rad, default each region's own.
    timing : (s, samples)
        The sample time and input delay of the balance loop the controller's catch test
        predicts (:func:`rip_cli.loop.swingup_law.catch_timing`): the region's edge is the
        controller's. ``loop`` may run the plant with another delay (an identified one).
    """
    # The loop as checked by ClosedLoop.from_rig, with the balance gain for its controller.
    balance = dataclasses.replace(loop, controller=gains_controller(K).controller)
    dt = loop.sensors.sample_time
    n = int(round(REGION_SECONDS / dt))
    settle = int(round(REGION_SETTLE / dt))
    states = [catch_region_states(p, design_rho, K, *timing) for p in params_list]
    x0 = np.concatenate(states)
    peak_alpha = np.zeros(x0.shape[0])
    peak_beta = np.zeros(x0.shape[0])
    settled = np.zeros(x0.shape[0])

    def monitor(k, x, v, saturated, mode):
        beta = np.abs(wrap(x[:, 1]))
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

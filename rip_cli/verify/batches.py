"""The balancing use of the verification engine: its limits, its checks, its batch and the
per-run metrics reduced on the fly (docs/contract.md, rip verify).

Below :mod:`rip_cli.verify.balance`, the region search and the Monte Carlo, which all run it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.core.defaults import LIMITS
from rip_cli.core.errors import InputError
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.verify.engine import CheckSpec, Metrics

#: A pendulum past the horizontal has fallen [rad].
FALLEN = math.pi / 2

#: Default initial states: the pendulum at rest, tilted either way [rad].
DEFAULT_TILTS = (0.05, -0.05, 0.1, -0.1)

#: The checks on a balancing run (:class:`~rip_cli.verify.engine.CheckSpec` rows).
TRAJECTORY_CHECKS = (
    CheckSpec("upright", "max_abs_beta", "max_beta", "<=", "rad", "max |beta| over the run"),
    CheckSpec("settled", "settled_beta", "settle_band", "<=", "rad", "max |beta| after the settling time"),
    CheckSpec("arm_excursion", "max_abs_alpha", "max_alpha", "<=", "rad", "max |alpha| over the run"),
    CheckSpec("saturation", "saturation", "max_saturation", "<=", "fraction", "share of samples clamped at ±v_max"),
)


# --------------------------------------------------------------------------------------
# Limits and per-run metrics


@dataclass(frozen=True)
class Limits:
    """Pass/fail limits of the checks.

    Attributes
    ----------
    max_beta : rad
        Bound on |beta| over the run (``upright``).
    settle_band : rad
        Band |beta| must stay inside from ``settle_time`` on (``settled``).
    settle_time : s
        When the settling band starts to apply.
    max_alpha : rad
        Bound on |alpha| over the run (``arm_excursion``).
    max_saturation : fraction in (0, 1]
        Largest share of samples with the command clamped (``saturation``).
    max_spectral_radius : float
        The sampled linear loop must have its spectral radius below this (1 = stable).
    min_success : fraction in [0, 1]
        Smallest share of Monte Carlo plants that must pass.
    min_region : rad or None
        Smallest largest-tilt-caught the region search must find (None: no check).
    """

    max_beta: float = LIMITS["max_beta"]
    settle_band: float = LIMITS["settle_band"]
    settle_time: float = LIMITS["settle_time"]
    max_alpha: float = LIMITS["max_alpha"]
    max_saturation: float = LIMITS["max_saturation"]
    max_spectral_radius: float = LIMITS["max_spectral_radius"]
    min_success: float = LIMITS["min_success"]
    min_region: float | None = LIMITS["min_region"]

    def check(self, duration: float) -> None:
        """Raise InputError naming the option of the first limit out of range."""
        for name in ("max_beta", "settle_band", "max_alpha", "max_spectral_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"--{name.replace('_', '-')} must be a positive number, got {value:g}")
        if not (0 < self.max_saturation <= 1):
            raise InputError(f"--max-saturation must be a fraction in (0, 1], got {self.max_saturation:g}")
        if not (0 <= self.min_success <= 1):
            raise InputError(f"--min-success must be a fraction in [0, 1], got {self.min_success:g}")
        if not (math.isfinite(self.settle_time) and 0 <= self.settle_time < duration):
            raise InputError(
                f"--settle-time must be at least 0 and shorter than --duration {duration:g} s, "
                f"got {self.settle_time:g}"
            )
        if self.min_region is not None and not (math.isfinite(self.min_region) and self.min_region > 0):
            raise InputError(f"--min-region must be a positive tilt [rad], got {self.min_region:g}")


@dataclass
class RunMetrics(Metrics):
    """What the checks look at, one entry per run of a batch, shape ``(n_runs,)``.

    A run that diverged (the loop froze it) gets infinite peaks, so it fails.
    """

    checks = TRAJECTORY_CHECKS

    max_abs_beta: np.ndarray
    settled_beta: np.ndarray
    max_abs_alpha: np.ndarray
    saturation: np.ndarray
    settling_time: np.ndarray
    diverged: np.ndarray

    def caught(self, limits: Limits) -> np.ndarray:
        """``(n_runs,)`` bool: never past the horizontal and settled inside the band."""
        return ~self.diverged & (self.max_abs_beta < FALLEN) & (self.settled_beta <= limits.settle_band)

    def run(self, i: int) -> dict:
        return {
            "max_abs_beta": finite_or_none(self.max_abs_beta[i]),
            "settled_beta": finite_or_none(self.settled_beta[i]),
            "max_abs_alpha": finite_or_none(self.max_abs_alpha[i]),
            "saturation_fraction": finite_or_none(self.saturation[i]),
            "settling_time": finite_or_none(self.settling_time[i]),
            "diverged": bool(self.diverged[i]),
        }


@dataclass
class Traces:
    """Samples of the runs kept whole (the nominal ones), time first.

    Attributes
    ----------
    t : (n,) s
    x : (n, n_runs, 4) true state
    v : (n, n_runs) command after the amplifier's clamp [V]
    saturated : (n, n_runs) bool
    """

    t: np.ndarray
    x: np.ndarray
    v: np.ndarray
    saturated: np.ndarray


class _Peaks:
    """Loop monitor: :class:`RunMetrics` of every run, traces of the first ``keep``."""

    def __init__(self, n_runs: int, n: int, settle_index: int, band: float, keep: int = 0):
        self.settle_index = settle_index
        self.band = band
        self.max_beta = np.zeros(n_runs)
        self.settled = np.zeros(n_runs)
        self.max_alpha = np.zeros(n_runs)
        self.clamped = np.zeros(n_runs, dtype=np.int64)
        self.last_outside = np.full(n_runs, -1, dtype=np.int64)
        self.keep = keep
        self.x = np.empty((n, keep, 4))
        self.v = np.empty((n, keep))
        self.saturated = np.empty((n, keep), dtype=bool)

    def __call__(self, k: int, x: np.ndarray, v: np.ndarray, saturated: np.ndarray, mode=None) -> None:
        if self.keep:
            self.x[k], self.v[k], self.saturated[k] = x[: self.keep], v[: self.keep], saturated[: self.keep]
        beta = np.abs(x[:, 1])
        np.maximum(self.max_beta, beta, out=self.max_beta)
        np.maximum(self.max_alpha, np.abs(x[:, 0]), out=self.max_alpha)
        if k >= self.settle_index:
            np.maximum(self.settled, beta, out=self.settled)
        self.clamped += saturated
        self.last_outside[beta > self.band] = k

    def metrics(self, n: int, dt: float, diverged: np.ndarray) -> RunMetrics:
        inf = np.where(diverged, np.inf, 0.0)
        return RunMetrics(
            max_abs_beta=self.max_beta + inf,
            settled_beta=self.settled + inf,
            max_abs_alpha=self.max_alpha + inf,
            saturation=self.clamped / n,
            # The time from which |beta| stays in the band; the run's length if it never does.
            settling_time=np.where(diverged, n * dt, (self.last_outside + 1) * dt),
            diverged=diverged.copy(),
        )


@dataclass(frozen=True)
class Batches:
    """The closed loop, the run length and the limits every batch of a verification shares."""

    #: The checks its runs are measured by (the Monte Carlo's reduction reads them here).
    checks = TRAJECTORY_CHECKS

    loop: ClosedLoop
    n: int
    limits: Limits

    @property
    def settle_index(self) -> int:
        return int(math.ceil(self.limits.settle_time / self.loop.dt - 1e-9))

    def run(self, rho, x0, seed: int, keep: int = 0, progress=None) -> tuple[RunMetrics, Traces]:
        """One vectorised batch: run ``i`` is plant ``rho[i]`` from ``x0[i]``.

        Only the first ``keep`` runs are kept whole; the rest are reduced on the fly.
        """
        x0 = np.atleast_2d(x0)
        peaks = _Peaks(x0.shape[0], self.n, self.settle_index, self.limits.settle_band, keep)
        result = self.loop.run(rho, x0, self.n, seed=seed, record=False, monitor=peaks, progress=progress)
        traces = Traces(t=result.t, x=peaks.x, v=peaks.v, saturated=peaks.saturated)
        return peaks.metrics(self.n, self.loop.dt, result.diverged), traces

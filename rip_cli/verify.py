"""``rip verify``: the closed loop as it will run on the rig, checked against limits.

A gain that balances the linear model can still drop the pendulum on the bench. This
module runs ``u = -K x_hat`` through :class:`~rip_cli.loop.ClosedLoop` — the
nonlinear model (9-6)/(9-7), quantized encoders, filtered-difference velocities, a
sample-and-hold controller, saturation at ``v_max`` and the input delay — and checks:

* ``upright``        max |beta| over the run stays below a bound;
* ``settled``        |beta| stays inside a band after a settling time;
* ``arm_excursion``  max |alpha| stays below a bound;
* ``saturation``     the share of samples with the command clamped stays below a fraction;
* ``discrete_stability``  the sampled linear loop (9-18), zero-order hold at the rig's
  sample time with its delay states, closed by ``[K, 0…0]``, has spectral radius < 1;
* ``monte_carlo_success`` (with ``monte_carlo > 0``) the share of plants drawn around
  the nominal that pass every trajectory check from every initial state;
* ``region`` (with ``limits.min_region``) the largest initial tilt caught.

The nominal plant from every initial state, every Monte Carlo plant from every initial
state and the region search's coarse grid of tilts are one batch, one
:meth:`ClosedLoop.run <rip_cli.loop.ClosedLoop.run>`: the plants are arrays stepped together, the checks' peaks are reduced
on the fly (its ``monitor``), and only the nominal runs keep their traces, so thousands
of long runs need memory for their states only. The region's fine grid is a second,
small batch.

The core never prints: :func:`verify` returns a :class:`Verification` whose
:meth:`~Verification.to_dict` is the ``--json`` output.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from .defaults import LIMITS, MONTE_CARLO, NOISE_STD, REGION_MAX_RAD, SEED, SPREAD, VERIFY_DURATION_S
from . import options
from .errors import InputError
from .model import RHO_NAMES
from .loop import VELOCITY_CUTOFF_HZ, ClosedLoop, Controller
from .plants import IdentifiedModel
from .rig import Rig
from .simulate import n_samples
from .validation import check_gains, finite_or_none

#: Default initial states: the pendulum at rest, tilted either way [rad].
DEFAULT_TILTS = (0.05, -0.05, 0.1, -0.1)
#: A pendulum past the horizontal has fallen (region search) [rad].
FALLEN = math.pi / 2
#: Tilts of the region search: a coarse grid, then a fine one inside the first miss.
REGION_COARSE, REGION_FINE = 48, 24
PLOT_FORMATS = ("png", "pdf", "svg")

# The checks on a trajectory: name, metric, limit field, unit, what it means.
TRAJECTORY_CHECKS = (
    ("upright", "max_abs_beta", "max_beta", "rad", "max |beta| over the run"),
    ("settled", "settled_beta", "settle_band", "rad", "max |beta| after the settling time"),
    ("arm_excursion", "max_abs_alpha", "max_alpha", "rad", "max |alpha| over the run"),
    ("saturation", "saturation", "max_saturation", "fraction", "share of samples clamped at ±v_max"),
)


# --------------------------------------------------------------------------------------
# Limits and checks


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

    def validate(self, duration: float) -> None:
        """Raise InputError naming the option of the first limit out of range."""
        for name in ("max_beta", "settle_band", "max_alpha", "max_spectral_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"--{_option(name)} must be a positive number, got {value:g}")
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


def _option(name: str) -> str:
    return name.replace("_", "-")


@dataclass
class Check:
    """One check: ``passed`` is ``value <comparison> limit``."""

    name: str
    passed: bool
    value: float
    limit: float
    comparison: str
    unit: str
    description: str
    detail: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """``name, passed, value, limit`` (docs/contract.md), then ``comparison, unit, description`` and details."""
        out = {
            "name": self.name,
            "passed": bool(self.passed),
            "value": finite_or_none(self.value),
            "limit": finite_or_none(self.limit),
            "comparison": self.comparison,
            "unit": self.unit,
            "description": self.description,
        }
        out.update(self.detail)
        return out


_COMPARE = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal}


def make_check(name, value, limit, comparison, unit, description, **detail) -> Check:
    """A :class:`Check` with ``passed`` computed (NaN never passes)."""
    value = float(value)
    return Check(name, bool(_COMPARE[comparison](value, limit)), value, float(limit), comparison, unit,
                 description, detail)


# --------------------------------------------------------------------------------------
# Per-run reductions of a batch


@dataclass
class RunMetrics:
    """What the checks look at, one entry per run of a batch, shape ``(n_runs,)``.

    A run that diverged (the loop froze it) gets infinite peaks, so it fails.
    """

    max_abs_beta: np.ndarray
    settled_beta: np.ndarray
    max_abs_alpha: np.ndarray
    saturation: np.ndarray
    settling_time: np.ndarray
    diverged: np.ndarray

    def values(self) -> np.ndarray:
        """``(n_runs, 4)``: the trajectory checks' values in :data:`TRAJECTORY_CHECKS` order."""
        return np.stack([getattr(self, metric) for _, metric, *_ in TRAJECTORY_CHECKS], axis=-1)

    def ratios(self, limits: Limits) -> np.ndarray:
        """``(n_runs, 4)``: value over limit; a run passes a check where this is <= 1."""
        bounds = np.array([getattr(limits, bound) for _, _, bound, *_ in TRAJECTORY_CHECKS])
        return self.values() / bounds

    def passed(self, limits: Limits) -> np.ndarray:
        """``(n_runs, 4)`` bool: each trajectory check passed."""
        return self.ratios(limits) <= 1.0

    def caught(self, limits: Limits) -> np.ndarray:
        """``(n_runs,)`` bool: never past the horizontal and settled inside the band."""
        return ~self.diverged & (self.max_abs_beta < FALLEN) & (self.settled_beta <= limits.settle_band)

    def take(self, index) -> "RunMetrics":
        """The runs selected by ``index`` (a slice or an index array)."""
        return RunMetrics(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(self)})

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


class _Progress:
    """Spreads ``progress(done, total)`` over the batches of a verification.

    Work is counted in run-samples; a batch of ``runs`` runs is announced with
    :meth:`phase`. The bar reaches its end only at :meth:`finish`.
    """

    def __init__(self, callback: Callable[[int, int], None] | None, runs: int, n: int):
        self.callback = callback
        self.n = n
        self.total = max(1, runs * n)
        self.start = 0

    def phase(self, runs: int):
        """A ``progress(done, total)`` for a phase of ``runs`` runs: ``done`` of ``total``
        samples of a batch, or of chunks of the Monte Carlo."""
        if self.callback is None:
            return None
        start = self.start
        self.start += runs * self.n

        def update(done: int, total: int) -> None:
            self.callback(min(self.total - 1, start + runs * self.n * done // max(1, total)), self.total)

        return update

    def finish(self) -> None:
        if self.callback is not None:
            self.callback(self.total, self.total)


# --------------------------------------------------------------------------------------
# The plants: nominal, and draws around it


# --------------------------------------------------------------------------------------
# Region results


@dataclass
class Region:
    """The largest initial tilt (from rest, either side) the gains catch.

    Caught: the pendulum never passes the horizontal and |beta| is inside the settling
    band from the settling time on. ``max_tilt`` is the largest tested tilt such that
    every smaller one was caught on both sides.
    """

    max_tilt: float
    bounded: bool
    resolution: float
    grid_max: float
    runs: int

    def to_dict(self) -> dict:
        return {
            "max_tilt": self.max_tilt,
            "max_tilt_deg": math.degrees(self.max_tilt),
            "bounded": self.bounded,
            "resolution": self.resolution,
            "grid_max": self.grid_max,
            "runs": self.runs,
            "criterion": "never past the horizontal, and |beta| inside the settle band after the settle time",
        }


def region_states(tilts: np.ndarray) -> np.ndarray:
    """At rest, the pendulum tilted by each of ``tilts`` and then by each of ``-tilts``."""
    x0 = np.zeros((2 * tilts.size, 4))
    x0[:, 1] = np.concatenate([tilts, -tilts])
    return x0


def _caught_both_sides(metrics: RunMetrics, limits: Limits) -> np.ndarray:
    ok = metrics.caught(limits)
    half = ok.size // 2
    return ok[:half] & ok[half:]


def _leading(ok: np.ndarray) -> int:
    """How many leading tilts were all caught."""
    return ok.size if ok.all() else int(np.argmin(ok))


def coarse_tilts(grid_max: float) -> np.ndarray:
    return grid_max * np.arange(1, REGION_COARSE + 1) / REGION_COARSE


def _region(loop: Batches, rho, grid_max: float, coarse: RunMetrics, seed: int, progress) -> Region:
    """Finish the region search from the coarse grid's runs with a fine grid inside the first miss."""
    tilts = coarse_tilts(grid_max)
    lead = _leading(_caught_both_sides(coarse, loop.limits))
    if lead == tilts.size:
        return Region(grid_max, False, grid_max / REGION_COARSE, grid_max, 2 * tilts.size)
    lo = tilts[lead - 1] if lead else 0.0
    hi = tilts[lead]
    fine = lo + (hi - lo) * np.arange(1, REGION_FINE + 1) / (REGION_FINE + 1)
    metrics, _ = loop.run(rho, region_states(fine), seed, progress=progress)
    lead_fine = _leading(_caught_both_sides(metrics, loop.limits))
    best = fine[lead_fine - 1] if lead_fine else lo
    return Region(float(best), True, float((hi - lo) / (REGION_FINE + 1)), grid_max, 2 * (tilts.size + fine.size))


# --------------------------------------------------------------------------------------
# The verification


@dataclass
class Verification:
    """A verification: the checks, the runs behind them, and how they were set up.

    ``nominal`` holds the traces of the nominal runs (one per row of ``x0``);
    :meth:`to_dict` is the ``--json`` output.
    """

    checks: list[Check]
    K: np.ndarray
    rho: np.ndarray
    plant: dict
    x0: np.ndarray
    limits: Limits
    loop: dict
    nominal: Traces
    nominal_metrics: RunMetrics
    poles: np.ndarray
    monte_carlo: MonteCarlo | None = None
    region: Region | None = None
    warnings: list[str] = field(default_factory=list)
    #: The warnings that say the gains were made for another loop or model (also in ``warnings``).
    mismatches: list[str] = field(default_factory=list)
    #: The controller file's law when a lab controller was verified (``rip verify CTRL.yaml``).
    controller: dict | None = None

    def add_mismatch(self, message: str | None) -> None:
        """Record a mismatch found outside the run (e.g. :func:`lineage_warning`)."""
        if message:
            self.warnings.append(message)
            self.mismatches.append(message)

    @property
    def passed(self) -> bool:
        return all(check.passed for check in self.checks)

    @property
    def failed(self) -> list[str]:
        return [check.name for check in self.checks if not check.passed]

    def check(self, name: str) -> Check:
        for check in self.checks:
            if check.name == name:
                return check
        raise KeyError(name)

    def verdict_dict(self) -> dict:
        """The head of :meth:`to_dict` every verification shares: verdict, checks, plant, rho, K."""
        return {
            "passed": self.passed,
            "checks": [check.to_dict() for check in self.checks],
            "failed": self.failed,
            "plant": self.plant,
            "rho": dict(zip(RHO_NAMES, map(float, self.rho))),
            "K": [float(v) for v in self.K.ravel()],
        }

    def to_dict(self) -> dict:
        passed_runs = self.nominal_metrics.passed(self.limits).all(axis=1)
        return {
            **self.verdict_dict(),
            "loop": self.loop,
            "limits": dataclasses.asdict(self.limits),
            "nominal": [
                {"x0": self.x0[j].tolist(), "passed": bool(passed_runs[j]), **self.nominal_metrics.run(j)}
                for j in range(self.x0.shape[0])
            ],
            "discrete_loop": {
                "spectral_radius": float(np.abs(self.poles).max()),
                "poles": [[float(p.real), float(p.imag)] for p in self.poles],
                "dt": self.loop["sample_time"],
                "delay": self.loop["delay"],
            },
            "monte_carlo": None if self.monte_carlo is None else self.monte_carlo.to_dict(),
            "region": None if self.region is None else self.region.to_dict(),
            "warnings": list(self.warnings),
            "mismatches": list(self.mismatches),
            "controller": self.controller,
        }


def lineage_warning(gains_artefact, rig_file, model: IdentifiedModel | None = None) -> str | None:
    """The warning ``verify`` gives when the gains were designed from another model than
    the one checked (another rig's gains, another identification), or ``None``.

    Parameters
    ----------
    gains_artefact : Artefact
        The loaded ``rip.gains/1``.
    rig_file : path
        The rig file checked against (when ``model`` is None).
    model : IdentifiedModel, optional
        The identified model checked against instead.
    """
    from .artefacts import provenance_mismatch
    from .inputs import read_input_bytes, sha256_bytes

    if model is not None:
        return provenance_mismatch(gains_artefact, model.sha256, model.source)
    digest = sha256_bytes(read_input_bytes(rig_file, "rig file"))
    return provenance_mismatch(gains_artefact, digest, str(rig_file))


def check_states(x0, limits: Limits) -> np.ndarray:
    """Initial states as (n, 4), each inside the bounds the checks hold it to."""
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    if x0.ndim != 2 or x0.shape[1] != 4 or x0.shape[0] == 0:
        raise InputError(f"--x0: expected states of 4 numbers alpha,beta,alpha_dot,beta_dot, got shape {x0.shape}")
    if not np.all(np.isfinite(x0)):
        raise InputError("--x0: values must be finite")
    for row in x0:
        if abs(row[1]) >= limits.max_beta:
            raise InputError(
                f"--x0 {_state_text(row)}: |beta| = {abs(row[1]):g} rad starts outside --max-beta "
                f"{limits.max_beta:g}; raise --max-beta or use a smaller tilt"
            )
        if abs(row[0]) >= limits.max_alpha:
            raise InputError(
                f"--x0 {_state_text(row)}: |alpha| = {abs(row[0]):g} rad starts outside --max-alpha "
                f"{limits.max_alpha:g}"
            )
    return x0


def _state_text(row) -> str:
    return ",".join(f"{v:g}" for v in row)


def default_states() -> np.ndarray:
    """At rest, the pendulum tilted by each of :data:`DEFAULT_TILTS`."""
    x0 = np.zeros((len(DEFAULT_TILTS), 4))
    x0[:, 1] = DEFAULT_TILTS
    return x0


def discrete_loop_poles(rho, K, dt: float, delay: int) -> np.ndarray:
    """Eigenvalues of the sampled linear loop ``Ad_aug - Bd_aug [K, 0…0]``.

    ``Ad_aug, Bd_aug``: (9-18) of ``rho``, zero-order hold at ``dt``, with ``delay``
    states for the commands on their way to the motor (:func:`linearize.discretize`).
    """
    from .linearize import discretize, state_matrices

    A, B = state_matrices(rho)
    Ad, Bd = discretize(A, B, dt, delay=delay)
    K_aug = np.zeros((1, Ad.shape[0]))
    K_aug[0, :4] = np.asarray(K, dtype=float).ravel()
    return np.linalg.eigvals(Ad - Bd @ K_aug)


def stream_seeds(seed: int) -> tuple[int, int, int]:
    """Independent seeds for the draws and the encoder noise of each batch."""
    children = np.random.SeedSequence(seed).spawn(3)
    return tuple(int(child.generate_state(1)[0]) for child in children)


def verify(
    K,
    rig: Rig,
    model: IdentifiedModel | None = None,
    *,
    x0=None,
    duration: float = VERIFY_DURATION_S,
    velocity_cutoff: float = VELOCITY_CUTOFF_HZ,
    limits: Limits | None = None,
    monte_carlo: int = MONTE_CARLO,
    spread: float | None = None,
    seed: int = SEED,
    region: bool = False,
    region_max: float = REGION_MAX_RAD,
    gains_dt: float = 0.0,
    gains_delay: int | None = None,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = NOISE_STD,
    progress: Callable[[int, int], None] | None = None,
    controller: Controller | None = None,
    input_delay: float | None = None,
    chunk_size: int | None = None,
    executor=None,
    keep_plants: bool = False,
) -> Verification:
    """Run the closed loop on the rig (or the identified model) and check it.

    Parameters
    ----------
    K : array_like, shape (1, 4)
        Gains for ``u = -K x``.
    rig : Rig
        Its ``sensors`` and ``actuator`` sections are required; its plant is the nominal
        plant unless ``model`` is given.
    model : IdentifiedModel, optional
        Identified ``rho`` to test against instead of the rig's plant; Monte Carlo
        plants are then drawn from its ``rho_cov``.
    x0 : array_like, shape (n_x0, 4), optional
        Initial states; default :func:`default_states`.
    duration : s
    velocity_cutoff : Hz
        Cutoff of the controller's velocity filter.
    limits : Limits
    monte_carlo : int
        Plants drawn around the nominal (0: none); each runs from every ``x0``.
    spread : fraction in [0, 1)
        Physical draws scale each parameter within ``±spread`` (default 0.1);
        ignored, with a warning, for a ``model``.
    seed : int
        Seeds the draws and any encoder noise. Monte Carlo plant ``i``, and its noise,
        come from block ``i // BLOCK``'s own stream (:mod:`rip_cli.montecarlo`), so they
        do not depend on chunking or on where the chunks run. The nominal runs' noise
        depends on their batch (nominal states and region grid).
    region : bool
        Estimate the largest initial tilt caught (also done when
        ``limits.min_region`` is set).
    region_max : rad
        Largest tilt the region search tries.
    gains_dt : s
        Sample time the gains were designed for (0: continuous design).
    gains_delay : int, optional
        Input delay the gains were designed for [samples], when the artefact says.
    substeps, quantized, noise_std
        As in :class:`~rip_cli.loop.ClosedLoop`.
    progress : callable, optional
        ``progress(done, total)`` while the batches run (the Monte Carlo advances it by
        completed chunks).
    controller : Controller, optional
        The controller the loop runs (default: :class:`~rip_cli.loop.StateFeedback`
        of ``K``); ``K`` is still the balance gain the linear check looks at.
    input_delay : float, optional
        Input delay [samples, fractional] replacing the rig's ``actuator.delay`` (an identified one).
    chunk_size : int, optional
        Monte Carlo plants per chunk, a multiple of :data:`~rip_cli.montecarlo.BLOCK`
        (default :data:`~rip_cli.montecarlo.DEFAULT_CHUNK`). The answer does not depend on it.
    executor : optional
        Where the chunks run (:class:`~rip_cli.montecarlo.InProcess` by default, or a
        :class:`~rip_cli.distributed.DaskExecutor`). The answer does not depend on it.
    keep_plants : bool
        Keep every Monte Carlo plant's arrays (``MonteCarlo.rho``, ``.metrics``); memory
        then grows with ``monte_carlo``.

    Returns
    -------
    Verification

    Raises
    ------
    InputError
        Bad gains, a rig without sensors or actuator, options out of range.
    EstimationError
        A covariance too wide to draw physical plants from;
        :class:`~rip_cli.montecarlo.IncompleteMonteCarlo` when chunks never came back.
    """
    K = check_gains(K)
    closed = ClosedLoop.from_rig(
        rig, K if controller is None else controller, gains_dt=gains_dt, gains_delay=gains_delay,
        velocity_cutoff=velocity_cutoff, substeps=substeps, quantized=quantized, noise_std=noise_std,
        purpose="verify", input_delay=input_delay,
    )
    actuator, dt = closed.actuator, closed.dt
    n = n_samples(duration, dt)
    limits = limits or Limits()
    limits.validate((n - 1) * dt)  # the time of the last sample: the band must see one
    monte_carlo = options.MONTE_CARLO.check(monte_carlo)
    seed = options.SEED.check(seed)
    if not (0 < region_max < FALLEN):
        raise InputError(f"--region-max must be a tilt between 0 and pi/2 rad, got {region_max:g}")
    warnings: list[str] = list(closed.warnings)
    rho, plant_info, spread = _nominal(rig, model, monte_carlo, spread, warnings)
    x0 = check_states(default_states() if x0 is None else x0, limits)
    # Gains made for another loop than the rig's (ClosedLoop.from_rig found them): the report's "not verified".
    mismatches = list(closed.warnings)

    loop = Batches(closed, n, limits)
    _, batch_seed, region_seed = stream_seeds(seed)  # Monte Carlo blocks have streams of their own
    n_x0 = x0.shape[0]
    do_region = region or limits.min_region is not None

    mc_spec = None
    draws = _draws(rig, model, monte_carlo, spread, warnings)
    if draws is not None:
        from .montecarlo import MonteCarloSpec

        mc_spec = MonteCarloSpec(batches=loop, x0=x0, draws=draws, n_plants=monte_carlo, seed=seed, keep=keep_plants)
        mc_spec.check_draws()

    # One batch: the nominal plant from every x0 (kept whole) and the region's coarse grid
    # of tilts on the nominal plant; the Monte Carlo plants run in chunks (montecarlo.run).
    region_x0 = region_states(coarse_tilts(region_max)) if do_region else np.zeros((0, 4))
    batch_x0 = np.concatenate([x0, region_x0])
    n_mc = monte_carlo * n_x0
    work = _Progress(progress, batch_x0.shape[0] + n_mc + (2 * REGION_FINE if do_region else 0), n)
    everything, nominal = loop.run(np.tile(rho, (batch_x0.shape[0], 1)), batch_x0, batch_seed, keep=n_x0,
                                   progress=work.phase(batch_x0.shape[0]))
    metrics = everything.take(slice(0, n_x0))

    checks = trajectory_checks(metrics, x0, limits)
    poles = discrete_loop_poles(rho, K, dt, closed.input_delay)
    checks.append(make_check(
        "discrete_stability", np.abs(poles).max(), limits.max_spectral_radius, "<", "",
        f"max |z| of the sampled linear loop (dt {dt:g} s, delay {closed.input_delay:g})",
    ))

    mc = None
    if monte_carlo:
        from .montecarlo import DEFAULT_CHUNK, run as run_monte_carlo

        mc = run_monte_carlo([mc_spec], chunk_size or DEFAULT_CHUNK, executor, work.phase(n_mc))[0]
        worst = mc.worst()
        checks.append(make_check(
            "monte_carlo_success", mc.success_rate, limits.min_success, ">=", "fraction",
            f"share of {monte_carlo} plants ({_mc_label(mc)}) passing",
            plants=monte_carlo, worst_plant=worst["plant"], worst_check=worst["check"],
            interval=list(mc.interval),
        ))

    found = None
    if do_region:
        coarse = everything.take(slice(n_x0, None))
        found = _region(loop, rho, region_max, coarse, region_seed, work.phase(2 * REGION_FINE))
        if not found.bounded:
            warnings.append(
                f"every tilt up to --region-max {region_max:g} rad was caught; the region is at least that"
            )
        if limits.min_region is not None:
            checks.append(make_check(
                "region", found.max_tilt, limits.min_region, ">=", "rad",
                "largest tilt caught, from rest, either side",
            ))
    work.finish()

    settings = {
        "sample_time": dt,
        "duration": n * dt,
        "samples": n,
        **{key: value for key, value in closed.settings().items() if key != "sample_time"},
        "gains_dt": float(gains_dt),
        "seed": seed,
    }
    return Verification(
        checks=checks, K=K, rho=rho, plant=plant_info, x0=x0, limits=limits, loop=settings, nominal=nominal,
        nominal_metrics=metrics, poles=poles, monte_carlo=mc, region=found, warnings=warnings,
        mismatches=mismatches,
    )


def _nominal(rig: Rig, model: IdentifiedModel | None, monte_carlo: int, spread, warnings: list[str]):
    """The nominal plant's rho, its description, and the spread the draws use (None: rho_cov)."""
    if spread is not None and not monte_carlo:
        warnings.append("--spread only shapes the Monte Carlo draws; without --monte-carlo N it is ignored")
    if model is None:
        spread = SPREAD if spread is None else float(spread)
        spread = options.SPREAD.check(spread)
        return rig.plant.rho(), {"kind": "physical", "rig": rig.name, "rig_file": rig.source}, spread
    if spread is not None and monte_carlo:
        warnings.append(
            f"--spread is ignored with --model: Monte Carlo plants are drawn from the "
            f"identification's rho_cov ({model.source})"
        )
    info = {"kind": "identified", "model": model.source, "rig": rig.name, "rig_file": rig.source}
    return np.asarray(model.rho, dtype=float), info, None


def _draws(rig: Rig, model: IdentifiedModel | None, monte_carlo: int, spread, warnings: list[str]):
    """Where the Monte Carlo plants come from (:class:`~rip_cli.montecarlo.PlantDraws`); None without any."""
    if not monte_carlo:
        return None
    from .montecarlo import PlantDraws

    if model is None:
        return PlantDraws("physical", plant=rig.plant, spread=spread)
    if not np.any(model.rho_cov):
        warnings.append(f"rho_cov of {model.source} is zero: every Monte Carlo plant is the nominal model")
    return PlantDraws("rho_cov", model=model)


def trajectory_checks(metrics: RunMetrics, x0: np.ndarray, limits: Limits) -> list[Check]:
    """The trajectory checks of the nominal runs (one per row of ``x0``), each at its worst run."""
    checks = []
    values = metrics.values()
    for c, (name, metric, bound, unit, description) in enumerate(TRAJECTORY_CHECKS):
        worst = int(np.argmax(values[:, c]))
        if name == "settled":
            description = f"max |beta| from t = {limits.settle_time:g} s on"
        checks.append(make_check(
            name, values[worst, c], getattr(limits, bound), "<=", unit, description,
            worst_x0=x0[worst].tolist(), runs=x0.shape[0],
        ))
    return checks


def verify_files(gains, rig_file, model=None, inner_loop: bool = False, **options) -> Verification:
    """Load the gains, the rig and the model, and verify as ``rip verify`` does: its one core call.

    Parameters
    ----------
    gains : path
        ``rip.gains/1`` artefact; the sample time and delay it was designed for are
        checked against the rig (:meth:`ClosedLoop.from_rig`).
    rig_file : path
        The rig: sensors and actuator, and the nominal plant unless ``model`` is given.
    model : path, optional
        ``rip.rho/1`` artefact to check against instead of the rig's plant.
    inner_loop : bool
        The model's identified inner loop runs under the gains
        (:class:`~rip_cli.feedback.InnerLoop`): the gains were designed on
        ``A - B K_inner`` (``linearize --inner-loop``); the linear checks see
        ``K + K_inner``.
    **options
        The other arguments of :func:`verify`.

    Returns
    -------
    Verification
        Its warnings include gains designed from another model than the one checked.
    """
    from .artefacts import load_gains
    from .rig import load_rig

    rig = load_rig(rig_file)
    gains_loaded = load_gains(gains)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    return verify_gains(gains_loaded, rig, identified, inner_loop=inner_loop, **options)


def verify_controller_file(path, rig_file, model=None, **options) -> Verification:
    """Verify the controller of a controller file (the lab's own) as ``rip verify CTRL.yaml`` does.

    The law runs in rip's realistic loop with its own rates' filter and clamp
    (:class:`rip_cli.law.LawController`; references and feedforward 0); the loop's
    velocity filter is set to the law's pole (``velocity_cutoff`` is its equivalent
    matched cut-off), so the loop's figures describe the controller. The file's sample
    time and delay are compared with the rig's (warnings, as for gains); the linear
    checks see the law as the state feedback ``K_rip`` (docs/contract.md, Controller file).

    Raises
    ------
    InputError
        A bad controller file, or ``velocity_cutoff`` given (the file says its filter).
    """
    from .controller import load_controller
    from .law import LawController, LinearLaw, equivalent_cutoff
    from .rig import load_rig

    spec = load_controller(path)
    law = LinearLaw.from_spec(spec)
    rig = load_rig(rig_file)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    dt = rig.require("sensors", "verify").sample_time
    if identified is not None and identified.delay is not None and options.get("input_delay") is None:
        options["input_delay"] = identified.delay
    result = verify(law.K.reshape(1, 4), rig, identified, gains_dt=spec.sample_time,
                    gains_delay=int(spec.delay) if float(spec.delay).is_integer() else spec.delay,
                    velocity_cutoff=equivalent_cutoff(law.pole, dt), controller=LawController(law), **options)
    result.controller = law.to_dict()
    if identified is not None and identified.delay is not None:
        result.warnings.append(f"the loop ran with the input delay identified in {identified.source}, "
                               f"{identified.delay:.3g} samples, instead of the rig's actuator.delay")
    return result


def verify_gains(gains, rig: Rig, model: IdentifiedModel | None = None, inner_loop: bool = False,
                 **options) -> Verification:
    """Verify loaded gains (as :func:`rip_cli.artefacts.load_gains` returns them) on ``rig``.

    The sample time and delay the gains were designed for are checked against the rig
    (:meth:`ClosedLoop.from_rig <rip_cli.loop.ClosedLoop.from_rig>`), and their lineage
    against the model checked (:func:`lineage_warning`): both are warnings and
    ``mismatches`` of the result. ``inner_loop`` as in :func:`verify_files`.
    """
    from .loop import gains_timing

    K, _, gains_artefact = gains
    gains_dt, gains_delay = gains_timing(gains_artefact)
    if model is not None and model.delay is not None and options.get("input_delay") is None:
        # The identified delay is the plant's: the loop runs with it instead of the rig's.
        options["input_delay"] = model.delay
    notes: list[str] = []
    if inner_loop:
        from .feedback import InnerLoop, inner_loop_notes

        if model is None or model.feedback is None:
            raise InputError("--inner-loop needs --model rho.npz holding an identified inner loop (identify with "
                             "--feedback or --estimate-feedback)")
        options["controller"] = InnerLoop(K, model.feedback)
        K = np.asarray(K, dtype=float).reshape(1, 4) + model.feedback.K[None, :]
        notes = inner_loop_notes(model.feedback)[1:]
    result = verify(K, rig, model, gains_dt=gains_dt, gains_delay=gains_delay, **options)
    result.warnings.extend(notes)
    if model is not None and model.delay is not None:
        result.warnings.append(f"the loop ran with the input delay identified in {model.source}, "
                               f"{model.delay:.3g} samples, instead of the rig's actuator.delay")
    result.add_mismatch(lineage_warning(gains_artefact, rig.source, model))
    return result


def _mc_label(mc: MonteCarlo) -> str:
    return f"±{mc.spread:.0%} parameters" if mc.source == "physical" else "rho from rho_cov"


# --------------------------------------------------------------------------------------
# The plot


def plot_format(path: str | Path) -> str:
    """The image format of ``path`` from its suffix, or an InputError."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in PLOT_FORMATS:
        raise InputError(f"--plot {path}: expected a .png, .pdf or .svg file name")
    return suffix


def plot_nominal(result: Verification, path: str | Path) -> None:
    """Draw beta, alpha and v against time for the nominal runs, with the limits; atomic write."""
    from .transaction import atomic_write

    fmt = plot_format(path)
    fig = nominal_figure(result)
    atomic_write(path, lambda handle: fig.savefig(handle, format=fmt, dpi=110))


#: Window of the averaged command drawn over the raw one in the plot [s].
RIPPLE_AVERAGE_S = 0.05


def quantization_ripple(K, loop: dict) -> dict | None:
    """How far one encoder count moves the command, through the angle and the velocity filter.

    A count of ``step = 2 pi / cpr`` moves the filtered-difference velocity by
    ``(1 - p) step / dt`` at once (``p`` the filter's pole), so ``u = -K x_hat`` jumps by
    ``|K_angle| step + |K_rate| (1 - p) step / dt``: with fine sampling this is the
    ±0.5 V chatter of a balanced pendulum's command, not noise in the plant.

    Parameters
    ----------
    K : (1, 4)
    loop : dict
        ``Verification.loop`` (sample_time, velocity_cutoff, quantized, alpha_cpr, beta_cpr).

    Returns
    -------
    dict or None
        ``alpha_v``, ``beta_v`` [V per count], ``pole``; None for ideal encoders.
    """
    from .loop import velocity_filter_coefficient

    if not loop.get("quantized") or not (loop.get("alpha_cpr") or loop.get("beta_cpr")):
        return None
    K = np.asarray(K, dtype=float).ravel()
    dt = loop["sample_time"]
    pole = velocity_filter_coefficient(loop["velocity_cutoff"], dt)
    out = {"pole": pole}
    for name, cpr, angle, rate in (("alpha", loop.get("alpha_cpr"), K[0], K[2]), ("beta", loop.get("beta_cpr"), K[1], K[3])):
        step = 2 * math.pi / cpr if cpr else 0.0
        out[f"{name}_v"] = abs(angle) * step + abs(rate) * (1 - pole) * step / dt
    return out


def _moving_average(values: np.ndarray, span: int) -> np.ndarray:
    """Centred moving average over ``span`` samples (shorter at the ends)."""
    kernel = np.ones(span)
    total = np.convolve(values, kernel, mode="same")
    count = np.convolve(np.ones_like(values), kernel, mode="same")
    return total / count


def nominal_figure(result: Verification):
    """A matplotlib Figure (no pyplot state) of beta, alpha and v of the nominal runs.

    With quantized encoders a fourth panel zooms on the command once settled: the
    chatter there is the encoders' counts through the velocity filter
    (:func:`quantization_ripple`), drawn with its average.
    """
    from matplotlib.figure import Figure

    limits = result.limits
    run = result.nominal
    t = run.t
    dt = result.loop["sample_time"]
    ripple = quantization_ripple(result.K, result.loop)
    settled = t >= limits.settle_time
    zoom = ripple is not None and np.count_nonzero(settled) > 2
    fig = Figure(figsize=(9.0, 10.0 if zoom else 8.0), layout="constrained")
    axes = fig.subplots(4 if zoom else 3, 1, sharex=False, gridspec_kw={"height_ratios": [3, 2, 2, 2] if zoom else [3, 2, 2]})
    ax_beta, ax_alpha, ax_v = axes[:3]
    for ax in axes[1:3]:
        ax.sharex(ax_beta)
    span = max(1, int(round(RIPPLE_AVERAGE_S / dt)))
    for j, state in enumerate(result.x0):
        label = f"x0 = ({_state_text(state)})"
        (line,) = ax_beta.plot(t, run.x[:, j, 1], lw=1.2, label=label)
        ax_alpha.plot(t, run.x[:, j, 0], lw=1.2)
        ax_v.step(t, run.v[:, j], where="post", lw=0.7, alpha=0.8)
        if zoom and j == 0:  # one run: the others chatter alike
            axes[3].step(t[settled], run.v[settled, j], where="post", lw=0.5, alpha=0.45, color=line.get_color())
            axes[3].plot(t[settled], _moving_average(run.v[:, j], span)[settled], lw=1.6, color=line.get_color())
    end = t[-1] if t.size else 0.0
    ax_beta.fill_between(
        [limits.settle_time, end], -limits.settle_band, limits.settle_band, color="tab:green", alpha=0.2,
        label=f"settle band ±{limits.settle_band:g} rad from {limits.settle_time:g} s",
    )
    bounds = (
        (ax_beta, limits.max_beta, f"max |beta| {limits.max_beta:g} rad"),
        (ax_alpha, limits.max_alpha, f"max |alpha| {limits.max_alpha:g} rad"),
        (ax_v, result.loop["v_max"], "v_max" if result.loop["v_max"] is None else f"±v_max {result.loop['v_max']:g} V"),
    )
    for ax, bound, label in bounds:
        if bound is not None:
            ax.axhline(bound, color="tab:red", ls="--", lw=1.0, label=label)
            ax.axhline(-bound, color="tab:red", ls="--", lw=1.0)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    ax_beta.set_ylabel("beta [rad] (0 = upright)")
    ax_alpha.set_ylabel("alpha (arm) [rad]")
    ax_v.set_ylabel("v (command) [V]")
    ax_v.set_xlabel("time [s]")
    if zoom:
        ax_q = axes[3]
        ax_q.grid(alpha=0.3)
        ax_q.set_ylabel("v once settled [V]")
        ax_q.set_xlabel("time [s]")
        ax_q.set_title(
            f"The command once settled (first run). Thin: as sent; it jumps by {ripple['beta_v']:.2g} V at each "
            f"count of the pendulum encoder ({ripple['alpha_v']:.2g} V of the arm's):\nthe encoders' counts "
            f"through the {result.loop['velocity_cutoff']:g} Hz velocity filter, |K|·(1−p)·(2π/cpr)/dt, not "
            f"noise in the plant.\nIt averages out: thick, the command averaged over {span * dt * 1e3:.0f} ms.",
            fontsize=8, loc="left",
        )
    verdict = "PASSED" if result.passed else "FAILED: " + ", ".join(result.failed)
    name = result.plant.get("model") or result.plant.get("rig")
    fig.suptitle(
        f"rip verify, {name}: {verdict}\n"
        f"K = [{', '.join(f'{k:.4g}' for k in result.K.ravel())}], dt = {result.loop['sample_time']:g} s, "
        f"delay = {result.loop['delay']}, velocity cutoff {result.loop['velocity_cutoff']:g} Hz",
        fontsize=10,
    )
    return fig

"""The verification engine: what every verification of rip shares, written once.

A verification runs a controller on :meth:`ClosedLoop.from_rig <rip_cli.loop.closed_loop.ClosedLoop.from_rig>`
(the rig's timing checked against what the gains were designed for), on the nominal plant
and on Monte Carlo plants drawn around it (:func:`rip_cli.verify.plants.plants_for`: physical
parameters scaled, or ``rho`` from an identified model's covariance), from initial states
each use chooses; each run is reduced on the fly to per-run :class:`Metrics`, checked
against limits by a table of :class:`CheckSpec` rows, and the checks give the verdict
(:class:`Verdict`). The Monte Carlo runs in chunks on an executor, in this process or on
Dask (:func:`rip_cli.verify.montecarlo.run_tasks`), under one memory guard (:func:`guard_memory`).

Its uses supply their controller(s), initial states, run length and checks
(docs/contract.md, rip verify and rip sweep):

* balancing (:func:`rip_cli.verify.balance.verify`): ``u = -K x`` (or a lab's law, or the gains
  over an identified inner loop) from small tilts, the trajectory checks;
* region (:mod:`rip_cli.verify.region`): the same loop from a grid of tilts, "caught";
* swing-up (:func:`rip_cli.swingup.verify.verify_swingup`): the swing-up controller from
  the hanging rest, the swing-up checks;
* sweep (:func:`rip_cli.verify.sweep.sweep`): one loop per design, the same plants for each.

:func:`set_up` makes the parts every use starts from (:class:`Setup`). Which options of
``rip verify`` a use acts on is the command line's to judge (:mod:`rip_cli.cli.verify_flags`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, NamedTuple, Sequence, cast

import numpy as np

from rip_cli.artefacts.rho import loop_input_delay
from rip_cli.control.sampled_loop import loop_poles
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import finite_or_none
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ
from rip_cli.core.inputs import VERIFY_BYTES_PER_RECORDED_SAMPLE, VERIFY_BYTES_PER_RUN, check_memory
from rip_cli.core.options import Option
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controllers import Controller
from rip_cli.loop.simulate import n_samples
from rip_cli.plant.model import RHO_NAMES
from rip_cli.plant.rig import Rig
from rip_cli.verify.plants import IdentifiedModel, Plants, plants_for

# --------------------------------------------------------------------------------------
# Checks


class CheckSpec(NamedTuple):
    """One row of a use's check table: a per-run metric held to a limit."""

    name: str
    metric: str  #: attribute of the use's Metrics
    bound: str  #: attribute of the use's limits
    comparison: str  #: "<=", "<" or ">="
    unit: str
    description: str


#: How a check's value is compared with its limit (NaN never passes).
COMPARE = {"<=": np.less_equal, "<": np.less, ">=": np.greater_equal}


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


def make_check(name, value, limit, comparison, unit, description, **detail) -> Check:
    """A :class:`Check` with ``passed`` computed (NaN never passes)."""
    value = float(value)
    return Check(name, bool(COMPARE[comparison](value, limit)), value, float(limit), comparison, unit,
                 description, detail)


class Metrics:
    """Per-run reductions of a batch, each field ``(n_runs,)``; subclasses are dataclasses.

    ``checks`` is the use's table of :class:`CheckSpec`: ``values`` has one column per
    row, in its order.
    """

    checks: ClassVar[tuple[CheckSpec, ...]] = ()

    def values(self) -> np.ndarray:
        """``(n_runs, n_checks)``: the checks' values."""
        return np.stack([getattr(self, spec.metric).astype(float) for spec in self.checks], axis=-1)

    @classmethod
    def bounds(cls, limits) -> np.ndarray:
        """``(n_checks,)``: the checks' limits."""
        return np.array([float(getattr(limits, spec.bound)) for spec in cls.checks])

    def ratios(self, limits) -> np.ndarray:
        """``(n_runs, n_checks)``: value over limit; a run passes a check where this is <= 1."""
        return self.values() / self.bounds(limits)

    def passed(self, limits) -> np.ndarray:
        """``(n_runs, n_checks)`` bool: each check passed."""
        return self.ratios(limits) <= 1.0

    def take(self, index):
        """The runs selected by ``index`` (a slice or an index array)."""
        return type(self)(**{f.name: getattr(self, f.name)[index] for f in dataclasses.fields(cast(Any, self))})

    @classmethod
    def concat(cls, parts: Sequence["Metrics"]):
        """The runs of ``parts``, in order."""
        if len(parts) == 1:
            return parts[0]
        return cls(**{f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cast(Any, cls))})


def table_checks(metrics: Metrics, x0: np.ndarray, limits, describe: dict | None = None,
                 explain: Callable[[str, int], dict] | None = None) -> list[Check]:
    """The checks of ``metrics``' table on the nominal runs (one per row of ``x0``), each at its worst run.

    Parameters
    ----------
    describe : {check name: description} replacing the table's (one that names a limit's value).
    explain : ``explain(name, worst_run) -> dict`` of extra details for a check (``why``).
    """
    values = metrics.values()
    checks = []
    for c, spec in enumerate(metrics.checks):
        worst = int(np.argmax(values[:, c]))
        detail = {"worst_x0": x0[worst].tolist(), "runs": x0.shape[0]}
        if explain is not None:
            detail.update(explain(spec.name, worst))
        checks.append(make_check(spec.name, values[worst, c], getattr(limits, spec.bound), spec.comparison,
                                 spec.unit, (describe or {}).get(spec.name, spec.description), **detail))
    return checks


def discrete_loop_poles(rho, K, dt: float, delay: float) -> np.ndarray:
    """Eigenvalues of the sampled linear loop ``Ad_aug - Bd_aug [K, 0…0]`` at ``dt`` with
    ``delay`` samples, fractional kept (:class:`rip_cli.control.sampled_loop.SampledPlant`)."""
    return loop_poles(rho, K, dt, delay)


def stability_check(loop: ClosedLoop, rho, K, limit: float, what: str = "linear loop") -> tuple[Check, np.ndarray]:
    """The ``discrete_stability`` check of ``K`` on ``rho`` at ``loop``'s sample time and delay, and the poles."""
    poles = discrete_loop_poles(rho, K, loop.dt, loop.input_delay)
    check = make_check("discrete_stability", np.abs(poles).max(), limit, "<", "",
                       f"max |z| of the sampled {what} (dt {loop.dt:g} s, delay {loop.input_delay:g})")
    return check, poles


class Verdict:
    """The verdict every verification gives: every check passed; the names of those that did not.

    Subclasses (dataclasses) hold ``checks``, ``plant``, ``rho`` and ``K``.
    """

    checks: list[Check]
    plant: dict
    rho: np.ndarray
    K: np.ndarray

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
        """The head of every verification's ``--json``: verdict, checks, plant, rho, K."""
        return {
            "passed": self.passed,
            "checks": [check.to_dict() for check in self.checks],
            "failed": self.failed,
            "plant": self.plant,
            "rho": dict(zip(RHO_NAMES, map(float, self.rho))),
            "K": [float(v) for v in self.K.ravel()],
        }


# --------------------------------------------------------------------------------------
# Seeds, counts, memory


class Seeds(NamedTuple):
    """The independent streams of a verification's seed (the Monte Carlo blocks have their own,
    :data:`rip_cli.verify.montecarlo.MC_STREAM`)."""

    batch: int  #: the encoder noise of the nominal batch
    aux: int  #: a use's second stream: the region's fine grid


def stream_seeds(seed: int) -> Seeds:
    """Independent seeds for the encoder noise of each batch.

    Spawn keys 1 and 2 of ``seed`` (key 0 drew the swing-up's plants before they were
    drawn by blocks; keeping the keys keeps every other stream as it was).
    """
    children = np.random.SeedSequence(seed).spawn(3)
    return Seeds(*(int(child.generate_state(1)[0]) for child in children[1:]))


def guard_memory(rig: Rig, duration: float, monte_carlo: int, n_x0: int, chunk_size: int) -> None:
    """Refuse a verification that cannot fit in memory before it starts (estimate: artefacts.py).

    The Monte Carlo plants run a chunk at a time, so only one chunk's runs are in memory
    at once: the nominal runs, a chunk and a region search's batch.
    """
    monte_carlo = options.MONTE_CARLO.check(monte_carlo)
    n = n_samples(duration, rig.require("sensors", "verify").sample_time)
    runs = (min(monte_carlo, chunk_size) + 1) * n_x0 + 64
    if monte_carlo == 0:
        # No plant is drawn: the initial states and the duration are what take the memory.
        what, advice = (f"{n_x0} initial states (--x0) of {n} samples each",
                        "give fewer --x0 states or a shorter --duration")
    else:
        what, advice = (f"--monte-carlo {monte_carlo} with {n_x0} initial states ({runs} runs of {n} samples)",
                        "give a smaller --chunk-size, or verify fewer plants per run")
    check_memory(runs * VERIFY_BYTES_PER_RUN + n * n_x0 * VERIFY_BYTES_PER_RECORDED_SAMPLE, what, advice)


# --------------------------------------------------------------------------------------
# The set-up every use starts from


@dataclass
class Setup:
    """The parts of a verification every use shares.

    Attributes
    ----------
    rig : Rig
    loop : the closed loop (the use's controller, built by :meth:`ClosedLoop.from_rig`).
    n : samples per run.
    plants : the nominal plant and the Monte Carlo draws (:class:`~rip_cli.verify.plants.Plants`).
    seed : the verification's seed; seeds : its streams.
    monte_carlo : plants drawn (checked).
    warnings : what the loop and the plants' set-up noticed (the result's ``warnings``).
    mismatches : the gains made for another loop than the rig's (also in ``warnings``).
    """

    rig: Rig
    loop: ClosedLoop
    n: int
    plants: Plants
    seed: int
    seeds: Seeds
    monte_carlo: int
    warnings: list[str]
    mismatches: list[str]

    @property
    def rho(self) -> np.ndarray:
        return self.plants.rho

    def loop_for(self, controller) -> ClosedLoop:
        """The same loop (sensors, actuator, delay, filter, the timing it was made for) with another
        controller (a sweep's design); gains ``K`` become ``u = -K x_hat`` as in :class:`ClosedLoop`."""
        return dataclasses.replace(self.loop, controller=controller)

    def settings(self, **extra) -> dict:
        """The JSON ``loop``: the loop's settings, the run's length and the seed."""
        dt = self.loop.dt
        rest = {key: value for key, value in self.loop.settings().items() if key != "sample_time"}
        return {"sample_time": dt, "duration": self.n * dt, "samples": self.n, **rest, **extra, "seed": self.seed}


def set_up(
    rig: Rig,
    model: IdentifiedModel | None,
    controller: Controller | np.ndarray,
    *,
    duration: float,
    monte_carlo: int,
    spread: float | None = None,
    seed: int = D.SEED,
    velocity_cutoff: float | None = None,
    gains_dt: float | None = None,
    gains_delay: int | float | None = None,
    substeps: int | None = None,
    quantized: bool = True,
    noise_std: float = D.NOISE_STD,
    input_delay: float | None = None,
    monte_carlo_option: Option = options.MONTE_CARLO,
    purpose: str = "verify",
) -> Setup:
    """The loop, the run length, the plants and the seeds of a verification; the options checked.

    Parameters
    ----------
    rig, model : the rig (sensors, actuator, plant) and an identified model to check against instead.
    controller : what the loop runs (:class:`~rip_cli.loop.controllers.Controller`, or gains ``K``).
    duration : s, of each run.
    monte_carlo : plants drawn around the nominal, checked by ``monte_carlo_option``
        (:data:`rip_cli.core.options.MONTE_CARLO`; a sweep needs one plant at least).
    spread, seed : as :func:`rip_cli.verify.plants.plants_for`; the seed's streams :func:`stream_seeds`.
    velocity_cutoff, gains_dt, gains_delay, substeps, quantized, noise_std
        As :meth:`ClosedLoop.from_rig <rip_cli.loop.closed_loop.ClosedLoop.from_rig>`.
    input_delay : samples, optional
        The loop's input delay; default ``model``'s identified delay when it has one
        (:func:`rip_cli.artefacts.rho.loop_input_delay`: every use runs the identified plant with
        it, and says so in ``warnings``), else the rig's ``actuator.delay``.
    purpose : named when the rig lacks a section.
    """
    monte_carlo = monte_carlo_option.check(monte_carlo)
    seed = options.SEED.check(seed)
    input_delay, delay_note = loop_input_delay(model, input_delay)
    loop = ClosedLoop.from_rig(rig, controller, gains_dt=gains_dt, gains_delay=gains_delay,
                               velocity_cutoff=VELOCITY_CUTOFF_HZ if velocity_cutoff is None else velocity_cutoff,
                               substeps=substeps, quantized=quantized, noise_std=noise_std, purpose=purpose,
                               input_delay=input_delay)
    n = n_samples(duration, loop.dt)
    plants = plants_for(rig, model, monte_carlo, spread)
    # Gains made for another loop than the rig's (ClosedLoop.from_rig found them): the report's "not verified".
    mismatches = list(loop.warnings)
    warnings = [*loop.warnings, *plants.warnings, *([delay_note] if delay_note else [])]
    return Setup(rig=rig, loop=loop, n=n, plants=plants, seed=seed, seeds=stream_seeds(seed),
                 monte_carlo=monte_carlo, warnings=warnings, mismatches=mismatches)


def success_check(rate: float, min_success: float, plants: int, label: str, what: str, **detail) -> Check:
    """The ``monte_carlo_success`` check: the share of ``plants`` (drawn as ``label``) that ``what``."""
    return make_check("monte_carlo_success", rate, min_success, ">=", "fraction",
                      f"share of {plants} plants ({label}) {what}", plants=plants, **detail)


# --------------------------------------------------------------------------------------
# Progress


class Progress:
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
        callback = self.callback
        if callback is None:
            return None
        start = self.start
        self.start += runs * self.n

        def update(done: int, total: int) -> None:
            callback(min(self.total - 1, start + runs * self.n * done // max(1, total)), self.total)

        return update

    def finish(self) -> None:
        if self.callback is not None:
            self.callback(self.total, self.total)

"""Monte Carlo verification in chunks: a small spec, a pure chunk function, an ordered reduction.

A Monte Carlo of ``N`` plants is cut into chunks of whole *blocks* of :data:`BLOCK`
plants. Block ``b`` draws its plants and its encoder noise from its own
``numpy.random.SeedSequence(seed, spawn_key=(MC_STREAM, b))``, so plant ``i``, its
initial states and its noise do not depend on how the plants are chunked, nor on where
or in what order the chunks run: in this process (:class:`InProcess`) or on a Dask
cluster (:mod:`rip_cli.verify.distributed`), any chunk size gives the same answer.

:func:`run_chunk` is pure: ``(spec, start, stop) -> ChunkSummary``. A summary holds
counts, per-check failure counts, maxima, histograms, per-block sums and the chunk's
worst plant, never per-plant arrays (unless :attr:`MonteCarloSpec.keep` asks for them),
so the client's memory does not grow with ``N``. :class:`Reduction` folds the
summaries in block order, whatever order they arrive in, so even floating-point sums
are the same for every chunking.

The core never prints; executors report progress by completed chunks.
"""

from __future__ import annotations

import bisect
import itertools
import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Sequence, cast

import numpy as np

from rip_cli.core import defaults as D
from rip_cli.core.errors import EstimationError, InputError, RipError
from rip_cli.core.inputs import env_limit
from rip_cli.core.validation import finite_or_none
from rip_cli.verify.batches import Batches, RunMetrics
from rip_cli.verify.plants import PlantDraws

#: Plants per seed block. Part of what a seed means: changing it changes every draw.
BLOCK = 250
#: Plants per chunk by default (a multiple of BLOCK): a few seconds to minutes of work
#: per task, and a few MB of state whatever the run length.
DEFAULT_CHUNK = D.CHUNK_PLANTS
#: Spawn key of the Monte Carlo blocks under the verification's seed (verify's own
#: nominal and region streams use keys 0, 1, 2).
MC_STREAM = 3
#: Confidence of the reported interval on the success rate (Clopper-Pearson, exact).
CONFIDENCE = 0.95
#: Plants kept as the worst cases of a Monte Carlo (each chunk keeps as many).
WORST_KEPT = 5
#: Value-over-limit a stress score counts at most (diverged runs are infinite).
STRESS_CAP = 10.0
#: Edges of the value-over-limit histograms: 0, log-spaced 1e-3 … 10, inf.
RATIO_EDGES = np.concatenate([[0.0], np.geomspace(1e-3, 10.0, 41), [np.inf]])
#: Bins of the settling-time histogram over ``[0, duration]``.
SETTLE_BINS = 50


# --------------------------------------------------------------------------------------
# The spec: everything a chunk needs, small and picklable


@dataclass(frozen=True)
class MonteCarloSpec:
    """One Monte Carlo: the loop, the initial states, the plants and the seed.

    Attributes
    ----------
    batches : the closed loop every plant runs in (:class:`~rip_cli.loop.closed_loop.ClosedLoop`),
        the run length and the limits.
    x0 : (n_x0, 4) initial states; every plant runs from each.
    draws : PlantDraws
    n_plants : int
    seed : int
    keep : bool
        Chunks also return their per-plant arrays (rho, parameters, metrics), for
        tests and small studies; memory then grows with ``n_plants``.
    """

    batches: Batches
    x0: np.ndarray
    draws: PlantDraws
    n_plants: int
    seed: int
    keep: bool = False

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[tuple[int, int]]:
        """``(start, stop)`` plant ranges of whole blocks, ``chunk_size`` plants or fewer, lazily.

        A generator: however large ``n_plants``, nothing is built here.
        """
        size = check_chunk_size(chunk_size)
        return ((start, min(start + size, self.n_plants)) for start in range(0, self.n_plants, size))

    def n_chunks(self, chunk_size: int = DEFAULT_CHUNK) -> int:
        """How many ranges :meth:`chunks` gives."""
        return -(-self.n_plants // check_chunk_size(chunk_size))

    def block_rngs(self, b: int) -> tuple[np.random.Generator, int]:
        """Block ``b``'s generator of plant draws and the seed of its encoder noise."""
        draws, noise = np.random.SeedSequence(self.seed, spawn_key=(MC_STREAM, b)).spawn(2)
        return np.random.default_rng(draws), int(noise.generate_state(1)[0])

    def check_draws(self) -> None:
        """Draw block 0 here, so a covariance too wide to sample fails before any work is sent."""
        rng, _ = self.block_rngs(0)
        self.draws.draw(min(BLOCK, self.n_plants), rng)


#: Most plants one run simulates by default (all its Monte Carlos together: a sweep's
#: designs times its plants); RIP_MAX_PLANTS raises it.
DEFAULT_MAX_PLANTS = 10_000_000
PLANTS_HINT = "raise the limit with RIP_MAX_PLANTS=N"


def max_plants() -> int:
    """The plant cap of this run: RIP_MAX_PLANTS, else :data:`DEFAULT_MAX_PLANTS`."""
    return int(min(env_limit("RIP_MAX_PLANTS", DEFAULT_MAX_PLANTS, "plants"), 2**62))


def check_plants(plants: int, what: str) -> int:
    """Refuse a run of more than :func:`max_plants` plants, before anything is allocated.

    ``what`` names the options the figure comes from (``--monte-carlo 100000 × 20 designs``).
    """
    cap = max_plants()
    if plants > cap:
        raise InputError(f"{what} is {plants} plants to simulate; a run simulates at most {cap}; {PLANTS_HINT}")
    return plants


def check_chunk_size(chunk_size) -> int:
    """``chunk_size`` as a positive multiple of :data:`BLOCK`, or an InputError."""
    if isinstance(chunk_size, bool) or int(chunk_size) != chunk_size or chunk_size < BLOCK or chunk_size % BLOCK:
        raise InputError(f"--chunk-size must be a multiple of {BLOCK} plants, got {chunk_size!r}")
    return int(chunk_size)


# --------------------------------------------------------------------------------------
# One chunk


@dataclass
class WorstPlant:
    """The plant closest to failing (or failing worst) among those summarised.

    ``key`` orders plants: its value-over-limit ratios sorted in descending order (NaN
    counted as infinite), compared lexicographically, then the plant index.
    """

    index: int
    key: tuple
    ratios: np.ndarray  # (n_x0, 4)
    values: np.ndarray  # (n_x0, 4) the checks' values
    parameters: np.ndarray
    deviations: np.ndarray

    def order(self) -> tuple:
        return self.key + (self.index,)


@dataclass
class ChunkSummary:
    """What one chunk of plants sends back: counts, maxima, histograms, sums, its worst plant.

    ``block_sums`` has one row per block: ``[n, S, S2, X (p), X2 (p), XS (p), T]``
    with ``S`` the plant stress score (mean of value-over-limit capped at
    :data:`STRESS_CAP`), ``X`` the parameter deviations and ``T`` the summed settling
    time of the runs. Rows are folded in block order so sums do not depend on chunking.
    """

    start: int
    stop: int
    runs: int
    passed: int
    rejected: int
    failures: np.ndarray  # (4,) plants failing each trajectory check
    diverged: int
    caught: int
    worst_values: np.ndarray  # (4,) run maxima of the checks' values
    ratio_counts: np.ndarray  # (4, len(RATIO_EDGES) - 1) runs per value-over-limit bin
    settle_counts: np.ndarray  # (SETTLE_BINS,) runs per settling-time bin
    settle_max: float
    block_sums: np.ndarray
    worst_cases: list  # of WorstPlant, worst first, at most WORST_KEPT
    kept: dict | None = None

    @property
    def worst(self) -> WorstPlant:
        return self.worst_cases[0]

    @property
    def plants(self) -> int:
        return self.stop - self.start


def run_chunk(spec: MonteCarloSpec, start: int, stop: int, progress=None) -> ChunkSummary:
    """Run plants ``start … stop - 1`` of the Monte Carlo, each from every initial state.

    ``start`` is a multiple of :data:`BLOCK`, ``stop`` too unless it is ``n_plants``.
    Without encoder noise the chunk is one vectorised batch; with noise each block is
    a batch of its own, so each block's noise comes from its own stream. ``progress(done,
    total)``, optional, follows the chunk's samples.
    """
    if start % BLOCK or not (start < stop <= spec.n_plants) or (stop % BLOCK and stop != spec.n_plants):
        raise InputError(f"Monte Carlo chunk {start}:{stop} is not made of whole blocks of {BLOCK} plants")
    batches, x0 = spec.batches, spec.x0
    n_x0 = x0.shape[0]
    blocks = range(start // BLOCK, -(-stop // BLOCK))
    rho, parameters, deviations, noise_seeds, sizes = [], [], [], [], []
    rejected = 0
    for b in blocks:
        size = min(BLOCK, spec.n_plants - b * BLOCK)
        rng, noise_seed = spec.block_rngs(b)
        r, p, d, rej = spec.draws.draw(size, rng)
        rho.append(r)
        parameters.append(p)
        deviations.append(d)
        noise_seeds.append(noise_seed)
        sizes.append(size)
        rejected += rej
    if batches.loop.noise_std > 0:
        parts = [
            batches.run(np.repeat(r, n_x0, axis=0), np.tile(x0, (r.shape[0], 1)), seed,
                        progress=_share(progress, j, len(rho)))[0]
            for j, (r, seed) in enumerate(zip(rho, noise_seeds))
        ]
        metrics = parts[0].concat(parts)
    else:
        everything = np.concatenate(rho)
        metrics, _ = batches.run(np.repeat(everything, n_x0, axis=0), np.tile(x0, (everything.shape[0], 1)), 0,
                                 progress=progress)
    return summarise(spec, start, stop, metrics, np.concatenate(parameters), np.concatenate(deviations), sizes, rejected,
                     np.concatenate(rho))


def _share(progress, part: int, parts: int):
    """``progress`` for batch ``part`` of ``parts`` equal batches (``None`` stays ``None``)."""
    if progress is None:
        return None
    return lambda done, total: progress(part * total + done, parts * total)


def summarise(spec: MonteCarloSpec, start: int, stop: int, metrics: RunMetrics, parameters: np.ndarray,
              deviations: np.ndarray, sizes: Sequence[int], rejected: int, rho: np.ndarray) -> ChunkSummary:
    """Reduce a chunk's per-run metrics to a :class:`ChunkSummary`."""
    limits = spec.batches.limits
    n_plants, n_x0 = stop - start, spec.x0.shape[0]
    ratios = metrics.ratios(limits).reshape(n_plants, n_x0, -1)
    values = metrics.values()
    passed = np.all(ratios <= 1.0, axis=(1, 2))
    failures = np.any(ratios > 1.0, axis=1).sum(axis=0)

    # The worst plants: the largest descending-sorted ratios, ties to the highest index.
    flat = ratios.reshape(n_plants, -1)
    keys = -np.sort(-np.where(np.isnan(flat), np.inf, flat), axis=1)
    order = np.lexsort(keys.T[::-1])
    worst_cases = [
        WorstPlant(index=start + int(w), key=tuple(float(v) for v in keys[w]), ratios=ratios[w].copy(),
                   values=values.reshape(n_plants, n_x0, -1)[w].copy(), parameters=parameters[w].copy(),
                   deviations=deviations[w].copy())
        for w in order[::-1][:WORST_KEPT]
    ]

    stress = np.minimum(np.where(np.isnan(flat), np.inf, flat), STRESS_CAP).mean(axis=1)
    settling = metrics.settling_time.reshape(n_plants, n_x0)
    rows, offset = [], 0
    for size in sizes:
        s, x = stress[offset:offset + size], deviations[offset:offset + size]
        rows.append(np.concatenate([
            [size, s.sum(), (s * s).sum()], x.sum(axis=0), (x * x).sum(axis=0), (x * s[:, None]).sum(axis=0),
            [settling[offset:offset + size].sum()],
        ]))
        offset += size

    duration = spec.batches.n * spec.batches.loop.dt
    run_ratios = np.where(np.isnan(values), np.inf, values) / _bounds(limits, spec.batches.checks)
    kept = None
    if spec.keep:
        kept = {"rho": rho, "parameters": parameters, "deviations": deviations, "metrics": metrics}
    return ChunkSummary(
        start=start, stop=stop, runs=int(values.shape[0]), passed=int(passed.sum()), rejected=int(rejected),
        failures=failures.astype(np.int64), diverged=int(metrics.diverged.sum()),
        caught=int(metrics.caught(limits).sum()), worst_values=values.max(axis=0),
        ratio_counts=np.stack([np.histogram(run_ratios[:, c], RATIO_EDGES)[0] for c in range(run_ratios.shape[1])]),
        settle_counts=np.histogram(np.clip(metrics.settling_time, 0, duration), SETTLE_BINS, (0.0, duration))[0],
        settle_max=float(metrics.settling_time.max()), block_sums=np.stack(rows), worst_cases=worst_cases, kept=kept,
    )


def _bounds(limits, checks) -> np.ndarray:
    return np.array([getattr(limits, bound) for _, _, bound, *_ in checks])


# --------------------------------------------------------------------------------------
# The reduction


class Reduction:
    """Folds :class:`ChunkSummary` objects into a :class:`MonteCarlo`, in block order.

    Summaries may arrive in any order; one that is ahead of the next expected start
    waits, so memory holds only the chunks that arrived early.
    """

    def __init__(self, spec: MonteCarloSpec, chunk_size: int):
        self.spec = spec
        self.chunk_size = chunk_size
        self.next = 0
        self.pending: dict[int, ChunkSummary] = {}
        self.received = 0
        self.chunks = 0
        self.total: ChunkSummary | None = None
        self.sums: np.ndarray | None = None
        self.kept: list[dict] = []

    @property
    def plants_run(self) -> int:
        """Plants whose chunk has come back, folded or waiting."""
        return self.received

    def add(self, summary: ChunkSummary) -> None:
        self.pending[summary.start] = summary
        self.received += summary.plants
        self.chunks += 1
        while self.next in self.pending:
            self._fold(self.pending.pop(self.next))

    def _fold(self, s: ChunkSummary) -> None:
        self.next = s.stop
        if s.kept is not None:
            self.kept.append(s.kept)
        sums = s.block_sums
        for row in sums:  # block order: the same additions for every chunking
            self.sums = row.copy() if self.sums is None else self.sums + row
        t = self.total
        if t is None:
            self.total = ChunkSummary(**cast(dict, {**s.__dict__, "kept": None, "block_sums": np.zeros(0)}))
            return
        t.stop, t.runs, t.passed, t.rejected = s.stop, t.runs + s.runs, t.passed + s.passed, t.rejected + s.rejected
        t.failures = t.failures + s.failures
        t.diverged += s.diverged
        t.caught += s.caught
        t.worst_values = np.max(np.stack([t.worst_values, s.worst_values]), axis=0)
        t.ratio_counts = t.ratio_counts + s.ratio_counts
        t.settle_counts = t.settle_counts + s.settle_counts
        t.settle_max = max(t.settle_max, s.settle_max)
        t.worst_cases = sorted(t.worst_cases + s.worst_cases, key=WorstPlant.order, reverse=True)[:WORST_KEPT]

    def result(self) -> "MonteCarlo":
        """The Monte Carlo over every plant; an :class:`IncompleteMonteCarlo` if any is missing."""
        if self.next != self.spec.n_plants:
            raise IncompleteMonteCarlo(self.spec.n_plants, self.plants_run, "not every chunk came back")
        return MonteCarlo.from_reduction(self)


class IncompleteMonteCarlo(EstimationError):
    """Some chunks never came back: no success rate over a silently smaller sample."""

    def __init__(self, wanted: int, ran: int, why: str):
        super().__init__(
            f"Monte Carlo incomplete: {ran} of {wanted} plants ran ({why}); no success rate is reported "
            f"over a smaller sample"
        )
        self.wanted = wanted
        self.ran = ran


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided interval on a success probability from ``k`` successes in ``n`` trials."""
    # The beta quantiles as the inverse regularised incomplete beta function: the same
    # boost routine scipy.stats.beta.ppf calls, without importing scipy.stats (0.8 s
    # of every verify's start-up; README, "Import policy").
    from scipy.special import betaincinv

    if n == 0:
        return 0.0, 1.0
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    return lo, hi


# --------------------------------------------------------------------------------------
# The result


@dataclass
class MonteCarlo:
    """Plants drawn around the nominal, each run from every initial state: the summary.

    Attributes
    ----------
    source : "physical" or "rho_cov"
    spread : fraction or None
    seed : int
    n_plants : int
    parameter_names : names of the drawn parameters
    x0 : (n_x0, 4)
    limits : Limits
    passed_plants, runs, rejected, diverged_runs, caught_runs : counts
    failures : plants failing each trajectory check from at least one initial state
    worst_values : (4,) largest value of each check over every run
    worst_cases : list of WorstPlant, worst first (at most :data:`WORST_KEPT`).
    sensitivity : dict
        Correlation of each parameter's deviation with the plant's stress score (mean
        value-over-limit, capped), strongest first.
    settle_counts, ratio_counts : histograms (see :class:`ChunkSummary`)
    chunks, chunk_size : how the work was cut (does not change the answer)
    rho, parameters, deviations, metrics : per-plant arrays, only when kept
        (``keep_plants``); ``None`` otherwise.
    """

    source: str
    spread: float | None
    seed: int
    n_plants: int
    parameter_names: tuple[str, ...]
    x0: np.ndarray
    limits: object
    duration: float
    passed_plants: int
    runs: int
    rejected: int
    diverged_runs: int
    caught_runs: int
    failure_counts: np.ndarray
    worst_values: np.ndarray
    worst_cases: list
    sensitivity: dict
    settle_counts: np.ndarray
    settle_mean: float
    settle_max: float
    ratio_counts: np.ndarray
    chunks: int
    chunk_size: int
    rho: np.ndarray | None = None
    parameters: np.ndarray | None = None
    deviations: np.ndarray | None = None
    metrics: RunMetrics | None = None
    checks: tuple = ()  # the trajectory checks (name, metric, limit field, unit, meaning), as the runs'

    @classmethod
    def from_reduction(cls, red: Reduction) -> "MonteCarlo":
        spec, t, sums = red.spec, red.total, red.sums
        assert t is not None and sums is not None  # a reduction folds one chunk at least
        p = len(spec.draws.parameter_names)
        n, S, S2 = sums[0], sums[1], sums[2]
        X, X2, XS, T = sums[3:3 + p], sums[3 + p:3 + 2 * p], sums[3 + 2 * p:3 + 3 * p], sums[-1]
        sensitivity = {}
        var_s = n * S2 - S * S
        if n >= 3 and var_s > 1e-12 * max(1.0, n * S2):
            for name, x, x2, xs in zip(spec.draws.parameter_names, X, X2, XS):
                var_x = n * x2 - x * x
                if var_x > 1e-12 * max(1.0, n * x2):
                    sensitivity[name] = float((n * xs - x * S) / math.sqrt(var_x * var_s))
        sensitivity = dict(sorted(sensitivity.items(), key=lambda item: -abs(item[1])))
        kept: dict[str, Any] = {}
        if red.kept:
            kept = {key: np.concatenate([k[key] for k in red.kept]) for key in ("rho", "parameters", "deviations")}
            parts = [k["metrics"] for k in red.kept]
            kept["metrics"] = parts[0].concat(parts)
        return cls(
            source=spec.draws.source, spread=spec.draws.spread, seed=spec.seed, n_plants=spec.n_plants,
            parameter_names=spec.draws.parameter_names, x0=spec.x0, limits=spec.batches.limits,
            duration=spec.batches.n * spec.batches.loop.dt, passed_plants=t.passed, runs=t.runs,
            rejected=t.rejected, diverged_runs=t.diverged, caught_runs=t.caught, failure_counts=t.failures,
            worst_values=t.worst_values, worst_cases=list(t.worst_cases), sensitivity=sensitivity,
            settle_counts=t.settle_counts, settle_mean=float(T / t.runs), settle_max=t.settle_max,
            ratio_counts=t.ratio_counts, chunks=red.chunks, chunk_size=red.chunk_size, checks=spec.batches.checks,
            **kept,
        )

    @property
    def success_rate(self) -> float:
        return self.passed_plants / self.n_plants

    @property
    def interval(self) -> tuple[float, float]:
        """Clopper-Pearson :data:`CONFIDENCE` interval on the success rate."""
        return clopper_pearson(self.passed_plants, self.n_plants)

    def ratios(self) -> np.ndarray:
        """``(n_plants, n_x0, 4)`` value over limit (kept plants only)."""
        if self.metrics is None:
            raise ValueError("per-plant results were not kept (verify(..., keep_plants=True))")
        return self.metrics.ratios(self.limits).reshape(self.n_plants, self.x0.shape[0], -1)

    def failures(self) -> dict[str, int]:
        return {name: int(self.failure_counts[c]) for c, (name, *_) in enumerate(self.checks)}

    def settling_quantile(self, q: float) -> float:
        """Settling time below which a share ``q`` of the runs settled (to one bin, upper edge)."""
        counts = np.cumsum(self.settle_counts)
        i = int(np.searchsorted(counts, q * counts[-1] - 1e-9))
        return min(self.settle_max, (i + 1) * self.duration / SETTLE_BINS)

    def worst(self, rank: int = 0) -> dict:
        """The plant closest to failing (or failing worst), its check, state and parameters;
        ``rank`` 1, 2, … the next ones (of :attr:`worst_cases`)."""
        w = self.worst_cases[rank]
        j, c = np.unravel_index(int(np.argmax(np.where(np.isnan(w.ratios), np.inf, w.ratios))), w.ratios.shape)
        name, bound, unit = self.checks[c].name, self.checks[c].bound, self.checks[c].unit
        order = np.argsort(-np.abs(w.deviations), kind="stable")
        names = self.parameter_names
        if self.source == "physical":
            parameters = {key: {"factor": float(f)} for key, f in zip(names, w.parameters)}
            largest = [{"name": names[i], "factor": float(w.parameters[i])} for i in order[:3]]
        else:
            parameters = {key: {"value": float(v), "z": float(z)} for key, v, z in zip(names, w.parameters, w.deviations)}
            largest = [{"name": names[i], "z": float(w.deviations[i])} for i in order[:3]]
        return {
            "plant": w.index,
            "passed": bool(np.all(w.ratios <= 1.0)),
            "check": name,
            "value": finite_or_none(w.values[j, c]),
            "limit": float(getattr(self.limits, bound)),
            "unit": unit,
            "x0": self.x0[j].tolist(),
            "values": {check: finite_or_none(w.values[:, k].max()) for k, (check, *_) in enumerate(self.checks)},
            "parameters": parameters,
            "largest_deviations": largest,
        }

    def to_dict(self) -> dict:
        lo, hi = self.interval
        return {
            "plants": self.n_plants,
            "plants_run": self.n_plants,
            "runs": self.runs,
            "source": self.source,
            "spread": self.spread,
            "seed": self.seed,
            "rejected_draws": int(self.rejected),
            "success_rate": self.success_rate,
            "success_interval": [lo, hi],
            "confidence": CONFIDENCE,
            "passed_plants": int(self.passed_plants),
            "failures": self.failures(),
            "diverged_runs": int(self.diverged_runs),
            "caught_runs": int(self.caught_runs),
            "worst_values": {name: finite_or_none(self.worst_values[c]) for c, (name, *_) in enumerate(self.checks)},
            "worst": self.worst(),
            "worst_cases": [self.worst(rank) for rank in range(len(self.worst_cases))],
            "sensitivity": self.sensitivity,
            "settling_time": {
                "mean": finite_or_none(self.settle_mean), "p50": finite_or_none(self.settling_quantile(0.5)),
                "p95": finite_or_none(self.settling_quantile(0.95)), "max": finite_or_none(self.settle_max),
            },
            "histograms": {
                "ratio_edges": [finite_or_none(e) for e in RATIO_EDGES],
                **{name: self.ratio_counts[c].tolist() for c, (name, *_) in enumerate(self.checks)},
            },
            "chunks": self.chunks,
            "chunk_size": self.chunk_size,
            "block": BLOCK,
        }


# --------------------------------------------------------------------------------------
# Running the chunks


class ChunkFailed(RipError):
    """A chunk could not be computed (its worker died too often, or it raised)."""

    def __init__(self, task: int, cause: BaseException):
        super().__init__(f"{type(cause).__name__}: {cause}")
        self.task = task
        self.cause = cause


class InProcess:
    """Runs the chunks one after another in this process."""

    description = "in-process"

    def imap(self, fn: Callable, tasks: Iterable[tuple]) -> Iterator[tuple[int, object]]:
        for i, args in enumerate(tasks):
            yield i, fn(*args)


def run(specs: Sequence[MonteCarloSpec], chunk_size: int = DEFAULT_CHUNK, executor=None,
        progress: Callable[[int, int], None] | None = None) -> list[MonteCarlo]:
    """Run every spec's chunks on ``executor`` (default :class:`InProcess`) and reduce them.

    Parameters
    ----------
    specs : the Monte Carlos (several for a sweep; their chunks share the executor).
    chunk_size : plants per chunk, a multiple of :data:`BLOCK`.
    executor : object with ``imap(fn, tasks) -> iterator of (task index, result)``
        in completion order (:class:`InProcess`, :class:`rip_cli.verify.distributed.DaskExecutor`).
    progress : ``progress(done_plants, total_plants)`` after each chunk; in this process
        (:class:`InProcess`) also while a chunk runs.

    Raises
    ------
    IncompleteMonteCarlo
        A chunk failed for good: the message says how many plants ran.
    """
    chunk_size = check_chunk_size(chunk_size)
    check_plants(sum(spec.n_plants for spec in specs), "the Monte Carlo")
    reductions = [Reduction(spec, chunk_size) for spec in specs]
    # Tasks are made as the executor takes them; task i belongs to the spec whose chunks
    # (counted cumulatively in ``firsts``) contain it.
    tasks = ((spec, start, stop) for spec in specs for start, stop in spec.chunks(chunk_size))
    firsts = list(itertools.accumulate((spec.n_chunks(chunk_size) for spec in specs), initial=0))
    total = sum(spec.n_plants for spec in specs)

    def owner(i: int) -> int:
        return bisect.bisect_right(firsts, i) - 1

    def plants_of(i: int) -> tuple[int, int]:
        """The plants ``start, stop`` of task ``i`` in its spec."""
        start = (i - firsts[owner(i)]) * chunk_size
        return start, min(start + chunk_size, specs[owner(i)].n_plants)

    def failed(task: int, exc: ChunkFailed) -> IncompleteMonteCarlo:
        start, stop = plants_of(task)
        ran = sum(r.plants_run for r in reductions)
        return IncompleteMonteCarlo(total, ran, f"plants {start}…{stop - 1} of a {specs[owner(task)].n_plants}-plant "
                                    f"run failed: {exc}")

    def work(task: int) -> int:
        start, stop = plants_of(task)
        return stop - start

    for i, summary in run_tasks(run_chunk, tasks, work, total, executor, progress, failed):
        reductions[owner(i)].add(summary)
    return [r.result() for r in reductions]


def run_tasks(fn: Callable, tasks: Iterable[tuple], work: Callable[[int], int], total: int, executor=None,
              progress: Callable[[int, int], None] | None = None,
              failed: Callable[[int, "ChunkFailed"], Exception] | None = None) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*task)`` for every task on ``executor`` (default :class:`InProcess`); yield ``(i, result)``
    as they complete: the one driver of every Monte Carlo's chunks, here or on Dask.

    Parameters
    ----------
    fn : a pure function of a task (picklable, for Dask), taking ``progress=`` too in this process.
    tasks : argument tuples, made as the executor takes them.
    work : ``work(i)``, the size of task ``i`` (plants, or runs) for the progress.
    total : the work of every task.
    progress : ``progress(done, total)`` after each task; in this process also while a task runs.
    failed : ``failed(i, ChunkFailed) -> exception`` to raise when task ``i`` failed for good
        with anything but a :class:`~rip_cli.core.errors.RipError` (which is raised as it is).
    """
    executor = executor or InProcess()
    done = 0
    count = itertools.count()

    def reporting(*args):
        # A Monte Carlo of one chunk (fewer plants than --chunk-size) would say nothing
        # until it ends: in this process each chunk reports its samples as it runs.
        size = work(next(count))
        assert progress is not None  # reporting runs only with a progress
        return fn(*args, progress=lambda d, t: progress(done + min(size - 1, size * d // max(1, t)), total))

    call = reporting if progress is not None and isinstance(executor, InProcess) else fn
    try:
        for i, result in executor.imap(call, tasks):
            done += work(i)
            if progress is not None:
                progress(done, total)
            yield i, result
    except ChunkFailed as exc:
        if isinstance(exc.cause, RipError) or failed is None:
            raise exc.cause from None
        raise failed(exc.task, exc) from None

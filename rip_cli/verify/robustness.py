"""The balance checks' use of the Monte Carlo: plants run from verify's states, reduced to counts.

:class:`BalanceRuns` is the :class:`~rip_cli.verify.montecarlo.MonteCarloUse` of ``rip verify``
and ``rip sweep`` (docs/contract.md, rip verify): every plant runs the balance loop
(:class:`~rip_cli.verify.batches.Batches`) from each of the same initial states, and a chunk is
reduced to a :class:`ChunkSummary`: counts, per-check failure counts, maxima,
value-over-limit and settling-time histograms, per-block sums and the chunk's worst
plants, never per-plant arrays (unless the spec keeps them), so the client's memory does
not grow with ``N``. The folded summaries are a :class:`MonteCarlo`, the JSON's
``monte_carlo``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.verify.batches import Batches, Limits, RunMetrics
from rip_cli.verify.montecarlo import BLOCK, CONFIDENCE, Drawn, MonteCarloSpec, Summary, clopper_pearson

#: Plants kept as the worst cases of a Monte Carlo (each chunk keeps as many).
WORST_KEPT = 5
#: Value-over-limit a stress score counts at most (diverged runs are infinite).
STRESS_CAP = 10.0
#: Edges of the value-over-limit histograms: 0, log-spaced 1e-3 … 10, inf.
RATIO_EDGES = np.concatenate([[0.0], np.geomspace(1e-3, 10.0, 41), [np.inf]])
#: Bins of the settling-time histogram over ``[0, duration]``.
SETTLE_BINS = 50


@dataclass(frozen=True)
class BalanceRuns:
    """The balance loop's runs: every plant from each of ``x0``.

    Attributes
    ----------
    batches : the closed loop every plant runs in, the run length and the limits.
    x0 : (n_x0, 4) initial states; every plant runs from each.
    """

    batches: Batches
    x0: np.ndarray

    @property
    def noisy(self) -> bool:
        return self.batches.loop.noise_std > 0

    def states(self, n: int, rng: np.random.Generator) -> None:
        """Every plant runs from the same states: nothing is drawn for them."""
        return None

    def run(self, drawn: Drawn, seed: int, progress=None) -> RunMetrics:
        n_x0 = self.x0.shape[0]
        return self.batches.run(np.repeat(drawn.rho, n_x0, axis=0), np.tile(self.x0, (drawn.plants, 1)), seed,
                                progress=progress)[0]

    def summarise(self, spec: MonteCarloSpec, drawn: Drawn, metrics: RunMetrics) -> "ChunkSummary":
        return summarise(self, drawn, metrics, spec.keep)

    def fold(self, total: "BalanceTotal | None", summary: "ChunkSummary") -> "BalanceTotal":
        return BalanceTotal.first(summary) if total is None else total.add(summary)

    def result(self, spec: MonteCarloSpec, total: "BalanceTotal", chunks: int, chunk_size: int) -> "MonteCarlo":
        return MonteCarlo.from_total(spec, total, chunks, chunk_size)


def balance_spec(batches: Batches, x0: np.ndarray, draws, n_plants: int, seed: int,
                 keep: bool = False) -> MonteCarloSpec:
    """The Monte Carlo of ``n_plants`` plants drawn by ``draws``, each run by ``batches`` from every ``x0``."""
    return MonteCarloSpec(use=BalanceRuns(batches, x0), draws=draws, n_plants=n_plants, seed=seed, keep=keep)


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
class ChunkSummary(Summary):
    """What one chunk of plants sends back: counts, maxima, histograms, sums, its worst plant.

    ``block_sums`` has one row per block: ``[n, S, S2, X (p), X2 (p), XS (p), T]``
    with ``S`` the plant stress score (mean of value-over-limit capped at
    :data:`STRESS_CAP`), ``X`` the parameter deviations and ``T`` the summed settling
    time of the runs. Rows are folded in block order so sums do not depend on chunking.
    """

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


def summarise(use: BalanceRuns, drawn: Drawn, metrics: RunMetrics, keep: bool = False) -> ChunkSummary:
    """Reduce a chunk's per-run metrics to a :class:`ChunkSummary`."""
    limits, parameters, deviations = use.batches.limits, drawn.parameters, drawn.deviations
    start, n_plants, n_x0 = drawn.start, drawn.plants, use.x0.shape[0]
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
    for size in drawn.sizes:
        s, x = stress[offset:offset + size], deviations[offset:offset + size]
        rows.append(np.concatenate([
            [size, s.sum(), (s * s).sum()], x.sum(axis=0), (x * x).sum(axis=0), (x * s[:, None]).sum(axis=0),
            [settling[offset:offset + size].sum()],
        ]))
        offset += size

    duration = use.batches.n * use.batches.loop.dt
    run_ratios = np.where(np.isnan(values), np.inf, values) / metrics.bounds(limits)
    kept = None
    if keep:
        kept = {"rho": drawn.rho, "parameters": parameters, "deviations": deviations, "metrics": metrics}
    return ChunkSummary(
        start=start, stop=start + n_plants, runs=int(values.shape[0]), passed=int(passed.sum()),
        rejected=int(drawn.rejected), failures=failures.astype(np.int64), diverged=int(metrics.diverged.sum()),
        caught=int(metrics.caught(limits).sum()), worst_values=values.max(axis=0),
        ratio_counts=np.stack([np.histogram(run_ratios[:, c], RATIO_EDGES)[0] for c in range(run_ratios.shape[1])]),
        settle_counts=np.histogram(np.clip(metrics.settling_time, 0, duration), SETTLE_BINS, (0.0, duration))[0],
        settle_max=float(metrics.settling_time.max()), block_sums=np.stack(rows), worst_cases=worst_cases, kept=kept,
    )


@dataclass
class BalanceTotal:
    """The fold of the chunks so far: their summary added up, the block sums, the kept arrays."""

    summary: ChunkSummary
    sums: np.ndarray
    kept: list[dict]

    @classmethod
    def first(cls, s: ChunkSummary) -> "BalanceTotal":
        total = ChunkSummary(**cast(dict, {**s.__dict__, "kept": None, "block_sums": np.zeros(0)}))
        out = cls(summary=total, sums=s.block_sums[0].copy(), kept=[])
        for row in s.block_sums[1:]:
            out.sums = out.sums + row
        if s.kept is not None:
            out.kept.append(s.kept)
        return out

    def add(self, s: ChunkSummary) -> "BalanceTotal":
        """``s`` folded in (the next chunk in block order): the same additions for every chunking."""
        if s.kept is not None:
            self.kept.append(s.kept)
        for row in s.block_sums:
            self.sums = self.sums + row
        t = self.summary
        t.stop, t.runs, t.passed, t.rejected = s.stop, t.runs + s.runs, t.passed + s.passed, t.rejected + s.rejected
        t.failures = t.failures + s.failures
        t.diverged += s.diverged
        t.caught += s.caught
        t.worst_values = np.max(np.stack([t.worst_values, s.worst_values]), axis=0)
        t.ratio_counts = t.ratio_counts + s.ratio_counts
        t.settle_counts = t.settle_counts + s.settle_counts
        t.settle_max = max(t.settle_max, s.settle_max)
        t.worst_cases = sorted(t.worst_cases + s.worst_cases, key=WorstPlant.order, reverse=True)[:WORST_KEPT]
        return self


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
    limits: Limits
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
    def from_total(cls, spec: MonteCarloSpec, total: BalanceTotal, chunks: int, chunk_size: int) -> "MonteCarlo":
        use = cast(BalanceRuns, spec.use)
        t, sums = total.summary, total.sums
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
        if total.kept:
            kept = {key: np.concatenate([k[key] for k in total.kept]) for key in ("rho", "parameters", "deviations")}
            parts = [k["metrics"] for k in total.kept]
            kept["metrics"] = parts[0].concat(parts)
        batches = use.batches
        return cls(
            source=spec.draws.source, spread=spec.draws.spread, seed=spec.seed, n_plants=spec.n_plants,
            parameter_names=spec.draws.parameter_names, x0=use.x0, limits=batches.limits,
            duration=batches.n * batches.loop.dt, passed_plants=t.passed, runs=t.runs,
            rejected=t.rejected, diverged_runs=t.diverged, caught_runs=t.caught, failure_counts=t.failures,
            worst_values=t.worst_values, worst_cases=list(t.worst_cases), sensitivity=sensitivity,
            settle_counts=t.settle_counts, settle_mean=float(T / t.runs), settle_max=t.settle_max,
            ratio_counts=t.ratio_counts, chunks=chunks, chunk_size=chunk_size, checks=batches.checks,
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



"""The swing-up's use of the Monte Carlo: plants swung up from their own states near hanging.

:class:`SwingUpRuns` is the :class:`~rip_cli.verify.montecarlo.MonteCarloUse` of ``rip verify
--x0 hanging`` (docs/contract.md, rip verify): block ``b`` draws its plants and then each
plant's initial state near the hanging rest (:func:`~rip_cli.swingup.checks.hanging_states`)
from its own generator, and its encoder noise from its own seed, so the answer does not
depend on the chunk size nor on where the chunks run (here or on Dask). A chunk sends back
its runs' :class:`~rip_cli.swingup.checks.SwingUpMetrics` (the swing-up's result reports
percentiles and its worst plants over every run: its memory grows with the plants, a few
hundred bytes each), and the chunk holding block 0 the plot's envelope over block 0's plants.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, cast

import numpy as np

from rip_cli.core.frame import wrap
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.swingup_law import BALANCE
from rip_cli.swingup.checks import (
    HANGING,
    HANGING_SPREAD,
    SWINGUP_CHECKS,
    SwingPeaks,
    SwingUpLimits,
    SwingUpMetrics,
    hanging_states,
)
from rip_cli.verify.montecarlo import BLOCK, Drawn, MonteCarloSpec, Summary, clopper_pearson


@dataclass
class SwingUpBatch:
    """A batch's per-run metrics and, for the batch holding plant 0, the envelope of block 0."""

    metrics: SwingUpMetrics
    envelope: dict | None

    @classmethod
    def concat(cls, parts: Sequence["SwingUpBatch"]) -> "SwingUpBatch":
        envelope = next((p.envelope for p in parts if p.envelope is not None), None)
        return cls(SwingUpMetrics.concat([p.metrics for p in parts]), envelope)


@dataclass
class SwingUpSummary(Summary):
    """A chunk of the swing-up's Monte Carlo: its plants, their states and their runs' metrics."""

    rho: np.ndarray
    x0: np.ndarray
    parameters: np.ndarray
    metrics: SwingUpMetrics
    rejected: int
    envelope: dict | None


@dataclass(frozen=True)
class SwingUpRuns:
    """The swing-up controller's runs, each plant from its own state near the hanging rest.

    Attributes
    ----------
    loop : the closed loop (the swing-up controller on the rig's sensors and actuator).
    n : samples per run; settle : samples from a catch to the settle band.
    design_rho : (7,) the model the envelope's energy is measured in.
    limits : the checks' limits (the result's success).
    envelope : whether block 0's runs are reduced to quantiles at every sample, for the plot.
    """

    loop: ClosedLoop
    n: int
    settle: int
    design_rho: np.ndarray
    limits: SwingUpLimits
    envelope: bool = True

    @property
    def noisy(self) -> bool:
        return self.loop.noise_std > 0

    def states(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return hanging_states(n, rng)

    def run(self, drawn: Drawn, seed: int, progress=None) -> SwingUpBatch:
        runs = drawn.plants
        peaks = SwingPeaks(drawn.rho, runs, self.n, self.settle)
        # Block 0's runs (the first of the batch holding plant 0) reduced to quantiles over
        # plants at every sample, on the fly: the same plants whatever the chunking.
        envelope = None
        if self.envelope and drawn.start == 0:
            envelope = Envelope(self.n, slice(0, min(BLOCK, runs)), self.design_rho)

        def monitor(k, x, v, saturated, mode):
            peaks(k, x, v, saturated, mode)
            if envelope is not None:
                envelope(k, x, v, mode)

        assert drawn.states is not None  # states() draws them
        result = self.loop.run(drawn.rho, drawn.states, self.n, seed=seed, record=False, monitor=monitor,
                               progress=progress)
        return SwingUpBatch(peaks.metrics(self.n, self.loop.dt, result.diverged),
                            None if envelope is None else {**envelope.result(), "plants": min(BLOCK, runs)})

    def summarise(self, spec: MonteCarloSpec, drawn: Drawn, metrics: SwingUpBatch) -> SwingUpSummary:
        assert drawn.states is not None
        return SwingUpSummary(start=drawn.start, stop=drawn.start + drawn.plants, rho=drawn.rho, x0=drawn.states,
                              parameters=drawn.parameters, metrics=metrics.metrics, rejected=drawn.rejected,
                              envelope=metrics.envelope)

    def fold(self, total: list | None, summary: SwingUpSummary) -> list:
        parts = [] if total is None else total
        parts.append(summary)
        return parts

    def result(self, spec: MonteCarloSpec, total: list, chunks: int, chunk_size: int) -> "SwingUpMonteCarlo":
        parts = cast(list[SwingUpSummary], total)
        return SwingUpMonteCarlo(
            source=spec.draws.source, spread=spec.draws.spread, seed=spec.seed,
            rho=np.concatenate([p.rho for p in parts]), x0=np.concatenate([p.x0 for p in parts]),
            parameter_names=spec.draws.parameter_names, parameters=np.concatenate([p.parameters for p in parts]),
            metrics=SwingUpMetrics.concat([p.metrics for p in parts]), limits=self.limits,
            rejected=sum(p.rejected for p in parts), envelope=parts[0].envelope,
        )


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
    #: Quantiles over block 0's plants at every sample (the plot's band), or None.
    envelope: dict | None = None

    @property
    def passed(self) -> np.ndarray:
        return cast(np.ndarray, self.metrics.passed(self.limits).all(axis=1))

    @property
    def success_rate(self) -> float:
        return float(self.passed.mean())

    @property
    def interval(self) -> tuple[float, float]:
        """Clopper-Pearson 95 % interval on the success rate (verify's)."""
        return clopper_pearson(int(self.passed.sum()), self.rho.shape[0])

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
        low, high = self.interval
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


class Envelope:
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
        beta = wrap(x[:, 1])
        self.beta[k] = np.quantile(np.abs(beta), self.QUANTILES)
        self.alpha[k] = np.quantile(x[:, 0], self.QUANTILES)
        self.v[k] = np.quantile(v[self.runs], self.QUANTILES)
        self.energy[k] = np.quantile(0.5 * x[:, 3] ** 2 + self.r7 * (np.cos(x[:, 1]) - 1.0), self.QUANTILES)

    def result(self) -> dict:
        return {"quantiles": self.QUANTILES, "abs_beta": self.beta, "alpha": self.alpha, "v": self.v,
                "energy": self.energy, "balancing": self.balancing}

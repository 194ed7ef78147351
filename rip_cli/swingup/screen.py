"""The swing-up design's tuning screen: every tuning on the same small Monte Carlo.

:func:`screen_tunings` scores the pump's tunings (:data:`rip_cli.swingup.design.TUNINGS`) on
the design model from the hanging rest and on :data:`SCREEN_PLANTS` plants near it, each
from its own state near the hanging rest. The plants run as the generic Monte Carlo
(:mod:`rip_cli.verify.montecarlo`) with :class:`ScreenRuns` for its use: drawn by blocks
under their own stream (:data:`SCREEN_STREAM`, independent of verify's), every tuning run on
each block's plants in one batch, so the scores depend neither on how the plants are
chunked nor on where the chunks run (in this process or on Dask).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Sequence, cast

import numpy as np

from rip_cli.core import defaults as D
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.registry import swingup_controller
from rip_cli.loop.swingup_law import SwingUpParams
from rip_cli.swingup.checks import HANGING, SwingPeaks, SwingUpLimits, hanging_states
from rip_cli.verify.engine import Setup
from rip_cli.verify.montecarlo import DEFAULT_CHUNK, Drawn, MonteCarloSpec, Summary
from rip_cli.verify.montecarlo import run as run_monte_carlo
from rip_cli.verify.plants import PlantDraws

#: The screen: SCREEN_PLANTS plants besides the design model, each with the rig's
#: physical parameters scaled within ±SCREEN_SPREAD (verify's default uncertainty), from
#: near the hanging rest; their blocks' own seed stream (SCREEN_STREAM under the seed).
SCREEN_PLANTS = 150
SCREEN_SPREAD = D.SPREAD
SCREEN_STREAM = 7


@dataclass(frozen=True)
class AroundDraws:
    """Plants around a model: ``rho`` times the change of ``rho`` that the rig's physical draws make.

    ``physical`` draws the rig's parameters scaled within ±spread
    (:class:`~rip_cli.verify.plants.PlantDraws`); plant ``i`` is ``rho * rho_i / rho_rig``.
    """

    physical: PlantDraws
    rho: np.ndarray

    @property
    def source(self) -> str:
        return self.physical.source

    @property
    def spread(self) -> float | None:
        return self.physical.spread

    @property
    def parameter_names(self) -> tuple[str, ...]:
        return self.physical.parameter_names

    def draw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        rho, parameters, deviations, rejected = self.physical.draw(n, rng)
        assert self.physical.plant is not None  # physical draws have their plant
        return self.rho * rho / self.physical.plant.rho(), parameters, deviations, rejected


@dataclass
class ScreenBatch:
    """Each tuning's runs of a batch of plants: passed every check, and the catch time [s]."""

    ok: np.ndarray  # (tunings, runs) bool
    times: np.ndarray  # (tunings, plants), never caught counted as twice the catch-time limit

    @classmethod
    def concat(cls, parts: Sequence["ScreenBatch"]) -> "ScreenBatch":
        return cls(np.concatenate([p.ok for p in parts], axis=1), np.concatenate([p.times for p in parts], axis=1))


@dataclass
class ScreenSummary(Summary):
    batch: ScreenBatch


@dataclass(frozen=True)
class ScreenRuns:
    """The tunings' runs: every tuning on each plant, from the plant's own state near hanging.

    Attributes
    ----------
    loop : the closed loop on the rig (its controller is replaced by the tunings').
    K : (1, 4) the balance gain; params : each tuning's parameters; design_rho : (7,) their model.
    n : samples per run; limits : the checks (verify's defaults, resolved for the designs).
    timing : (s, samples) the sampled loop the tunings' catch test predicts (the designs').
    """

    loop: ClosedLoop
    K: np.ndarray
    params: tuple[SwingUpParams, ...]
    design_rho: np.ndarray
    n: int
    limits: SwingUpLimits
    timing: tuple[float, float]

    @property
    def noisy(self) -> bool:
        return self.loop.noise_std > 0

    def states(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return hanging_states(n, rng)

    def run(self, drawn: Drawn, seed: int, progress=None) -> ScreenBatch:
        """The plants ``drawn``; the batch holding plant 0 runs the design model from the
        hanging rest first (its column 0): one batch more would cost as much again."""
        assert drawn.states is not None  # states() draws them
        rho, x0 = drawn.rho, drawn.states
        if drawn.start == 0:
            rho, x0 = np.vstack([self.design_rho, rho]), np.vstack([HANGING, x0])
        return self.batch(rho, x0, seed, progress)

    def batch(self, rho: np.ndarray, x0: np.ndarray, seed: int, progress=None) -> ScreenBatch:
        """Every tuning on plants ``rho`` (m, 7) from ``x0`` (m, 4), one batch (the parameters
        are arrays over it)."""
        m, c = rho.shape[0], len(self.params)
        stacked = {f.name: np.repeat([getattr(p, f.name) for p in self.params], m)
                   for f in dataclasses.fields(SwingUpParams)}
        params = SwingUpParams(**stacked)  # type: ignore[arg-type]  # arrays over the batch: not checked, never stored
        loop = dataclasses.replace(self.loop, controller=swingup_controller(
            self.K, params, self.design_rho, dt=self.timing[0], delay=self.timing[1]).controller)
        dt, limits = loop.dt, self.limits
        peaks = SwingPeaks(self.design_rho, m * c, self.n, int(np.ceil(limits.settle_time / dt - 1e-9)))
        result = loop.run(np.tile(rho, (c, 1)), np.tile(x0, (c, 1)), self.n, seed=seed, record=False, monitor=peaks,
                          progress=progress)
        metrics = peaks.metrics(self.n, dt, result.diverged)
        ok = metrics.passed(limits).all(axis=1).reshape(c, m)
        times = np.where(np.isfinite(metrics.catch_time), metrics.catch_time, 2 * limits.catch_time).reshape(c, m)
        return ScreenBatch(ok, times)

    def summarise(self, spec: MonteCarloSpec, drawn: Drawn, metrics: ScreenBatch) -> ScreenSummary:
        return ScreenSummary(start=drawn.start, stop=drawn.start + drawn.plants, batch=metrics)

    def fold(self, total: list | None, summary: ScreenSummary) -> list:
        parts = [] if total is None else total
        parts.append(summary.batch)
        return parts

    def result(self, spec: MonteCarloSpec, total: list, chunks: int, chunk_size: int) -> ScreenBatch:
        return ScreenBatch.concat(cast(list[ScreenBatch], total))


def screen_tunings(designs: list, K, setup: Setup, *, progress=None, executor=None,
                   chunk_size: int = DEFAULT_CHUNK) -> np.ndarray:
    """Share of a Monte Carlo each design swings up and holds, shape (len(designs),).

    Every design runs on the same plants from the same states: the design model from the
    hanging rest, then ``SCREEN_PLANTS`` plants near it from states near the hanging rest,
    drawn by blocks (:class:`ScreenRuns`). A plant is the design model times the change of
    ``rho`` that scaling the rig's physical parameters within ±:data:`SCREEN_SPREAD` makes
    (:class:`AroundDraws`: ``verify --x0 hanging``'s default Monte Carlo, around the model
    the swing-up was designed from). Success: verify's checks at their default limits
    (:class:`SwingUpLimits`) over a run of verify's default length. Ties are broken by the
    median catch time (returned as a small penalty).

    Parameters
    ----------
    designs : the :class:`~rip_cli.swingup.design.SwingUpDesign` of each tuning (one model, one catch region).
    K : (1, 4) the balance gain.
    setup : the design's set-up (:func:`rip_cli.swingup.design.design_setup`): the loop on the
        rig, the run length, the physical draws and the seed.
    progress, executor, chunk_size : as :func:`rip_cli.verify.montecarlo.run`.
    """
    rho = np.asarray(designs[0].rho, dtype=float)
    limits = SwingUpLimits().resolved(designs[0].params)  # the designs share their catch and arm limits
    runs = ScreenRuns(setup.loop, np.asarray(K, dtype=float), tuple(d.params for d in designs), rho, setup.n, limits,
                      designs[0].timing)  # one model, one catch region: one loop
    draws = setup.plants.draws
    assert draws is not None  # the set-up draws SCREEN_PLANTS plants
    spec = MonteCarloSpec(use=runs, draws=AroundDraws(draws, rho), n_plants=SCREEN_PLANTS, seed=setup.seed,
                          stream=SCREEN_STREAM)
    every = run_monte_carlo([spec], chunk_size, executor, progress)[0]  # the design model, then the plants
    return every.ok.mean(axis=1) - 1e-3 * np.median(every.times, axis=1) / limits.catch_time

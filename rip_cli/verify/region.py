"""The region search of ``rip verify --region``: the largest initial tilt the balance loop catches.

A use of the verification engine (:mod:`rip_cli.verify.engine`): the balancing loop and its
nominal plant, run from rest at a coarse grid of tilts (in the nominal batch of
:func:`rip_cli.verify.balance.verify`), then at a fine grid inside the first tilt missed; a run
is caught when the pendulum never passes the horizontal and |beta| is inside the settle
band from the settle time on (docs/contract.md, rip verify).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.verify.batches import Batches, RunMetrics

#: Tilts of the region search: a coarse grid, then a fine one inside the first miss.
REGION_COARSE, REGION_FINE = 48, 24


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


def coarse_tilts(grid_max: float) -> np.ndarray:
    """The coarse grid: :data:`REGION_COARSE` tilts up to ``grid_max`` [rad]."""
    return grid_max * np.arange(1, REGION_COARSE + 1) / REGION_COARSE


def caught_both_sides(metrics: RunMetrics, limits) -> np.ndarray:
    """Per tilt of :func:`region_states`' runs: caught on either side."""
    ok = metrics.caught(limits)
    half = ok.size // 2
    return ok[:half] & ok[half:]


def leading(ok: np.ndarray) -> int:
    """How many leading tilts were all caught."""
    return ok.size if ok.all() else int(np.argmin(ok))


def search_region(batches: Batches, rho, grid_max: float, coarse: RunMetrics, seed: int, progress) -> Region:
    """Finish the region search from the coarse grid's runs with a fine grid inside the first miss."""
    tilts = coarse_tilts(grid_max)
    lead = leading(caught_both_sides(coarse, batches.limits))
    if lead == tilts.size:
        return Region(grid_max, False, grid_max / REGION_COARSE, grid_max, 2 * tilts.size)
    lo = tilts[lead - 1] if lead else 0.0
    hi = tilts[lead]
    fine = lo + (hi - lo) * np.arange(1, REGION_FINE + 1) / (REGION_FINE + 1)
    metrics, _ = batches.run(rho, region_states(fine), seed, progress=progress)
    lead_fine = leading(caught_both_sides(metrics, batches.limits))
    best = fine[lead_fine - 1] if lead_fine else lo
    return Region(float(best), True, float((hi - lo) / (REGION_FINE + 1)), grid_max, 2 * (tilts.size + fine.size))

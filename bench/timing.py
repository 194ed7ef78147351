"""Timing helpers shared by the benchmark scripts (medians, never single runs)."""

from __future__ import annotations

import statistics
import subprocess
import time


def timed(fn, repeats: int, warmup: bool = False):
    """Run ``fn`` ``repeats`` times; return its last result and the CPU and wall times [s].

    Returns
    -------
    result, cpu : list of float, wall : list of float
    """
    if warmup:
        fn()
    cpu, wall, result = [], [], None
    for _ in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        result = fn()
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return result, cpu, wall


def wall_times(fn, repeats: int) -> list[float]:
    """Wall times [s] of ``repeats`` runs of ``fn``."""
    return timed(fn, repeats)[2]


def median_cpu(fn, repeats: int, warmup: bool = False) -> float:
    """Median CPU time [s] of ``fn`` over ``repeats`` runs."""
    return statistics.median(timed(fn, repeats, warmup)[1])


def command_wall(command: list[str], repeats: int, warmup: bool = True) -> list[float]:
    """Wall times [s] of a whole command (a subprocess), after an optional warm-up run."""
    run = lambda: subprocess.run(command, check=True, capture_output=True)  # noqa: E731
    return timed(run, repeats, warmup)[2]

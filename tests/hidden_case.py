"""The simulated case of a hidden controller estimated whole (docs/contract.md, "closed-loop logs").

Hanging-side logs as a lab takes them under its own arm controller, of which only the
excitation is logged: 250 Hz, 2048-count encoders, 4 s runs from random starts, bursts of
dropped samples, a hidden LQR ``K = [5, -1, 0.4, -0.2]`` about the hanging rest whose rates
go through a backward-Euler 50 rad/s filter, and an input delay. Simulated with rip's own
closed loop (:func:`tests.reallogs.experiments`, as ``rip simulate --hidden-gains`` runs it):
a backward-Euler filter ``d_k = (d_{k-1} + w (x_k - x_{k-1})) / (1 + w T)`` is the loop's
recursion with the pole ``1 / (1 + w T)``, i.e. the matched cut-off :data:`CUTOFF_HZ`.
"""

from __future__ import annotations

import math

import numpy as np

from rip_cli.loop.law import LinearLaw
from tests.reallogs import at_rate, experiments, log_bytes

DT = 0.004
K = (5.0, -1.0, 0.4, -0.2)
OMEGA = 50.0  # rad/s, the filter's backward-Euler corner
POLE = 1.0 / (1.0 + OMEGA * DT)
CUTOFF_HZ = -math.log(POLE) / (2.0 * math.pi * DT)  # 7.2546 Hz
DELAY = 0.5  # samples of input delay
RUNS = 12
DROPOUTS = 2  # bursts per run
V_MAX = 10.0


def hidden_feedback() -> LinearLaw:
    return LinearLaw.from_feedback(np.array(K), about="hanging")


def hidden_logs(qube_rig, runs: int = RUNS, seed0: int = 240) -> tuple:
    """``(rig, log bytes)`` of the case: one CSV with a ``segment`` column."""
    rig = at_rate(qube_rig, DT)
    sims = experiments(rig, runs, hidden=hidden_feedback(), dropouts=DROPOUTS, seed0=seed0,
                       velocity_cutoff=CUTOFF_HZ, input_delay=DELAY)
    return rig, log_bytes(sims)

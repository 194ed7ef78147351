"""``rip verify`` speed: 1000 closed-loop runs of 10 s at 500 Hz, against looping single runs.

1. The batch: ``verify(..., monte_carlo=999)`` from one initial state, i.e. the
   nominal QUBE-Servo 2 plus 999 plants drawn within ±10 %, 1000 runs of 10 s at the
   rig's 500 Hz (5000 samples, 2 RK4 substeps each, quantized encoders, filtered
   velocities, saturation), all stepped together in one ``ClosedLoop.run`` batch, checks
   and worst case included. Target: at most 10 s on this 2-core machine.
2. The reference: the single-run simulator, ``ClosedLoop.run`` at N = 1 on the same
   plants (what ``rip simulate --gains`` runs), timed on a handful of runs and
   extrapolated to 1000 (the loop would take over 20 minutes; it is not run).

Wall-clock medians (the target is a wall time); run as ``python bench/bench_verify.py``.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import wall_times as wall  # noqa: E402

from rip_cli.control.design import lqr  # noqa: E402
from rip_cli.loop.closed_loop import ClosedLoop, StateFeedback  # noqa: E402
from rip_cli.loop.simulate import n_samples  # noqa: E402
from rip_cli.plant.linearize import state_matrices  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402
from rip_cli.verify.balance import verify  # noqa: E402
from rip_cli.verify.plants import draw_physical  # noqa: E402

RUNS = 1000
DURATION = 10.0
TARGET = 10.0


def main() -> None:
    rig = load_rig(ROOT / "configs/qube_servo2.yaml")
    A, B = state_matrices(rig.plant.rho())
    K = lqr(A, B, np.diag([5.0, 50.0, 1.0, 1.0]), 1.0).K
    x0 = np.array([[0.0, 0.1, 0.0, 0.0]])
    n = n_samples(DURATION, rig.sensors.sample_time)
    print(f"rig {rig.name}: {RUNS} runs of {DURATION:g} s at {1 / rig.sensors.sample_time:g} Hz "
          f"({n} samples each), K = {np.round(K[0], 3).tolist()}")

    result = {}

    def batch():
        result["v"] = verify(K, rig, x0=x0, duration=DURATION, monte_carlo=RUNS - 1, seed=1)

    batch_times = wall(batch, repeats=3)
    batch_median = statistics.median(batch_times)
    mc = result["v"].monte_carlo
    print(f"batch   verify(monte_carlo={RUNS - 1}) = {mc.n_plants + 1} runs in one ClosedLoop.run batch: "
          f"median {batch_median:.2f} s over {len(batch_times)} repeats "
          f"({', '.join(f'{t:.2f}' for t in batch_times)}); success rate {mc.success_rate:.1%}; "
          f"target <= {TARGET:g} s: {'met' if batch_median <= TARGET else 'MISSED'}")

    plants, _, _ = draw_physical(rig.plant, 5, 0.1, np.random.default_rng(1))
    loop = ClosedLoop(rig.sensors, rig.actuator, StateFeedback(K))
    single_times = [wall(lambda: loop.run(rho, x0, n), 1)[0] for rho in plants]
    single_median = statistics.median(single_times)
    looped = single_median * RUNS
    print(f"single  ClosedLoop.run at N = 1: median {single_median:.3f} s per run over {len(single_times)} "
          f"runs; x {RUNS} = {looped:.0f} s (extrapolated, not run)")
    print(f"ratio   looping single runs / batch = {looped / batch_median:.0f}x")


if __name__ == "__main__":
    main()

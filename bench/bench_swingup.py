"""Swing-up speed: 1000 swing-ups of 10 s at 500 Hz, against looping single runs.

1. The batch: ``SwingUpController`` on the QUBE-Servo 2, the nominal plant plus 999
   plants drawn within ±10 %, each from its own state near the hanging rest, 1000 runs of
   10 s at the rig's 500 Hz (5000 samples, 2 RK4 substeps each, quantized encoders,
   filtered velocities, saturation, the mode switching per plant), all stepped together
   in one ``ClosedLoop.run`` with the swing-up checks reduced on the fly (the monitor of
   ``verify --x0 hanging``). Target: at most 10 s on this 2-core machine.
2. The whole ``verify_swingup(..., monte_carlo=999, duration=12.5)`` (catch-region runs,
   Monte Carlo envelope, checks) for the record.
3. The reference: ``ClosedLoop.run`` at N = 1 on the same controller (what
   ``rip simulate --gains`` runs), timed on a handful of runs and extrapolated to 1000.

Wall-clock medians with the load average (the machine is shared); run as
``python bench/bench_swingup.py``.
"""

from __future__ import annotations

import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import wall_times as wall  # noqa: E402

from rip_cli.control.design import design_for  # noqa: E402
from rip_cli.loop.closed_loop import ClosedLoop  # noqa: E402
from rip_cli.loop.swingup_law import (  # noqa: E402
    SwingUpController,
)
from rip_cli.plant.linearize import linearize  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402
from rip_cli.swingup.checks import (  # noqa: E402
    HANGING,
    SwingPeaks,
    hanging_states,
)
from rip_cli.swingup.design import (  # noqa: E402
    swingup_for,
)
from rip_cli.swingup.verify import (  # noqa: E402
    verify_swingup,
)
from rip_cli.verify.plants import draw_physical  # noqa: E402

RUNS = 1000
DURATION = 10.0
TARGET = 10.0


def main() -> None:
    rig = load_rig(ROOT / "configs/qube_servo2.yaml")
    rho = rig.plant.rho()
    K = design_for(linearize(rho, dt=rig.sensors.sample_time, delay=rig.actuator.delay, notes=[])).K
    design = swingup_for(K, rho, rig)
    controller = SwingUpController(K, design.params, design.rho, dt=design.dt, delay=design.delay)
    loop = ClosedLoop.from_rig(rig, controller)
    dt = rig.sensors.sample_time
    n = int(round(DURATION / dt))
    rng = np.random.default_rng(1)
    plants = np.vstack([rho, draw_physical(rig.plant, RUNS - 1, 0.1, rng)[0]])
    x0 = np.vstack([HANGING, hanging_states(RUNS - 1, rng)])
    load = os.getloadavg()
    print(f"rig {rig.name}: {RUNS} swing-ups of {DURATION:g} s at {1 / dt:g} Hz ({n} samples, "
          f"{loop.substeps} substeps each); load average {load[0]:.2f}, {load[1]:.2f}, {load[2]:.2f}")

    result = {}

    def batch():
        peaks = SwingPeaks(plants, RUNS, n, int(round(2.0 / dt)))
        run = loop.run(plants, x0, n, record=False, monitor=peaks)
        result["m"] = peaks.metrics(n, dt, run.diverged)

    times = wall(batch, repeats=3)
    median = statistics.median(times)
    m = result["m"]
    caught = np.isfinite(m.catch_time)
    print(f"batch   ClosedLoop.run of {RUNS} swing-ups with the checks reduced on the fly: median {median:.2f} s "
          f"over {len(times)} repeats ({', '.join(f'{t:.2f}' for t in times)}); {caught.mean():.1%} balancing at "
          f"{DURATION:g} s, median catch {np.median(m.catch_time[caught]):.2f} s; target <= {TARGET:g} s: "
          f"{'met' if median <= TARGET else 'MISSED'}")

    full = wall(lambda: result.__setitem__("v", verify_swingup(K, design.params, design.rho, rig,
                                                             monte_carlo=RUNS - 1, duration=12.5)), 1)[0]
    mc = result["v"].monte_carlo
    print(f"verify  verify_swingup(monte_carlo={RUNS - 1}, duration=12.5 s) with catch-region runs and the "
          f"envelope: {full:.2f} s (one run); success {mc.success_rate:.1%}")

    single = [wall(lambda: loop.run(plants[i], x0[i], n), 1)[0] for i in range(5)]
    single_median = statistics.median(single)
    looped = single_median * RUNS
    print(f"single  ClosedLoop.run at N = 1: median {single_median:.3f} s per run over {len(single)} runs; "
          f"x {RUNS} = {looped:.0f} s (extrapolated, not run)")
    print(f"ratio   looping single runs / batch = {looped / median:.0f}x; load average now "
          f"{os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

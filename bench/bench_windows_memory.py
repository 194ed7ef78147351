"""The refinement's window batch under a feedback: memory and time, kept angles against a recorded run.

A Jacobian-sized batch (``--copies``, default 8680: the upright recipe's) of 0.5 s windows of
a QUBE log taken under a feedback, each copy with its own rho and delay, simulated by
``identify.windows.simulate_windows`` (the two angles kept as the loop runs) and, in the
same run, by the way it was done before (a recorded run: states, readings, commands and
saturation of every copy, then its states copied to read two angles). Prints the peak of
traced NumPy memory and the median CPU time of each, and whether the answers are equal.
Run as ``python bench/bench_windows_memory.py [--copies N] [--repeats N]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rip_cli.identify import windows  # noqa: E402
from rip_cli.identify.logs import Segment  # noqa: E402
from rip_cli.loop import simulate  # noqa: E402
from rip_cli.loop.closed_loop import ClosedLoop  # noqa: E402
from rip_cli.loop.feedback import ExcitedFeedback, LinearLaw  # noqa: E402
from rip_cli.loop.registry import feedback_controller  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402


def recorded(rho, x0, win, delay, idx):
    """Before: the angles read from a recorded run's states."""
    controller = ExcitedFeedback(win.v[:, idx], win.feedback, reads="state")
    loop = ClosedLoop.ideal(win.dt, controller, v_max=win.v_max, substeps=win.substeps)
    out = loop.run(rho, x0, win.length, delay=delay, history=win.history[:, idx]).states()
    return np.ascontiguousarray(np.transpose(out[1:, :, :2], (1, 0, 2)))


def kept(rho, x0, win, delay, idx):
    return np.ascontiguousarray(windows.simulate_windows(rho, x0, win, delay=delay, idx=idx))


def measure(fn, repeats):
    tracemalloc.start()
    result = fn()
    peak = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    cpu = []
    for _ in range(repeats):
        start = time.process_time()
        fn()
        cpu.append(time.process_time() - start)
    return result, peak, statistics.median(cpu)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--copies", type=int, default=8680)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rig = load_rig(ROOT / "configs" / "qube_servo2.yaml")
    dt = rig.sensors.sample_time
    feedback = LinearLaw.from_feedback(np.array([-1.0, 30.0, -1.5, 3.0]), about="upright")
    v = simulate.excitation("multisine", simulate.n_samples(20.0, dt), dt, 1.0)
    sim = simulate.simulate_rig(rig, 20.0, controller=feedback_controller(feedback, v), x0=(0.0, 0.05, 0.0, 0.0))
    win = windows.cut_windows([Segment(dt, sim.alpha, sim.beta, sim.v, "loop")], 0.5, None, "bench",
                              controller=feedback, v_max=rig.actuator.v_max)
    rng = np.random.default_rng(0)
    idx = np.arange(args.copies) % win.count
    rho = rig.plant.rho() * rng.uniform(0.95, 1.05, (args.copies, 7))
    x0 = win.x0[idx]
    delay = rng.uniform(0, 1, args.copies)
    print(f"load average {os.getloadavg()[0]:.2f}; {args.copies} copies of {win.count} windows of {win.length} "
          f"samples ({win.substeps} substeps), median CPU of {args.repeats}")
    new, new_peak, new_cpu = measure(lambda: kept(rho, x0, win, delay, idx), args.repeats)
    old, old_peak, old_cpu = measure(lambda: recorded(rho, x0, win, delay, idx), args.repeats)
    print(f"  angles kept as the loop runs  peak {new_peak:7.1f} MiB   cpu {new_cpu:6.2f} s")
    print(f"  recorded run, then its states peak {old_peak:7.1f} MiB   cpu {old_cpu:6.2f} s")
    print(f"  peak ratio {new_peak / old_peak:.2f}, cpu ratio {new_cpu / old_cpu:.2f}; "
          f"answers equal: {np.array_equal(new, old, equal_nan=True)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Monte Carlo in chunks, in-process against a Dask ``local:2`` cluster; the sweep's cost per design.

1. ``verify(..., monte_carlo=N)``: N plants within ±10 % of the QUBE-Servo 2, one
   initial state each (N runs of 10 s at 500 Hz), in chunks of 2000 plants; once in
   this process (the reference) and once on a LocalCluster of 2 single-threaded worker
   processes. Figures: wall time, speed-up, peak memory of the client (``ru_maxrss``
   of a fresh process per case, and the tracemalloc peak of its Python allocations),
   and whether both gave the same answer (they must).
2. ``sweep``: D LQR designs × 1000 plants, in-process and on local:2: seconds per design.

Each case runs in a fresh subprocess so its peak memory is its own. The cores are
shared with whatever else runs: the load average is printed with the figures.

    python bench/bench_dask.py                 # 100 000 plants (long: tens of minutes)
    python bench/bench_dask.py --plants 10000  # a shorter run
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DURATION = 10.0
SWEEP_PLANTS = 1000


def case(kind: str, where: str, plants: int, designs: int) -> dict:
    """One measured case in this (fresh) process; returns its figures."""
    import numpy as np

    from rip_cli.control.design import design_for
    from rip_cli.plant.linearize import linearize
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.balance import verify
    from rip_cli.verify.distributed import connect
    from rip_cli.verify.sweep import DesignPoint, sweep

    rig = load_rig(ROOT / "configs/qube_servo2.yaml")
    x0 = np.array([[0.0, 0.1, 0.0, 0.0]])
    K = design_for(linearize(rig.plant.rho(), dt=rig.sensors.sample_time, delay=rig.actuator.delay)).K
    tracemalloc.start()
    start = time.perf_counter()

    def body(executor):
        if kind == "verify":
            out = verify(K, rig, x0=x0, duration=DURATION, monte_carlo=plants, seed=1, executor=executor).to_dict()
            mc = out["monte_carlo"]
            for key in ("chunks", "chunk_size"):
                mc.pop(key)
            return out
        points = [DesignPoint(q=(q1, 50.0, 0.1, 0.5), r=1.0) for q1 in np.geomspace(1, 100, designs)]
        return sweep(points, rig, x0=x0, duration=DURATION, monte_carlo=SWEEP_PLANTS, seed=1,
                     executor=executor).to_dict()

    if where == "local:2":
        with connect("local:2") as executor:
            started = time.perf_counter() - start
            result = body(executor)
    else:
        started = 0.0
        result = body(None)
    wall = time.perf_counter() - start
    _, traced = tracemalloc.get_traced_memory()
    return {
        "wall": wall, "cluster_start": started, "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "traced_peak_mb": traced / 2**20, "result": result,
    }


def run_case(kind: str, where: str, plants: int, designs: int) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--case", kind, where, "--plants", str(plants), "--designs", str(designs)],
        check=True, capture_output=True, text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def load() -> str:
    return "/".join(f"{v:.2f}" for v in os.getloadavg())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plants", type=int, default=100_000)
    parser.add_argument("--designs", type=int, default=4)
    parser.add_argument("--case", nargs=2, metavar=("KIND", "WHERE"), help=argparse.SUPPRESS)
    parser.add_argument("--skip-sweep", action="store_true")
    args = parser.parse_args()
    if args.case:
        print(json.dumps(case(*args.case, args.plants, args.designs)))
        return

    print(f"{os.cpu_count()} cores; load average (1/5/15 min) at start {load()}")
    print(f"verify: {args.plants} plants x 1 initial state, {DURATION:g} s at 500 Hz, chunks of 2000")
    here = run_case("verify", "in-process", args.plants, args.designs)
    print(f"  in-process  wall {here['wall']:8.1f} s   client max RSS {here['maxrss_mb']:7.0f} MB   "
          f"tracemalloc peak {here['traced_peak_mb']:6.1f} MB   (load {load()})")
    dask = run_case("verify", "local:2", args.plants, args.designs)
    print(f"  local:2     wall {dask['wall']:8.1f} s   client max RSS {dask['maxrss_mb']:7.0f} MB   "
          f"tracemalloc peak {dask['traced_peak_mb']:6.1f} MB   (cluster start {dask['cluster_start']:.1f} s; "
          f"load {load()})")
    same = here["result"] == dask["result"]
    mc = here["result"]["monte_carlo"]
    print(f"  speed-up in-process / local:2 = {here['wall'] / dask['wall']:.2f}x; same answer: {same} "
          f"(success {mc['success_rate']:.4%}, interval {mc['success_interval'][0]:.4%} … "
          f"{mc['success_interval'][1]:.4%}, worst plant #{mc['worst']['plant']})")
    if args.skip_sweep:
        return
    print(f"sweep: {args.designs} designs x {SWEEP_PLANTS} plants, {DURATION:g} s at 500 Hz")
    here = run_case("sweep", "in-process", args.plants, args.designs)
    dask = run_case("sweep", "local:2", args.plants, args.designs)
    print(f"  in-process  {here['wall'] / args.designs:6.1f} s per design   local:2 "
          f"{dask['wall'] / args.designs:6.1f} s per design (speed-up {here['wall'] / dask['wall']:.2f}x; "
          f"same table: {here['result']['rows'] == dask['result']['rows']}; load {load()})")


if __name__ == "__main__":
    main()

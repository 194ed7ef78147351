"""The real QUBE-Servo 2 balancing logs through ``rip identify --controller``, as a lab runs it.

The 31 runs of ``shared/realdata/qube2_decar_upright/controller_20230915/`` (20 s at 500 Hz,
310 000 samples, a PD balancing the pendulum while references and a feedforward excite it;
six of them ship in ``data/qube2_decar_upright/``):

(a) all 31 fitted: ``rip identify RUNS --alpha-col theta --beta-col alpha --v-col plant_input
    --controller configs/controllers/qube_decar_pd.yaml --refine --compare configs/qube_servo2.yaml``
    (the datasheet seeds the instruments) [target: a physical model in <= 60 s on this 2-core
    machine];
(b) every third run held out (21 fitted, 10 held out), scored by closed-loop replay
    (``--validate ... --validate-window 2``: 2 s windows from t = 4 s, the lab's PD replayed on
    the model with the logged references and feedforward), the datasheet
    (``--compare configs/qube_servo2.yaml``) on the same windows;
(c) the reference approach, measured in the same run: the plain
    ``rip identify RUNS ... --beta-sign -1`` without a controller (it refuses: not a pendulum).

Prints each wall time (median of ``--repeats``), the ratio (a) / (c), the held-out fits and the
load average. Run as ``python bench/bench_upright.py [--repeats N] [--data DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "realdata" / "qube2_decar_upright" / "controller_20230915"
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
RIG = ROOT / "configs" / "qube_servo2.yaml"
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]


def rip(*args) -> tuple[float, subprocess.CompletedProcess]:
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "rip_cli", *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT)
    return time.perf_counter() - start, done


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--data", type=Path, default=DATA, help="folder of the 31 runs (*.csv.gz)")
    args = parser.parse_args()
    runs = sorted(args.data.glob("*.csv.gz"))
    if not runs:
        print(f"no runs in {args.data}: give --data FOLDER", file=sys.stderr)
        return 1
    fitted, held = [r for i, r in enumerate(runs) if i % 3 != 2], [r for i, r in enumerate(runs) if i % 3 == 2]
    print(f"{len(runs)} runs in {args.data}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        times_a, times_c = [], []
        for _ in range(args.repeats):
            wall, done = rip("identify", *runs, *READ, "--controller", CONTROLLER, "--refine", "--compare", RIG,
                             "--json", "-o", Path(tmp) / "rho.npz")
            times_a.append(wall)
            if done.returncode != 0:
                print(done.stderr[-2000:], file=sys.stderr)
                return 1
            a = json.loads(done.stdout)
            wall, done_c = rip("identify", *runs, *READ, "--beta-sign", "-1", "--json")
            times_c.append(wall)
        print(f"(a) {len(runs)} runs, {a['samples']} samples: {statistics.median(times_a):.1f} s "
              f"(median of {args.repeats}; target <= 60 s); consistent {a['consistent']}; "
              f"least squares: {a['least_squares_estimator']['name']} (Hausman {a['least_squares_estimator']['hausman']:.3g}); "
              f"refine: {a['refine']['verdict']}, {a['refine']['nfev']} evaluations, {a['refine']['windows']} windows")
        print("    rho " + ", ".join(f"{k} {v:.4g}" for k, v in a["rho"].items()))
        message = done_c.stderr.strip().splitlines()[-1] if done_c.stderr.strip() else ""
        print(f"(c) the same logs without --controller: {statistics.median(times_c):.1f} s, exit {done_c.returncode}: "
              f"{message[:200]}")
        print(f"    ratio (a) / (c): {statistics.median(times_a) / statistics.median(times_c):.2f}")
        validate = [x for run in held for x in ("--validate", run)]
        wall, done = rip("identify", *fitted, *READ, "--controller", CONTROLLER, "--refine", "--compare", RIG,
                         *validate, "--validate-window", "2", "--json")
        if done.returncode != 0:
            print(done.stderr[-2000:], file=sys.stderr)
            return 1
        b = json.loads(done.stdout)
        fit, sheet = b["validation"], b["compare"]["validation"]
        print(f"(b) {len(fitted)} fitted, {len(held)} held out ({wall:.1f} s): closed-loop replay fit "
              f"alpha {fit['alpha_fit']:.1f} %, beta {fit['beta_fit']:.1f} % over {fit['windows']} windows of "
              f"{fit['window_s']:g} s; datasheet alpha {sheet['alpha_fit']:.1f} %, beta {sheet['beta_fit']:.1f} %")
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Plain least squares on the 31 real balancing runs (310 000 samples), A/B against a reference commit.

``rip identify RUNS --alpha-col theta --beta-col alpha --v-col plant_input --beta-sign -1
--allow-inconsistent --json`` (no controller given: the delay search and the advice's trial
refits run too) from this tree and from the reference (default 247060b: every trial refit
with its covariance), checked out into a temporary git worktree and run by the same
interpreter, alternating. Prints the median CPU
time (user + system) and wall time, the peak resident memory (``/usr/bin/time``), and the
largest relative difference between the two JSON answers (``rho_cov`` entries relative to
``sqrt(C_ii C_jj)``). Run as ``python bench/bench_identify_real.py [--repeats N] [--ref COMMIT]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "realdata" / "qube2_decar_upright" / "controller_20230915"
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input", "--beta-sign", "-1"]
LAUNCH = "import sys; sys.argv[0] = 'rip'; from rip_cli.cli.app import entry; entry()"


def timed_rip(tree: Path, args, out: Path) -> tuple[float, float, float]:
    """CPU [s], wall [s] and peak RSS [MiB] of one ``rip`` run from ``tree``; its stdout into ``out``."""
    stats = out.with_suffix(".time")
    env = dict(os.environ, PYTHONPATH=str(tree))
    with open(out, "wb") as stdout:
        done = subprocess.run(["/usr/bin/time", "-o", str(stats), "-f", "%U %S %e %M", sys.executable, "-c", LAUNCH,
                               *map(str, args)], cwd=tree, env=env, stdout=stdout, stderr=subprocess.PIPE)
    if done.returncode != 0:
        raise SystemExit(f"rip {' '.join(map(str, args[:1]))} from {tree} exited {done.returncode}: "
                         f"{done.stderr.decode()[-500:]}")
    user, system, wall, rss = (float(x) for x in stats.read_text().split()[-4:])
    return user + system, wall, rss / 1024


def largest_difference(a, b, where="") -> tuple[float, str]:
    """The largest relative difference between two JSON answers, and where."""
    if isinstance(b, dict):
        worst = (0.0, where)
        for key in b:
            if key == "rho_cov":
                A, B = np.array(a[key]), np.array(b[key])
                d = float(np.max(np.abs(A - B) / np.sqrt(np.outer(np.diag(B), np.diag(B)))))
                worst = max(worst, (d, f"{where}.rho_cov"))
            else:
                worst = max(worst, largest_difference(a[key], b[key], f"{where}.{key}"))
        return worst
    if isinstance(b, list):
        return max([(0.0, where)] + [largest_difference(x, y, f"{where}[{i}]") for i, (x, y) in enumerate(zip(a, b))])
    if isinstance(b, float):
        return (abs(a - b) / max(abs(b), 1e-300) if a != b else 0.0), where
    return (0.0 if a == b else float("inf")), where


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ref", default="247060b")
    parser.add_argument("--data", type=Path, default=DATA)
    args = parser.parse_args()
    runs = sorted(args.data.glob("*.csv.gz"))
    if not runs:
        print(f"no runs in {args.data}: give --data FOLDER", file=sys.stderr)
        return 1
    print(f"{len(runs)} runs; load average {os.getloadavg()[0]:.2f} at start; reference {args.ref}; "
          f"median of {args.repeats} alternating runs")
    command = ["identify", *runs, *READ, "--allow-inconsistent", "--json"]
    with tempfile.TemporaryDirectory(prefix="rip-bench-identify-") as tmp:
        tmp = Path(tmp)
        ref_tree = tmp / "tree-ref"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(ref_tree), args.ref], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            trees = {"ref": ref_tree, "this": ROOT}
            figures = {name: [] for name in trees}
            for _ in range(args.repeats):
                for name, tree in trees.items():
                    figures[name].append(timed_rip(tree, command, tmp / f"{name}.json"))
            med = {name: [statistics.median(f[i] for f in runs_) for i in range(3)] for name, runs_ in figures.items()}
            for name in trees:
                cpu, wall, rss = med[name]
                print(f"  {name:4s} cpu {cpu:6.2f} s   wall {wall:6.2f} s   peak {rss:6.0f} MiB")
            print(f"  this/ref: cpu {med['this'][0] / med['ref'][0]:.2f}, peak {med['this'][2] / med['ref'][2]:.2f}")
            diff, where = largest_difference(json.loads((tmp / "this.json").read_text()),
                                             json.loads((tmp / "ref.json").read_text()))
            print(f"  largest relative difference of the JSON answers: {diff:.1e} (at {where if diff else 'nowhere'})")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(ref_tree)], cwd=ROOT, capture_output=True)
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())

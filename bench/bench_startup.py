"""Whole-process time of ``rip simulate`` and a plain ``rip verify``, A/B against a reference commit.

The reference (default 9627574, the code of the week before the layers) is checked out into
a temporary git worktree and run from there by the same interpreter, so both sides see the
same NumPy/SciPy and the same machine load. The runs alternate (reference, this tree,
reference, ...) so a change in load hits both; each figure is the median CPU time (user +
system, the child's own) and wall time of ``--repeats`` runs after one warm-up. On a shared
machine the wall time mostly measures the wait for a core; the CPU time is the comparison.
A third column runs this tree with ``scipy.signal`` and ``scipy.stats`` imported before the
CLI: what the lazy imports save (README, "Import policy").

Each side writes its own linear model and gains with its own ``linearize``/``design``; the
outputs of this tree are compared byte for byte with the eager-import run (which must agree)
and with the reference (which may differ where the code changed since; it says so).

Prints the load average; run as ``python bench/bench_startup.py [--repeats N] [--ref COMMIT]``.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "configs" / "qube_servo2.yaml"

# How each tree's CLI is started: the old one was a module, the new one a package.
LAUNCH = {
    "old": "import sys; sys.argv[0] = 'rip'; from rip_cli.cli import entry; entry()",
    "new": "import sys; sys.argv[0] = 'rip'; from rip_cli.cli.app import entry; entry()",
    "eager": "import sys; sys.argv[0] = 'rip'; import scipy.signal, scipy.stats; "
             "from rip_cli.cli.app import entry; entry()",
}


def launcher(tree: Path, kind: str):
    """A function running ``rip ARGS`` from ``tree`` (its stdout into a file if asked); returns
    its CPU time (user + system) [s], wall time [s] and exit code."""
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="Agg")

    def run(*args, stdout: Path | None = None) -> tuple[float, float, int]:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-c", LAUNCH[kind], *map(str, args)], cwd=tree, env=env,
                              capture_output=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        if stdout is not None:
            stdout.write_bytes(proc.stdout)
        return cpu, wall, proc.returncode

    return run


HEAVY = ("scipy.signal", "scipy.stats", "scipy.linalg", "pandas", "scipy.optimize, scipy.sparse")


def import_costs(repeats: int) -> None:
    """Print each heavy module's import CPU time and resident-memory growth in a fresh
    interpreter that has imported NumPy (medians): the figures of the README's import policy."""
    for module in HEAVY:
        code = ("import resource, time, numpy; r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss; "
                f"t = time.process_time(); import {module}; "
                "print(time.process_time() - t, (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r) / 1024)")
        runs = [[float(x) for x in subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                                  check=True).stdout.split()] for _ in range(repeats)]
        print(f"import {module:30s} {statistics.median(r[0] for r in runs):6.3f} s cpu  "
              f"+{statistics.median(r[1] for r in runs):4.0f} MiB (after numpy)")


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:12]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7, help="runs per side and command (median)")
    parser.add_argument("--ref", default="9627574", help="reference commit")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} at start; reference {args.ref}; "
          f"median of {args.repeats} alternating runs each")
    import_costs(args.repeats)
    with tempfile.TemporaryDirectory(prefix="rip-bench-startup-") as tmp:
        tmp = Path(tmp)
        old_tree = tmp / "tree-ref"
        subprocess.run(["git", "worktree", "add", "--detach", "-q", str(old_tree), args.ref], cwd=ROOT, check=True,
                       capture_output=True)
        try:
            sides = {"ref": launcher(old_tree, "old"), "this": launcher(ROOT, "new"),
                     "eager": launcher(ROOT, "eager")}
            for name, rip in sides.items():
                d = tmp / name
                d.mkdir()
                for cmd in (("linearize", RIG, "-o", d / "linear.npz", "-q"),
                            ("design", d / "linear.npz", "-o", d / "gains.npz", "-q")):
                    if rip(*cmd)[2] != 0:
                        print(f"{name}: {cmd[0]} failed")
                        return 1
            commands = {
                "rip simulate RIG -o LOG.csv": lambda d: (("simulate", RIG, "-o", d / "log.csv"), None),
                "rip verify GAINS --rig RIG --json": lambda d: (("verify", d / "gains.npz", "--rig", RIG, "--json"),
                                                                d / "verify.json"),
            }
            ratios = []
            for label, make in commands.items():
                cpu = {name: [] for name in sides}
                wall = {name: [] for name in sides}
                for rep in range(args.repeats + 1):  # the first round is the warm-up
                    for name, rip in sides.items():
                        argv, stdout = make(tmp / name)
                        c, w, code = rip(*argv, stdout=stdout)
                        if code not in (0, 3):
                            print(f"{name}: {label} exited {code}")
                            return 1
                        if rep:
                            cpu[name].append(c)
                            wall[name].append(w)
                print(label)
                for what, times in (("cpu", cpu), ("wall", wall)):
                    med = {name: statistics.median(t) for name, t in times.items()}
                    ratio = med["this"] / med["ref"]
                    if what == "cpu":
                        ratios.append(ratio)
                    print(f"  {what:4s} ref {med['ref']:6.3f} s   this {med['this']:6.3f} s   this/ref {ratio:5.2f}   "
                          f"eager-import {med['eager']:6.3f} s (lazy saves {med['eager'] - med['this']:+.3f} s)")
            for out in ("log.csv", "verify.json"):
                this, eager, ref = (digest(tmp / name / out) for name in ("this", "eager", "ref"))
                print(f"{out:12s} this {this}  eager-import {eager} ({'identical' if this == eager else 'DIFFER'})  "
                      f"ref {ref} ({'identical' if this == ref else 'differs: the code changed since'})")
            print(f"load average {os.getloadavg()[0]:.2f} at end; worst CPU this/ref {max(ratios):.2f} "
                  f"(target <= 1.0; wall times wait for a core at this load, CPU times do not)")
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old_tree)], cwd=ROOT, capture_output=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

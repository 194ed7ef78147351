"""Whole-command wall time of ``rip design`` (target: at most 1.5 s).

Everything a user waits for is timed: a fresh interpreter, the imports, reading the
linear artefact, the design, the margins, writing the gains. Each command runs as a
subprocess, several times, and the median wall time is printed.

1. ``rip design linear.npz -o gains.npz --quiet`` (continuous LQR, the default), on the
   SRV02 model as ``rip linearize configs/srv02_rotpen.yaml`` writes it (so the sampled
   loop with its one-sample delay is checked too), and with ``--discrete``.
2. The reference, in the same run: a script that does the same job the obvious way,
   importing python-control eagerly (``control.lqr``, ``control.stability_margins``,
   ``control.disk_margins``) and writing the gains with NumPy.
3. ``rip --help``, the floor every command pays (interpreter, typer, rich).

Run as ``python bench/bench_design.py [--runs N]``.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from timing import command_wall

ROOT = Path(__file__).resolve().parents[1]
SRV02 = ROOT / "configs/srv02_rotpen.yaml"
LIMIT = 1.5

REFERENCE = '''
import sys
import numpy as np
import control

with np.load(sys.argv[1], allow_pickle=False) as npz:
    A, B = npz["A"], npz["B"]
K, _, poles = control.lqr(A, B, np.diag([5.0, 50.0, 0.1, 0.5]), np.eye(1))
loop = control.ss(A, B, K, 0)
gm, pm, *_ = control.stability_margins(loop)
dm, dgm, dpm = control.disk_margins(loop, np.logspace(-3, 3, 1500))
np.savez(sys.argv[2], K=K, dt=np.array(0.0))
print(K, poles, gm, pm, dm)
'''


def rip_command() -> list[str]:
    script = Path(sys.executable).with_name("rip")
    return [str(script)] if script.exists() else [sys.executable, "-m", "rip_cli"]


def wall(command: list[str], runs: int) -> tuple[float, float]:
    """Median and minimum wall time [s] of ``command`` over ``runs`` runs (after one warm-up)."""
    times = command_wall(command, runs)
    return statistics.median(times), min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=9)
    args = parser.parse_args()
    rip = rip_command()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        linear = tmp / "linear.npz"
        subprocess.run([*rip, "linearize", str(SRV02), "-o", str(linear), "--quiet"], check=True)
        reference = tmp / "reference.py"
        reference.write_text(REFERENCE)
        cases = {
            "rip design (LQR, sampled loop checked)": [*rip, "design", str(linear), "-o", str(tmp / "g.npz"), "--quiet"],
            "rip design --discrete (DLQR, delay states)": [
                *rip, "design", str(linear), "-o", str(tmp / "g.npz"), "--discrete", "--quiet",
            ],
            "reference: import control, lqr + margins": [sys.executable, str(reference), str(linear), str(tmp / "r.npz")],
            "rip --help (floor)": [*rip, "--help"],
        }
        results = {name: wall(command, args.runs) for name, command in cases.items()}
    reference_median = results["reference: import control, lqr + margins"][0]
    print(f"wall time over {args.runs} runs (median, min) [s]; limit for rip design: {LIMIT} s")
    for name, (median, best) in results.items():
        ratio = median / reference_median
        verdict = ""
        if name.startswith("rip design"):
            verdict = "  within limit" if median <= LIMIT else "  OVER LIMIT"
        print(f"  {name:<44s} {median:6.3f}  {best:6.3f}   x{ratio:4.2f} of reference{verdict}")


if __name__ == "__main__":
    main()

"""Peak memory of ``rip verify --monte-carlo N`` as N grows past one chunk.

``rip verify GAINS --rig configs/qube_servo2.yaml --monte-carlo N --json`` (the default
10 s runs, the default chunk of plants) for N = one chunk, two chunks and 10 000 plants,
each as a whole process under ``/usr/bin/time``: peak resident memory, CPU and wall time.
The plants run a chunk at a time and only per-plant results are kept, so the peak should
stay that of one chunk; the reference in the same run is the process that imports the same
modules and runs no plant (``--monte-carlo`` with the fewest plants, one). Run as
``python bench/bench_memory.py [--plants 2000,4000,10000]``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "configs" / "qube_servo2.yaml"
LAUNCH = "import sys; sys.argv[0] = 'rip'; from rip_cli.cli.app import entry; entry()"


def measured(args, tmp: Path) -> tuple[float, float, float, int]:
    """CPU [s], wall [s], peak RSS [MiB] and exit code of one ``rip`` process."""
    stats = tmp / "time.txt"
    done = subprocess.run(["/usr/bin/time", "-o", str(stats), "-f", "%U %S %e %M", sys.executable, "-c", LAUNCH,
                           *map(str, args)], cwd=ROOT, capture_output=True)
    user, system, wall, rss = (float(x) for x in stats.read_text().split()[-4:])
    return user + system, wall, rss / 1024, done.returncode


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plants", default="2000,4000,10000", help="comma-separated Monte Carlo sizes")
    args = parser.parse_args()
    from rip_cli.verify.montecarlo import DEFAULT_CHUNK

    print(f"load average {os.getloadavg()[0]:.2f} at start; chunk {DEFAULT_CHUNK} plants; one run each")
    with tempfile.TemporaryDirectory(prefix="rip-bench-memory-") as tmp:
        tmp = Path(tmp)
        for cmd in (("linearize", RIG, "-o", tmp / "linear.npz", "-q"),
                    ("design", tmp / "linear.npz", "-o", tmp / "gains.npz", "-q")):
            if measured(cmd, tmp)[3] != 0:
                print(f"{cmd[0]} failed")
                return 1
        for n in [1] + [int(x) for x in args.plants.split(",")]:
            cpu, wall, rss, code = measured(("verify", tmp / "gains.npz", "--rig", RIG, "--monte-carlo", n, "--json"),
                                            tmp)
            print(f"verify --monte-carlo {n:6d}: peak {rss:6.0f} MiB   cpu {cpu:6.1f} s   wall {wall:6.1f} s   "
                  f"exit {code}")
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The batch engine against the compiled limit, in the same run.

A batch of QUBE plants (rho spread by 10 %, hanging starts, random commands, a 1-sample
input delay, 0.1 V of Coulomb friction on the arm), 1000 samples of 2 ms x 4 RK4 substeps,
at 1 k, 4 k and 16 k plants, stepped by

1. rip's engine (:class:`rip_cli.loop.integrate.Stepper` on NumPy arrays), through
   :meth:`Stepper.drive` (the commands known in advance: open loop, the refinement's
   windows) and through :meth:`Stepper.step` called once a sample from Python (the closed
   loop's path);
2. the reference: a single-threaded numba kernel of the same arithmetic written here, apart
   from rip (plant by plant, sample by sample: the delay, the substeps, the Coulomb term,
   the divergence guard), whose answers rip's must equal to rounding.

Figures are M plant-substeps per second of wall time, medians of ``--repeats`` rounds after
a warm-up (the kernel's compile is not timed), each round one run of every path in turn so
that a change of load hits all alike, with the ratio against the reference and against the
reference's two-core limit (half its time), and the load average. Run as ``python
bench/bench_engine.py`` (``--quick``: 1 k and 4 k plants, 3 rounds); the reference needs
numba in the bench's environment (``pip install numba``), rip does not.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import wall_times  # noqa: E402

from rip_cli.loop.integrate import COULOMB_WIDTH, DIVERGED_RATE, Stepper  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402

SAMPLES, SUBSTEPS, DT, DELAY, COULOMB_V = 1000, 4, 2e-3, 1, 0.1

try:
    import numba
except ImportError:  # the bench's own environment must have it: the reference is numba
    sys.exit("bench_engine.py needs numba for its reference kernel: pip install numba")


@numba.njit(cache=False, error_model="numpy")
def _acc(r1, r2, r3, r4, r5, r6, r7, b, ad, bd, u, coulomb_v):
    # (9-6)/(9-7) solved for the accelerations, the Coulomb term in the motor's input.
    um = u - coulomb_v * math.tanh(ad / COULOMB_WIDTH)
    s, c = math.sin(b), math.cos(b)
    sc = s * c
    m11 = r1 + r3 * s * s
    q = r2 * c
    f1 = r6 * um - ad * (r4 + 2.0 * r3 * sc * bd) - r2 * s * bd * bd
    f2 = (r3 * sc * ad) * ad - r5 * bd + r7 * s
    inv_det = 1.0 / (m11 - q * q)
    return (f1 + q * f2) * inv_det, (m11 * f2 + q * f1) * inv_det


@numba.njit(cache=False, error_model="numpy")
def reference(rho, x0, v, delay, dt, substeps, coulomb_v):
    """States (n + 1, n_plants, 4) of plants ``rho`` (n_plants, 7) from ``x0`` under the
    commands ``v`` (n, n_plants) seen ``delay`` whole samples late (0 V before), one thread."""
    n, n_plants = v.shape
    out = np.empty((n + 1, n_plants, 4))
    h = dt / substeps
    hh, h6 = 0.5 * h, h / 6.0
    for p in range(n_plants):
        r1, r2, r3, r4, r5, r6, r7 = rho[p, 0], rho[p, 1], rho[p, 2], rho[p, 3], rho[p, 4], rho[p, 5], rho[p, 6]
        a, b, ad, bd = x0[p, 0], x0[p, 1], x0[p, 2], x0[p, 3]
        out[0, p, 0], out[0, p, 1], out[0, p, 2], out[0, p, 3] = a, b, ad, bd
        for k in range(n):
            u = v[k - delay, p] if k >= delay else 0.0
            a0, b0 = a, b
            for _ in range(substeps):
                k1a, k1b = _acc(r1, r2, r3, r4, r5, r6, r7, b, ad, bd, u, coulomb_v)
                ad2, bd2 = ad + hh * k1a, bd + hh * k1b
                k2a, k2b = _acc(r1, r2, r3, r4, r5, r6, r7, b + hh * bd, ad2, bd2, u, coulomb_v)
                ad3, bd3 = ad + hh * k2a, bd + hh * k2b
                k3a, k3b = _acc(r1, r2, r3, r4, r5, r6, r7, b + hh * bd2, ad3, bd3, u, coulomb_v)
                ad4, bd4 = ad + h * k3a, bd + h * k3b
                k4a, k4b = _acc(r1, r2, r3, r4, r5, r6, r7, b + h * bd3, ad4, bd4, u, coulomb_v)
                a, b, ad, bd = (a + h6 * (ad + 2.0 * (ad2 + ad3) + ad4), b + h6 * (bd + 2.0 * (bd2 + bd3) + bd4),
                                ad + h6 * (k1a + 2.0 * (k2a + k3a) + k4a), bd + h6 * (k1b + 2.0 * (k2b + k3b) + k4b))
            if not (abs(ad) <= DIVERGED_RATE and abs(bd) <= DIVERGED_RATE):
                a, b, ad, bd = a0, b0, 0.0, 0.0
            out[k + 1, p, 0], out[k + 1, p, 1], out[k + 1, p, 2], out[k + 1, p, 3] = a, b, ad, bd
    return out


def plants(n_plants: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    rho = load_rig(ROOT / "configs/qube_servo2.yaml").plant.rho() * (1 + 0.1 * rng.uniform(-1, 1, (n_plants, 7)))
    x0 = np.column_stack([rng.normal(0, 0.2, n_plants), rng.normal(math.pi, 0.5, n_plants),
                          np.zeros(n_plants), np.zeros(n_plants)])
    v = rng.uniform(-3, 3, (SAMPLES, n_plants))
    return rho, x0, v


def rip_drive(rho, x0, v):
    return Stepper(rho, x0, DT, SUBSTEPS, delay=DELAY, coulomb_v=COULOMB_V).drive(v)


def rip_steps(rho, x0, v):
    stepper = Stepper(rho, x0, DT, SUBSTEPS, delay=DELAY, coulomb_v=COULOMB_V)
    for k in range(v.shape[0]):
        stepper.step(v[k])
    return stepper.x


def rate(n_plants: int, seconds: float) -> float:
    return n_plants * SAMPLES * SUBSTEPS / seconds / 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 k and 4 k plants, 3 repeats")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    repeats = 3 if args.quick else args.repeats
    sizes = (1000, 4000) if args.quick else (1000, 4000, 16000)
    print(f"load average {os.getloadavg()[0]:.2f} at start; {os.cpu_count()} cores; numpy {np.__version__}, "
          f"numba {numba.__version__} (the reference)")
    print(f"{'plants':>6}  {'path':<28} {'M plant-substeps/s':>18}  {'time/ref':>8}  {'time/(ref/2)':>12}  max |diff| vs ref")
    for n_plants in sizes:
        rho, x0, v = plants(n_plants)
        want = reference(rho, x0, v, DELAY, DT, SUBSTEPS, COULOMB_V)  # also the warm-up (compile)
        paths = {"reference": lambda: reference(rho, x0, v, DELAY, DT, SUBSTEPS, COULOMB_V),
                 "drive": lambda: rip_drive(rho, x0, v), "step": lambda: rip_steps(rho, x0, v)}
        errors = {"drive": float(np.abs(rip_drive(rho, x0, v) - want).max()),
                  "step": float(np.abs(rip_steps(rho, x0, v) - want[-1]).max())}
        # Interleaved, one run of each path a round: a change of load hits every path alike.
        times: dict[str, list[float]] = {name: [] for name in paths}
        for _ in range(repeats):
            for name, fn in paths.items():
                times[name] += wall_times(fn, 1)
        figures = {name: statistics.median(ts) for name, ts in times.items()}
        t_ref = figures["reference"]
        print(f"{n_plants:>6}  {'reference (numba, 1 thread)':<28} {rate(n_plants, t_ref):>18.2f}  {1.0:>8.2f}  {2.0:>12.2f}")
        for name in ("drive", "step"):
            t = figures[name]
            print(f"{'':>6}  {'rip ' + name:<28} {rate(n_plants, t):>18.2f}  {t / t_ref:>8.2f}  "
                  f"{t / (t_ref / 2):>12.2f}  {errors[name]:.1e}", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f} at the end; time/ref <= 1.2 is the target")


if __name__ == "__main__":
    main()

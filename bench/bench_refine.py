"""Output-error refinement: accuracy against the true rho, and speed against references.

Logs come from ``simulate.simulate_rig`` (open loop, quantized encoders), 20 s from the
hanging rest x0 = (0, pi, 0, 0) under the excitation below, which swings the pendulum to
about ±1.6 rad from hanging on both shipped rigs without saturating the amplifier:

    simulate.excitation("chirp", n, dt, 3.0, band=(0.2, 3.0))   # 3 V, 0.2 -> 3 Hz sweep

1. Accuracy and time on four logs: QUBE at 1 kHz / 2048 cpr and 500 Hz / 4096 cpr, SRV02
   as shipped (500 Hz / 4096 cpr, one sample of input delay) and at 1 kHz / 2048 cpr.
   rho0 is the true rho perturbed by 5-10 % (seeded) and, when ``rip_cli/identify/leastsquares.py``
   is there, also the least-squares estimate. Target: every rho within 0.2 %,
   in at most 10 s. Time is the median of several runs (process time and wall time).
2. The same fit with the initial angles held at their measured values (free_angles=False).
3. Speed against the references, in the same run, on a 5 s log (the references are too
   slow for 20 s): ours (batch Jacobian, Levenberg-Marquardt on the Schur complement)
   against SciPy's trf with its finite differences told the sparsity pattern (one residual
   evaluation per column group), and with its default dense 2-point differences (one per
   column).

Run as ``python bench/bench_refine.py [--quick]``.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import timed as run_timed  # noqa: E402

from rip_cli.identify.logs import Segment  # noqa: E402
from rip_cli.identify.refine import OutputErrorRefiner  # noqa: E402
from rip_cli.loop import simulate
from rip_cli.plant.model import RHO_NAMES  # noqa: E402
from rip_cli.plant.rig import Sensors, load_rig  # noqa: E402

EXCITATION = dict(kind="chirp", amplitude=3.0, band=(0.2, 3.0))
TARGET = 0.2e-2
CASES = [
    ("QUBE 1 kHz 2048 cpr", "configs/qube_servo2.yaml", 1e-3, 2048),
    ("QUBE 500 Hz 4096 cpr", "configs/qube_servo2.yaml", 2e-3, 4096),
    ("SRV02 as shipped (500 Hz 4096 cpr, delay 1)", "configs/srv02_rotpen.yaml", None, None),
    ("SRV02 1 kHz 2048 cpr", "configs/srv02_rotpen.yaml", 1e-3, 2048),
]


def make_log(path, dt=None, cpr=None, duration=20.0):
    """A simulated log as a Segment (voltage shifted by the rig's delay) and the true rho."""
    rig = load_rig(ROOT / path)
    if dt is not None:
        rig = dataclasses.replace(rig, sensors=Sensors(dt, cpr, cpr))
    dt = rig.sensors.sample_time
    n = simulate.n_samples(duration, dt)
    v = simulate.excitation(EXCITATION["kind"], n, dt, EXCITATION["amplitude"], band=EXCITATION["band"])
    sim = simulate.simulate_rig(rig, duration, v=v, excitation_name=EXCITATION["kind"])
    delay = rig.actuator.delay if rig.actuator else 0
    applied = np.concatenate([np.zeros(delay), sim.v])[:n]
    swing = float(np.max(np.abs(sim.beta - math.pi)))
    return Segment(dt, sim.alpha, sim.beta, applied, f"{rig.name} {duration:g} s"), rig.plant.rho(), swing


def perturbed(rho, seed=1):
    rng = np.random.default_rng(seed)
    return rho * (1 + rng.choice([-1.0, 1.0], 7) * rng.uniform(0.05, 0.10, 7))


def least_squares_start(segment):
    try:
        from rip_cli.identify.leastsquares import LeastSquaresIdentifier
    except ImportError:
        return None
    try:
        return LeastSquaresIdentifier().fit([segment]).rho_
    except Exception as exc:  # the other helper's code may be unfinished: report, go on
        print(f"    (least-squares start failed: {type(exc).__name__}: {exc})")
        return None


def timed(fn, repeats):
    result, cpu, wall = run_timed(fn, repeats)
    return result, statistics.median(cpu), statistics.median(wall)


def report(label, ref, true, cpu, wall):
    err = ref.rho_ / true - 1
    z = (ref.rho_ - true) / ref.std_
    worst = float(np.max(np.abs(err)))
    ok = worst <= TARGET and wall <= 10.0
    print(f"  {label}: {ref.windows_} windows, nfev {ref.nfev_}, njev {ref.njev_}; "
          f"median cpu {cpu:.2f} s, wall {wall:.2f} s; worst |error| {100 * worst:.4f} %  "
          f"[{'PASS' if ok else 'FAIL'} <= 0.2 %, <= 10 s]")
    print("    " + "  ".join(f"{n} {100 * e:+.4f}%" for n, e in zip(RHO_NAMES, err)))
    print("    error/std " + "  ".join(f"{v:+.2f}" for v in z))
    before, after = ref.fit_before_, ref.fit_after_
    print(f"    NRMSE alpha {before['alpha_nrmse']:.4g} -> {after['alpha_nrmse']:.4g}, "
          f"beta {before['beta_nrmse']:.4g} -> {after['beta_nrmse']:.4g}; "
          f"RMSE beta {after['beta_rmse']:.3g} rad")
    return ok


def main(quick=False):
    repeats = 1 if quick else 3
    print(f"excitation: {EXCITATION}, 20 s from (0, pi, 0, 0)")
    all_ok = True
    print("\n1. accuracy and time (window 0.5 s)")
    for label, path, dt, cpr in CASES:
        segment, true, swing = make_log(path, dt, cpr)
        print(f"{label}: {len(segment)} samples, swing up to {swing:.2f} rad from hanging")
        rho0 = perturbed(true)
        ref, cpu, wall = timed(lambda: OutputErrorRefiner().fit([segment], rho0), repeats)
        all_ok &= report("from true rho ±5-10 %", ref, true, cpu, wall)
        ls = least_squares_start(segment)
        if ls is not None:
            print("    least squares: " + "  ".join(f"{n} {100 * e:+.3f}%" for n, e in zip(RHO_NAMES, ls / true - 1)))
            ref, cpu, wall = timed(lambda: OutputErrorRefiner().fit([segment], ls), repeats)
            all_ok &= report("from the least squares", ref, true, cpu, wall)
        if label.startswith("SRV02 1 kHz"):
            ref, cpu, wall = timed(lambda: OutputErrorRefiner(free_angles=False).fit([segment], rho0), 1)
            print("\n2. initial angles held at the measured values (free_angles=False), same log")
            report("angles fixed", ref, true, cpu, wall)

    print("\n3. speed against the references, QUBE 1 kHz 2048 cpr, 5 s log, same rho0")
    segment, true, _ = make_log("configs/qube_servo2.yaml", 1e-3, 2048, duration=5.0)
    rho0 = perturbed(true)
    runs = {}
    for jacobian, reps in (("batch", max(3, repeats)), ("2-point-sparse", 1 if quick else 3), ("2-point", 1)):
        # "batch": ours (the Schur-complement Levenberg-Marquardt); the others SciPy's trf.
        solver = "schur" if jacobian == "batch" else "scipy"
        ref, cpu, wall = timed(lambda: OutputErrorRefiner(jacobian=jacobian, solver=solver).fit([segment], rho0), reps)
        err = float(np.max(np.abs(ref.rho_ / true - 1)))
        runs[jacobian] = wall
        print(f"  {jacobian:15s} median wall {wall:7.2f} s (cpu {cpu:.2f} s, {reps} run(s)), nfev {ref.nfev_}, "
              f"njev {ref.njev_}, worst |error| {100 * err:.4f} %")
    for jacobian in ("2-point-sparse", "2-point"):
        print(f"  speed-up of the batch Jacobian over {jacobian}: {runs[jacobian] / runs['batch']:.1f}x")
    print(f"\n{'ALL PASS' if all_ok else 'SOME TARGET MISSED'}")
    return 0 if all_ok else 1


if __name__ == "__main__":
    sys.exit(main(quick="--quick" in sys.argv))

"""Refinement at the scale of the issue's real data set, and against SciPy's reference.

150 experiments × 4 s at 125 Hz (75 000 samples) of the QUBE (2048 cpr), each started
mid-swing (pendulum up to ±1 rad from hanging, spinning up to ±3 rad/s), under a ±3 V
random-binary excitation, with what real logs hold: a controller on the motor about the
hanging rest (``v − K (x − x_hang)``, only ``v`` logged), 1.5 samples of input delay, and
a few dropped samples (10 samples missing at 20 places). Simulated in one batch by
``simulate.integrate_batch`` (10 substeps), quantized.

1. Scale: ``OutputErrorRefiner(feedback=K, fit_delay=True)`` on all 150 experiments, from
   the truth perturbed by ±5 %; median wall time of several runs [target ≤ 60 s on this
   2-core machine], accuracy, convergence verdict. The same without the feedback option
   (the model then lacks the controller: the issue's "without a feedback option").
2. Speed against the reference approach, in the same run, on the first 30 experiments:
   SciPy's ``least_squares`` (trf) with its 2-point finite differences told the sparsity
   pattern, against ours (batch Jacobian, Levenberg–Marquardt on the Schur complement).

The load average is printed with the figures: the cores are shared.

Run as ``python bench/bench_refine_reallogs.py [--quick]``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rip_cli import simulate  # noqa: E402
from rip_cli.feedback import Feedback  # noqa: E402
from rip_cli.logs import Segment  # noqa: E402
from rip_cli.model import RHO_NAMES  # noqa: E402
from rip_cli.refine import OutputErrorRefiner  # noqa: E402
from rip_cli.rig import Sensors, load_rig  # noqa: E402
from timing import timed  # noqa: E402

EXPERIMENTS, DURATION, DT, DELAY, DROPOUTS = 150, 4.0, 0.008, 1.5, 20
FEEDBACK = Feedback(K=[1.5, 0.0, 0.08, 0.0], about="hanging")
TARGET_S = 60.0


def make_logs(rig, count=EXPERIMENTS, seed=0):
    n = simulate.n_samples(DURATION, DT)
    rng = np.random.default_rng(seed)
    v = np.stack([simulate.excitation("prbs", n, DT, 3.0, seed=i, band=(0.5, 4.0)) for i in range(count)], axis=1)
    x0 = np.column_stack([np.zeros(count), math.pi + rng.uniform(-1, 1, count), np.zeros(count),
                          rng.uniform(-3, 3, count)])
    x = simulate.integrate_batch(rig.plant.rho(), x0, v[:-1], DT, 10, delay=DELAY, history=np.zeros(3),
                                 feedback=FEEDBACK)
    step = 2 * math.pi / 2048
    angles = np.round(x[:, :, :2] / step) * step
    logs = [Segment(DT, angles[:, i, 0], angles[:, i, 1], v[:, i], f"run{i:03d}.csv") for i in range(count)]
    for j, i in enumerate(rng.choice(count, min(DROPOUTS, count), replace=False)):
        seg, at = logs[i], int(rng.integers(50, n - 60))
        keep = np.r_[0:at, at + 10:n]
        logs[i] = Segment(DT, seg.alpha[keep], seg.beta[keep], seg.v[keep], seg.name)
    return logs


def load():
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def run(label, make, logs, rho0, true, repeats):
    fit, cpu, wall = timed(lambda: make().fit(logs, rho0), repeats)
    err = fit.rho_ / true - 1
    print(f"  {label}: {fit.windows_} windows, nfev {fit.nfev_}, njev {fit.njev_}, {fit.verdict_}; "
          f"median wall {statistics.median(wall):.1f} s (cpu {statistics.median(cpu):.1f} s, {repeats} run(s)); {load()}")
    print("    " + "  ".join(f"{n} {100 * e:+.3f}%" for n, e in zip(RHO_NAMES, err)))
    extra = f", delay {fit.delay_:.3f} ± {fit.delay_std_:.3f} samples" if fit.delay_std_ is not None else ""
    print(f"    fit RMSE alpha {fit.fit_after_['alpha_rmse']:.4g}, beta {fit.fit_after_['beta_rmse']:.4g} rad; "
          f"trimmed windows {len(fit.trimmed_)}{extra}")
    return fit, statistics.median(wall)


def main(quick=False):
    repeats = 1 if quick else 3
    rig = load_rig(ROOT / "configs/qube_servo2.yaml")
    rig = dataclasses.replace(rig, sensors=Sensors(DT, 2048, 2048))
    true = rig.plant.rho()
    rho0 = true * (1 + 0.05 * np.array([1, -1, 1, -1, 1, -1, 1]))
    logs = make_logs(rig)
    samples = sum(len(s) for s in logs)
    print(f"{len(logs)} experiments, {samples} samples at {1 / DT:g} Hz; hidden controller K {FEEDBACK.K.tolist()} "
          f"about hanging, input delay {DELAY} samples, {DROPOUTS} dropouts; {load()}")

    print("\n1. scale (window 0.5 s)")
    known = lambda: OutputErrorRefiner(feedback=FEEDBACK, fit_delay=True)  # noqa: E731
    fit, wall = run("known feedback, delay estimated", known, logs, rho0, true, repeats)
    ok = wall <= TARGET_S and fit.converged_ and abs(fit.delay_ - DELAY) < 0.1
    print(f"    [{'PASS' if ok else 'FAIL'} <= {TARGET_S:g} s, converged, delay within 0.1 sample]")
    run("no feedback option (model lacks the controller), delay estimated",
        lambda: OutputErrorRefiner(fit_delay=True), logs, rho0, true, 1)

    print("\n2. against SciPy's 2-point sparse Jacobian, first 30 experiments, known feedback, delay fixed")
    subset = logs[:30]
    ours_fit, ours = run("ours (batch Jacobian, Schur LM)",
                         lambda: OutputErrorRefiner(feedback=FEEDBACK, delay=DELAY), subset, rho0, true, repeats)
    ref_fit, ref = run("scipy trf, 2-point sparse",
                       lambda: OutputErrorRefiner(feedback=FEEDBACK, delay=DELAY, solver="scipy",
                                                  jacobian="2-point-sparse"), subset, rho0, true, 1)
    print(f"  ratio (scipy 2-point sparse / ours): {ref / ours:.1f}x; {load()}")
    print(f"\n{'ALL PASS' if ok else 'TARGET MISSED'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(quick="--quick" in sys.argv))

"""Refinement at the scale of a real lab data set (150 × 4 s), and against SciPy's reference.

150 experiments × 4 s at 125 Hz (75 000 samples) of the QUBE (2048 cpr), each started
mid-swing (``simulate.random_state``), under a ±3 V random-binary excitation, with what
real logs hold: a controller on the motor about the hanging rest (``v − K (x̂ − x_hang)``
on its readings and 8 Hz filtered-difference velocities, only ``v`` logged), 1.5 samples
of input delay, and a few dropped samples (5–12 samples missing in 20 experiments).
Simulated in one batch through rip's closed loop (``tests/reallogs.py``).

1. Scale: ``OutputErrorRefiner(feedback=K, fit_delay=True)`` on all 150 experiments, from
   the truth perturbed by ±5 %; median wall time of several runs [target ≤ 60 s on this
   2-core machine], accuracy, convergence verdict. The same without the feedback option
   (the model then lacks the controller).
2. Speed against the reference approach, in the same run, on the first 30 experiments:
   SciPy's ``least_squares`` (trf) with its 2-point finite differences told the sparsity
   pattern, against ours (batch Jacobian, Levenberg–Marquardt on the Schur complement).

The load average is printed with the figures: the cores are shared.

Run as ``python bench/bench_refine_reallogs.py [--quick]``.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import timed  # noqa: E402

from rip_cli.identify.logs import Segment  # noqa: E402
from rip_cli.identify.refine import OutputErrorRefiner  # noqa: E402
from rip_cli.loop import simulate
from rip_cli.loop.feedback import LinearLaw  # noqa: E402
from rip_cli.plant.model import RHO_NAMES  # noqa: E402
from rip_cli.plant.rig import Sensors, load_rig  # noqa: E402
from tests.reallogs import experiments  # noqa: E402

EXPERIMENTS, DURATION, DT, DELAY, DROPOUTS = 150, 4.0, 0.008, 1.5, 20
FEEDBACK = LinearLaw.from_feedback(K=[1.5, 0.0, 0.08, 0.0], about="hanging")
TARGET_S = 60.0


def make_logs(rig, count=EXPERIMENTS, seed=0):
    """The experiments through rip's closed loop (``tests/reallogs.py``): the controller acts
    on its quantized readings and filtered-difference velocities, as on the rig."""
    n = simulate.n_samples(DURATION, DT)
    gaps = np.zeros(count, int)
    gaps[np.random.default_rng(seed).choice(count, min(DROPOUTS, count), replace=False)] = 1
    sims = experiments(rig, count, hidden=FEEDBACK, dropouts=gaps, input_delay=DELAY, amplitude=3.0, seed0=seed)
    return [Segment(DT, e.alpha[:n], e.beta[:n], e.v[:n], f"run{i:03d}.csv") for i, e in enumerate(sims)]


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
    for warning in fit.warnings_:
        if "its bound" in warning:
            print(f"    warning: {warning}")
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
    # The model then lacks the controller: the delay is a knob the fit uses against that
    # misfit, not an estimate of the rig's (it may stop at a bound; the refiner says so).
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

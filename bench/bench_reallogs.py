"""Least squares on stand-ins for real QUBE logs taken under a controller: recovery and speed.

The data: 150 experiments of 4 s at 125 Hz (74 k samples), 2048-count encoders, a ±7 V
random binary excitation, a stabilising LQR about the hanging position acting on the
motor (v0 = 0.3 V) with only the excitation logged, starts mid-swing, one dropout of 5–12
samples per experiment — simulated as one batch through rip's closed loop
(``tests/reallogs.py``), written to CSV and read back.

Figures, each against the reference approach (the plain least squares, which sees no
controller):

1. recovery: the largest relative error of the identifiable quantities (rho with
   ``rho4_eff = rho4 + rho6 k3``, and k1, k2, k4) for the plain fit, the known feedback
   (``--feedback``) and the estimated one (``--estimate-feedback``), all with
   ``--v-max 10``; the pendulum zero offset found;
2. speed: median wall time of ``identify()`` (dropout split, advice, the fit), and the
   ratio against the plain fit.

Run as ``python bench/bench_reallogs.py`` (about a minute on a loaded 2-core machine);
``--quick`` for 50 experiments and one repeat.
"""

from __future__ import annotations

import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from timing import timed  # noqa: E402

from rip_cli.identify.logs import read_log  # noqa: E402
from rip_cli.identify.pipeline import IdentifySettings, identify  # noqa: E402
from rip_cli.loop.feedback import LinearLaw  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402
from tests.reallogs import at_rate, experiments, hanging_lqr, log_bytes  # noqa: E402


def main(quick: bool = False) -> None:
    count, repeats = (50, 1) if quick else (150, 3)
    rig = at_rate(load_rig(ROOT / "configs" / "qube_servo2.yaml"))
    rho = rig.plant.rho()
    hidden = LinearLaw.from_feedback(hanging_lqr(rho), about="hanging", v0=0.3)
    segs = read_log(log_bytes(experiments(rig, count, hidden=hidden, dropouts=1)), "log stand-in.csv")
    samples = sum(len(s) for s in segs)
    print(f"stand-in: {count} experiments, {samples} samples, load average {os.getloadavg()[0]:.1f}")
    truth = rho.copy()
    truth[3] += rho[5] * hidden.K[2]
    cases = {
        "plain (reference)": (IdentifySettings(), None),
        "known feedback": (IdentifySettings(v_max=10.0), hidden),
        "estimated feedback": (IdentifySettings(estimate_feedback=True, feedback_about="hanging", v_max=10.0), None),
    }
    walls = {}
    for name, (settings, feedback) in cases.items():
        found, _, wall = timed(lambda: identify(segs, settings, controller=feedback), repeats)
        walls[name] = statistics.median(wall)
        if name == "known feedback":
            error = np.abs(found.rho - rho) / rho
        else:
            error = np.abs(found.rho - truth) / truth
        line = f"{name:20s} max |rho error| {100 * error.max():8.3f} %  (rho{int(np.argmax(error)) + 1})"
        fb = found.feedback
        if fb is not None and fb.estimated:
            k_error = np.abs(fb.K[[0, 1, 3]] - hidden.K[[0, 1, 3]]) / np.abs(hidden.K[[0, 1, 3]])
            line += f", max |k error| {100 * k_error.max():.3f} %, v0 {fb.v0:.4f} V (true 0.3)"
        offset = found.beta_offset
        line += f", beta offset {1e3 * offset['value']:+.3f} ± {1e3 * offset['std']:.3f} mrad"
        line += f", wall {walls[name]:.2f} s (median of {repeats})"
        print(line)
    base = walls["plain (reference)"]
    for name in ("known feedback", "estimated feedback"):
        print(f"ratio {name} / plain: {walls[name] / base:.2f}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)

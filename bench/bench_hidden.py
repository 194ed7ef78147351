"""The hidden controller estimated whole: the simulated case of ``tests/hidden_case.py``.

12 hanging-side runs × 4 s at 250 Hz, 2048-count encoders, random starts, two bursts of
dropped samples per run, a hidden LQR ``K = [5, -1, 0.4, -0.2]`` about the hanging rest whose
rates go through a backward-Euler 50 rad/s filter (pole 1/1.2, the matched 7.25 Hz), half a
sample of input delay, only the excitation logged (rip's own closed loop, as ``rip simulate
--hidden-gains`` runs it).

In the same run, from the same least squares (``--estimate-feedback --feedback-about hanging
--v-max 10``, its own search of the pole, k3 folded into rho4):

* reference: the refinement with the least squares' controller held (rip before the joint
  estimate: ``fit_feedback=False``);
* joint: the refinement estimating the controller's gains, offset and pole with rho and the
  delay (``fit_feedback=True``, what ``identify --estimate-feedback --refine`` runs).

Printed: each rho's error, the pole's, k3's and the delay's, convergence, median wall time of
the refinement and of the whole ``identify`` call, their ratio to the reference, and the load
average (the cores are shared). Targets (docs/contract.md, "closed-loop logs"): every rho but
rho4 within 1 %, the pole within 2 %.

Run as ``python bench/bench_hidden.py [--quick]``.
"""

from __future__ import annotations

import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import timed  # noqa: E402

from rip_cli.core.checks import spans_window  # noqa: E402
from rip_cli.core.defaults import REFINE_WINDOW_S  # noqa: E402
from rip_cli.identify.logs import read_log  # noqa: E402
from rip_cli.identify.pipeline import IdentifySettings, identify, split_logs  # noqa: E402
from rip_cli.identify.refine import OutputErrorRefiner  # noqa: E402
from rip_cli.plant.model import RHO_NAMES  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402
from tests.hidden_case import CUTOFF_HZ, DELAY, POLE, V_MAX, K, hidden_logs  # noqa: E402

CONFIG = ROOT / "configs" / "qube_servo2.yaml"
SETTINGS = dict(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX)


def load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def refine(ls, segments, fit_feedback: bool) -> OutputErrorRefiner:
    """The pipeline's refinement of ``ls`` (its options), with or without the controller's globals."""
    used = [seg for seg in segments if seg.name in set(ls.segments_) and spans_window(len(seg), REFINE_WINDOW_S, seg.dt)]
    return OutputErrorRefiner(
        fit_delay=True, feedback=ls.feedback_, v_max=ls.v_max, velocity_cutoff=ls.velocity_cutoff,
        beta_offset=(ls.beta_offset_ or 0.0) if ls.beta_offset_corrected_ else 0.0, fit_feedback=fit_feedback,
    ).fit(used, ls.rho_)


def report(name: str, ref: OutputErrorRefiner, true: np.ndarray, wall: list) -> float:
    error = 100 * (ref.rho_ / true - 1)
    worst = max(abs(e) for i, e in enumerate(error) if i != 3)
    print(f"{name}: median wall {statistics.median(wall):.2f} s ({len(wall)} run(s)); {ref.verdict_}, "
          f"nfev {ref.nfev_}, {ref.windows_} windows")
    print("    rho error %: " + ", ".join(f"{n} {e:+.3f}" for n, e in zip(RHO_NAMES, error))
          + f"; worst but rho4 {worst:.3f} %")
    fb = ref.feedback_ if ref.feedback_ is not None else ref.feedback
    pole = ref.pole_ if ref.pole_ is not None else np.exp(-2 * np.pi * ref.velocity_cutoff * 0.004)
    print(f"    pole {pole:.5f} (true {POLE:.5f}, {100 * (pole / POLE - 1):+.2f} %), "
          f"k3 {fb.K[2]:.4f} (true {K[2]}), K {np.round(fb.K, 4).tolist()}, "
          f"delay {ref.delay_:.3f} ± {ref.delay_std_:.3f} (true {DELAY})")
    return worst


def main(quick: bool = False) -> None:
    repeats = 1 if quick else 3
    rig, data = hidden_logs(load_rig(CONFIG))
    segments = read_log(data, "hidden.csv")
    true = rig.plant.rho()
    print(f"# hidden controller estimated whole: 12 runs x 4 s at 250 Hz, K {list(K)}, pole {POLE:.5f} "
          f"({CUTOFF_HZ:.3f} Hz matched), delay {DELAY} samples; {load()}")
    ls = identify(segments, IdentifySettings(**SETTINGS)).least_squares
    pieces = split_logs(segments)[0]  # as identify reads them: split at the dropped samples
    print(f"least squares: cut-off {ls.velocity_cutoff:.3f} Hz (true {CUTOFF_HZ:.3f}), K "
          f"{np.round(ls.feedback_.K, 4).tolist()} (k3 folded into rho4 = {ls.rho_[3]:.3f}; true rho4 {true[3]:.3f})")
    held, _, wall_held = timed(lambda: refine(ls, pieces, False), repeats)
    report("reference (controller held at the least squares')", held, true, wall_held)
    joint, _, wall_joint = timed(lambda: refine(ls, pieces, True), repeats)
    worst = report("joint (controller estimated with rho and the delay)", joint, true, wall_joint)
    ratio = statistics.median(wall_joint) / statistics.median(wall_held)
    print(f"ratio joint / reference refinement wall: {ratio:.2f}; {load()}")
    _, _, wall = timed(lambda: identify(segments, IdentifySettings(**SETTINGS, refine=True, refine_delay=True)), repeats)
    print(f"identify --estimate-feedback --refine --refine-delay (the whole call): median wall "
          f"{statistics.median(wall):.2f} s ({repeats} run(s)); {load()}")
    pole_error = abs(joint.pole_ / POLE - 1)
    ok = worst < 1.0 and pole_error < 0.02 and joint.converged_
    print(("PASS" if ok else "FAIL") + f": every rho but rho4 within 1 % ({worst:.3f} %), pole within 2 % "
          f"({100 * pole_error:.3f} %), converged {joint.converged_}")


if __name__ == "__main__":
    main(quick="--quick" in sys.argv[1:])

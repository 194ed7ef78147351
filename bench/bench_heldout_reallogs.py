"""Held-out logs, run as a user runs it: ``rip identify`` on a lab's folder of logs.

The real data set (200 QUBE-Servo 2 experiments of 4 s at 125 Hz) is not ours, so this is
its closest stand-in (``tests/reallogs.py``): 2048-count encoders, a ±7 V random binary
excitation, a stabilising LQR about the hanging position acting on the motor with only
the excitation logged (clamped at the amplifier's 10 V), 47 dropouts of 5–12 samples in
27 experiments, an input delay of 1.5 samples, starts mid-swing (the pendulum often
going over the top), Coulomb friction on the arm (2 mN m, about 0.4 V of motor input) —
and a rig that is not its datasheet: the truth has 8 % more arm inertia, 4 % more
pendulum inertia, 1.6× the arm and pendulum damping, a 5 % weaker motor and 5 % more
resistance than ``configs/qube_servo2.yaml``. One CSV per experiment as a lab logger
writes it (Quanser's column names, raw counts, the pendulum zeroed hanging, a units row).

150 experiments are fitted and 50 held out, through the command line:

(a) ``rip identify train/*.csv LAB --refine --refine-delay --validate held/ --validate-window
    0.256 --compare configs/qube_servo2.yaml`` — no feedback option;
(b) the same with ``--estimate-feedback --feedback-about hanging --v-max 10`` — what (a)'s
    warnings advise.

Scored as ``identify --validate`` scores (docs/contract.md, rip identify): RMS error of beta predicted by a free run of the model
over the 0.256 s windows of the held-out experiments, each window started from the
measured state (angles as read, velocities fitted to the window's head), with the
identified inner loop when there is one (``validation.beta_rmse``); the datasheet
(the rig file's nominal model) on the same windows (``compare.validation.beta_rmse``).
For scale, also the true plant with and without its controller (core ``validate``).

Prints the wall time of each ``rip identify`` [target ≤ 60 s on this 2-core machine],
the held-out errors and the load average; with ``--repeats N`` the median wall time.
The shape sought is checked: (a) physical, converged and better than the datasheet;
(b) much better (at most half the datasheet's error). The thresholds aimed at on the
real logs (≤ 0.26 rad, ≤ 0.08 rad) are printed beside them, for reference only: this
stand-in is easier than the real rig.

Run as ``python bench/bench_heldout_reallogs.py [--repeats N] [--keep DIR]``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rip_cli.loop.feedback import LinearLaw  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402
from tests.reallogs import LAB_OPTIONS, at_rate, experiments, hanging_lqr, write_lab_logs  # noqa: E402

RIG = ROOT / "configs" / "qube_servo2.yaml"
EXPERIMENTS, HELD_OUT = 200, 50
DROPOUTS, DROPOUT_EXPERIMENTS = 47, 27
INPUT_DELAY = 1.5
COULOMB_NM = 2e-3
V_MAX = 10.0
WINDOW_S = 0.256
TARGET_S = 60.0
#: The thresholds aimed at on the real logs, printed for reference.
REAL_LOG_LIMITS = {"a": 0.26, "b": 0.08}


def true_rig(rig):
    """The rig the stand-in logs come from: not the datasheet (see the module notes)."""
    p = rig.plant
    plant = dataclasses.replace(p, J0=1.08 * p.J0, J1=1.04 * p.J1, C0=1.6 * p.C0, C1=1.6 * p.C1,
                                k=0.95 * p.k, R=1.05 * p.R)
    return dataclasses.replace(rig, plant=plant)


def dropout_counts(count=EXPERIMENTS, total=DROPOUTS, spread=DROPOUT_EXPERIMENTS, seed=9):
    """Gaps per experiment: ``total`` of them in ``spread`` experiments (two or one each)."""
    gaps = np.zeros(count, int)
    chosen = np.random.default_rng(seed).choice(count, spread, replace=False)
    twos = total - spread
    gaps[chosen[:twos]], gaps[chosen[twos:]] = 2, 1
    return gaps


def make_logs(folder: Path, count=EXPERIMENTS, held=HELD_OUT, seed0=0):
    """Write the stand-in logs into ``folder/train`` and ``folder/held``; return the truth."""
    rig = true_rig(at_rate(load_rig(RIG)))
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    sims = experiments(rig, count, hidden=hidden, dropouts=dropout_counts(count), coulomb=COULOMB_NM,
                       input_delay=INPUT_DELAY, seed0=seed0)
    for name, part in (("train", sims[:count - held]), ("held", sims[count - held:])):
        (folder / name).mkdir(parents=True, exist_ok=True)
        write_lab_logs(part, folder / name)
    # Over the top: beta (0 upright, pi hanging) passes a multiple of 2 pi.
    over = sum(np.ptp(np.floor(s.x[:, 1] / (2 * np.pi))) > 0 for s in sims)
    return rig, hidden, over


def load() -> str:
    return "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


#: CPU time [s] (user + system) of each ``rip identify`` run, in order.
CPU: list[float] = []


def rip_identify(folder: Path, extra: list[str], repeats: int):
    """Run ``rip identify`` on ``folder``'s logs; its JSON and the wall times [s]."""
    train = sorted(str(p) for p in (folder / "train").glob("*.csv"))
    command = [str(Path(sys.executable).parent / "rip"), "identify", *train, *LAB_OPTIONS, "--refine", "--refine-delay",
               "--validate", str(folder / "held"), "--validate-window", f"{WINDOW_S:g}", "--compare", str(RIG),
               "--json", "-o", str(folder / "rho.npz"), *extra]
    walls, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(command, capture_output=True, text=True, cwd=ROOT)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        # On a shared machine the wall mostly measures the wait for a core: the child's own CPU too.
        CPU.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
        if done.returncode != 0:
            raise SystemExit(f"rip identify failed ({done.returncode}): {done.stderr.strip()[-2000:]}")
        result = json.loads(done.stdout)
    return result, walls


def truth_scores(folder: Path, rig, hidden):
    """Held-out beta error of the true plant without and with its controller (core ``validate``)."""
    from rip_cli.identify.logs import LogOptions, read_log, split_at_dropouts
    from rip_cli.identify.prediction import validate

    options = LogOptions(time_col="time", alpha_col="theta", beta_col="alpha", v_col="vm", alpha_cpr=2048,
                         beta_cpr=2048, beta_offset=np.pi).check()
    segments = []
    for path in sorted((folder / "held").glob("*.csv")):
        segments += read_log(path.read_bytes(), str(path), options)
    segments = [s for s in split_at_dropouts(segments)[0] if (len(s) - 1) * s.dt >= WINDOW_S]
    rho = rig.plant.rho()
    plain = validate(rho, segments, WINDOW_S, delay=INPUT_DELAY)
    looped = validate(rho, segments, WINDOW_S, delay=INPUT_DELAY, feedback=hidden, v_max=V_MAX)
    return float(plain.pooled_rmse[1]), float(looped.pooled_rmse[1])


def main(argv: list[str]) -> int:
    repeats = int(argv[argv.index("--repeats") + 1]) if "--repeats" in argv else 1
    keep = Path(argv[argv.index("--keep") + 1]) if "--keep" in argv else None
    with tempfile.TemporaryDirectory() as tmp:
        folder = keep or Path(tmp)
        rig, hidden, over = make_logs(folder)
        print(f"stand-in: {EXPERIMENTS} experiments x 4 s at 125 Hz ({EXPERIMENTS - HELD_OUT} fitted, {HELD_OUT} held "
              f"out), {DROPOUTS} dropouts in {DROPOUT_EXPERIMENTS} experiments, input delay {INPUT_DELAY} samples, "
              f"Coulomb {1e3 * COULOMB_NM:g} mN m, hidden LQR about hanging K {np.round(hidden.K, 3).tolist()}, "
              f"{over} experiments going over the top; {load()}")
        cases = {
            "a": ("no feedback option", []),
            "b": ("--estimate-feedback", ["--estimate-feedback", "--feedback-about", "hanging", "--v-max", f"{V_MAX:g}"]),
        }
        if "--case" in argv:  # one case alone (e.g. ``--case b``)
            cases = {key: cases[key] for key in argv[argv.index("--case") + 1].split(",")}
        found, ok = {}, True
        for key, (label, extra) in cases.items():
            result, walls = rip_identify(folder, extra, repeats)
            wall = statistics.median(walls)
            refine, val = result["refine"], result["validation"]
            datasheet = result["compare"]["validation"]["beta_rmse"]
            found[key] = (result, wall)
            delay = result.get("delay") or {}
            print(f"\n({key}) {label}: wall {wall:.1f} s (median of {len(walls)}: "
                  f"{', '.join(f'{w:.1f}' for w in walls)}); CPU {statistics.median(CPU[-len(walls):]):.1f} s; {load()}")
            print(f"    refine: {refine['verdict']}, nfev {refine['nfev']}, {refine['windows']} windows, "
                  f"delay {delay.get('samples', float('nan')):.3f} ± {delay.get('std', float('nan')):.3f} samples "
                  f"(true {INPUT_DELAY}); physical: {result['consistent']}")
            print(f"    held-out beta error {val['beta_rmse']:.4f} rad over {val['windows']} windows of "
                  f"{val['window_s']:g} s (alpha {val['alpha_rmse']:.4f}); datasheet {datasheet:.4f} rad; "
                  f"aimed at on the real logs {REAL_LOG_LIMITS[key]:g} rad")
            feedback = result.get("feedback")
            if feedback is not None:
                print(f"    feedback ({feedback.get('source', 'least-squares')}): K {feedback['K']}, cut-off "
                      f"{feedback['velocity_cutoff_hz']:.4g} Hz")
            ok &= wall <= TARGET_S and result["consistent"] and refine["converged"]
            if key == "a":
                ok &= val["beta_rmse"] < datasheet
            else:
                ok &= val["beta_rmse"] <= 0.5 * datasheet
        plain, looped = truth_scores(folder, rig, hidden)
        print(f"\nfor scale: the true plant without its controller {plain:.4f} rad, with it {looped:.4f} rad")
        print(f"\n{'ALL PASS' if ok else 'FAIL'}: each <= {TARGET_S:g} s, physical and converged; (a) better than the "
              "datasheet, (b) at most half its error; " + load())
        return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

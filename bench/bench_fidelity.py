"""What limits the closed-loop prediction on the real balancing logs: effects beyond the seed's seven rho.

DECAR's 31 QUBE-Servo 2 runs (``shared/realdata/qube2_decar_upright/controller_20230915/``, a PD
balancing the pendulum under an excitation) are split as ``rip identify --hold-out every:K`` splits
them (the K-th, 2K-th, … run held out; K = 4: 24 fitted, 7 held out). The runs of the lab's *other*
controller are not on this machine: every figure here is on the shipped runs' own held-out part,
under the same controller as the fit.

Rows, each fitted on the fitted runs' 2 s windows (from t = 4 s) by closed-loop replay, the lab's PD
acting on the simulated angles with the logged references and feedforward
(``bench/fidelity_effects.py``), and scored on the held-out runs' windows by the same replay
(``fit = 100 (1 - |y_sim - y| / |y - mean y|)``, :func:`rip_cli.identify.replay.replay_fit`):

* ``datasheet``: the rig file's physical rho, nothing fitted;
* ``rip identify --refine``: the command as shipped (``--controller --compare --refine --hold-out``:
  seven rho and one pendulum offset for all runs), its own held-out figures beside this bench's
  scoring of its model (they must agree);
* ``rip identify's model, quantized reading``: the same model, the law reading whole encoder
  counts of the simulated angles (no parameter, not refitted);
* ``rip identify's model, each run's zero``: the same rho, each run's pendulum zero offset read
  from its own first 4 s (balancing only, before the first scored window; ``log_zeros``) in place
  of the one offset (not refitted);
* ``seed, replay-fitted``: the seven rho and the offset refitted by this bench's replay (the same
  structure, the same fit as every row below: what the structure itself reaches);
* ``+ Coulomb``, ``+ lag``, ``+ delay``, ``+ all three``: effects more (arm dry friction [V], a
  first-order lag of the motor's voltage [ms], a fractional input delay [samples]);
* ``+ arm spring``: a torque restoring the arm to its start [V/rad] (the ``a31``, ``a41`` of the
  free linear plant, which (9-18) holds at zero);
* ``... + each run's zero``: the same fits with each run's zero (fitted and held-out runs alike);
* ``free linear plant``: A's rows 3 and 4 and B's, ten numbers, and the offset, started from the
  seed's linearization.

Also printed: the ceiling the encoders put on the measure (a perfect model still misses the logged
angles by their quantization, ``q / sqrt(12)``). Run as
``nice -n 10 python bench/bench_fidelity.py [--every K] [--runs N] [--max-nfev N] [--data DIR]``.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fidelity_effects import ReplayWindows, fit_replay, log_zeros, simulate_effects, simulate_linear

from rip_cli.identify.files import controller_log_options, read_controller_log
from rip_cli.identify.logs import LogOptions
from rip_cli.loop.controller_file import load_controller
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.linearize import state_matrices
from rip_cli.plant.rig import load_rig

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "realdata" / "qube2_decar_upright" / "controller_20230915"
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
RIG = ROOT / "configs" / "qube_servo2.yaml"
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]
WINDOW = 2.0

#: Each effect: its start, typical size (the fit's scale) and bounds.
OFFSET_SCALE, OFFSET_BOUND = 1e-3, 0.1
#: Parts of a window [s] over which the error's growth is shown.
PARTS = ((0.0, 0.05), (0.05, 0.25), (0.25, 0.5), (0.5, 1.0), (1.0, 2.0))
EFFECT_START = {"spring_v": (0.1, 0.1, -5.0, 5.0), "coulomb_v": (0.1, 0.1, 0.0, 5.0),
                 "lag_ms": (1.0, 1.0, 0.0, 50.0), "delay": (0.3, 0.3, 0.0, 2.9)}


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def read_runs(paths, spec):
    options = controller_log_options(LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input"), spec)
    segments = []
    for path in paths:
        segments += read_controller_log(gzip.decompress(path.read_bytes()), f"log {path}", options, spec)
    return segments


def identify_as_shipped(paths, every: int) -> tuple[dict, float]:
    """``rip identify`` of the runs with ``--hold-out every:K``, as a lab runs it: its JSON and wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "rip_cli", "identify", *map(str, paths), *READ, "--controller",
                               str(CONTROLLER), "--refine", "--compare", str(RIG), "--hold-out", f"every:{every}",
                               "--validate-window", str(WINDOW), "--json", "-o", str(Path(tmp) / "rho.npz")],
                              capture_output=True, text=True, cwd=ROOT)
        wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"rip identify exited {done.returncode}: {done.stderr[-2000:]}")
    return json.loads(done.stdout), wall


def effect_model(names, quantized: bool = False):
    """``simulate(theta, win)`` of the seed's rho, the pendulum's offset, then the effects ``names``."""
    def simulate(theta, win):
        theta = np.atleast_2d(theta)
        extra = {name: theta[:, 8 + i] for i, name in enumerate(names)}
        return simulate_effects(theta[:, :7], win, beta_offset=theta[:, 7], quantized=quantized, **extra)
    return simulate


def fit_row(label, names, rho0, offset0, fitted, held, max_nfev, quantized=False):
    """One model fitted by replay on ``fitted`` from rip's ``rho0`` and ``offset0``, scored on ``held``."""
    start = [EFFECT_START[n] for n in names]
    theta0 = np.concatenate([rho0, [offset0], [s[0] for s in start]])
    scale = np.concatenate([np.abs(rho0), [OFFSET_SCALE], [s[1] for s in start]])
    lower = np.concatenate([np.full(7, 1e-6), [-OFFSET_BOUND], [s[2] for s in start]])
    upper = np.concatenate([np.full(7, np.inf), [OFFSET_BOUND], [s[3] for s in start]])
    simulate = effect_model(names, quantized)
    t0 = time.perf_counter()
    result = fit_replay(simulate, theta0, fitted, lower=lower, upper=upper, scale=scale, max_nfev=max_nfev)
    wall = time.perf_counter() - t0
    score = held.score(simulate(result.theta[None], held)[0])
    extra = ", ".join(f"{n} {v:.4g}" for n, v in zip(("beta_offset", *names), result.theta[7:], strict=True))
    count = theta0.size if not np.any(fitted.zero) else f"{theta0.size} + 1 a run"
    return (label, count, result.fit, score, result, wall, extra)


def fit_linear(rho0, offset0, fitted, held, max_nfev, label="free linear plant"):
    """The free linear plant (ten numbers and the offset) fitted by replay from ``rho0``'s linearization."""
    A, B = state_matrices(rho0)
    theta0 = np.concatenate([A[2], A[3], B[2:, 0], [offset0]])
    scale = np.where(np.abs(theta0) > 0, np.abs(theta0), 1.0)
    scale[10] = OFFSET_SCALE

    def simulate(theta, win):
        theta = np.atleast_2d(theta)
        return simulate_linear(theta[:, :10], win, beta_offset=theta[:, 10])

    t0 = time.perf_counter()
    result = fit_replay(simulate, theta0, fitted, scale=scale, max_nfev=max_nfev)
    wall = time.perf_counter() - t0
    score = held.score(simulate(result.theta[None], held)[0])
    if np.any(fitted.zero):
        label_count: int | str = f"{theta0.size} + 1 a run"
    else:
        label_count = theta0.size
    extra = "A3 " + np.array2string(result.theta[:4], precision=3) + ", A4 " + \
        np.array2string(result.theta[4:8], precision=3) + f", b {result.theta[8]:.4g} {result.theta[9]:.4g}" + \
        f", beta_offset {result.theta[10]:.4g}"
    return (label, label_count, result.fit, score, result, wall, extra)


def print_table(rows) -> None:
    """The rows as a Markdown table."""
    print("\n| model | parameters | fitted alpha % | fitted beta % | held-out alpha % | held-out beta % | "
          "evaluations | wall s | fitted values |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, count, fit_in, fit_out, result, wall, extra in rows:
        evals = "" if result is None else f"{result.nfev}{'' if result.converged else ' (not converged)'}"
        if result is None or label.startswith("free linear plant"):
            values = extra
        else:
            values = "rho " + " ".join(f"{v:.4g}" for v in result.theta[:7]) + f"; {extra}"
        print(f"| {label} | {count} | {fit_in[0]:.1f} | {fit_in[1]:.1f} | {fit_out[0]:.1f} | {fit_out[1]:.1f} | "
              f"{evals} | {wall:.0f} | {values} |")


def print_growth(rho, offset, held) -> None:
    """Where ``rho`` misses the held-out windows: the RMS error by time into the window."""
    predicted = simulate_effects(rho, held, beta_offset=offset)[0]
    print("\nwhere rip identify's model misses the held-out windows, RMS error [mrad] by time into the window:")
    for first, last in PARTS:
        part = slice(int(round(first / held.dt)), int(round(last / held.dt)))
        rms = 1e3 * np.sqrt(np.mean((predicted[:, part] - held.y[:, part]) ** 2, axis=(0, 1)))
        print(f"  {first:g}-{last:g} s: alpha {rms[0]:.1f}, beta {rms[1]:.2f}")
    print(f"  (spread |y - mean y|: alpha {1e3 * held.spread[0]:.1f}, beta {1e3 * held.spread[1]:.2f}; "
          f"an encoder count {1e3 * held.step[0]:.2f})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--every", type=int, default=4, help="hold out every K-th run (rip identify --hold-out every:K)")
    parser.add_argument("--runs", type=int, default=None, help="only the first N runs (default all)")
    parser.add_argument("--max-nfev", type=int, default=15, help="most cost evaluations per replay fit")
    parser.add_argument("--data", type=Path, default=DATA, help="folder of the 31 runs (*.csv.gz)")
    args = parser.parse_args()
    paths = sorted(args.data.glob("*.csv.gz"))[: args.runs]
    if not paths:
        print(f"no runs in {args.data}: give --data FOLDER", file=sys.stderr)
        return 1
    print(f"{len(paths)} runs in {args.data}; held out every {args.every}-th; load average {load_average()}")
    spec = load_controller(CONTROLLER)
    law = LinearLaw.from_spec(spec)
    segments = read_runs(paths, spec)
    fitted_runs = [s for i, s in enumerate(segments) if (i + 1) % args.every != 0]
    held_runs = [s for i, s in enumerate(segments) if (i + 1) % args.every == 0]
    fitted, held = ReplayWindows.cut(fitted_runs, law, WINDOW), ReplayWindows.cut(held_runs, law, WINDOW)
    print(f"{len(fitted_runs)} runs fitted ({fitted.count} windows of {WINDOW:g} s), {len(held_runs)} held out "
          f"({held.count} windows)")
    ceiling = 100.0 * (1.0 - held.step / np.sqrt(12.0) / held.spread)
    print(f"the encoders' ceiling on the held-out measure (q / sqrt 12 against |y - mean y|): "
          f"alpha {ceiling[0]:.1f} %, beta {ceiling[1]:.1f} %")

    shipped, wall = identify_as_shipped(paths, args.every)
    rho_id = np.array(list(shipped["rho"].values()))
    offset = float((shipped.get("beta_offset") or {}).get("value") or 0.0)
    own = shipped["validation"]
    sheet = load_rig(RIG).plant.rho()
    zeros = log_zeros(fitted_runs), log_zeros(held_runs)
    fitted_z = ReplayWindows.cut(fitted_runs, law, WINDOW, zeros=zeros[0])
    held_z = ReplayWindows.cut(held_runs, law, WINDOW, zeros=zeros[1])
    print("each run's pendulum zero from its first 4 s [mrad]: held out "
          + " ".join(f"{1e3 * z:.2f}" for z in zeros[1]) + f"; fitted runs {1e3 * zeros[0].min():.2f} to "
          f"{1e3 * zeros[0].max():.2f} (one encoder count: {1e3 * held.step[1]:.2f})")
    rows = [("datasheet", 0, fitted.score(simulate_effects(sheet, fitted)[0]),
             held.score(simulate_effects(sheet, held)[0]), None, 0.0, ""),
            ("rip identify --refine", 8, fitted.score(simulate_effects(rho_id, fitted, beta_offset=offset)[0]),
             held.score(simulate_effects(rho_id, held, beta_offset=offset)[0]), None, wall,
             f"its own held-out: alpha {own['alpha_fit']:.1f} %, beta {own['beta_fit']:.1f} %; "
             f"{shipped['refine']['verdict']}"),
            ("rip identify's model, quantized reading", 8,
             fitted.score(simulate_effects(rho_id, fitted, beta_offset=offset, quantized=True)[0]),
             held.score(simulate_effects(rho_id, held, beta_offset=offset, quantized=True)[0]), None, 0.0,
             "not refitted"),
            ("rip identify's model, each run's zero", "7 + 1 a run", fitted_z.score(simulate_effects(rho_id, fitted_z)[0]),
             held_z.score(simulate_effects(rho_id, held_z)[0]), None, 0.0,
             "not refitted; the zero from each run's first 4 s")]
    print(f"rip identify --refine: {wall:.1f} s; rho " + ", ".join(f"{v:.4g}" for v in rho_id)
          + f", beta_offset {offset:.4g}", flush=True)
    for label, names, zeroed in (("seed, replay-fitted", (), False), ("+ Coulomb", ("coulomb_v",), False),
                                 ("+ lag", ("lag_ms",), False), ("+ delay", ("delay",), False),
                                 ("+ all three", ("coulomb_v", "lag_ms", "delay"), False),
                                 ("+ arm spring", ("spring_v",), False),
                                 ("seed + each run's zero, replay-fitted", (), True),
                                 ("+ all three + each run's zero", ("coulomb_v", "lag_ms", "delay"), True),
                                 ("+ arm spring + each run's zero", ("spring_v",), True)):
        windows = (fitted_z, held_z) if zeroed else (fitted, held)
        rows.append(fit_row(label, names, rho_id, 0.0 if zeroed else offset, *windows, args.max_nfev))
        print(f"  {label}: held out alpha {rows[-1][3][0]:.1f} %, beta {rows[-1][3][1]:.1f} % "
              f"({rows[-1][5]:.0f} s; load average {load_average()})", flush=True)
    rows.append(fit_linear(rho_id, offset, fitted, held, args.max_nfev))
    rows.append(fit_linear(rho_id, 0.0, fitted_z, held_z, args.max_nfev, "free linear plant + each run's zero"))

    print_table(rows)
    print_growth(rho_id, offset, held)
    print(f"load average {load_average()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Simulator speed, measured against its references in the same run.

1. One open-loop run of 20 s at 1 kHz through rip's loop (``loop.open_loop``: a replayed
   input; one plant is stepped in pure-Python RK4 at the default substeps) against
   python-control's ``input_output_response`` on the same job at the same accuracy
   (1e-6 rad against a DOP853 reference at rtol = atol = 1e-12).
2. A batch of plants through the same loop in plant-substeps per second on one core,
   against looping the single-plant run over the same plants.
3. ``rip --help`` wall time (lazy imports), against a CLI that imports its stack eagerly.

Prints medians; run as ``python bench/bench_simulate.py``.
"""

from __future__ import annotations

import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from timing import command_wall, median_cpu  # noqa: E402

from rip_cli.loop.closed_loop import open_loop  # noqa: E402
from rip_cli.loop.integrate import default_substeps  # noqa: E402
from rip_cli.loop.simulate import excitation  # noqa: E402
from rip_cli.plant.model import accelerations  # noqa: E402
from rip_cli.plant.rig import load_rig  # noqa: E402


def median_time(fn, repeats=5):
    return median_cpu(fn, repeats)


def median_wall(cmd, repeats=7):
    return statistics.median(command_wall(cmd, repeats, warmup=False))


def single_run(results):
    import control
    from scipy.integrate import solve_ivp

    rho = load_rig(ROOT / "configs/qube_servo2.yaml").plant.rho()
    dt, n = 1e-3, 20000
    substeps = default_substeps(dt)
    t = np.arange(n + 1) * dt
    x0 = np.array([0.0, 0.05, 0.0, 0.0])  # falls from near upright: 20 s of large swings

    def rhs(_t, x):
        return np.concatenate([x[2:], accelerations(rho, x, 0.0)])

    ref = solve_ivp(rhs, (0, t[-1]), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t).y.T
    ours = open_loop(rho, x0, np.zeros(n), dt, substeps)
    err_ours = np.abs(ours[:, :2] - ref[:, :2]).max()
    t_ours = median_time(lambda: open_loop(rho, x0, np.zeros(n), dt, substeps))

    sys_ = control.nlsys(lambda _t, x, u, params: rhs(_t, x), None, inputs=1, states=4, outputs=4)
    # Loosest tolerance at which python-control's default solver reaches the same accuracy.
    for tol in (1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        kwargs = {"rtol": tol, "atol": tol * 1e-2}
        resp = control.input_output_response(sys_, t, 0.0, x0, solve_ivp_kwargs=kwargs)
        err_ctrl = np.abs(resp.states.T[:, :2] - ref[:, :2]).max()
        if err_ctrl <= 1e-6:
            break
    t_ctrl = median_time(lambda: control.input_output_response(sys_, t, 0.0, x0, solve_ivp_kwargs=kwargs), 3)

    v = excitation("multisine", n, dt, 3.0, seed=0)
    t_zoh = median_time(lambda: open_loop(rho, [0, np.pi, 0, 0], v, dt, substeps))
    results.append(("single run 20 s @ 1 kHz, free swing [s cpu]", t_ours, f"max err {err_ours:.1e} rad"))
    results.append((f"  python-control input_output_response (rtol {tol:g}) [s cpu]", t_ctrl,
                    f"max err {err_ctrl:.1e} rad; rip is {t_ctrl / t_ours:.1f}x faster"))
    results.append(("single run 20 s @ 1 kHz, multisine ZOH [s cpu]", t_zoh, "target <= 0.3 s"))


def batch(results):
    rho = load_rig(ROOT / "configs/qube_servo2.yaml").plant.rho()
    steps = 200
    for n_plants in (1000, 4096, 16384):
        x0 = np.zeros((n_plants, 4))
        x0[:, 1] = np.linspace(-3, 3, n_plants)
        v = np.zeros((steps, n_plants))
        t = median_time(lambda: open_loop(rho, x0, v, 1e-3, 1), 3)
        results.append((f"batch of {n_plants} plants [M plant-substeps/s]", steps * n_plants / t / 1e6, "target >= 5"))
    loop_plants = 20
    t_loop = median_time(lambda: [open_loop(rho, x0[i], v[:, i], 1e-3, 1) for i in range(loop_plants)], 3)
    rate_loop = steps * loop_plants / t_loop / 1e6
    best = max(r[1] for r in results if r[0].startswith("batch"))
    results.append(("  looping the single-run integrator [M plant-substeps/s]", rate_loop,
                     f"batch is {best / rate_loop:.1f}x faster"))


def cli_help(results):
    rip = [sys.executable, "-m", "rip_cli", "--help"]
    eager = [sys.executable, "-c", "import scipy.integrate, scipy.signal, pandas, control, rip_cli.cli.app"]
    t_help = median_wall(rip)
    t_eager = median_wall(eager)
    results.append(("rip --help [s wall]", t_help, "target <= 0.3 s"))
    results.append(("  eager-import CLI start-up [s wall]", t_eager, f"lazy is {t_eager / t_help:.1f}x faster"))


def main():
    results = []
    single_run(results)
    batch(results)
    cli_help(results)
    width = max(len(r[0]) for r in results)
    for name, value, note in results:
        print(f"{name:<{width}}  {value:10.4g}  {note}")


if __name__ == "__main__":
    main()

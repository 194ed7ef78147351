"""Stand-ins for real lab logs: what a QUBE-Servo 2 data set of closed-loop experiments holds.

4 s experiments at 125 Hz, 2048-count encoders, a ±7 V random binary excitation, a
stabilising LQR about the hanging position acting on the motor with only the excitation
logged, starts mid-swing, a few dropped samples.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rip_cli.core.csvtable import format_log
from rip_cli.loop.law import LinearLaw
from rip_cli.loop.simulate import excitation, plan_dropouts, random_state
from tests.conftest import numerical_linearization

DT = 0.008
DURATION = 4.0
AMPLITUDE = 7.0
BAND = (0.5, 10.0)  # PRBS bits of 50 ms


def at_rate(rig, dt: float = DT, cpr: int | None = 2048):
    sensors = dataclasses.replace(rig.sensors, sample_time=dt, alpha_cpr=cpr, beta_cpr=cpr)
    return dataclasses.replace(rig, sensors=sensors)


def hanging_lqr(rho, q=(1.0, 1.0, 0.1, 0.1), r: float = 1.0) -> np.ndarray:
    """LQR gains (4,) about the hanging rest of ``rho`` (Jacobians by central differences)."""
    from scipy.linalg import solve_continuous_are

    A, B = numerical_linearization(rho, [0.0, math.pi, 0.0, 0.0])
    P = solve_continuous_are(A, B, np.diag(q), np.array([[r]]))
    return (B.T @ P / r).ravel()


@dataclasses.dataclass
class Experiment:
    """One simulated experiment as logged: ``t, alpha, beta, v`` and the truth behind it."""

    t: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    v: np.ndarray
    x: np.ndarray
    dropouts: object

    def columns(self) -> dict:
        return {"t": self.t, "alpha": self.alpha, "beta": self.beta, "v": self.v}


def experiments(rig, count: int, hidden: LinearLaw | None = None, dropouts=0, coulomb: float = 0.0,
                seed0: int = 0, kind: str = "prbs", x0="random", amplitude: float = AMPLITUDE,
                velocity_cutoff: float = 8.0, input_delay: float | None = None) -> list[Experiment]:
    """``count`` experiments simulated as one batch through the closed loop of ``rip simulate``.

    The hidden controller (or, without one, a zero feedback: open loop) runs as
    :class:`~rip_cli.loop.feedback.ExcitedFeedback` in :class:`rip_cli.loop.closed_loop.ClosedLoop`,
    exactly as ``rip simulate --hidden-gains`` runs it, all experiments stepped together.
    ``dropouts`` is the number of gaps in every experiment, or one number per experiment;
    ``input_delay`` [samples, fractional] replaces the rig's ``actuator.delay``.
    """
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.loop.feedback import ExcitedFeedback

    dt = rig.sensors.sample_time
    n = int(round(DURATION / dt))
    gaps = np.broadcast_to(np.asarray(dropouts, dtype=int), (count,))
    plans = [plan_dropouts(n, int(gaps[i]), seed0 + i) for i in range(count)]
    n_run = n + max(plan.total for plan in plans)
    v = np.stack([excitation(kind, n_run, dt, amplitude, seed0 + i, BAND) for i in range(count)], axis=1)
    starts = np.stack([random_state(seed0 + i) if isinstance(x0, str) else np.asarray(x0, float)
                       for i in range(count)])
    controller = ExcitedFeedback(v, hidden if hidden is not None else LinearLaw.from_feedback(np.zeros(4)))
    coulomb_v = coulomb * rig.plant.R / rig.plant.k
    loop = ClosedLoop.from_rig(rig, controller, coulomb_v=coulomb_v, require_actuator=False,
                               velocity_cutoff=velocity_cutoff, input_delay=input_delay)
    result = loop.run(rig.plant.rho(), starts, n_run, seed=seed0)
    out = []
    for i, plan in enumerate(plans):
        keep = plan.keep(n_run)
        keep[np.flatnonzero(keep)[n:]] = False  # the run is as long as the longest plan needs
        out.append(Experiment(t=np.arange(n) * dt, alpha=result.measured[keep, i, 0], beta=result.measured[keep, i, 1],
                              v=v[keep, i], x=result.x[keep, i], dropouts=plan))
    return out


def log_bytes(sims, beta_error: float = 0.0) -> bytes:
    """One CSV with a ``segment`` column; ``beta_error`` [rad] is added to the logged beta."""
    columns = {"t": [], "alpha": [], "beta": [], "v": [], "segment": []}
    for i, sim in enumerate(sims):
        for key, value in sim.columns().items():
            columns[key].append(value + (beta_error if key == "beta" else 0.0))
        columns["segment"].append(np.full(sim.t.size, i))
    return format_log({key: np.concatenate(value) for key, value in columns.items()})


#: How ``write_lab_logs`` files are read: the options a user gives ``rip identify``.
LAB_OPTIONS = ("--time-col", "time", "--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "vm",
               "--counts", "2048", "--beta-offset", "pi")


def write_lab_logs(sims, folder, stem: str = "exp", cpr: int = 2048) -> list:
    """One CSV per experiment as a QUBE lab logger writes it; returns the paths.

    Quanser's names (``theta`` the arm, ``alpha`` the pendulum, ``vm`` the command),
    raw encoder counts, the pendulum counting from the hanging rest, a metadata line and
    a units row before the numbers: read with :data:`LAB_OPTIONS`.
    """
    from pathlib import Path

    folder = Path(folder)
    step = 2 * math.pi / cpr
    paths = []
    for i, sim in enumerate(sims):
        theta = np.rint(sim.alpha / step).astype(np.int64)
        alpha = np.rint((sim.beta - math.pi) / step).astype(np.int64)
        rows = "\n".join(f"{t:.3f},{a},{b},{v:.4f}" for t, a, b, v in zip(sim.t, theta, alpha, sim.v))
        path = folder / f"{stem}_{i:03d}.csv"
        path.write_text(f"# qube-servo-2 logger, experiment {i}\ntime,theta,alpha,vm\ns,counts,counts,V\n{rows}\n")
        paths.append(path)
    return paths

"""Validation of a model by windowed prediction on logs it was not fitted to (``identify --validate``).

:func:`judge_held_out` is the one judgement of held-out logs, used by ``rip identify
--validate`` and ``rip report`` with the same window: the closed-loop replay under the
logs' controller (:func:`rip_cli.identify.replay.replay_fit`), else the open-loop windowed
prediction below.

:func:`validate` cuts every segment into consecutive windows (:func:`rip_cli.identify.windows.cut_windows`),
simulates each from its measured state under the logged voltage and reports the NRMSE of
each angle (defined in :mod:`rip_cli.identify.windows`); docs/contract.md, "rip identify", describes the
``validation`` object it gives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.core.defaults import VALIDATE_WINDOW_S
from rip_cli.core.errors import InputError
from rip_cli.identify.replay import ReplayFit, replay_fit
from rip_cli.identify.windows import (
    ANGLES,
    MIN_WINDOW_SAMPLES,
    REFINE_MAX_DELAY,
    cut_windows,
    fit_window_states,
    nrmse_of,
    simulate_windows,
    window_rmse,
)
from rip_cli.loop.law import LinearLaw


@dataclass
class Validation:
    """Prediction fit of a model on logs it was not fitted to.

    Attributes
    ----------
    window_s : float
        Window length [s].
    head_s : float
        Leading part of each window the initial velocities are fitted to [s].
    windows, samples : int
        Windows scored, and angle samples per angle.
    rmse : ndarray (W, 2)
        RMSE of alpha and beta in each window [rad] (inf: the simulation diverged).
    nrmse : ndarray (W, 2)
        ``rmse`` over the pooled motion of each angle (see the module notes).
    pooled_rmse, pooled_nrmse : ndarray (2,)
        The same over all windows together.
    names : list of str
        Segment of each window.
    t_start : ndarray (W,)
        Start of each window in its segment [s].
    measured, predicted : ndarray (W, L, 2) or None
        alpha and beta at the L samples after each window's start [rad]: logged, and
        simulated by the model (for pictures of the fit).
    """

    window_s: float
    head_s: float
    windows: int
    samples: int
    rmse: np.ndarray
    nrmse: np.ndarray
    pooled_rmse: np.ndarray
    pooled_nrmse: np.ndarray
    names: list
    t_start: np.ndarray
    measured: np.ndarray | None = None
    predicted: np.ndarray | None = None

    @property
    def diverged(self) -> int:
        """Windows whose simulation left the finite numbers."""
        return int(np.sum(~np.all(np.isfinite(self.rmse), axis=1)))

    def to_dict(self) -> dict:
        """JSON-ready summary (the ``validation`` object of ``identify --json``).

        Per angle: ``<angle>_nrmse_mean``, ``<angle>_nrmse_worst`` over windows,
        ``<angle>_nrmse`` and ``<angle>_rmse`` [rad] pooled, and where the worst window
        starts. ``null`` stands for infinity (a diverged window, or an angle that never
        moved).
        """
        out = {
            "window_s": float(self.window_s),
            "initial_velocity": f"fitted to the first {self.head_s:.4g} s of each window (angles measured)",
            "head_s": float(self.head_s),
            "windows": int(self.windows),
            "samples": int(self.samples),
            "diverged_windows": self.diverged,
        }
        for i, angle in enumerate(ANGLES):
            worst = int(np.argmax(self.nrmse[:, i]))
            out[f"{angle}_nrmse_mean"] = finite_or_none(np.mean(self.nrmse[:, i]))
            out[f"{angle}_nrmse_worst"] = finite_or_none(self.nrmse[worst, i])
            out[f"{angle}_nrmse"] = finite_or_none(self.pooled_nrmse[i])
            out[f"{angle}_rmse"] = finite_or_none(self.pooled_rmse[i])
            out[f"{angle}_worst_window"] = {"segment": self.names[worst], "t_start": float(self.t_start[worst])}
        return out


def validate(rho, segments, window: float, substeps: int | None = None, head: float = 0.2, *,
             delay: float = 0.0, feedback=None, beta_offset: float = 0.0, v_max: float | None = None) -> Validation:
    """Score ``rho`` by simulating every window of ``segments`` from its measured state.

    Each segment is cut into consecutive windows of ``window`` seconds; the model runs
    open loop through each window under the logged voltage, from the measured angles at
    the window's start. The encoders give no velocities, and a smoothing differentiator's
    estimate at a single instant is too coarse for a simulation (an error of 1 % of the
    rate grows into the angles over the window), so the two initial velocities of each
    window are fitted by least squares to the angles of the window's first
    ``head`` fraction, ``rho`` held fixed — all windows in one batch, started from a
    Savitzky–Golay estimate. The rest of the window is pure prediction; the error is
    scored over the whole window.

    Parameters
    ----------
    rho : array_like (7,)
        The model to score (need not be physical; a diverging simulation scores inf).
    segments : list of rip_cli.identify.logs.Segment
        Logs *not* used for fitting ``rho``.
    window : float
        Window length [s].
    substeps : int, optional
        RK4 steps per sample (default: steps of at most 1 ms).
    head : float
        Fraction of each window, in (0, 1], the initial velocities are fitted to.
    delay : float
        Input delay of the model [samples beyond the segments' own shift, fractional].
    feedback : rip_cli.loop.law.LinearLaw, optional
        An inner loop the model runs with (it acts on the simulated state).
    beta_offset : float
        Pendulum zero offset of the logs [rad]: true beta = logged beta + offset.
    v_max : float, optional
        The amplifier's clamp [V] on what the motor sees.

    Returns
    -------
    Validation

    Raises
    ------
    InputError
        Bad rho, window or head; no segments; a segment shorter than one window.
    """
    rho = np.asarray(rho, dtype=float)
    if rho.shape != (7,) or not np.all(np.isfinite(rho)):
        raise InputError(f"validation needs rho as 7 finite numbers, got {np.array2string(rho)}")
    if not (isinstance(head, (int, float)) and 0 < head <= 1):
        raise InputError(f"validation: the velocity-fit head must be a fraction in (0, 1], got {head!r}")
    if not (isinstance(delay, (int, float)) and math.isfinite(delay) and 0 <= delay <= REFINE_MAX_DELAY):
        raise InputError(f"validation: the input delay must be 0 to {REFINE_MAX_DELAY:g} samples, got {delay!r}")
    if not (isinstance(beta_offset, (int, float)) and math.isfinite(beta_offset)):
        raise InputError(f"validation: the pendulum offset must be a finite angle, got {beta_offset!r}")
    win = cut_windows(segments, window, substeps, "validation", controller=feedback, v_max=v_max)
    win.y = win.y + np.array([0.0, beta_offset])
    win.x0 = win.x0 + np.array([0.0, beta_offset, 0.0, 0.0])
    steps = max(MIN_WINDOW_SAMPLES // 2, min(win.length, int(round(head * win.length))))
    shift = float(delay) or None  # None: no delay, the plain replay
    x0 = fit_window_states(rho, win, win.x0, steps, free=(2, 3), delay=shift)
    predicted = simulate_windows(rho, x0, win, delay=shift)
    residual = predicted - win.y
    rmse = window_rmse(residual)
    pooled = np.sqrt(np.mean(rmse**2, axis=0))
    return Validation(
        window_s=win.length * win.dt,
        head_s=steps * win.dt,
        windows=win.count,
        samples=win.samples,
        rmse=rmse,
        nrmse=nrmse_of(rmse, win),
        pooled_rmse=pooled,
        pooled_nrmse=nrmse_of(pooled, win),
        names=list(win.names),
        t_start=win.starts * win.dt,
        measured=win.y,
        predicted=predicted,
    )


@dataclass(frozen=True)
class HeldOutModel:
    """What a model runs with besides ``rho`` when judged on held-out logs (:func:`judge_held_out`).

    :attr:`Identification.model_options <rip_cli.identify.identification.Identification.model_options>`
    of an identification, or :func:`rip_cli.identify.files.validation_options` rebuilt from the
    artefact it wrote; the defaults are the bare model's.

    Attributes
    ----------
    delay : float
        Input delay [samples beyond the segments' own shift, fractional].
    beta_offset : float
        Pendulum zero offset of the logs [rad]: true beta = logged beta + offset.
    feedback : rip_cli.loop.law.LinearLaw, optional
        An inner loop the model runs with (open loop only: a replay runs the logs' controller).
    v_max : float, optional
        The amplifier's clamp [V] (open loop only).
    """

    delay: float = 0.0
    beta_offset: float = 0.0
    feedback: LinearLaw | None = None
    v_max: float | None = None


def judge_held_out(rho, segments, window: float = VALIDATE_WINDOW_S, law=None,
                   model: HeldOutModel | None = None) -> "Validation | ReplayFit":
    """Score ``rho`` on held-out ``segments``: the one judgement ``identify --validate`` and
    ``rip report`` give (docs/contract.md, rip identify, "Closed-loop validation", rip report).

    Parameters
    ----------
    rho : array_like (7,)
    segments : list of rip_cli.identify.logs.Segment
        Logs the model was not fitted to.
    window : float
        Window length [s]: the identification's ``--validate-window`` (its model's meta
        ``validate_window``).
    law : rip_cli.loop.law.LinearLaw, optional
        The controller that ran while the logs were recorded: the model is then judged in
        closed loop, by replaying it (:func:`rip_cli.identify.replay.replay_fit`, which
        takes ``delay`` and ``beta_offset`` of ``model``); else open loop (:func:`validate`).
    model : HeldOutModel, optional
        What the model runs with besides ``rho`` (default: nothing).
    """
    model = HeldOutModel() if model is None else model
    segments = list(segments)
    if law is not None:
        return replay_fit(rho, segments, law, window, delay=model.delay or 0.0, beta_offset=model.beta_offset or 0.0)
    return validate(rho, segments, window, delay=model.delay, feedback=model.feedback, beta_offset=model.beta_offset,
                    v_max=model.v_max)

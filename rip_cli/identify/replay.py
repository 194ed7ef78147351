"""Closed-loop replay: a model judged by what matters on the bench (docs/contract.md,
"Closed-loop validation").

At the upright the open-loop model diverges within a fraction of a second, so a model
identified there is scored by replaying the closed loop: the model, the controller as it
ran (:class:`rip_cli.loop.law.LinearLaw`: its gains, its rates' filter, its clamp), and the
logged references and feedforward. Each window starts at the logged state (angles as
logged, rates from a Savitzky-Golay derivative) with the controller's filter run over the
logged past, and runs free for ``window`` seconds. The fit of each angle, pooled over all
windows, is::

    fit = 100 (1 - |y_sim - y| / |y - mean y|)   [%]

(100 is a perfect prediction, 0 no better than the mean, negative worse). A model
identified under one controller can be scored on logs taken under another: the law is
the held-out log's, not the model's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.checks import finite_or_none
from rip_cli.core.errors import InputError
from rip_cli.identify.differentiate import SavitzkyGolay
from rip_cli.loop.closed_loop import ClosedLoop, LoopResult

#: The measure's first window starts at t = 4 s (after the start's transient); its window
#: is the held-out judgement's, ``--validate-window`` (:func:`rip_cli.identify.prediction.judge_held_out`).
REPLAY_START_S = 4.0
ANGLES = ("alpha", "beta")


@dataclass
class ReplayFit:
    """Closed-loop replay fit of a model on some logs.

    Attributes
    ----------
    window_s, start_s : float
        Window length and the time of the first window in each log [s].
    windows : int
    fit : ndarray (2,)
        Fit [%] of alpha and beta, pooled over windows.
    pooled_rmse : ndarray (2,)
        Pooled RMS error [rad].
    rmse, nrmse : ndarray (W, 2)
        Each window's RMS error [rad], and over the pooled spread ``|y - mean y|``'s RMS
        (so that their RMS over windows is ``1 - fit / 100``).
    diverged : int
        Windows whose simulation left the finite numbers (they count as misses).
    names, t_start : list, ndarray (W,)
        Log and start time of each window.
    measured, predicted : ndarray (W, L, 2)
    """

    window_s: float
    start_s: float
    windows: int
    fit: np.ndarray
    pooled_rmse: np.ndarray
    rmse: np.ndarray
    nrmse: np.ndarray
    diverged: int
    names: list
    t_start: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray

    method = "closed-loop replay"

    @property
    def pooled_nrmse(self) -> np.ndarray:
        """``|y_sim - y| / |y - mean y|`` of each angle (2,): ``1 - fit / 100``."""
        return 1.0 - self.fit / 100.0

    def to_dict(self) -> dict:
        out = {"method": "closed-loop replay", "window_s": self.window_s, "start_s": self.start_s,
               "windows": self.windows, "diverged_windows": self.diverged}
        for i, angle in enumerate(ANGLES):
            out[f"{angle}_fit"] = finite_or_none(self.fit[i])
            out[f"{angle}_rmse"] = finite_or_none(self.pooled_rmse[i])
        return out


def replay_windows(rho, cuts, law, length: int, substeps: int | None = None, *, delay: float = 0.0,
                   beta_offset: float = 0.0) -> LoopResult:
    """The closed loop of ``law`` replayed on ``rho`` from each start of ``cuts`` for ``length`` samples.

    Each window starts at the logged state (angles as logged, rates from a Savitzky-Golay
    derivative) with the law's filter run over the logged past; a ``delay`` reaches back
    to the voltage the motor saw before the window (logged, or the law's on the readings
    for an excitation log).

    Parameters
    ----------
    cuts : sequence of (Segment, ndarray of int)
        Each log with its windows' starts (at least ``floor(delay) + 1``).
    beta_offset : float
        Pendulum zero offset [rad]: true beta = logged beta + offset.

    Returns
    -------
    LoopResult
        The run of the W windows: ``states()`` (length + 1, W, 4), the logged start
        first, and ``v`` (length, W) the law's commands along it.
    """
    dt = cuts[0][0].dt
    depth = int(math.floor(delay)) + 1
    x0, history = [], []
    for seg, starts in cuts:
        rates = SavitzkyGolay.for_signal(dt).d(seg.angles, dt, 1)
        x0.append(np.concatenate([seg.angles, rates], axis=1)[starts] + np.array([0.0, beta_offset, 0.0, 0.0]))
        seen = np.asarray(seg.v, float) if law.voltage == "applied" else law.commanded(seg)
        history.append(seen[np.clip(starts[:, None] + np.arange(-depth, 0)[None, :], 0, None)].T)
    replay = law.replay(cuts, length)
    if beta_offset:
        # The controller read the logged angle, true - offset: its error is the true
        # angle's against the reference moved by the offset.
        replay.r = replay.r + np.array([0.0, beta_offset])
    loop = ClosedLoop.ideal(dt, replay, substeps=substeps, delay=float(delay))
    return loop.run(rho, np.concatenate(x0), length, history=np.concatenate(history, axis=1))


def replay_fit(rho, segments, law, window: float, start: float = REPLAY_START_S,
               substeps: int | None = None, delay: float = 0.0, beta_offset: float = 0.0) -> ReplayFit:
    """Score ``rho`` by replaying the closed loop of ``law`` over windows of ``segments``.

    Parameters
    ----------
    rho : array_like (7,)
    segments : list of rip_cli.identify.logs.Segment
        Logs with the columns ``law`` reads.
    law : rip_cli.loop.law.LinearLaw
        The controller that ran while they were logged.
    window, start : float
        Window length and the first window's start in each log [s]; consecutive windows
        follow to the end of each log.
    substeps : int, optional
        RK4 steps per sample (default: steps of at most 1 ms).
    delay : float
        The model's input delay [samples, fractional].
    beta_offset : float
        Pendulum zero offset [rad]: true beta = logged beta + offset.

    Raises
    ------
    InputError
        Bad rho or window; no log holds a window after ``start``.
    """
    rho = np.asarray(rho, dtype=float)
    if rho.shape != (7,) or not np.all(np.isfinite(rho)):
        raise InputError(f"closed-loop validation needs rho as 7 finite numbers, got {np.array2string(rho)}")
    if not (math.isfinite(window) and window > 0 and math.isfinite(start) and start >= 0):
        raise InputError(f"closed-loop validation: window {window!r} s and start {start!r} s must be positive")
    segments = list(segments)
    if not segments:
        raise InputError("closed-loop validation needs at least one log")
    dt = segments[0].dt
    length = int(round(window / dt))
    first = max(int(round(start / dt)), int(math.floor(delay)) + 1)
    cuts = [(seg, starts) for seg in segments
            if (starts := np.arange(first, len(seg) - length, length)).size]
    if not cuts:
        raise InputError(f"closed-loop validation: no log holds a window of {window:g} s after {start:g} s")
    out = replay_windows(rho, cuts, law, length, substeps, delay=delay, beta_offset=beta_offset).states()
    y = np.concatenate([seg.angles[starts[:, None] + np.arange(1, length + 1)[None, :]] for seg, starts in cuts])
    y = y + np.array([0.0, beta_offset])
    names = [seg.name for seg, starts in cuts for _ in starts]
    t0 = [starts * dt for _, starts in cuts]
    predicted = np.transpose(out[1:, :, :2], (1, 0, 2))
    bad = ~np.all(np.isfinite(predicted), axis=(1, 2))
    predicted = np.where(np.isfinite(predicted), predicted, 1e3)
    fit, pooled = np.empty(2), np.empty(2)
    window_rmse = np.sqrt(np.mean((predicted - y) ** 2, axis=1))  # (W, 2)
    spread = np.sqrt(np.mean((y - y.mean(axis=(0, 1))) ** 2, axis=(0, 1)))  # (2,)
    for i in range(2):
        err = np.linalg.norm(predicted[..., i] - y[..., i])
        fit[i] = 100.0 * (1.0 - err / np.linalg.norm(y[..., i] - y[..., i].mean())) if spread[i] > 0 else -math.inf
        pooled[i] = err / math.sqrt(y[..., i].size)
    with np.errstate(divide="ignore", invalid="ignore"):
        nrmse = window_rmse / spread
    return ReplayFit(window_s=length * dt, start_s=first * dt, windows=int(y.shape[0]), fit=fit,
                     pooled_rmse=pooled, rmse=window_rmse, nrmse=nrmse, diverged=int(bad.sum()), names=names,
                     t_start=np.concatenate(t0), measured=y, predicted=predicted)

"""The sampled loop the report shows: ``u = -K x`` on the model, as the controller runs it.

Nothing of this is stored: the gains artefact holds ``K`` and the design's own poles, not
the margins and responses of the loop as the rig runs it (its sample time and input delay,
on the model given to ``rip report``), so they are computed here (docs/contract.md,
rip report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.control.stability import LoopAnalysis, analyse
from rip_cli.core.validation import finite_or_none
from rip_cli.plant.linearize import discretize, state_matrices

#: Arm set-point step of the step response [rad], input pulse of the disturbance response.
STEP_RAD = 0.1


PULSE_V, PULSE_S = 1.0, 0.05


def sampled_responses(Ad: np.ndarray, Bd: np.ndarray, K: np.ndarray, dt: float) -> tuple[dict, dict]:
    """Step and pulse responses of ``x+ = Ad x + Bd (u + d)``, ``u = -K (x - r)``.

    ``Ad``, ``Bd`` may carry delay states (the first four states are the plant's).
    Returns two dicts of ``t``, ``alpha``, ``beta``, ``u`` and figures of merit.
    """
    n_x = Ad.shape[0]
    K_aug = np.zeros(n_x)
    K_aug[:4] = np.asarray(K, dtype=float).ravel()
    radius = np.abs(np.linalg.eigvals(Ad - Bd @ K_aug[None, :]))
    radius = radius[(radius > 1e-9) & (radius < 1.0)]
    slowest = float(-np.log(radius.max()) / dt) if radius.size else 1.0
    n = int(min(max(1.0, 8.0 / max(slowest, 1e-3)), 15.0) / dt)  # 8 time constants of the slowest pole

    def run(reference: float, disturbance: np.ndarray) -> dict:
        x = np.zeros(n_x)
        r = np.zeros(n_x)
        r[0] = reference
        xs, us = np.empty((n, n_x)), np.empty(n)
        for k in range(n):
            u = -K_aug @ (x - r)
            xs[k], us[k] = x, u
            x = Ad @ x + Bd[:, 0] * (u + disturbance[k])
        return {"t": np.arange(n) * dt, "alpha": xs[:, 0], "beta": xs[:, 1], "u": us}

    step = run(STEP_RAD, np.zeros(n))
    pulse_samples = max(1, int(round(PULSE_S / dt)))
    disturbance = np.zeros(n)
    disturbance[:pulse_samples] = PULSE_V
    pulse = run(0.0, disturbance)
    step.update(_step_merit(step, STEP_RAD))
    pulse.update(_pulse_merit(pulse))
    return step, pulse


def _settling_time(t: np.ndarray, error: np.ndarray, band: float) -> float:
    outside = np.nonzero(np.abs(error) > band)[0]
    if not outside.size:
        return 0.0
    last = int(outside[-1])
    return float(t[last + 1]) if last + 1 < t.size else math.inf


def _step_merit(resp: dict, size: float) -> dict:
    alpha = resp["alpha"]
    return {
        "overshoot": float(max(0.0, alpha.max() - size) / size),
        "undershoot": float(max(0.0, -alpha.min()) / size),  # the arm first swings the other way
        "settling_time": _settling_time(resp["t"], alpha - size, 0.02 * size),
        "peak_beta": float(np.abs(resp["beta"]).max()),
        "peak_u": float(np.abs(resp["u"]).max()),
    }


def _pulse_merit(resp: dict) -> dict:
    beta = resp["beta"]
    peak = float(np.abs(beta).max())
    return {
        "peak_beta": peak,
        "peak_alpha": float(np.abs(resp["alpha"]).max()),
        "recovery_time": _settling_time(resp["t"], beta, 0.02 * peak) if peak > 0 else 0.0,
        "peak_u": float(np.abs(resp["u"]).max()),
    }


@dataclass
class SampledLoop:
    """The loop as the controller runs it, linearized: ZOH at ``dt``, ``delay`` states."""

    dt: float
    delay: int
    A: np.ndarray
    B: np.ndarray
    analysis: LoopAnalysis
    step: dict
    pulse: dict

    @property
    def margins(self) -> dict | None:
        return None if self.analysis.margins is None else self.analysis.margins.to_dict()


def sampled_loop(rho, K, dt: float, delay: int) -> SampledLoop:
    """Margins, poles and responses of ``u = -K x`` on (9-18) of ``rho`` sampled at ``dt``."""
    A, B = state_matrices(rho)
    Ad, Bd = discretize(A, B, dt, delay=delay)
    step, pulse = sampled_responses(Ad, Bd, K, dt)
    return SampledLoop(dt, delay, A, B, analyse(Ad, Bd, K, dt, delay), step, pulse)


def response_scalars(response: dict) -> dict:
    """The figures of merit of a response (its traces left out), JSON-safe (inf: None)."""
    return {key: finite_or_none(value) for key, value in response.items() if np.ndim(value) == 0}


def compared_loop(loop: SampledLoop, spec) -> tuple[np.ndarray, LoopAnalysis]:
    """The lab's controller (a controller file's law as ``u = -K_rip x``) on the same sampled loop.

    Returns its gain ``K_lab`` (1, 4) and its :class:`~rip_cli.control.stability.LoopAnalysis`.
    """
    K_lab = np.asarray(spec.rip_gains(), dtype=float).reshape(1, 4)
    Ad, Bd = discretize(loop.A, loop.B, loop.dt, delay=loop.delay)
    return K_lab, analyse(Ad, Bd, K_lab, loop.dt, loop.delay)

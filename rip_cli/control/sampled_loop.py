"""The sampled closed loop ``u = -K x`` with a (fractional) input delay: written once.

The digital controller reads the state every ``dt`` and its command reaches the motor
``delay`` samples later (an identified delay may be fractional: the split hold of
:func:`rip_cli.plant.linearize.fractional_delay`). Linearized at the upright (9-18) and
sampled with a zero-order hold, the loop is ``x+ = (Ad - Bd [K, 0…0]) x`` on the
``4 + ceil(delay)`` states of the plant and the commands on their way.

:class:`SampledPlant` holds that sampled model once; its poles, spectral radius, margins
(:func:`rip_cli.control.stability.analyse`) and responses are what ``rip design`` checks,
``rip verify`` holds to ``discrete_stability``, ``rip sweep`` ranks and ``rip report``
shows, so a fractional delay is the same loop for all of them (docs/contract.md, rip
verify, rip sweep, rip report).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.control.stability import LoopAnalysis, analyse
from rip_cli.plant.linearize import check_delay, delayed_gain, discretize, sampled_closed_loop, state_matrices

#: Arm set-point step of the step response [rad], input pulse of the disturbance response.
STEP_RAD = 0.1
PULSE_V, PULSE_S = 1.0, 0.05


@dataclass(frozen=True)
class SampledPlant:
    """The plant (9-18) sampled at ``dt`` with its input delay's states.

    Attributes
    ----------
    A : (4, 4), B : (4, 1)
        The continuous model.
    dt : s
    delay : int or float
        Input delay [samples]; an int when whole, a float when fractional.
    Ad : (4 + ceil(delay), 4 + ceil(delay)), Bd : (4 + ceil(delay), 1)
        The sampled model with the delay states (the first four states are the plant's).
    """

    A: np.ndarray
    B: np.ndarray
    dt: float
    delay: int | float
    Ad: np.ndarray
    Bd: np.ndarray

    @classmethod
    def of_matrices(cls, A, B, dt: float, delay: float = 0, augmented=None) -> "SampledPlant":
        """Sample ``A``, ``B`` at ``dt`` with ``delay`` samples (or take ``augmented``, already sampled)."""
        delay = check_delay(delay, fractional=True)
        A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        Ad, Bd = discretize(A, B, dt, delay=delay) if augmented is None else augmented
        return cls(A=A, B=B, dt=float(dt), delay=delay, Ad=np.asarray(Ad), Bd=np.asarray(Bd))

    @classmethod
    def of_rho(cls, rho, dt: float, delay: float = 0) -> "SampledPlant":
        """(9-18) of ``rho`` (7,) sampled at ``dt`` with ``delay`` samples."""
        return cls.of_matrices(*state_matrices(rho), dt, delay)

    def gain(self, K) -> np.ndarray:
        """``[K, 0…0]`` (1, n): ``K`` (1, 4) on the plant's states, nothing on the delay states
        (:func:`rip_cli.plant.linearize.delayed_gain`)."""
        return delayed_gain(K, self.Ad.shape[0])

    def closed(self, K) -> np.ndarray:
        """``Ad - Bd [K, 0…0]``, the closed loop's state matrix
        (:func:`rip_cli.plant.linearize.sampled_closed_loop`)."""
        return sampled_closed_loop(self.Ad, self.Bd, K)

    def poles(self, K) -> np.ndarray:
        """Eigenvalues of the closed loop (``4 + ceil(delay)``, unsorted)."""
        return np.linalg.eigvals(self.closed(K))

    def spectral_radius(self, K) -> float:
        """Largest ``|z|`` of the closed loop: below 1 is stable."""
        return float(np.abs(self.poles(K)).max())

    def analyse(self, K) -> LoopAnalysis:
        """Poles (sorted), stability and margins at the plant input (:func:`~rip_cli.control.stability.analyse`)."""
        return analyse(self.Ad, self.Bd, K, self.dt, self.delay)

    def responses(self, K) -> tuple[dict, dict]:
        """Step and pulse responses of ``x+ = Ad x + Bd (u + d)``, ``u = -K (x - r)``.

        The step moves the arm's set-point by :data:`STEP_RAD`; the pulse adds
        :data:`PULSE_V` volts for :data:`PULSE_S` seconds. Each runs for 8 time constants
        of the slowest stable pole (1 to 15 s). Returns two dicts of ``t`` [s], ``alpha``,
        ``beta`` [rad], ``u`` [V] (n,) and their figures of merit.
        """
        dt = self.dt
        K_aug = self.gain(K)[0]
        n_x = K_aug.size
        radius = np.abs(self.poles(K))
        radius = radius[(radius > 1e-9) & (radius < 1.0)]
        slowest = float(-np.log(radius.max()) / dt) if radius.size else 1.0
        n = int(min(max(1.0, 8.0 / max(slowest, 1e-3)), 15.0) / dt)  # 8 time constants of the slowest pole
        Ad, Bd = self.Ad, self.Bd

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
        disturbance = np.zeros(n)
        disturbance[:max(1, int(round(PULSE_S / dt)))] = PULSE_V
        pulse = run(0.0, disturbance)
        step.update(_step_merit(step, STEP_RAD))
        pulse.update(_pulse_merit(pulse))
        return step, pulse


def loop_poles(rho, K, dt: float, delay: float) -> np.ndarray:
    """Eigenvalues of the sampled loop of ``K`` on ``rho`` at ``dt`` with ``delay`` samples."""
    return SampledPlant.of_rho(rho, dt, delay).poles(K)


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

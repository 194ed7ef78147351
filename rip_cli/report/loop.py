"""The sampled loop the report shows: ``u = -K x`` on the model, as the controller runs it.

Nothing of this is stored: the gains artefact holds ``K`` and the design's own poles, not
the margins and responses of the loop as the rig runs it (its sample time and input delay,
fractional for an identified one, on the model given to ``rip report``), so they are
computed here from the one sampled loop (:mod:`rip_cli.control.sampled_loop`; docs/contract.md,
rip report).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rip_cli.control.sampled_loop import PULSE_S, PULSE_V, STEP_RAD, SampledPlant
from rip_cli.control.stability import LoopAnalysis
from rip_cli.core.checks import finite_or_none

__all__ = ["PULSE_S", "PULSE_V", "STEP_RAD", "SampledLoop", "compared_loop", "response_scalars",
           "sampled_loop", "sampled_responses"]


def sampled_responses(Ad: np.ndarray, Bd: np.ndarray, K: np.ndarray, dt: float) -> tuple[dict, dict]:
    """Step and pulse responses of ``x+ = Ad x + Bd (u + d)``, ``u = -K (x - r)``
    (:meth:`SampledPlant.responses`); ``Ad``, ``Bd`` may carry delay states."""
    plant = SampledPlant(A=np.zeros((4, 4)), B=np.zeros((4, 1)), dt=float(dt), delay=Ad.shape[0] - 4,
                         Ad=np.asarray(Ad), Bd=np.asarray(Bd))
    return plant.responses(K)


@dataclass
class SampledLoop:
    """The loop as the controller runs it, linearized: ZOH at ``dt``, ``delay`` states
    (``delay`` [samples] an int when whole, a float when fractional)."""

    dt: float
    delay: int | float
    A: np.ndarray
    B: np.ndarray
    analysis: LoopAnalysis
    step: dict
    pulse: dict
    plant: SampledPlant | None = None

    @property
    def margins(self) -> dict | None:
        return None if self.analysis.margins is None else self.analysis.margins.to_dict()


def sampled_loop(rho, K, dt: float, delay: float) -> SampledLoop:
    """Margins, poles and responses of ``u = -K x`` on (9-18) of ``rho`` sampled at ``dt``
    with ``delay`` samples (fractional kept, as ``verify`` checks it)."""
    plant = SampledPlant.of_rho(rho, dt, delay)
    step, pulse = plant.responses(K)
    return SampledLoop(plant.dt, plant.delay, plant.A, plant.B, plant.analyse(K), step, pulse, plant)


def response_scalars(response: dict) -> dict:
    """The figures of merit of a response (its traces left out), JSON-safe (inf: None)."""
    return {key: finite_or_none(value) for key, value in response.items() if np.ndim(value) == 0}


def compared_loop(loop: SampledLoop, spec) -> tuple[np.ndarray, LoopAnalysis]:
    """The lab's controller (a controller file's law as ``u = -K_rip x``) on the same sampled loop.

    Returns its gain ``K_lab`` (1, 4) and its :class:`~rip_cli.control.stability.LoopAnalysis`.
    """
    K_lab = np.asarray(spec.rip_gains(), dtype=float).reshape(1, 4)
    plant = loop.plant if loop.plant is not None else SampledPlant.of_matrices(loop.A, loop.B, loop.dt, loop.delay)
    return K_lab, plant.analyse(K_lab)

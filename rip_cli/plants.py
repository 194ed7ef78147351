"""The plants a verification runs: an identified model, and plants drawn around the nominal.

Shared by :mod:`rip_cli.verify` (balancing), :mod:`rip_cli.montecarlo` (its chunks draw
their plants here), :mod:`rip_cli.sweep` and :mod:`rip_cli.swingup_verify`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .artefacts import load_rho
from .errors import EstimationError, InputError
from .feedback import from_artefact
from .model import consistency_problems, physical_mask
from .rig import PLANT_KEYS, Plant

#: Physical parameters a Monte Carlo draw scales (those that are not zero); gravity is known.
SPREAD_KEYS = tuple(key for key in PLANT_KEYS if key != "g")
#: Draws tried per plant wanted before a covariance is declared too wide to sample.
MAX_DRAWS_PER_PLANT = 50


@dataclass(frozen=True)
class IdentifiedModel:
    """An identified ``rho`` (7,) and its covariance ``rho_cov`` (7, 7), from ``rip identify``."""

    rho: np.ndarray
    rho_cov: np.ndarray
    source: str = "<model>"
    sha256: str = ""
    delay: float | None = None  # identified input delay [samples], when the artefact has one
    #: The identified inner loop (a rip.feedback.Feedback), when the artefact holds one.
    feedback: object = None

    @classmethod
    def from_artefact(cls, path) -> "IdentifiedModel":
        """Load a ``rip.rho/1`` artefact and check it: a physical rho and a real covariance."""
        rho, cov, artefact = load_rho(path)
        problems = consistency_problems(rho)
        if problems:
            raise InputError(f"model {path}: rho is not a model of a pendulum: {problems[0]}")
        delay = float(artefact.array("delay", ())) if "delay" in artefact.arrays else None
        return cls(rho=rho, rho_cov=cov, source=str(artefact.path), sha256=artefact.sha256, delay=delay,
                   feedback=from_artefact(artefact))


def draw_physical(
    plant: Plant, n: int, spread: float, rng: np.random.Generator
) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """``n`` plants with each non-zero parameter of :data:`SPREAD_KEYS` scaled within ``±spread``.

    A parameter that is zero (often ``B_M``) stays zero under any scaling, so it is
    not drawn and does not dilute the worst-case report.

    Returns
    -------
    rho : ndarray, shape (n, 7)
    names : tuple of str
        The parameters drawn.
    factors : ndarray, shape (n, len(names))
        The scale factors, uniform in ``[1 - spread, 1 + spread]``.
    """
    names = tuple(key for key in SPREAD_KEYS if getattr(plant, key) != 0)
    factors = rng.uniform(1.0 - spread, 1.0 + spread, size=(n, len(names)))
    batch = plant.scaled({key: factors[:, j] for j, key in enumerate(names)})
    return batch.rho().reshape(n, 7), names, factors


def draw_rho(model: IdentifiedModel, n: int, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """``n`` draws of ``rho ~ N(rho, rho_cov)``, unphysical draws rejected and redrawn.

    Returns
    -------
    rho : ndarray, shape (n, 7)
    rejected : int
        Draws thrown away as unphysical.

    Raises
    ------
    EstimationError
        Fewer than ``n`` physical draws among ``MAX_DRAWS_PER_PLANT * n``: the
        identification is too uncertain to say which plants the rig could be.
    """
    w, V = np.linalg.eigh(model.rho_cov)
    root = V * np.sqrt(np.clip(w, 0.0, None))  # root @ root.T == rho_cov, singular ones too
    kept: list[np.ndarray] = []
    have = drawn = rejected = 0
    while have < n:
        if drawn >= MAX_DRAWS_PER_PLANT * n:
            raise EstimationError(
                f"model {model.source}: only {have} of {drawn} draws from 'rho_cov' are physically "
                f"consistent (rho1 > rho2^2, rho3 >= 0, rho4…rho7 > 0); the identification is too "
                f"uncertain for a Monte Carlo of {n} plants"
            )
        chunk = max(n - have, 16)
        draws = model.rho + rng.standard_normal((chunk, 7)) @ root.T
        drawn += chunk
        good = draws[physical_mask(draws)]
        kept.append(good)
        have += good.shape[0]
        rejected += chunk - good.shape[0]
    return np.concatenate(kept)[:n], rejected

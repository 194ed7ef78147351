"""The plants a verification runs: the nominal one, and Monte Carlo plants drawn around it.

:func:`plants_for` is the one place a verification's plants are set up (every use of the
verification engine, :mod:`rip_cli.verify.engine`, calls it): the nominal ``rho`` is the rig's
plant or an identified model's, and the Monte Carlo plants (:class:`PlantDraws`) are the
physical parameters scaled within ``±spread`` or ``rho`` drawn from the model's
``rho_cov`` (docs/contract.md, rip verify).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rip_cli.artefacts.rho import RhoArtefact, load_rho_artefact
from rip_cli.core import options
from rip_cli.core.defaults import SPREAD
from rip_cli.core.errors import EstimationError, InputError
from rip_cli.loop.feedback import from_artefact
from rip_cli.plant.model import PLANT_KEYS, RHO_NAMES, Plant, consistency_problems, physical_mask
from rip_cli.plant.rig import Rig

#: Physical parameters a Monte Carlo draw scales (those that are not zero); gravity is known.
SPREAD_KEYS = tuple(key for key in PLANT_KEYS if key != "g")
#: Draws tried per plant wanted before a covariance is declared too wide to sample.
MAX_DRAWS_PER_PLANT = 50


@dataclass(frozen=True)
class IdentifiedModel:
    """An identified model as a verification's plant: ``rho`` (7,), its covariance
    ``rho_cov`` (7, 7), the identified input delay and inner loop, from ``rip identify``.

    Built from the one loader of ``rip.rho/1`` (:func:`rip_cli.artefacts.rho.load_rho_artefact`)
    with the physical check a plant needs; the set-up (:func:`rip_cli.verify.engine.set_up`)
    runs every loop on it with its delay (:func:`rip_cli.artefacts.rho.loop_input_delay`).
    """

    rho: np.ndarray
    rho_cov: np.ndarray
    source: str = "<model>"
    sha256: str = ""
    delay: float | None = None  # identified input delay [samples], when the artefact has one
    #: The identified inner loop (a feedback, :class:`rip_cli.loop.law.LinearLaw`), when the artefact holds one.
    feedback: object = None

    @classmethod
    def from_artefact(cls, path) -> "IdentifiedModel":
        """Load a ``rip.rho/1`` artefact and check it: a physical rho and a real covariance."""
        return cls.from_rho(load_rho_artefact(path))

    @classmethod
    def from_rho(cls, model: RhoArtefact) -> "IdentifiedModel":
        """The plant of a loaded ``rip.rho/1`` artefact, refused when ``rho`` is not a pendulum's."""
        problems = consistency_problems(model.rho)
        if problems:
            raise InputError(f"model {model.source}: rho is not a model of a pendulum: {problems[0]}")
        return cls(rho=model.rho, rho_cov=model.rho_cov, source=model.source, sha256=model.sha256,
                   delay=model.delay, feedback=from_artefact(model))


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


def covariance_root(cov: np.ndarray) -> np.ndarray:
    """The symmetric square root ``S`` of a covariance (``S @ S == cov``, singular ones too).

    Unlike an eigenvector basis ``V sqrt(w)``, whose columns' signs and, for close
    eigenvalues, directions are the LAPACK build's choice, ``S = V sqrt(w) V^T`` is unique
    and continuous in ``cov``: the same model and seed draw the same plants on every machine
    (docs/contract.md, Monte Carlo in chunks, on Dask).

    Parameters
    ----------
    cov : ndarray, shape (p, p)
        Symmetric positive semi-definite (negative eigenvalues of rounding are taken as 0).

    Returns
    -------
    ndarray, shape (p, p)
    """
    w, V = np.linalg.eigh(cov)
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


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
    root = covariance_root(model.rho_cov)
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


@dataclass(frozen=True)
class PlantDraws:
    """Where the Monte Carlo plants come from: scaled physical parameters or ``rho_cov``.

    Attributes
    ----------
    source : "physical" or "rho_cov"
    plant : Plant, for ``physical``: each non-zero parameter scaled within ``±spread``.
    spread : fraction, for ``physical``.
    model : IdentifiedModel, for ``rho_cov``: ``rho ~ N(rho, rho_cov)``, unphysical draws redrawn.
    """

    source: str
    plant: Plant | None = None
    spread: float | None = None
    model: IdentifiedModel | None = None

    @property
    def parameter_names(self) -> tuple[str, ...]:
        if self.source == "physical":
            return tuple(key for key in SPREAD_KEYS if getattr(self.plant, key) != 0)
        return RHO_NAMES

    def draw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``n`` plants: ``rho (n, 7)``, ``parameters``, ``deviations`` (n, n_params), rejected draws.

        Physical: parameters are the scale factors, deviations ``factor - 1``;
        covariance: parameters are rho, deviations the z-scores ``(rho - rho0) / std``.
        """
        if self.source == "physical":
            assert self.plant is not None and self.spread is not None  # plants_for sets them with "physical"
            rho, _, factors = draw_physical(self.plant, n, self.spread, rng)
            return rho, factors, factors - 1.0, 0
        assert self.model is not None  # the covariance source has its model
        rho, rejected = draw_rho(self.model, n, rng)
        std = np.sqrt(np.diag(self.model.rho_cov))
        z = np.divide(rho - self.model.rho, std, out=np.zeros_like(rho), where=std > 0)
        return rho, rho, z, rejected

    @property
    def label(self) -> str:
        """What the draws are, for a check's description."""
        return f"±{self.spread:.0%} parameters" if self.source == "physical" else "rho from rho_cov"


@dataclass(frozen=True)
class Plants:
    """A verification's plants: the nominal ``rho`` and where the Monte Carlo ones come from.

    Attributes
    ----------
    rho : (7,) the nominal plant.
    info : the JSON ``plant`` (``kind`` physical or identified, the rig, the model).
    draws : PlantDraws, or None without a Monte Carlo.
    spread : the physical spread used (None with a model).
    warnings : what the set-up noticed (an option that shapes nothing run, a zero ``rho_cov``).
    """

    rho: np.ndarray
    info: dict
    draws: PlantDraws | None
    spread: float | None
    warnings: tuple[str, ...] = ()


def check_spread(spread: float | None) -> float:
    """``spread`` (default :data:`~rip_cli.core.defaults.SPREAD`) as a fraction in [0, 1), or an InputError."""
    return options.SPREAD.check(SPREAD if spread is None else spread)


def plants_for(rig: Rig, model: IdentifiedModel | None, monte_carlo: int, spread: float | None = None) -> Plants:
    """The nominal plant and the Monte Carlo draws of a verification on ``rig`` (or ``model``).

    Parameters
    ----------
    rig : Rig; its plant is the nominal one unless ``model`` is given.
    model : IdentifiedModel, optional; the Monte Carlo then draws from its ``rho_cov``.
    monte_carlo : plants to draw (0: no draws).
    spread : physical draws' ±fraction (default :data:`~rip_cli.core.defaults.SPREAD`);
        with ``model`` it is ignored, with a warning.
    """
    warnings = []
    if spread is not None and not monte_carlo:
        warnings.append("--spread only shapes the Monte Carlo draws; without --monte-carlo N it is ignored")
    if model is None:
        spread = check_spread(spread)
        info = {"kind": "physical", "rig": rig.name, "rig_file": rig.source}
        draws = PlantDraws("physical", plant=rig.plant, spread=spread) if monte_carlo else None
        return Plants(rig.plant.rho(), info, draws, spread, tuple(warnings))
    if spread is not None and monte_carlo:
        warnings.append(
            f"--spread is ignored with --model: Monte Carlo plants are drawn from the "
            f"identification's rho_cov ({model.source})"
        )
    if monte_carlo and not np.any(model.rho_cov):
        warnings.append(f"rho_cov of {model.source} is zero: every Monte Carlo plant is the nominal model")
    info = {"kind": "identified", "model": model.source, "rig": rig.name, "rig_file": rig.source}
    draws = PlantDraws("rho_cov", model=model) if monte_carlo else None
    return Plants(np.asarray(model.rho, dtype=float), info, draws, None, tuple(warnings))

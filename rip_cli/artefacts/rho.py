"""The identified model, ``rip.rho/1``, as one type with one loader (docs/contract.md, Artefacts).

:func:`load_rho_artefact` is the only reader of a ``rip.rho/1`` artefact: ``rho`` (7,) and
its covariance ``rho_cov`` (7, 7), the identified input delay, the identified inner loop
(``feedback_*``) and the lineage, checked once. Every command that runs an identified
model (``linearize``, ``design --swing-up``, ``simulate --model``, ``verify``, ``sweep``,
``report``) gets them from the :class:`RhoArtefact` it returns, and the delay a loop on
the model runs with from :func:`loop_input_delay`, so no command runs the model without it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rip_cli.artefacts.store import Artefact, LoadedArtefact, load_artefact
from rip_cli.core.errors import InputError

SCHEMA = "rip.rho/1"


@dataclass(frozen=True)
class InnerLoopRecord:
    """The inner loop a model was identified under, as its artefact records it (``feedback_*``).

    Attributes
    ----------
    K : ndarray (4,)
        Gains of the inner loop ``v = w - K (x - x_ref) + v0`` [V/rad, V s/rad].
    about : str
        Its reference, ``"upright"`` or ``"hanging"`` (checked by :mod:`rip_cli.loop.feedback`).
    v0 : float
        Its constant voltage [V].
    cov : ndarray (5, 5) or None
        Covariance of an estimated inner loop (``K`` and ``v0``), else None.
    """

    K: np.ndarray
    about: str
    v0: float
    cov: np.ndarray | None


@dataclass(frozen=True)
class RhoArtefact(LoadedArtefact):
    """A loaded ``rip.rho/1`` artefact, checked.

    Attributes
    ----------
    rho : ndarray (7,)
    rho_cov : ndarray (7, 7), symmetric, no negative eigenvalue.
    delay : float or None
        The identified input delay [samples, possibly fractional]; None when the model
        has none (it then runs with the rig's ``actuator.delay``).
    inner_loop : InnerLoopRecord or None
    artefact : the artefact as loaded (its ``meta``, path and sha256).
    """

    rho: np.ndarray
    rho_cov: np.ndarray
    delay: float | None
    inner_loop: InnerLoopRecord | None
    artefact: Artefact


def load_rho_artefact(path: str | Path) -> RhoArtefact:
    """Load and check a ``rip.rho/1`` artefact (the one loader of the identified model).

    The covariance is checked to be one (symmetric, no negative eigenvalue) and returned
    symmetrised; physical consistency of ``rho`` is the caller's to judge
    (:func:`rip_cli.plant.model.consistency_problems`).

    Raises
    ------
    InputError
        Naming the artefact and the array: a malformed ``rho``, ``rho_cov``, ``delay`` or
        ``feedback_*``, or a covariance that is not one.
    """
    artefact = load_artefact(path, SCHEMA)
    where = f"artefact {path}"
    rho = artefact.array("rho", (7,))
    cov = _covariance(artefact.array("rho_cov", (7, 7)), where)
    # Its range (docs/contract.md, Every command) is checked by load_artefact, for every artefact.
    delay = float(artefact.array("delay", ())) if "delay" in artefact.arrays else None
    return RhoArtefact(rho=rho, rho_cov=cov, delay=delay, inner_loop=inner_loop_record(artefact), artefact=artefact)


def _covariance(cov: np.ndarray, where: str) -> np.ndarray:
    scale = max(float(np.abs(cov).max()), 1e-300)
    if np.abs(cov - cov.T).max() > 1e-8 * scale:
        raise InputError(f"{where}: 'rho_cov' is not symmetric, so it is not a covariance")
    cov = 0.5 * cov + 0.5 * cov.T  # halves first: no overflow for entries near the float limit
    try:
        lowest = float(np.linalg.eigvalsh(cov / scale).min()) * scale
    except np.linalg.LinAlgError:
        raise InputError(f"{where}: 'rho_cov' is not a usable covariance (its eigenvalues do not converge)") from None
    if lowest < -1e-9 * scale:
        raise InputError(f"{where}: 'rho_cov' has a negative eigenvalue ({lowest:.3g}), so it is not a covariance")
    return cov


def inner_loop_record(artefact: Artefact) -> InnerLoopRecord | None:
    """The ``feedback_*`` arrays of a ``rip.rho/1`` artefact, checked, or None when it has none."""
    arrays = artefact.arrays
    if "feedback_K" not in arrays:
        return None
    K = artefact.array("feedback_K", (4,))
    about = arrays.get("feedback_about", np.array("upright"))
    v0 = float(artefact.array("feedback_v0", ())) if "feedback_v0" in arrays else 0.0
    estimated = bool(arrays["feedback_estimated"]) if "feedback_estimated" in arrays else False
    cov = artefact.array("feedback_cov", (5, 5)) if estimated and "feedback_cov" in arrays else None
    return InnerLoopRecord(K=K, about=str(about), v0=v0, cov=cov)


def loop_input_delay(model, input_delay: float | None) -> tuple[float | None, str | None]:
    """The input delay a loop on ``model`` runs with, and the note that says so.

    The identified delay is the plant's: a loop on an identified model runs with it
    instead of the rig's ``actuator.delay``, unless ``input_delay`` is given (docs/contract.md,
    rip simulate, rip verify, rip sweep). Every command that runs an identified model
    calls this.

    Parameters
    ----------
    model : RhoArtefact, IdentifiedModel or None
        Anything with ``delay`` [samples] and ``source``.
    input_delay : float or None
        The delay asked for; it wins.

    Returns
    -------
    delay : float or None
        ``input_delay``, else the model's identified delay, else None (the rig's).
    note : str or None
        Said when the identified delay replaced the rig's.
    """
    if input_delay is not None or model is None or model.delay is None:
        return input_delay, None
    return model.delay, (f"the loop ran with the input delay identified in {model.source}, "
                         f"{model.delay:.3g} samples, instead of the rig's actuator.delay")

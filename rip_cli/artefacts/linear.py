"""The linear model, ``rip.linear/1``, as one type with one loader (docs/contract.md, Artefacts).

:func:`load_linear` is the only reader of a ``rip.linear/1`` artefact: ``A`` (4, 4) and
``B`` (4, 1) of (9-14)…(9-17) about the upright, and when it was sampled ``Ad``, ``Bd``,
the sample time and the input delay (9-18); the rho it was made from and the lineage,
checked once. ``rip design`` gets them from the :class:`LinearArtefact` it returns (the
plant's :class:`~rip_cli.plant.linearize.LinearModel` is rebuilt from it), and the C
export the identification's log options up its lineage.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rip_cli.artefacts.lineage import log_options_of
from rip_cli.artefacts.store import Artefact, LoadedArtefact, load_artefact

SCHEMA = "rip.linear/1"
#: States of the linear model: alpha, beta, alpha_dot, beta_dot.
N_STATES = 4


@dataclass(frozen=True)
class LinearArtefact(LoadedArtefact):
    """A loaded ``rip.linear/1`` artefact, checked.

    Attributes
    ----------
    A : ndarray (4, 4)
        Continuous state matrix about the upright [1/s, 1/s^2].
    B : ndarray (4, 1)
        Continuous input matrix [rad/(V s^2) in its last two rows].
    rho : ndarray (7,) or None
        The rho it was linearised from (``rip linearize`` stores it), else None.
    dt : float or None
        Sample time of the zero-order-hold model [s]; None when it was not sampled.
    delay : int or float
        Input delay of the sampled model [samples]: an int when whole, a float when
        fractional (an identified delay); 0 when it was not sampled.
    Ad, Bd : ndarray (4, 4), (4, 1) or None
        The sampled model without its delay states, with ``dt``.
    artefact : the artefact as loaded (its ``meta``, path and sha256).
    """

    A: np.ndarray
    B: np.ndarray
    rho: np.ndarray | None
    dt: float | None
    delay: int | float
    Ad: np.ndarray | None
    Bd: np.ndarray | None
    artefact: Artefact

    def log_options(self) -> tuple[dict | None, str | None]:
        """How the identification up the lineage read its logs, and its command
        (:func:`~rip_cli.artefacts.lineage.log_options_of`)."""
        return log_options_of(self.meta)


def load_linear(path: str | Path) -> LinearArtefact:
    """Load and check a ``rip.linear/1`` artefact (the one loader of the linear model).

    Raises
    ------
    InputError
        Naming the artefact and the array: a malformed ``A``, ``B``, ``rho``, or a sampled
        model without ``Ad``/``Bd``. The ranges of ``dt`` and ``delay`` are checked by
        :func:`~rip_cli.artefacts.store.load_artefact`.
    """
    artefact = load_artefact(path, SCHEMA)
    A = artefact.array("A", (N_STATES, N_STATES))
    B = artefact.array("B", (N_STATES, 1))
    rho = artefact.array("rho", (7,)) if "rho" in artefact.arrays else None
    if "dt" not in artefact.arrays:
        return LinearArtefact(A=A, B=B, rho=rho, dt=None, delay=0, Ad=None, Bd=None, artefact=artefact)
    dt = float(artefact.array("dt", ()))
    delay = float(artefact.array("delay", ())) if "delay" in artefact.arrays else 0.0
    Ad = artefact.array("Ad", (N_STATES, N_STATES))
    Bd = artefact.array("Bd", (N_STATES, 1))
    return LinearArtefact(A=A, B=B, rho=rho, dt=dt, delay=int(delay) if delay.is_integer() else delay, Ad=Ad, Bd=Bd,
                          artefact=artefact)

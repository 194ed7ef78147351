"""The gains, ``rip.gains/1``, as one type with one loader (docs/contract.md, Artefacts).

:func:`load_gains` is the only reader of a ``rip.gains/1`` artefact: ``K`` (1, 4) for
``u = -K x``, the sample time and input delay the design was made for, its method, the
swing-up it carries (``design --swing-up``) and its lineage, checked once. Every command
that takes gains (``simulate``, ``verify``, ``report``, ``identify --feedback``, ``simulate
--hidden-gains``) gets them from the :class:`GainsArtefact` it returns.
:func:`gains_argument` reads the one option value that is either a gains artefact or the
four gains written out (``GAINS.npz|k1,k2,k3,k4``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rip_cli.artefacts.lineage import designed_from, lineage_fit
from rip_cli.artefacts.store import Artefact, LoadedArtefact, load_artefact
from rip_cli.core.errors import InputError

SCHEMA = "rip.gains/1"


@dataclass(frozen=True)
class SwingUpRecord:
    """The swing-up a gains artefact carries, as it records it (``swingup_*``).

    Attributes
    ----------
    names : tuple of str (n,)
        The parameters' names, in the order of ``values``.
    values : ndarray (n,)
        Their values (units by name: :data:`rip_cli.loop.swingup_law.PARAM_UNITS`);
        their meaning is checked by :meth:`rip_cli.loop.swingup_law.SwingUpParams.from_arrays`.
    rho : ndarray (7,)
        The rho the swing-up was designed on.
    """

    names: tuple[str, ...]
    values: np.ndarray
    rho: np.ndarray


@dataclass(frozen=True)
class GainsArtefact(LoadedArtefact):
    """A loaded ``rip.gains/1`` artefact, checked.

    Attributes
    ----------
    K : ndarray (1, 4)
        Gains of ``u = -K x`` [V/rad, V s/rad].
    dt : float
        The sample time the gains were designed for [s]; 0 for a continuous design.
    delay : int, float or None
        The input delay the design was checked on [samples]: an int when whole, a float
        when fractional (designed on an identified delay), None when not recorded.
    swingup : SwingUpRecord or None
        The swing-up of ``design --swing-up``, else None.
    artefact : the artefact as loaded (its ``meta``, path and sha256).
    """

    K: np.ndarray
    dt: float
    delay: int | float | None
    swingup: SwingUpRecord | None
    artefact: Artefact

    @property
    def method(self) -> str | None:
        """How the gains were designed (``lqr``, ``dlqr``, ``place``, …) as recorded, else None."""
        method = self.meta.get("method")
        if method is None and "method" in self.artefact.arrays:
            method = self.artefact.arrays["method"]
        return None if method is None else str(method)

    def lineage_fit(self) -> dict[str, float]:
        """The R² figures of the identification up the lineage (:func:`~rip_cli.artefacts.lineage.lineage_fit`)."""
        return lineage_fit(self.meta)

    def designed_from(self) -> dict | None:
        """The model the gains were designed from (:func:`~rip_cli.artefacts.lineage.designed_from`)."""
        return designed_from(self.meta)

    def mismatch(self, checked_sha256: str, checked_path: str) -> str | None:
        """A warning when the gains were designed from another model than the one being checked."""
        source = self.designed_from()
        if source is not None and source["sha256"] != checked_sha256:
            return (f"gains {self.path} were designed from {source['path']} (sha256 {source['sha256'][:12]}…), "
                    f"not from {checked_path} (sha256 {checked_sha256[:12]}…) that this command checks against")
        return None


def load_gains(path: str | Path, data: bytes | None = None) -> GainsArtefact:
    """Load and check a ``rip.gains/1`` artefact (the one loader of gains).

    Parameters
    ----------
    path : path or ``-``
    data : bytes, optional
        The file's bytes when the caller has read them already (the file is read once).

    Raises
    ------
    InputError
        Naming the artefact and the array: a malformed ``K``, ``dt``, ``delay`` or ``swingup_*``.
    """
    artefact = load_artefact(path, SCHEMA, data=data)
    K = artefact.array("K", (1, 4))
    # Its range (0, or a sample time; docs/contract.md, Every command) is checked by load_artefact.
    dt = float(artefact.array("dt", ()))
    delay: int | float | None = None
    if "delay" in artefact.arrays:
        value = float(artefact.array("delay", ()))  # in range: checked by load_artefact
        delay = int(value) if value.is_integer() else value
    return GainsArtefact(K=K, dt=dt, delay=delay, swingup=_swingup(artefact), artefact=artefact)


def _swingup(artefact: Artefact) -> SwingUpRecord | None:
    arrays = artefact.arrays
    if "swingup_params" not in arrays:
        return None
    where = f"artefact {artefact.path}"
    if "swingup_names" not in arrays or arrays["swingup_names"].dtype.kind != "U":
        raise InputError(f"{where}: has 'swingup_params' but no 'swingup_names' naming them")
    values = arrays["swingup_params"]
    if values.dtype.kind not in "fiu" or values.ndim != 1:
        raise InputError(f"{where}: 'swingup_params' must be a 1-D array of numbers, got shape {values.shape}")
    names = tuple(str(name) for name in np.atleast_1d(arrays["swingup_names"]))
    return SwingUpRecord(names=names, values=values.astype(float), rho=artefact.array("swingup_rho", (7,)))


def gains_argument(text: str, option: str) -> tuple[np.ndarray, GainsArtefact | None]:
    """The value of an option taking ``GAINS.npz|k1,k2,k3,k4``: the four gains (4,) and the
    artefact they came from (None for gains written out).

    A value naming a ``.npz`` or an existing file is a gains artefact; anything else must
    be 4 finite comma-separated numbers (nothing is evaluated).

    Raises
    ------
    InputError
        Naming ``option``: an unreadable artefact, or text that is not 4 finite numbers.
    """
    if text.lower().endswith(".npz") or Path(text).is_file():
        gains = load_gains(text)
        return gains.K.reshape(4), gains
    parts = [part.strip() for part in text.split(",")]
    try:
        K = np.array([float(part) for part in parts])
    except ValueError:
        raise InputError(f"{option}: {text!r} is neither a gains artefact (.npz) nor 4 numbers k1,k2,k3,k4") from None
    if K.shape != (4,) or not np.all(np.isfinite(K)):
        raise InputError(f"{option} needs 4 finite comma-separated gains k1,k2,k3,k4; got {text!r}")
    return K, None

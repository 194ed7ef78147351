"""Artefacts passed between stages, and atomic output files.

An artefact is a ``.npz`` of numeric and string arrays only, always loaded with
``allow_pickle=False``. Each carries ``schema`` (``rip.rho/1``, ``rip.linear/1``,
``rip.gains/1``) and ``meta``, a JSON string: tool version, command line, UTC time,
the sha256 of every input file and, for inputs that were artefacts themselves, their
own meta (``lineage``), so any artefact tells the whole chain that produced it.

Every output goes through :func:`atomic_write`: a temporary file beside the target,
renamed over it only once complete, so a failed run never leaves a half-written file
or destroys the previous one.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import io
import json
import os
import sys
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import numpy as np

from . import __version__
from .errors import InputError

SCHEMAS = ("rip.rho/1", "rip.linear/1", "rip.gains/1")
#: The arrays each schema promises (docs/contract.md), with their shapes; checked on every load.
REQUIRED_ARRAYS = {
    "rip.rho/1": {"rho": (7,), "rho_cov": (7, 7)},
    "rip.linear/1": {"A": (4, 4), "B": (4, 1)},
    "rip.gains/1": {"K": (1, 4), "dt": ()},
}


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_input_bytes(path: str | Path, what: str = "input") -> bytes:
    """The bytes of ``path``, or of standard input for ``-``."""
    if str(path) == "-":
        return sys.stdin.buffer.read()
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise InputError(f"{what} {path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{what} {path}: is a directory, expected a file") from None
    except OSError as exc:
        raise InputError(f"{what} {path}: cannot be read ({exc.strerror})") from None


@dataclass
class Provenance:
    """Collects the inputs of one run for the ``meta`` of its outputs."""

    command: list[str] = field(default_factory=lambda: list(sys.argv))
    inputs: list[dict] = field(default_factory=list)
    lineage: list[dict] = field(default_factory=list)

    def add_file(self, path: str | Path, data: bytes, schema: str | None = None, role: str | None = None) -> dict:
        """Record an input file by its sha256; ``role`` says what it was used for
        (e.g. ``"validation"``, ``"compare"``). Returns the entry."""
        entry = {"path": str(path), "sha256": sha256_bytes(data)}
        if schema:
            entry["schema"] = schema
        if role:
            entry["role"] = role
        self.inputs.append(entry)
        return entry

    def add_artefact(self, artefact: "Artefact") -> None:
        self.inputs.append({"path": artefact.path, "sha256": artefact.sha256, "schema": artefact.schema})
        self.lineage.append(artefact.meta)

    def meta(self, **extra) -> dict:
        meta = {
            "tool": "rip",
            "version": __version__,
            "command": self.command,
            "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "inputs": self.inputs,
            "lineage": self.lineage,
        }
        meta.update(extra)
        return meta


@dataclass
class Artefact:
    """A loaded artefact: its schema, arrays, meta, and the sha256 of its file."""

    schema: str
    arrays: dict[str, np.ndarray]
    meta: dict
    path: str
    sha256: str

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.arrays[key]
        except KeyError:
            raise InputError(f"artefact {self.path}: has no array '{key}' ({self.schema})") from None

    def array(self, key: str, shape: tuple[int, ...]) -> np.ndarray:
        """Array ``key`` as floats, checked to have ``shape`` and finite values."""
        value = self[key]
        if value.dtype.kind not in "fiu" or value.shape != shape:
            raise InputError(
                f"artefact {self.path}: array '{key}' has shape {value.shape} and dtype "
                f"{value.dtype}; expected numbers of shape {shape}"
            )
        value = value.astype(float)
        if not np.all(np.isfinite(value)):
            raise InputError(f"artefact {self.path}: array '{key}' holds NaN or infinite values")
        return value


def save_artefact(path: str | Path, schema: str, arrays: dict[str, np.ndarray], meta: dict) -> str:
    """Write an artefact atomically; returns the sha256 of the bytes written.

    ``arrays`` must be numeric or string arrays.
    """
    if schema not in SCHEMAS:
        raise ValueError(f"unknown schema {schema!r}")
    payload = {"schema": np.array(schema), "meta": np.array(json.dumps(meta, sort_keys=True))}
    for key, value in arrays.items():
        value = np.asarray(value)
        if value.dtype.kind not in "biufcU":
            raise ValueError(f"array {key!r} has dtype {value.dtype}; artefacts hold numbers and text only")
        payload[key] = value
    buffer = io.BytesIO()
    np.savez(buffer, **payload)
    data = buffer.getvalue()
    atomic_write(path, data)
    return sha256_bytes(data)


def load_artefact(path: str | Path, expect: str | tuple[str, ...]) -> Artefact:
    """Load and check an artefact.

    Parameters
    ----------
    path : path or ``-``
    expect : schema or tuple of schemas the caller accepts, e.g. ``"rip.rho/1"``.

    Raises
    ------
    InputError
        Missing or corrupt file, pickled content, another kind of artefact, or a newer
        schema than this rip reads.
    """
    expect = (expect,) if isinstance(expect, str) else tuple(expect)
    data = read_input_bytes(path, "artefact")
    where = f"artefact {path}"
    # Checked first: np.load would take any other file for a pickle or a bare .npy.
    if not data.startswith(b"PK"):
        raise InputError(f"{where}: not a .npz artefact")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {key: npz[key] for key in npz.files}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(f"{where}: holds pickled objects, which rip never loads") from None
        raise InputError(f"{where}: not a valid .npz artefact ({exc})") from None
    except (OSError, EOFError, zipfile.BadZipFile, KeyError, NotImplementedError, RuntimeError, zlib.error) as exc:
        # A damaged archive fails in zipfile or zlib in many ways (version, CRC, inflate).
        raise InputError(f"{where}: not a valid .npz artefact ({type(exc).__name__})") from None
    schema_arr = arrays.pop("schema", None)
    meta_arr = arrays.pop("meta", None)
    if schema_arr is None or schema_arr.dtype.kind != "U" or schema_arr.shape != ():
        raise InputError(f"{where}: has no 'schema' string; not a rip artefact")
    schema = str(schema_arr)
    kind, _, version = schema.partition("/")
    accepted = ", ".join(expect)
    known = {s.partition("/")[0]: int(s.partition("/")[2]) for s in SCHEMAS}
    if kind in known and version.isdigit() and int(version) > known[kind]:
        raise InputError(
            f"{where}: schema {schema} is newer than this rip (version {__version__}) reads; "
            f"upgrade rip"
        )
    if schema not in expect:
        raise InputError(f"{where}: is a {schema} artefact; expected {accepted}")
    for key, value in arrays.items():
        # No array rip writes holds NaN or inf; one that does was damaged.
        if value.dtype.kind in "fc" and not np.all(np.isfinite(value)):
            raise InputError(f"{where}: array '{key}' holds NaN or infinite values")
        if value.dtype.kind not in "biufcU":
            raise InputError(f"{where}: array '{key}' has dtype {value.dtype}; artefacts hold numbers and text only")
    if meta_arr is None or meta_arr.dtype.kind != "U" or meta_arr.shape != ():
        raise InputError(f"{where}: has no 'meta' string (its provenance); not a complete rip artefact")
    try:
        meta = json.loads(str(meta_arr))
    except json.JSONDecodeError:
        raise InputError(f"{where}: its 'meta' is not valid JSON") from None
    if not isinstance(meta, dict):
        raise InputError(f"{where}: its 'meta' is not a JSON object")
    artefact = Artefact(schema=schema, arrays=arrays, meta=meta, path=str(path), sha256=sha256_bytes(data))
    for key, shape in REQUIRED_ARRAYS[schema].items():
        artefact.array(key, shape)
    return artefact


def atomic_write(path: str | Path, data: bytes | str | Callable[[io.IOBase], None]) -> None:
    """Write ``data`` to ``path`` (``-`` = standard output) all at once or not at all.

    ``data`` is bytes, text, or a function that writes to a binary file object.
    """
    if isinstance(data, str):
        data = data.encode("utf-8")
    if str(path) == "-":
        out = sys.stdout.buffer
        if callable(data):
            buffer = io.BytesIO()
            data(buffer)
            data = buffer.getvalue()
        out.write(data)
        out.flush()
        return
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"output {path}: directory {directory} does not exist")
    with _temporary_beside(path) as (handle, tmp_name):
        if callable(data):
            data(handle)
        else:
            handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
        handle.close()
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_name, _output_mode(path))
        os.replace(tmp_name, path)


def _output_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def _temporary_beside(path: Path) -> Iterator[tuple[io.BufferedWriter, str]]:
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    except OSError as exc:
        raise InputError(f"output {path}: cannot be written ({exc.strerror})") from None
    handle = os.fdopen(fd, "wb")
    try:
        yield handle, tmp_name
    finally:
        if not handle.closed:
            handle.close()
        if os.path.exists(tmp_name):
            os.unlink(tmp_name)


def load_gains(path: str | Path) -> tuple[np.ndarray, float, Artefact]:
    """Load a ``rip.gains/1`` artefact: ``K`` of shape (1, 4) for ``u = -K x``, and ``dt``.

    ``dt`` is the sample time the gains were designed for [s]; 0 for a
    continuous-time design.
    """
    artefact = load_artefact(path, "rip.gains/1")
    K = artefact.array("K", (1, 4))
    dt = artefact.array("dt", ())
    if dt < 0:
        raise InputError(f"artefact {path}: 'dt' must be >= 0 (0 = continuous design), got {dt:g}")
    return K, float(dt), artefact


def load_rho(path: str | Path) -> tuple[np.ndarray, np.ndarray, Artefact]:
    """Load a ``rip.rho/1`` artefact: ``rho`` (7,) and its covariance ``rho_cov`` (7, 7).

    The covariance is checked to be one (symmetric, no negative eigenvalue) and returned
    symmetrised; physical consistency of ``rho`` is the caller's to judge.
    """
    artefact = load_artefact(path, "rip.rho/1")
    where = f"artefact {path}"
    rho = artefact.array("rho", (7,))
    cov = artefact.array("rho_cov", (7, 7))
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
    return rho, cov, artefact


def design_source(gains_meta: dict) -> dict | None:
    """The model the gains were designed from, as recorded in their lineage.

    Follows ``gains -> linear -> model``: returns the linear artefact's first input
    (``{"path", "sha256", "schema"?}``; a ``rip.rho/1`` artefact or a rig file), or
    ``None`` when the gains carry no such record.
    """
    for linear_meta in gains_meta.get("lineage", []):
        if not isinstance(linear_meta, dict):
            continue
        for entry in linear_meta.get("inputs", []):
            if isinstance(entry, dict) and entry.get("sha256") and entry.get("role") is None:
                return entry
    return None


def provenance_mismatch(gains: Artefact, checked_sha256: str, checked_path: str) -> str | None:
    """A warning when ``gains`` were designed from another model than the one being checked."""
    source = design_source(gains.meta)
    if source is not None and source["sha256"] != checked_sha256:
        return (f"gains {gains.path} were designed from {source['path']} (sha256 {source['sha256'][:12]}…), "
                f"not from {checked_path} (sha256 {checked_sha256[:12]}…) that this run checks against")
    return None

"""Artefacts passed between stages: their schemas, provenance, writing and checked loading.

An artefact is a ``.npz`` of numeric and string arrays only, always loaded with
``allow_pickle=False``. Each carries ``schema`` (``rip.rho/1``, ``rip.linear/1``,
``rip.gains/1``) and ``meta``, a JSON string: tool version, command line, UTC time,
the sha256 of every input file and, for inputs that were artefacts themselves, their
own meta (``lineage``), so any artefact tells the whole chain that produced it.

:func:`save_artefact` writes through the command's output transaction
(:mod:`rip_cli.core.transaction`); :func:`load_artefact` reads within the input limits
(:mod:`rip_cli.core.inputs`) and checks the npz member headers and the ``meta`` JSON before
anything is decompressed (docs/contract.md, Artefacts).
"""


from __future__ import annotations

import datetime as _dt
import io
import json
import math
import sys
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rip_cli import __version__
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import describe_content, env_limit, read_input_bytes, sha256_bytes
from rip_cli.core.messages import clip_path, size_text
from rip_cli.core.options import INPUT_DELAY, SAMPLE_TIME
from rip_cli.core.transaction import atomic_write

SCHEMAS = ("rip.rho/1", "rip.linear/1", "rip.gains/1")
#: The arrays each schema promises (docs/contract.md), with their shapes; checked on every load.
REQUIRED_ARRAYS: dict[str, dict[str, tuple[int, ...]]] = {
    "rip.rho/1": {"rho": (7,), "rho_cov": (7, 7)},
    "rip.linear/1": {"A": (4, 4), "B": (4, 1)},
    "rip.gains/1": {"K": (1, 4), "dt": ()},
}
#: Every array each schema names (docs/contract.md, Artefacts): only these members are
#: loaded; any other member of the file is neither decompressed nor kept.
SCHEMA_ARRAYS = {
    "rip.rho/1": ("rho", "rho_cov", "std", "ci95", "names", "rho_ls", "rho_cov_ls", "delay", "delay_std",
                  "beta_offset", "beta_offset_std", "feedback_K", "feedback_about", "feedback_v0",
                  "feedback_estimated", "feedback_cov", "feedback_velocity_cutoff"),
    "rip.linear/1": ("A", "B", "Ad", "Bd", "dt", "rho", "sigma", "delay", "Ad_aug", "Bd_aug"),
    "rip.gains/1": ("K", "dt", "checked_dt", "delay", "closed_loop_poles", "method", "Q", "R", "requested_poles",
                    "swingup_params", "swingup_names", "swingup_rho"),
}



def max_unpacked_bytes() -> int:
    """The most an artefact's members may unpack to in all: RIP_MAX_UNPACKED_MB, else 64 MB."""
    return int(min(env_limit("RIP_MAX_UNPACKED_MB", DEFAULT_MAX_UNPACKED_MB, "megabytes"), 1e9) * 2**20)


@dataclass
class Provenance:
    """Collects the inputs of one command for the ``meta`` of its outputs."""

    command: list[str] = field(default_factory=lambda: list(sys.argv))
    inputs: list[dict] = field(default_factory=list)
    lineage: list[dict] = field(default_factory=list)

    def add_file(self, path: str | Path, data: bytes, schema: str | None = None, role: str | None = None) -> dict:
        """Record an input file by its sha256; ``role`` says what it was used for
        (e.g. ``"validation"``, ``"compare"``). Returns the entry."""
        return self.add_digest(path, sha256_bytes(data), schema, role)

    def add_digest(self, path: str | Path, sha256: str, schema: str | None = None, role: str | None = None) -> dict:
        """Record an input file already read, by the sha256 of its bytes (a loaded rig's
        :attr:`~rip_cli.plant.rig.Rig.sha256`): the file is not read again. Returns the entry."""
        entry = {"path": str(path), "sha256": sha256}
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


class LoadedArtefact:
    """What a typed artefact (:class:`~rip_cli.artefacts.rho.RhoArtefact`, ``LinearArtefact``,
    ``GainsArtefact``) tells of the file it was loaded from: its dataclass's ``artefact`` field."""

    artefact: Artefact

    @property
    def source(self) -> str:
        return self.artefact.path

    @property
    def path(self) -> str:
        return self.artefact.path

    @property
    def sha256(self) -> str:
        return self.artefact.sha256

    @property
    def schema(self) -> str:
        return self.artefact.schema

    @property
    def meta(self) -> dict:
        return self.artefact.meta

    @property
    def lineage(self) -> list[dict]:
        """The metas of the artefacts this one was made from (the nearest first)."""
        return list(self.meta.get("lineage", []))


def save_artefact(path: str | Path, schema: str, arrays: dict[str, np.ndarray], meta: dict) -> str:
    """Write an artefact atomically; returns the sha256 of the bytes written.

    ``arrays`` must be numeric or string arrays.
    """
    if schema not in SCHEMAS:
        raise ValueError(f"unknown schema {schema!r}")
    unnamed = sorted(set(arrays) - set(SCHEMA_ARRAYS[schema]))
    if unnamed:
        # A reader loads only the arrays its schema names: one written beyond them would be lost.
        raise ValueError(f"array(s) {', '.join(unnamed)} are not named by {schema} (SCHEMA_ARRAYS, "
                         "docs/contract.md, Artefacts)")
    payload: dict[str, np.ndarray] = {"schema": np.array(schema), "meta": np.array(json.dumps(meta, sort_keys=True))}
    for key, value in arrays.items():
        value = np.asarray(value)
        if value.dtype.kind not in "biufcU":
            raise ValueError(f"array {key!r} has dtype {value.dtype}; artefacts hold numbers and text only")
        payload[key] = value
    buffer = io.BytesIO()
    np.savez(buffer, **payload)  # type: ignore[arg-type]  # the stubs type **kwds as allow_pickle's bool
    data = buffer.getvalue()
    atomic_write(path, data)
    return sha256_bytes(data)


def load_artefact(path: str | Path, expect: str | tuple[str, ...], data: bytes | None = None) -> Artefact:
    """Load and check an artefact.

    Parameters
    ----------
    path : path or ``-``
    expect : schema or tuple of schemas the caller accepts, e.g. ``"rip.rho/1"``.
    data : bytes, optional
        The file's bytes when the caller has read them already (each file is read once
        per run); otherwise read from ``path`` within the input limits.

    Raises
    ------
    InputError
        Missing or corrupt file, pickled content, another kind of artefact, or a newer
        schema than this rip reads.
    """
    expect = (expect,) if isinstance(expect, str) else tuple(expect)
    if data is None:
        data = read_input_bytes(path, "artefact")
    where = f"artefact {path}"
    # Checked first: np.load would take any other file for a pickle or a bare .npy.
    if not data.startswith(b"PK"):
        kind = describe_content(data)
        raise InputError(f"{where}: not a .npz artefact" + (f"; it is {kind} (arguments swapped?)" if kind else ""))
    _check_members(data, where)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            # The schema first: it says which members are read; the others stay packed.
            present = set(npz.files)
            head = {key: npz[key] for key in ("schema", "meta") if key in present}
            named = head.get("schema")
            wanted = SCHEMA_ARRAYS.get(str(named), ()) if named is not None and named.dtype.kind == "U" else ()
            arrays = {**head, **{key: npz[key] for key in wanted if key in present}}
    except ValueError as exc:
        if "pickle" in str(exc).lower():
            raise InputError(f"{where}: holds pickled objects, which rip never loads") from None
        raise InputError(f"{where}: not a valid .npz artefact ({clip_path(exc)})") from None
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
    meta = parse_meta(str(meta_arr), where)
    artefact = Artefact(schema=schema, arrays=arrays, meta=meta, path=str(path), sha256=sha256_bytes(data))
    for key, shape in REQUIRED_ARRAYS[schema].items():
        artefact.array(key, shape)
    _check_scalars(artefact, where)
    return artefact


#: The scalars a later stage relies on, by schema, with the contract's range for each
#: (docs/contract.md, Every command: a sample time, an input delay); ``True`` where 0
#: is also taken (a gains artefact's dt = 0: a continuous design).
_SCALAR_RANGES = {
    "rip.rho/1": (("delay", INPUT_DELAY, False),),
    "rip.linear/1": (("dt", SAMPLE_TIME, False), ("delay", INPUT_DELAY, False)),
    "rip.gains/1": (("dt", SAMPLE_TIME, True), ("checked_dt", SAMPLE_TIME, True), ("delay", INPUT_DELAY, False)),
}


def _check_scalars(artefact: Artefact, where: str) -> None:
    """Each scalar of :data:`_SCALAR_RANGES` the artefact holds is in its range, named as the
    artefact's key (never as the command-line option of the same range)."""
    for key, option, zero in _SCALAR_RANGES.get(artefact.schema, ()):
        if key not in artefact.arrays:
            continue
        value = float(artefact.array(key, ()))
        if not (option.accepts(value) or (zero and value == 0)):
            expected = f"0 or {option.expected}" if zero else option.expected
            raise InputError(f"{where}: '{key}' must be {expected}, got {value:g}; the file is damaged or was "
                             "not written by rip")


#: Largest array an artefact member may hold [bytes], and most members: rip's own
#: artefacts hold a few kilobytes; beyond these a file is damaged or hostile.
MAX_MEMBER_BYTES = 64 * 2**20
MAX_MEMBERS = 256
#: Default largest total an artefact's members unpack to [MB]; RIP_MAX_UNPACKED_MB raises it.
DEFAULT_MAX_UNPACKED_MB = 64
UNPACKED_HINT = "raise the limit with RIP_MAX_UNPACKED_MB=N"
#: Largest ``meta`` JSON [characters] and nesting depth.
MAX_META_CHARS = 4 * 2**20
MAX_META_DEPTH = 64


def _check_members(data: bytes, where: str) -> None:
    """Read each member's zip and ``.npy`` headers, before anything is decompressed whole.

    Refuses members that are not ``.npy`` arrays, pickled (object) arrays, arrays whose
    declared shape and dtype do not match the member's size, and arrays above
    :data:`MAX_MEMBER_BYTES` (a 4 MB npz can declare a 4 GB array of zeros).
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, OSError, EOFError, ValueError, NotImplementedError):
        raise InputError(f"{where}: not a valid .npz artefact (a damaged zip archive)") from None
    with archive:
        members = archive.infolist()
        if len(members) > MAX_MEMBERS:
            raise InputError(f"{where}: has {len(members)} members; a rip artefact has at most {MAX_MEMBERS}")
        # The zip's own sizes, summed before any member is decompressed: 20 members of 64 MB
        # of zeros pack into 1 MB.
        total, limit = sum(info.file_size for info in members), max_unpacked_bytes()
        if total > limit:
            raise InputError(f"{where}: its members unpack to {size_text(total)} in all, above the "
                             f"{size_text(limit)} limit (rip's artefacts hold kilobytes); {UNPACKED_HINT}")
        for info in members:
            name = clip_path(info.filename, 40)
            if not info.filename.endswith(".npy"):
                raise InputError(f"{where}: member {name} is not a .npy array; not a rip artefact")
            if info.file_size > MAX_MEMBER_BYTES:
                raise InputError(f"{where}: member {name} unpacks to {size_text(info.file_size)}, above the "
                                 f"{size_text(MAX_MEMBER_BYTES)} a rip array may hold")
            try:
                with archive.open(info) as handle:
                    version = np.lib.format.read_magic(handle)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
                    elif version in ((2, 0), (3, 0)):
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
                    else:
                        raise ValueError("unknown .npy version")
                    header = handle.tell() if handle.seekable() else None
            except Exception:  # noqa: BLE001 - NumPy parses a damaged header with ast/tokenize: any of their errors
                raise InputError(f"{where}: member {name} is not a readable .npy array") from None
            if dtype.hasobject:
                raise InputError(f"{where}: holds pickled objects, which rip never loads")
            count = math.prod(shape)
            declared = count * dtype.itemsize
            if declared > MAX_MEMBER_BYTES:
                raise InputError(f"{where}: member {name} declares an array of {size_text(declared)}, above the "
                                 f"{size_text(MAX_MEMBER_BYTES)} a rip array may hold")
            if header is not None and info.file_size - header != declared:
                raise InputError(f"{where}: member {name} declares shape {clip_path(shape, 40)} of {dtype} "
                                 f"({declared} bytes) but holds {info.file_size - header}; the file is damaged")


def parse_meta(text: str, where: str) -> dict:
    """An artefact's ``meta``: a JSON object, bounded, with the types rip relies on.

    NaN and infinities are refused (rip never writes them, and ``--json`` cannot
    print them), as is nesting beyond :data:`MAX_META_DEPTH`.
    """
    if len(text) > MAX_META_CHARS:
        raise InputError(f"{where}: its 'meta' is {size_text(len(text))}; rip writes a few kilobytes")

    def refuse_constant(name):
        raise ValueError(f"{name} is not a JSON number")

    try:
        meta = json.loads(text, parse_constant=refuse_constant)
    except RecursionError:
        raise InputError(f"{where}: its 'meta' JSON is nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError included
        raise InputError(f"{where}: its 'meta' is not valid JSON ({clip_path(exc)})") from None
    if not isinstance(meta, dict):
        raise InputError(f"{where}: its 'meta' is not a JSON object")
    _check_meta(meta, where, "meta", 0)
    return meta


def _check_meta(meta: dict, where: str, key: str, depth: int) -> None:
    """The keys rip reads from a meta (and from each meta in its lineage) have their types."""
    if depth > MAX_META_DEPTH:
        raise InputError(f"{where}: its '{key}' is nested more than {MAX_META_DEPTH} levels deep")
    stack = [(meta, depth)]
    while stack:
        value, level = stack.pop()
        if level > MAX_META_DEPTH:
            raise InputError(f"{where}: its '{key}' is nested more than {MAX_META_DEPTH} levels deep")
        if isinstance(value, dict):
            stack.extend((v, level + 1) for v in value.values())
        elif isinstance(value, list):
            stack.extend((v, level + 1) for v in value)
    for name in ("tool", "version", "created_utc"):
        if name in meta and not isinstance(meta[name], str):
            raise InputError(f"{where}: '{key}.{name}' must be text")
    if "command" in meta and not (isinstance(meta["command"], list) and all(isinstance(c, str) for c in meta["command"])):
        raise InputError(f"{where}: '{key}.command' must be a list of strings")
    for name in ("inputs", "lineage"):
        if name in meta and not (isinstance(meta[name], list) and all(isinstance(e, dict) for e in meta[name])):
            raise InputError(f"{where}: '{key}.{name}' must be a list of objects")
    for entry in meta.get("inputs", []):
        for field_name in ("path", "sha256", "schema", "role"):
            if field_name in entry and not isinstance(entry[field_name], str):
                raise InputError(f"{where}: '{key}.inputs[].{field_name}' must be text")
    for parent in meta.get("lineage", []):
        _check_meta(parent, where, f"{key}.lineage[]", depth + 1)

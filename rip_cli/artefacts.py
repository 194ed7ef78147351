"""Artefacts passed between stages, and atomic output files.

An artefact is a ``.npz`` of numeric and string arrays only, always loaded with
``allow_pickle=False``. Each carries ``schema`` (``rip.rho/1``, ``rip.linear/1``,
``rip.gains/1``) and ``meta``, a JSON string: tool version, command line, UTC time,
the sha256 of every input file and, for inputs that were artefacts themselves, their
own meta (``lineage``), so any artefact tells the whole chain that produced it.

Every output goes through :func:`atomic_write`. Inside a :class:`Transaction` (every
CLI command runs in one) outputs are staged and committed together once the whole run
has succeeded: a temporary file beside each regular-file target, renamed over it at the
end; devices, FIFOs and standard output are written in place, never replaced; a symlink
is written through. A failed or interrupted run never leaves a half-written file, a
temporary file, or a destroyed previous output.

Inputs are bounded here too: :func:`read_input_bytes` (size limit), :func:`load_artefact`
(npz member headers, ``meta`` JSON), :func:`check_memory` (a run's estimated peak).
"""

from __future__ import annotations

import contextlib
import contextvars
import datetime as _dt
import errno
import hashlib
import io
import json
import math
import os
import stat
import sys
import tempfile
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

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


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_input_bytes(path: str | Path, what: str = "input") -> bytes:
    """The bytes of ``path``, or of standard input for ``-``, within the input size limit.

    Reads in chunks, so a device (``/dev/zero``) or a huge file is refused at the limit
    (:func:`max_input_bytes`) instead of filling memory. A path that is also one of
    the run's outputs (:meth:`Transaction.claim`) is refused.
    """
    limit = max_input_bytes()
    where = f"{what} {path}"
    if str(path) == "-":
        return read_limited(sys.stdin.buffer, limit, where)
    path = Path(path)
    run = _CURRENT.get()
    if run is not None:
        run.check_not_output(path, what)
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{where}: is a directory, expected a file")
        if stat.S_ISREG(st.st_mode) and st.st_size > limit:
            raise InputError(f"{where}: is {_size_text(st.st_size)}, above the {_size_text(limit)} input limit; "
                             f"{LIMIT_HINT}")
        with open(path, "rb") as handle:
            return read_limited(handle, limit, where)
    except FileNotFoundError:
        raise InputError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{where}: is a directory, expected a file") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({_strerror(exc)})") from None


#: Default largest input file [bytes]; RIP_MAX_INPUT_MB or --max-input-mb raise it.
DEFAULT_MAX_INPUT_MB = 512
LIMIT_HINT = "raise the limit with --max-input-mb N (or RIP_MAX_INPUT_MB=N)"


def max_input_bytes() -> int:
    """The input size limit of this run: --max-input-mb, else RIP_MAX_INPUT_MB, else 512 MB."""
    run = _CURRENT.get()
    if run is not None and run.max_input_mb is not None:
        megabytes = run.max_input_mb
    else:
        text = os.environ.get("RIP_MAX_INPUT_MB", "")
        try:
            megabytes = float(text) if text.strip() else DEFAULT_MAX_INPUT_MB
        except ValueError:
            raise InputError(f"RIP_MAX_INPUT_MB must be a number of megabytes, got {clip(text)}") from None
    if not (math.isfinite(megabytes) and megabytes > 0):
        raise InputError(f"the input size limit must be a positive number of megabytes, got {megabytes:g}")
    return int(min(megabytes, 1e9) * 2**20)


def env_limit(name: str, default: float, what: str) -> float:
    """A bound of this run from the environment variable ``name`` (a positive number), else ``default``.

    One reader for every bound an environment variable overrides (docs/contract.md,
    Every command), so each refuses a bad value the same way, naming the variable.
    """
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number ({what}), got {clip(text)}")
    return value


def max_unpacked_bytes() -> int:
    """The most an artefact's members may unpack to in all: RIP_MAX_UNPACKED_MB, else 64 MB."""
    return int(min(env_limit("RIP_MAX_UNPACKED_MB", DEFAULT_MAX_UNPACKED_MB, "megabytes"), 1e9) * 2**20)


def compression_of(data: bytes) -> str | None:
    """``"gzip"``, ``"bzip2"`` or ``"xz"`` when ``data`` starts with that format's magic bytes, else None."""
    if data.startswith(b"\x1f\x8b"):
        return "gzip"
    # "BZh", a block size digit, then a block's or the end of stream's magic.
    if data[:3] == b"BZh" and data[3:4].isdigit() and data[4:10] in (b"1AY&SY", b"\x17rE8P\x90"):
        return "bzip2"
    if data.startswith(b"\xfd7zXZ\x00"):
        return "xz"
    return None


def read_limited(handle, limit: int, where: str) -> bytes:
    """At most ``limit`` bytes of ``handle``, read in chunks: one more is refused naming ``where``."""
    chunks, total = [], 0
    while True:
        chunk = handle.read(min(1 << 20, limit + 1 - total))
        if not chunk:
            break
        chunks.append(chunk)
        total += len(chunk)
        if total > limit:
            raise InputError(f"{where}: is larger than the {_size_text(limit)} input limit; {LIMIT_HINT}")
    return b"".join(chunks)


def _size_text(n: float) -> str:
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} TB"


def _strerror(exc: OSError) -> str:
    if isinstance(exc, OSError):
        return exc.strerror or type(exc).__name__
    return clip_path(exc, 60)


def clip(value, width: int = 60) -> str:
    """``repr``-like text of a user's value, never longer than ``width`` characters.

    Containers are described, not printed: formatting a YAML alias bomb or a huge list
    would take longer than the run.
    """
    if isinstance(value, (list, tuple, dict, set)):
        return f"a {type(value).__name__} of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    if isinstance(value, str) and len(value) > 4 * width:
        value = value[: 4 * width]
    text = repr(value)
    return text if len(text) <= width else text[: width - 1] + "…"


def clip_path(path, width: int = 80) -> str:
    """A path for a message, shortened in the middle beyond ``width`` characters."""
    text = str(path)
    if len(text) <= width:
        return text
    half = (width - 1) // 2
    return text[:half] + "…" + text[-half:]


def describe_content(data: bytes) -> str | None:
    """What a file holds when it is not what was expected, for messages; ``None`` if unknown.

    Names the common swaps: an artefact given as a rig file or a log, a rig file or a
    log given as an artefact.
    """
    if data.startswith(b"PK"):
        match = _SCHEMA_IN_ZIP(data)
        return f"a .npz artefact ({match})" if match else "a .npz or zip archive"
    if data.startswith(b"\x93NUMPY"):
        return "a .npy array"
    packed = compression_of(data)
    if packed:
        return f"a {packed}-compressed file"
    head = data[:4096]
    if b"\x00" in head:
        return "a binary file"
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError:
        return "a binary file (not UTF-8 text)"
    lines = [line.strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        return None
    if any(line.startswith(("plant:", "sensors:", "actuator:")) for line in lines):
        return "a YAML rig file"
    # A controller file (docs/contract.md, Controller file): 'law' or 'sample_time' at top level.
    if any(line.startswith(("law:", "sample_time:")) for line in text.splitlines()):
        return "a YAML controller file"
    first = lines[0]
    if any(first.count(sep) >= 1 for sep in (",", ";", "\t")) and ":" not in first:
        return "CSV text (an encoder log?)"
    return None


def _SCHEMA_IN_ZIP(data: bytes) -> str | None:
    """The schema string of an npz held in ``data``, if it can be read cheaply."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            info = archive.getinfo("schema.npy")
            if info.file_size > 4096:
                return None
            value = np.load(io.BytesIO(archive.read(info)), allow_pickle=False)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, KeyError, ValueError, OSError, EOFError,
            NotImplementedError):
        # A hint for a message only: a file that is not a readable npz gives no hint.
        return None
    return str(value) if value.dtype.kind == "U" and value.shape == () else None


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
    unnamed = sorted(set(arrays) - set(SCHEMA_ARRAYS[schema]))
    if unnamed:
        # A reader loads only the arrays its schema names: one written beyond them would be lost.
        raise ValueError(f"array(s) {', '.join(unnamed)} are not named by {schema} (SCHEMA_ARRAYS, "
                         "docs/contract.md, Artefacts)")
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
    return artefact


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
            raise InputError(f"{where}: its members unpack to {_size_text(total)} in all, above the "
                             f"{_size_text(limit)} limit (rip's artefacts hold kilobytes); {UNPACKED_HINT}")
        for info in members:
            name = clip_path(info.filename, 40)
            if not info.filename.endswith(".npy"):
                raise InputError(f"{where}: member {name} is not a .npy array; not a rip artefact")
            if info.file_size > MAX_MEMBER_BYTES:
                raise InputError(f"{where}: member {name} unpacks to {_size_text(info.file_size)}, above the "
                                 f"{_size_text(MAX_MEMBER_BYTES)} a rip array may hold")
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
                raise InputError(f"{where}: member {name} declares an array of {_size_text(declared)}, above the "
                                 f"{_size_text(MAX_MEMBER_BYTES)} a rip array may hold")
            if header is not None and info.file_size - header != declared:
                raise InputError(f"{where}: member {name} declares shape {clip_path(shape, 40)} of {dtype} "
                                 f"({declared} bytes) but holds {info.file_size - header}; the file is damaged")


def parse_meta(text: str, where: str) -> dict:
    """An artefact's ``meta``: a JSON object, bounded, with the types rip relies on.

    NaN and infinities are refused (rip never writes them, and ``--json`` cannot
    print them), as is nesting beyond :data:`MAX_META_DEPTH`.
    """
    if len(text) > MAX_META_CHARS:
        raise InputError(f"{where}: its 'meta' is {_size_text(len(text))}; rip writes a few kilobytes")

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


def atomic_write(path: str | Path, data: bytes | str | Callable[[io.IOBase], None]) -> None:
    """Write ``data`` to ``path`` (``-`` = standard output) all at once or not at all.

    ``data`` is bytes, text, or a function that writes to a binary file object. Inside
    a :class:`Transaction` (every CLI command runs in one) the bytes are staged and
    written when the whole run has succeeded; outside, they are written now.
    """
    data = _as_bytes(data)
    run = _CURRENT.get()
    if run is not None:
        run.stage(path, data)
    else:
        Transaction().commit_one(path, data)


def _as_bytes(data) -> bytes:
    if isinstance(data, str):
        return data.encode("utf-8")
    if callable(data):
        buffer = io.BytesIO()
        data(buffer)
        return buffer.getvalue()
    return bytes(data)


# --------------------------------------------------------------------------------------
# Outputs: one transaction per run

_CURRENT: contextvars.ContextVar["Transaction | None"] = contextvars.ContextVar("rip_transaction", default=None)
#: Longest path the kernel takes, and longest file name (when the file system says nothing).
PATH_MAX = 4096
NAME_MAX = 255


@dataclass
class _Target:
    """Where an output really goes: ``stdout``, ``in_place`` (device, FIFO, /proc fd) or ``replace``."""

    how: str
    path: Path | None  # the file to write or replace (a symlink's target)


def resolve_output(path: str | Path, option: str = "output") -> _Target:
    """How an output is written, checked without touching it (see docs: outputs).

    - ``-``: standard output.
    - a character or block device (``/dev/null``), a FIFO, or a path through
      ``/proc/self/fd`` (``/dev/stdout``): opened and written in place, never replaced.
    - a symlink: written through (its target is replaced, the link stays).
    - anything else: a temporary file beside it, renamed over it at commit.

    Raises
    ------
    InputError
        A path over PATH_MAX or a name over NAME_MAX, a directory, a missing or
        unwritable parent directory, a symlink loop.
    """
    where = f"{option} {clip_path(path)}"
    if str(path) == "-":
        return _Target("stdout", None)
    raw = os.fsencode(str(path))
    if len(raw) >= PATH_MAX:
        raise InputError(f"{where}: the path is {len(raw)} bytes long, beyond the system's limit of {PATH_MAX - 1}")
    if b"\x00" in raw:
        raise InputError(f"{where}: the path holds a NUL character")
    if raw.endswith(b"/") and not os.path.isdir(raw):
        # Path() would drop the slash and write a file of that name.
        raise InputError(f"{where}: names a folder (it ends in /) that does not exist; give a file name")
    path = Path(path)
    longest = max((len(os.fsencode(part)) for part in path.parts), default=0)
    if longest > NAME_MAX:
        raise InputError(f"{where}: a name in the path is {longest} bytes, beyond the file system's limit of "
                         f"{NAME_MAX}")
    hops = 0
    through_proc = False
    while _is_symlink(path, where):
        if str(path).startswith(("/proc/", "/dev/fd/")):
            # /dev/stdout -> /proc/self/fd/1 -> 'pipe:[123]' or a terminal: the descriptor
            # itself is the output; never follow it to a name to rename over.
            through_proc = True
            break
        hops += 1
        if hops > 40:
            raise InputError(f"{where}: too many levels of symbolic links")
        link = Path(os.readlink(path))
        path = link if link.is_absolute() else path.parent / link
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{where}: cannot be written ({_strerror(exc)})") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(f"{where}: is a directory; give a file name")
    if st is not None and (not stat.S_ISREG(st.st_mode) or through_proc):
        if not os.access(path, os.W_OK):
            raise InputError(f"{where}: cannot be written (permission denied)")
        return _Target("in_place", path)
    name_max = _name_max(path.parent)
    if len(os.fsencode(path.name)) > name_max:
        raise InputError(f"{where}: the file name is {len(os.fsencode(path.name))} bytes, beyond the "
                         f"file system's limit of {name_max}")
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"{where}: directory {clip_path(directory)} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise InputError(f"{where}: directory {clip_path(directory)} is not writable")
    return _Target("replace", path)


def _is_symlink(path: Path, where: str) -> bool:
    try:
        return stat.S_ISLNK(os.lstat(path).st_mode)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise InputError(f"{where}: cannot be written ({_strerror(exc)})") from None


def _name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory if str(directory) else ".", "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def _identity(path: Path) -> tuple:
    """What makes two paths the same file: device and inode if it exists, else its real path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.realpath(path))


class Transaction:
    """The outputs of one run, written together once the run has succeeded.

    ``claim`` checks an output before any computation; ``stage`` holds its bytes;
    ``commit`` writes temporary files beside every regular-file output, writes
    in-place outputs (devices, FIFOs, standard output), then renames the temporary
    files over their targets. ``abort`` (or any error, or SIGTERM, during
    ``commit``) removes the temporary files: a failed run replaces nothing.
    """

    def __init__(self, strict: bool = False, max_input_mb: float | None = None):
        self.strict = strict
        self.max_input_mb = max_input_mb
        self.warnings: list[str] = []
        self._noted: list[str] = []
        self._claims: dict[tuple, str] = {}
        self._staged: list[tuple[str | Path, bytes]] = []
        self._temps: list[str] = []
        #: Every output is in place (the last rename done), and their paths.
        self.committed = False
        self.written: list[str] = []

    # -- context --------------------------------------------------------------------
    def __enter__(self) -> "Transaction":
        self._token = _CURRENT.set(self)
        return self

    def __exit__(self, *exc) -> None:
        _CURRENT.reset(self._token)
        self.abort()

    # -- before the run -------------------------------------------------------------
    def claim(self, path: str | Path | None, option: str, inputs: tuple = ()) -> None:
        """Check that ``path`` can be written, is no input and no other output of the run."""
        if path is None:
            return
        target = resolve_output(path, option)
        key = ("stdout",) if target.how == "stdout" else _identity(target.path)
        shown = clip_path(path)
        if key in self._claims and target.how != "in_place":
            raise InputError(f"{option} {shown}: is also the run's {self._claims[key]}; give each output its own file")
        for item in inputs:
            if item is None or str(item) == "-" or target.how == "stdout":
                continue
            if _identity(Path(item)) == key and target.how != "in_place":
                raise InputError(f"{option} {shown}: is also an input of this run ({clip_path(item)}); "
                                 "writing it would destroy the input")
        self._claims[key] = option

    def check_not_output(self, path: Path, what: str) -> None:
        key = _identity(path)
        if key in self._claims and key[0] == "inode" and stat.S_ISREG(os.stat(path).st_mode):
            raise InputError(f"{what} {clip_path(path)}: is also this run's {self._claims[key]}; "
                             "writing it would destroy the input")

    def warn(self, message: str) -> None:
        """Record a warning the CLI has printed."""
        self.warnings.append(message)

    def pending_warnings(self) -> list[str]:
        """Warnings the core noted (:func:`note_warnings`) that the CLI has not printed yet."""
        pending = [m for m in self._noted if m not in self.warnings]
        self._noted = []
        return pending

    # -- the run --------------------------------------------------------------------
    def stage(self, path: str | Path, data: bytes) -> None:
        resolve_output(path)  # an unclaimed output is still checked now, not at commit
        self._staged.append((path, data))

    @property
    def staged(self) -> list[str]:
        return [str(path) for path, _ in self._staged]

    # -- after the run --------------------------------------------------------------
    def commit(self) -> None:
        """Write every staged output, all or nothing (docs/contract.md, Outputs).

        Temporary files first, then the in-place outputs (devices, FIFOs, standard
        output), then the renames. Before each rename the previous file is kept (a hard
        link, else a copy); a failure or a signal before the last rename puts every
        file already replaced back, and the message says what happened.
        """
        staged, self._staged = self._staged, []
        renames, replaced, written = [], [], []
        current, partly = None, False
        try:
            targets = [(path, resolve_output(path), data) for path, data in staged]
            for current, target, data in targets:
                if target.how == "replace":
                    renames.append((self._write_temp(target.path, data), target.path))
            for current, target, data in targets:
                partly = target.how != "replace"
                if target.how == "stdout":
                    write_stdout(data)
                    written.append("- (standard output)")
                elif target.how == "in_place":
                    with open(target.path, "wb") as handle:
                        handle.write(data)
                    written.append(clip_path(current))
            partly = False
            for tmp_name, final in renames:
                current = final
                backup = self._keep_previous(final)
                os.replace(tmp_name, final)
                self._temps.remove(tmp_name)
                replaced.append((final, backup))
            self.committed = True
            self.written += [str(path) for path, _ in staged]
        except BaseException as exc:
            restored = self._roll_back(replaced)
            if isinstance(exc, InputError) or not isinstance(exc, (OSError, ValueError)):
                raise  # a temporary file refused (nothing replaced yet), or Ctrl-C, SIGTERM, SIGHUP
            name = "- (standard output)" if str(current) == "-" else clip_path(current)
            story = _commit_story(written, replaced, restored)
            if partly:  # written in place: what reached it before the failure stays
                story += f"; {name} may hold the start of its output"
            raise InputError(f"output {name}: cannot be written ({_strerror(exc)}); {story}") from None
        finally:
            self.abort()

    def _keep_previous(self, final: Path) -> str | None:
        """A copy of the file ``final`` names (a hard link when the file system allows), or None."""
        if not os.path.lexists(final):
            return None
        directory = final.parent if str(final.parent) else Path(".")
        fd, keep = tempfile.mkstemp(prefix=".rip-previous.", suffix=".tmp", dir=directory)
        os.close(fd)
        self._temps.append(keep)
        try:
            os.unlink(keep)
            os.link(final, keep)
        except OSError:
            import shutil

            shutil.copy2(final, keep)
        return keep

    def _roll_back(self, replaced: list) -> list[str]:
        """Put back every file already replaced (signals held meanwhile); the ones that could not be."""
        import signal

        failed = []
        held = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            for final, keep in reversed(replaced):
                try:
                    if keep is None:
                        os.unlink(final)
                    else:
                        os.replace(keep, final)
                        self._temps.remove(keep)
                except OSError as exc:
                    failed.append(f"{clip_path(final)} ({_strerror(exc)})")
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        return failed

    def commit_one(self, path: str | Path, data: bytes) -> None:
        self._staged.append((path, data))
        self.commit()

    def abort(self) -> None:
        """Drop what is staged and remove every temporary file."""
        self._staged = []
        while self._temps:
            name = self._temps.pop()
            with contextlib.suppress(OSError):
                os.unlink(name)

    def _write_temp(self, path: Path, data: bytes) -> str:
        directory = path.parent if str(path.parent) else Path(".")
        # Within NAME_MAX whatever the output's name: '.' + name + '.' + 8 random + '.tmp'.
        room = _name_max(directory) - len(".") - len(".XXXXXXXX.tmp")
        stem = os.fsencode(path.name)[: max(room, 1)].decode("utf-8", "ignore")
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{stem}.", suffix=".tmp", dir=directory)
        except OSError as exc:
            raise InputError(f"output {clip_path(path)}: cannot be written ({_strerror(exc)})") from None
        self._temps.append(tmp_name)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_name, _output_mode(path))
        return tmp_name


def _commit_story(written: list[str], replaced: list, failed: list[str]) -> str:
    """What a failed commit left behind, for its message."""
    if failed:
        story = (f"the outputs already replaced were put back except {', '.join(failed)}, "
                 "which now hold this run's output")
    elif replaced:
        story = f"no output was replaced ({len(replaced)} already renamed were put back)"
    else:
        story = "no output was replaced"
    if written:
        story += f"; {', '.join(written)} had already been written (written in place, it cannot be taken back)"
    return story


def write_stdout(data: bytes) -> None:
    """Write ``data`` to standard output, every byte or an OSError (a short write is one).

    Written straight to the descriptor, each ``os.write`` checked: a file-size limit
    (EFBIG under ``ulimit -f``), a full disk or a closed pipe fails the run.
    """
    if sys.stdout is None:  # started with standard output closed
        raise ValueError("standard output is closed")
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError, AttributeError):  # not a descriptor (a test's captured stream)
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(errno.EIO, "short write")
        view = view[n:]


def note_warnings(messages) -> None:
    """Let the running command print (and ``--strict`` refuse) warnings found deep in the core.

    A rig file's implausible values, for one, are found wherever a rig is loaded; the
    command prints them after its body (or before its error) and counts them for
    ``--strict`` and the JSON's ``warnings``. Outside a command this does nothing: the
    warnings stay on the object that carries them (e.g. :attr:`Rig.warnings`).
    """
    run = _CURRENT.get()
    if run is not None:
        run._noted.extend(m for m in messages if m not in run._noted)


def current_transaction() -> Transaction | None:
    """The transaction of the running command, if any."""
    return _CURRENT.get()


def _output_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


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


# --------------------------------------------------------------------------------------
# Memory: runs are refused up front when they cannot fit, instead of dying in MemoryError

#: Peak memory of ``rip simulate`` per logged sample [bytes] (the trajectory, the CSV text
#: and pandas' frame; measured with tracemalloc at 1e5 samples: ~670 B), with a margin.
SIMULATE_BYTES_PER_SAMPLE = 1000
#: Peak memory of ``rip verify`` per closed-loop run of its batch [bytes] (state, filter and
#: monitor arrays with RK4 temporaries; measured below 1 KB), with a margin; plus the
#: nominal runs' recorded trajectories per sample.
VERIFY_BYTES_PER_RUN = 4096
VERIFY_BYTES_PER_RECORDED_SAMPLE = 400


def available_memory() -> int:
    """Memory this run may use [bytes]: RIP_MAX_MEMORY_MB if set, else the system's MemAvailable."""
    text = os.environ.get("RIP_MAX_MEMORY_MB", "").strip()
    if text:
        try:
            return int(float(text) * 2**20)
        except ValueError:
            raise InputError(f"RIP_MAX_MEMORY_MB must be a number of megabytes, got {clip(text)}") from None
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30


def check_memory(needed: float, what: str, advice: str) -> None:
    """Refuse a run whose estimated peak memory ``needed`` [bytes] exceeds 80 % of what is available."""
    available = available_memory()
    if needed > 0.8 * available:
        raise InputError(f"{what} needs about {_size_text(needed)} of memory and {_size_text(available)} is "
                         f"available; {advice} (or set RIP_MAX_MEMORY_MB if the estimate is wrong)")

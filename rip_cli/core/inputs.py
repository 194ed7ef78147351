"""Reading the user's input files within bounds, and the memory a command may take.

:func:`read_input_bytes` reads a file (or standard input) up to the input size limit
(``--max-input-mb``, ``RIP_MAX_INPUT_MB``; docs/contract.md, Every command) and refuses a
path that is also an output of the command; :func:`env_limit` reads every other bound an
environment variable sets; :func:`describe_content` names what a file holds when it is
not what was expected; :func:`check_memory` refuses a command whose estimated peak memory
does not fit, before it starts.
"""

from __future__ import annotations

import hashlib
import io
import math
import os
import resource
import stat
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np

from rip_cli.core.environment import env_number
from rip_cli.core.errors import InputError
from rip_cli.core.messages import os_error_text, size_text
from rip_cli.core.transaction import current_transaction


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def read_input_bytes(path: str | Path, what: str = "input") -> bytes:
    """The bytes of ``path``, or of standard input for ``-``, within the input size limit.

    Reads in chunks, so a device (``/dev/zero``) or a huge file is refused at the limit
    (:func:`max_input_bytes`) instead of filling memory. A path that is also one of
    the command's outputs (:meth:`Transaction.claim`) is refused.
    """
    limit = max_input_bytes()
    where = f"{what} {path}"
    if str(path) == "-":
        return read_limited(sys.stdin.buffer, limit, where)
    path = Path(path)
    run = current_transaction()
    if run is not None:
        run.check_not_output(path, what)
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise InputError(f"{where}: is a directory, expected a file")
        if stat.S_ISREG(st.st_mode) and st.st_size > limit:
            raise InputError(f"{where}: is {size_text(st.st_size)}, above the {size_text(limit)} input limit; "
                             f"{LIMIT_HINT}")
        with open(path, "rb") as handle:
            return read_limited(handle, limit, where)
    except FileNotFoundError:
        raise InputError(f"{where}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{where}: is a directory, expected a file") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot be read ({os_error_text(exc)})") from None


#: Default largest input file [bytes]; RIP_MAX_INPUT_MB or --max-input-mb raise it.
DEFAULT_MAX_INPUT_MB = 512
LIMIT_HINT = "raise the limit with --max-input-mb N (or RIP_MAX_INPUT_MB=N)"


def max_input_bytes() -> int:
    """The input size limit of this command: --max-input-mb, else RIP_MAX_INPUT_MB, else 512 MB."""
    run = current_transaction()
    if run is not None and run.max_input_mb is not None:
        megabytes = run.max_input_mb
        if not (math.isfinite(megabytes) and megabytes > 0):
            raise InputError(f"--max-input-mb must be a positive number of megabytes, got {megabytes:g}")
    else:
        megabytes = env_number("RIP_MAX_INPUT_MB", DEFAULT_MAX_INPUT_MB)
    return int(min(megabytes, 1e9) * 2**20)


def env_limit(name: str, default: float, what: str = "") -> float:
    """A bound of this command from the environment variable ``name``, else ``default``.

    The one parser of :mod:`rip_cli.core.environment` (its table says what each variable
    holds; ``what`` is kept for the callers and not needed), so each refuses a bad value
    the same way, naming the variable (docs/contract.md, Every command).
    """
    return env_number(name, default)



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
            raise InputError(f"{where}: is larger than the {size_text(limit)} input limit; {LIMIT_HINT}")
    return b"".join(chunks)



def describe_content(data: bytes) -> str | None:
    """What a file holds when it is not what was expected, for messages; ``None`` if unknown.

    Names the common swaps: an artefact given as a rig file or a log, a rig file or a
    log given as an artefact.
    """
    if data.startswith(b"PK"):
        match = _schema_in_zip(data)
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


def _schema_in_zip(data: bytes) -> str | None:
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
    """Memory this command may use [bytes]: RIP_MAX_MEMORY_MB if set, else the system's MemAvailable
    (or what an address-space limit, ``ulimit -v``, leaves this process, if less)."""
    megabytes = env_number("RIP_MAX_MEMORY_MB")
    if megabytes is not None:
        return int(megabytes * 2**20)
    return int(min(_system_memory(), _address_space_left()))


def _address_space_left() -> float:
    """What an address-space limit (``ulimit -v``, RLIMIT_AS) leaves this process [bytes], or inf."""
    try:
        soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    except (OSError, ValueError):
        return math.inf
    if soft == resource.RLIM_INFINITY or soft <= 0:
        return math.inf
    try:
        with open("/proc/self/status") as handle:
            used = next(int(line.split()[1]) * 1024 for line in handle if line.startswith("VmSize:"))
    except (OSError, ValueError, IndexError, StopIteration):
        used = 0
    return max(soft - used, 0)


def _system_memory() -> int:
    """The system's MemAvailable [bytes] (else free pages, else 8 GB)."""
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
    """Refuse a command whose estimated peak memory ``needed`` [bytes] exceeds 80 % of what is available."""
    available = available_memory()
    if needed > 0.8 * available:
        raise InputError(f"{what} needs about {size_text(needed)} of memory and {size_text(available)} is "
                         f"available; {advice} (or set RIP_MAX_MEMORY_MB if the estimate is wrong)")

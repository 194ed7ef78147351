"""Compressed inputs: gzip, bzip2 and xz logs read like plain CSV (docs/contract.md, Encoder log).

A file is recognised by its first bytes (its magic number), never by its name alone, and
decompressed with the standard library in chunks against the command's input limit
(:func:`rip_cli.core.inputs.max_input_bytes`), which applies to the *decompressed* bytes: a
decompression bomb is refused as soon as it passes the limit, with bounded memory. The
bytes as stored are what provenance records (their sha256); only the reader sees the
decompressed ones.
"""

from __future__ import annotations

import bz2
import gzip
import io
import lzma
import zlib

from rip_cli.core.errors import InputError
from rip_cli.core.inputs import compression_of, max_input_bytes, read_limited


def decompressed(data: bytes, where: str) -> bytes:
    """``data`` decompressed when it is gzip, bzip2 or xz (by its magic bytes), else as it is.

    Parameters
    ----------
    data : bytes
        A file's bytes as stored.
    where : str
        The file in messages (``"log run1.csv.gz"``).

    Raises
    ------
    InputError
        The decompressed bytes pass the input limit (refused there, having held at most
        the limit in memory); the archive is damaged or truncated; it holds another
        compressed file.
    """
    kind = compression_of(data)
    if kind is None:
        return data
    opener = {"gzip": gzip.GzipFile, "bzip2": bz2.BZ2File, "xz": lzma.LZMAFile}[kind]
    try:
        with opener(fileobj=io.BytesIO(data)) if kind == "gzip" else opener(io.BytesIO(data)) as handle:
            text = read_limited(handle, max_input_bytes(), f"{where} (decompressed from {kind})")
    except EOFError:
        raise InputError(f"{where}: the {kind} file is truncated (it ends before its end-of-stream marker); "
                         "copy it again") from None
    except (OSError, zlib.error, lzma.LZMAError) as exc:
        detail = str(exc).strip()[:80] or type(exc).__name__
        raise InputError(f"{where}: is not a readable {kind} file ({detail}); it is damaged") from None
    inner = compression_of(text)
    if inner is not None:
        raise InputError(f"{where}: decompressed, it holds another {inner} file; decompress it once first")
    return text

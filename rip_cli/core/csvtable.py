"""CSV tables as loggers write them: parsing, numeric columns and time columns checked, log paths expanded.

:func:`read_csv_bytes` takes a logger's CSV (comma, semicolon with a decimal comma, or
tab; a units row; comments) into a :class:`pandas.DataFrame`; :func:`numeric_column` and
:func:`check_time` read its columns with errors that name file, column and row
(docs/contract.md, Encoder log); :func:`expand_log_paths` reads a folder or a quoted
pattern as its log files, within bounds; :func:`format_log` writes one. The columns a
log's meaning gives them are :mod:`rip_cli.identify.logs`'s.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import itertools
import math
import os
import re
import stat

import numpy as np
import pandas as pd

from rip_cli.core.compressed import decompressed
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import check_memory, describe_content, env_limit
from rip_cli.core.messages import size_text
from rip_cli.core.transaction import current_transaction

#: Field separators a logger may use, in the order preferred when several fit.
DELIMITERS = ("\t", ";", ",")
_DELIMITER_NAMES = {",": "comma", ";": "semicolon", "\t": "tab"}
#: Time units of ``--time-unit`` and of a units row, as factors to seconds.
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
#: Sample times a pendulum logger plausibly uses [s]; a time column whose step falls
#: outside, but inside once read in another unit, is named as being in that unit.
PLAUSIBLE_DT = (2e-5, 0.2)
#: Where a reinterpreted step must land to be named as the likely unit [s]: 20 Hz-10 kHz.
TYPICAL_DT = (1e-4, 0.05)


def read_csv_bytes(data: bytes, where: str):
    """Parse CSV bytes as loggers write them into a :class:`pandas.DataFrame`.

    - the separator is detected: comma, semicolon (with a decimal comma when the
      numbers use one) or tab;
    - blank lines, ``#`` comments and metadata lines before the header (lines with
      fewer fields than the table: a logger's name, a date) are skipped;
    - a units row under the header (``s, rad, rad, V`` or ``[s], [rad], ...``) is
      removed and kept as ``frame.attrs["units"]`` (column -> unit);
    - ``frame.attrs["lines"]`` holds the file line of every value row, for messages.

    Raises :class:`InputError` for empty, binary or unparseable input, or another kind
    of file (an artefact, a rig file).
    """
    data = decompressed(data, where)
    if not data.strip():
        raise InputError(f"{where}: is empty")
    check_log_memory(data, where)
    kind = describe_content(data)
    if kind is not None and not kind.startswith("CSV"):
        raise InputError(f"{where}: is {kind}, not a CSV table (arguments swapped?)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{where}: is not UTF-8 text, expected CSV") from None
    content = [(number, line) for number, line in enumerate(text.splitlines(), 1)
               if line.strip() and not line.lstrip().startswith("#")]
    if not content:
        raise InputError(f"{where}: holds only comments and blank lines")
    most = max_columns()
    _check_line_lengths(content, where, most)
    sep, fields = _delimiter([line for _, line in content[-200:]])
    start = next((i for i, (_, line) in enumerate(content) if len(_fields(line, sep)) == fields), 0)
    header_line = content[start][1]
    if fields > most:
        raise InputError(f"{where}: the table has {fields:,} columns (header at line {content[start][0]}), above the "
                         f"{most:,} a log may have; {COLUMNS_HINT}")
    rows = content[start + 1:]
    units = {}
    if len(rows) >= 2 and fields >= 2 and _is_units_row(rows[0][1], sep) and not _is_units_row(rows[1][1], sep):
        names = [cell.strip() for cell in _fields(header_line, sep)]
        units = {name: _unit_text(cell) for name, cell in zip(names, _fields(rows[0][1], sep))}
        rows = rows[1:]
    decimal = "," if sep == ";" and _decimal_comma([line for _, line in rows[:50]]) else "."
    body = "\n".join([header_line] + [line for _, line in rows]) + "\n"
    try:
        # keep_default_na=False: a cell reading "nan" is reported as such, not as empty.
        frame = pd.read_csv(io.StringIO(body), sep=sep, decimal=decimal, comment="#", skipinitialspace=True,
                            keep_default_na=False, skip_blank_lines=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        shown = first[:120]
        raise InputError(f"{where}: not a valid CSV table ({shown}; read as {_DELIMITER_NAMES[sep]}-separated "
                         f"with its header at line {content[start][0]})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    lines = np.array([number for number, _ in rows], dtype=np.int64)
    frame.attrs["lines"] = lines if lines.size == len(frame) else np.arange(len(frame)) + 2
    frame.attrs["units"] = units
    frame.attrs["delimiter"] = _DELIMITER_NAMES[sep]
    frame.attrs["header_line"] = content[start][0]
    return frame


#: Most columns a log may have, and most characters a line of it may hold per column:
#: bounds checked before the table is split (a line of a million commas would take
#: minutes and gigabytes to parse); RIP_MAX_COLUMNS raises both.
DEFAULT_MAX_COLUMNS = 1000
LINE_CHARS_PER_COLUMN = 100
COLUMNS_HINT = "RIP_MAX_COLUMNS=N raises the limit"


def max_columns() -> int:
    """The most columns a log may have: RIP_MAX_COLUMNS, else :data:`DEFAULT_MAX_COLUMNS`."""
    return int(env_limit("RIP_MAX_COLUMNS", DEFAULT_MAX_COLUMNS, "columns"))


def _check_line_lengths(content: list[tuple[int, str]], where: str, most: int) -> None:
    """Refuse a line longer than ``most`` columns can make, before any line is split."""
    limit = most * LINE_CHARS_PER_COLUMN
    number, line = max(content, key=lambda item: len(item[1]))
    if len(line) > limit:
        raise InputError(f"{where}: line {number} is {len(line):,} characters long, above the {limit:,} a line of "
                         f"a log may hold ({most:,} columns of {LINE_CHARS_PER_COLUMN}); {COLUMNS_HINT}")


#: Peak memory of a command per line of CSV log it reads [bytes]: the parse (text, lines, the
#: frame) and ``rip identify``'s arrays. Measured as peak RSS over a 190 MB start: about
#: 680 B a line for 0.5 and 0.9 million lines, whether 23 or 45 bytes long, and 1100 B
#: with ``--refine``; with a margin.
LOG_BYTES_PER_ROW = 1500
#: …plus per byte of CSV text: the bytes, the decoded text and the joined body held at once.
LOG_BYTES_PER_BYTE = 4


def check_log_memory(data: bytes, where: str) -> None:
    """Refuse a log whose parse and fit would not fit in memory, before parsing it.

    The estimate counts the log's rows (its newlines) and bytes, with every other log the
    command has read before it (a command pools its logs; the same bytes read again count
    once), against :func:`check_memory`'s figure;
    ``RIP_MAX_MEMORY_MB`` overrides the figure (docs/contract.md, Every command).
    """
    run = current_transaction()
    # A log read twice in one command (the report reads its logs for identify's replay and its
    # own) is held once: its bytes are counted once, by content, not by how often it was read.
    digest = hashlib.blake2b(data, digest_size=16).digest()
    if run is not None and digest in run.logs_counted:
        return
    rows = data.count(b"\n") + (not data.endswith(b"\n"))  # lines, the header too
    before_rows, before_bytes = (run.log_rows, run.log_bytes) if run is not None else (0, 0)
    needed = LOG_BYTES_PER_ROW * (rows + before_rows) + LOG_BYTES_PER_BYTE * (len(data) + before_bytes)
    pooled = f", with the {before_rows:,} lines of the logs read before it" if before_rows else ""
    check_memory(needed, f"{where} ({rows:,} lines, {size_text(len(data))} of CSV{pooled})",
                 "fit fewer or shorter logs at once, or split this one")
    if run is not None:
        run.log_rows += rows
        run.log_bytes += len(data)
        run.logs_counted.add(digest)


def _delimiter(sample: list[str]) -> tuple[str, int]:
    """The separator and field count that split ``sample`` (the file's last lines) evenly."""
    best = None
    for sep in DELIMITERS:
        counts = [len(_fields(line, sep)) for line in sample]
        values, freq = np.unique(counts, return_counts=True)
        mode = int(values[np.argmax(freq)])
        share = freq.max() / len(counts)
        if mode >= 2 and share >= 0.9:
            return sep, mode
        if best is None:
            best = (sep, mode)
    return ",", len(_fields(sample[-1], ",")) if sample else 1


def _fields(line: str, sep: str) -> list[str]:
    """The cells of one line as a CSV reader splits it: a quoted cell ("ok, fine") is one cell."""
    if '"' not in line:
        return line.split(sep)
    try:
        return next(csv.reader([line], delimiter=sep), [""])
    except csv.Error:
        return line.split(sep)


_UNITS = {"s", "sec", "ms", "us", "µs", "rad", "deg", "degree", "degrees", "°", "v", "mv", "a", "ma", "hz",
          "count", "counts", "cnt", "cnts", "ticks", "rad/s", "deg/s", "-", "1", "n m", "nm", "%"}


def _is_units_row(line: str, sep: str) -> bool:
    """A row of units: every cell empty, bracketed (``[rad]``) or a unit (``s``, ``V``, ``counts``)."""
    cells = [cell.strip() for cell in _fields(line, sep)]
    filled = [cell for cell in cells if cell]
    if len(filled) < max(1, len(cells) // 2):
        return False
    return all(re.fullmatch(r"[\[(][^\])]{0,20}[\])]", cell) or cell.lower() in _UNITS for cell in filled)


def _unit_text(cell: str) -> str:
    return cell.strip().strip("[]()").strip()


def _decimal_comma(lines: list[str]) -> bool:
    cells = [cell.strip() for line in lines for cell in line.split(";")]
    return any(re.fullmatch(r"[-+]?\d*,\d+([eE][-+]?\d+)?", cell) for cell in cells)


def row_label(frame, index: int) -> int:
    """The file line (header = row 1 in a plain file) of value row ``index``."""
    lines = frame.attrs.get("lines")
    if lines is not None and 0 <= index < len(lines):
        return int(lines[index])
    return index + 2


#: Largest magnitudes a log may hold: beyond them a value is damage, not a measurement
#: (a million radians is 160 000 turns; no lab amplifier gives a kilovolt).
MAX_ANGLE = 1e6
MAX_VOLTAGE = 1e3
MAX_TIME = 1e9


def numeric_column(
    frame, column: str, where: str, rows: slice | None = None, hint: str = "",
    limit: float = math.inf, unit: str = "",
) -> np.ndarray:
    """Column ``column`` as finite floats, or an error naming the first bad row.

    Rows are counted as in a spreadsheet: the header is row 1, the first value row 2.
    ``rows`` (a slice of value rows) checks and returns only those rows; ``hint`` is
    added to the message of a missing column (e.g. which option names it). A value
    whose magnitude exceeds ``limit`` (in the column's own units, ``unit``) is refused.
    """
    if column not in frame.columns:
        have = columns_text(frame)
        raise InputError(f"{where}: missing column '{column}' (columns present: {have}){hint}")
    rows = slice(0, len(frame)) if rows is None else rows
    raw = frame[column].iloc[rows]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad))
        shown = raw.iloc[row]
        empty = shown is None or (isinstance(shown, str) and not shown.strip()) or (
            isinstance(shown, float) and math.isnan(shown))
        if empty:
            what = "is empty"
        elif isinstance(shown, float) and math.isinf(shown):
            # The parser reads a number past the float range (1e400, a million digits) as inf.
            what = "holds a number beyond the float range (±1.8e308), or an infinity"
        else:
            what = f"holds {str(shown)[:40]!r}"
        raise InputError(
            f"{where}: column '{column}', row {row_label(frame, (rows.start or 0) + row)} {what}; "
            "expected a finite number"
        )
    huge = np.abs(values) > limit
    if huge.any():
        row = int(np.argmax(huge))
        raise InputError(
            f"{where}: column '{column}', row {row_label(frame, (rows.start or 0) + row)} holds {values[row]:g}; "
            f"a magnitude above {limit:g}{unit} is not a plausible reading"
        )
    return values


def columns_text(frame) -> str:
    """The columns of a table for a message, at most a dozen of them."""
    names = [str(c)[:30] for c in frame.columns[:12]]
    more = len(frame.columns) - len(names)
    sep = frame.attrs.get("delimiter")
    note = f"; read as {sep}-separated" if sep and (sep != "comma" or len(frame.columns) == 1) else ""
    return (", ".join(names) or "none") + (f" and {more} more" if more > 0 else "") + note


def check_time(t: np.ndarray, where: str, column: str = "t", rel_tol: float = 0.05, first_row: int = 2) -> float:
    """Check a time column is strictly increasing and evenly sampled; return the step [s].

    ``rel_tol`` is the largest deviation of any step from the median step, relative.
    ``first_row`` is the file row of ``t[0]`` (header = row 1), for the messages.
    """
    if t.size < 2:
        raise InputError(f"{where}: needs at least 2 rows, has {t.size}")
    steps = np.diff(t)
    nonpositive = steps <= 0
    if nonpositive.any():
        row = int(np.argmax(nonpositive)) + 1
        verb = "repeats" if steps[row - 1] == 0 else "goes backwards"
        raise InputError(
            f"{where}: column '{column}', row {row + first_row}: time {verb} ({t[row - 1]:g} then {t[row]:g})"
        )
    dt = float(np.median(steps))
    uneven = np.abs(steps - dt) > rel_tol * dt
    if uneven.any():
        row = int(np.argmax(uneven)) + 1
        raise InputError(
            f"{where}: column '{column}', row {row + first_row}: sample time {steps[row - 1]:g} s differs "
            f"from the median {dt:g} s by more than {rel_tol:.0%}; resample the log first"
        )
    return dt


#: The files a folder of logs is read for: CSV, plain or compressed (rip_cli.core.compressed).
LOG_PATTERNS = ("*.csv", "*.csv.gz", "*.csv.bz2", "*.csv.xz")
#: Characters that make a log path a pattern (``--validate 'held/*.csv'``).
GLOB_CHARS = "*?["


#: Most log files, and most bytes of logs in all [MB], one option's folders and patterns
#: expand to by default; RIP_MAX_LOG_FILES and RIP_MAX_LOGS_MB raise them.
DEFAULT_MAX_LOG_FILES = 1000
DEFAULT_MAX_LOGS_MB = 1024


def expand_log_paths(paths, option: str = "log") -> list[str]:
    """Log paths as given, with a folder read as its :data:`LOG_PATTERNS` files and a pattern as its matches.

    A lab's held-out experiments are a folder of files; ``--validate held/*.csv``
    unquoted would give the option only the first of them (the shell expands the
    pattern), so a folder (``held/``) or a quoted pattern (``'held/*.csv'``) is expanded
    here, sorted. ``-`` and existing files are kept as they are. Only regular files
    are taken from a folder or a pattern: a FIFO or a device there (which would block or
    never end) is skipped.

    The expansion is bounded before any file is read (docs/contract.md, Every command):
    at most RIP_MAX_LOG_FILES files (default 1000) and RIP_MAX_LOGS_MB megabytes in all
    (default 1024).

    Raises
    ------
    InputError
        A folder without such files, a pattern that matches nothing, too many files
        or bytes (named with ``option``).
    """
    most = int(env_limit("RIP_MAX_LOG_FILES", DEFAULT_MAX_LOG_FILES, "log files"))
    limit = int(min(env_limit("RIP_MAX_LOGS_MB", DEFAULT_MAX_LOGS_MB, "megabytes"), 1e9) * 2**20)
    out: list[str] = []
    total = 0

    def regular(candidates, text: str) -> list[str]:
        nonlocal total
        found = []
        # One more than the bound is enough to refuse: 100 000 names are never listed.
        for name in itertools.islice(candidates, most + 1 - len(out)):
            try:
                st = os.stat(name)
            except OSError:
                continue
            if stat.S_ISREG(st.st_mode):
                found.append(name)
                total += st.st_size
        if len(out) + len(found) > most:
            raise InputError(f"{option} {text}: more than {most} log files; RIP_MAX_LOG_FILES=N raises the limit")
        if total > limit:
            raise InputError(f"{option} {text}: the logs hold {size_text(total)}, above the {size_text(limit)} "
                             "limit for one command; RIP_MAX_LOGS_MB=N raises it")
        return sorted(found)

    for path in paths:
        text = str(path)
        if text == "-" or os.path.isfile(text):
            out.append(text)
        elif os.path.isdir(text):
            found = regular(itertools.chain.from_iterable(
                glob.iglob(os.path.join(glob.escape(text), pattern)) for pattern in LOG_PATTERNS), text)
            if not found:
                raise InputError(f"{option} {text}: is a folder without *.csv files (plain or .gz, .bz2, .xz)")
            out += found
        elif any(c in text for c in GLOB_CHARS):
            found = regular(glob.iglob(text), text)
            if not found:
                raise InputError(f"{option} {text}: no file matches the pattern")
            out += found
        else:
            out.append(text)  # read_input_bytes names a missing file
    return out


def format_log(columns: dict[str, np.ndarray]) -> bytes:
    """CSV bytes of a log with the given columns (in order), full float precision."""
    # Adding 0.0 turns -0.0 (a quantized angle just below zero) into a plain 0.
    frame = pd.DataFrame({name: np.asarray(values) + 0.0 if np.asarray(values).dtype.kind == "f" else values
                          for name, values in columns.items()})
    return frame.to_csv(index=False, float_format="%.10g").encode("utf-8")

"""Encoder logs and other CSV tables: reading with checks that name file, column and row.

A log has the columns of docs/contract.md: ``t`` [s], ``alpha`` [rad], ``beta`` [rad, 0 =
upright], ``v`` [V], and optionally ``segment``. Extra columns are ignored. Logs from
real loggers (other names, counts, a pendulum zeroed hanging, wrapped angles, an input
delay, junk samples, several experiments) are read through :class:`LogOptions` by
:func:`read_log`.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from .defaults import LOG_OPTIONS
from .errors import InputError
from .validation import check_sample_time


def read_csv_bytes(data: bytes, where: str):
    """Parse CSV bytes into a :class:`pandas.DataFrame` of strings-or-numbers.

    Raises :class:`InputError` for empty, binary or unparseable input.
    """
    import pandas as pd

    if not data.strip():
        raise InputError(f"{where}: is empty")
    if b"\x00" in data[:4096]:
        raise InputError(f"{where}: is binary, expected CSV text")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{where}: is not UTF-8 text, expected CSV") from None
    try:
        # keep_default_na=False: a cell reading "nan" is reported as such, not as empty.
        frame = pd.read_csv(io.StringIO(text), comment="#", skipinitialspace=True, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{where}: not a valid CSV table ({first})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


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
    import pandas as pd

    if column not in frame.columns:
        have = ", ".join(map(str, frame.columns)) or "none"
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
        what = "is empty" if empty else f"holds {str(shown)!r}"
        raise InputError(
            f"{where}: column '{column}', row {(rows.start or 0) + row + 2} {what}; expected a finite number"
        )
    huge = np.abs(values) > limit
    if huge.any():
        row = int(np.argmax(huge))
        raise InputError(
            f"{where}: column '{column}', row {(rows.start or 0) + row + 2} holds {values[row]:g}; "
            f"a magnitude above {limit:g}{unit} is not a plausible reading"
        )
    return values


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


def format_log(columns: dict[str, np.ndarray]) -> bytes:
    """CSV bytes of a log with the given columns (in order), full float precision."""
    import pandas as pd

    # Adding 0.0 turns -0.0 (a quantized angle just below zero) into a plain 0.
    frame = pd.DataFrame({name: np.asarray(values) + 0.0 if np.asarray(values).dtype.kind == "f" else values
                          for name, values in columns.items()})
    return frame.to_csv(index=False, float_format="%.10g").encode("utf-8")


class Segment:
    """One continuous experiment, ready for identification.

    Attributes
    ----------
    dt : float
        Sample time [s].
    alpha, beta : ndarray, shape (n,)
        Angles [rad], beta = 0 upright, unwrapped (continuous).
    v : ndarray, shape (n,)
        Voltage *applied to the motor* over ``[k dt, (k+1) dt)`` [V], i.e. already
        shifted by the input delay.
    name : str
        Where it came from, for messages (``"log.csv segment 2"``).
    alpha_step, beta_step : float or None
        Encoder resolution [rad] when known (angles logged in counts), else ``None``.
    first_row : int or None
        File row (header = row 1) of sample 0, for messages.
    """

    def __init__(
        self,
        dt: float,
        alpha: np.ndarray,
        beta: np.ndarray,
        v: np.ndarray,
        name: str,
        alpha_step: float | None = None,
        beta_step: float | None = None,
        first_row: int | None = None,
    ):
        self.dt = float(dt)
        self.alpha = np.asarray(alpha, dtype=float)
        self.beta = np.asarray(beta, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.name = name
        self.alpha_step = alpha_step
        self.beta_step = beta_step
        self.first_row = first_row

    def __len__(self) -> int:
        return self.alpha.size

    def __repr__(self) -> str:
        return f"Segment({self.name!r}, {len(self)} samples, dt={self.dt:g})"

    @property
    def angles(self) -> np.ndarray:
        """``[alpha, beta]`` stacked time-first, shape (n, 2)."""
        return np.stack([self.alpha, self.beta], axis=-1)


# --------------------------------------------------------------------------------------
# Encoder logs as real loggers write them


@dataclass(frozen=True)
class LogOptions:
    """How to read an encoder log that is not in rip's own layout (docs/contract.md).

    The angles are ``alpha = alpha_sign * a`` and ``beta = beta_offset + beta_sign * b``
    where ``a``, ``b`` are the logged values in radians, or in counts when a
    counts-per-revolution is given; both are then unwrapped, so angles wrapped to
    (-pi, pi] (or to one turn of counts) and multi-turn angles read the same.

    Attributes
    ----------
    time_col : str
        Time column [s]; not read when ``dt`` is given.
    alpha_col, beta_col, v_col : str
        Arm angle, pendulum angle and voltage columns.
    segment_col : str or None
        Column keying independent experiments (contiguous rows with one value);
        ``None`` uses ``segment`` when the file has it.
    dt : float or None
        Sample time [s] for a log without a time column.
    alpha_cpr, beta_cpr : float or None
        Counts per revolution when that angle is logged in raw encoder counts.
    alpha_sign, beta_sign : {1, -1}
        -1 for an encoder counting the other way round.
    beta_offset : float
        Added to the pendulum angle [rad]: pi for an encoder that reads 0 hanging down.
    v_sign : {1, -1}
        -1 for a voltage logged with the opposite sign.
    delay : int
        Samples between a logged command and the motor seeing it; the first ``delay``
        samples of each experiment, whose applied voltage is unknown, are dropped.
    skip : int
        Junk samples dropped at the start of each experiment.
    time_tolerance : float
        Largest relative deviation of a time step from the median step.
    """

    # Defaults: defaults.LOG_OPTIONS, the one place the CLI reads them from too.
    time_col: str = LOG_OPTIONS["time_col"]
    alpha_col: str = LOG_OPTIONS["alpha_col"]
    beta_col: str = LOG_OPTIONS["beta_col"]
    v_col: str = LOG_OPTIONS["v_col"]
    segment_col: str | None = LOG_OPTIONS["segment_col"]
    dt: float | None = LOG_OPTIONS["dt"]
    alpha_cpr: float | None = LOG_OPTIONS["alpha_cpr"]
    beta_cpr: float | None = LOG_OPTIONS["beta_cpr"]
    alpha_sign: int = LOG_OPTIONS["alpha_sign"]
    beta_sign: int = LOG_OPTIONS["beta_sign"]
    beta_offset: float = LOG_OPTIONS["beta_offset"]
    v_sign: int = LOG_OPTIONS["v_sign"]
    delay: int = LOG_OPTIONS["delay"]
    skip: int = LOG_OPTIONS["skip"]
    time_tolerance: float = LOG_OPTIONS["time_tolerance"]

    def validate(self) -> "LogOptions":
        """Check every option once; raise :class:`InputError` naming the option."""
        if self.dt is not None:
            check_sample_time(self.dt, "--dt")
        for name, cpr in (("--alpha-cpr", self.alpha_cpr), ("--beta-cpr", self.beta_cpr)):
            if cpr is not None and not (math.isfinite(cpr) and cpr > 0):
                raise InputError(f"{name} must be a positive number of counts per revolution, got {cpr:g}")
        for name, sign in (("--alpha-sign", self.alpha_sign), ("--beta-sign", self.beta_sign), ("--v-sign", self.v_sign)):
            if sign not in (1, -1):
                raise InputError(f"{name} must be 1 or -1, got {sign:g}")
        if not math.isfinite(self.beta_offset):
            raise InputError(f"--beta-offset must be a finite angle in rad, got {self.beta_offset:g}")
        for name, count in (("--delay", self.delay), ("--skip", self.skip)):
            if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
                raise InputError(f"{name} must be a whole number of samples >= 0, got {count!r}")
        if not (self.time_tolerance > 0):
            raise InputError(f"--time-tolerance must be positive, got {self.time_tolerance:g}")
        names = {"--alpha-col": self.alpha_col, "--beta-col": self.beta_col, "--v-col": self.v_col}
        if self.dt is None:
            names["--time-col"] = self.time_col
        if self.segment_col is not None:
            names["--segment-col"] = self.segment_col
        seen: dict[str, str] = {}
        for option, column in names.items():
            if not column:
                raise InputError(f"{option} must name a column")
            if column in seen:
                raise InputError(f"{seen[column]} and {option} both name column '{column}'; each needs its own")
            seen[column] = option
        return self


def _column_hint(option: str, default: str, column: str) -> str:
    if column == default:
        return f"; name yours with {option}"
    return f" (named by {option})"


def _experiments(frame, options: LogOptions, where: str) -> list[tuple[str | None, int, int]]:
    """``(key, first, stop)`` value-row ranges of each experiment, in file order."""
    column = options.segment_col
    if column is None:
        column = "segment" if "segment" in frame.columns else None
    elif column not in frame.columns:
        have = ", ".join(map(str, frame.columns)) or "none"
        raise InputError(f"{where}: missing segment column '{column}' (columns present: {have})")
    if column is None:
        return [(None, 0, len(frame))]
    raw = frame[column]
    missing = (raw.isna() | (raw.astype(str).str.strip() == "")).to_numpy()
    if missing.any():
        row = int(np.argmax(missing))
        raise InputError(f"{where}: column '{column}', row {row + 2} is empty; every row needs its experiment's key")
    keys = [str(value).strip() for value in raw.tolist()]
    # A float column reads 1 as "1.0": show keys as written by a logger of integers.
    keys = [key[:-2] if key.endswith(".0") and key[:-2].lstrip("-").isdigit() else key for key in keys]
    runs: list[tuple[str | None, int, int]] = []
    start = 0
    for i in range(1, len(keys) + 1):
        if i == len(keys) or keys[i] != keys[start]:
            runs.append((keys[start], start, i))
            start = i
    seen: dict[str, int] = {}
    for key, first, _ in runs:
        if key in seen:
            raise InputError(
                f"{where}: column '{column}', row {first + 2}: experiment '{key}' continues after other "
                f"experiments (it began at row {seen[key] + 2}); rows of one experiment must be contiguous"
            )
        seen[key] = first
    return runs


def read_log(data: bytes, where: str, options: LogOptions | None = None) -> list[Segment]:
    """Read an encoder log into one :class:`Segment` per experiment.

    Parameters
    ----------
    data : bytes
        The CSV file.
    where : str
        How to name the file in messages (``"log log.csv"``).
    options : LogOptions
        Column names and conversions (default: rip's own layout).

    Returns
    -------
    list of Segment
        In file order; ``v`` is the voltage applied to the motor (delay removed).

    Raises
    ------
    InputError
        Empty or too short logs, a missing column, text, NaN or inf in a numeric
        column, time that repeats, goes backwards or is unevenly sampled: the message
        names the file, column and row.
    """
    options = (options or LogOptions()).validate()
    frame = read_csv_bytes(data, where)
    if len(frame) == 0:
        raise InputError(f"{where}: has a header but no data rows")
    for option, default, column in (
        ("--alpha-col", "alpha", options.alpha_col),
        ("--beta-col", "beta", options.beta_col),
        ("--v-col", "v", options.v_col),
    ):
        if column not in frame.columns:
            numeric_column(frame, column, where, hint=_column_hint(option, default, column))
    if options.dt is None and options.time_col not in frame.columns:
        have = ", ".join(map(str, frame.columns)) or "none"
        raise InputError(
            f"{where}: missing time column '{options.time_col}' (columns present: {have}); "
            "name it with --time-col, or give the sample time with --dt if the log has none"
        )
    dropped = options.skip + options.delay
    scale_a = 2 * math.pi / options.alpha_cpr if options.alpha_cpr else 1.0
    scale_b = 2 * math.pi / options.beta_cpr if options.beta_cpr else 1.0
    segments = []
    runs = _experiments(frame, options, where)
    for key, first, stop in runs:
        name = where if key is None else f"{where} segment {key}"
        rows = slice(first + options.skip, stop)
        n = stop - first - options.skip
        if n - options.delay < 2:
            detail = []
            if options.skip:
                detail.append(f"less {options.skip} junk samples (--skip)")
            if options.delay:
                detail.append(f"less {options.delay} for the input delay (--delay)")
            extra = f", {' and '.join(detail)}" if detail else ""
            count = stop - first
            span = f"row {first + 2}" if count == 1 else f"rows {first + 2}-{stop + 1}"
            raise InputError(
                f"{name}: has {count} sample{'s' if count != 1 else ''} ({span}){extra}; "
                f"an experiment needs at least {dropped + 2}"
            )
        if options.dt is None:
            t = numeric_column(frame, options.time_col, name, rows, limit=MAX_TIME, unit=" s")
            dt = check_time(t, name, options.time_col, options.time_tolerance, first_row=rows.start + 2)
        else:
            dt = float(options.dt)
        a = numeric_column(frame, options.alpha_col, name, rows, limit=MAX_ANGLE / scale_a,
                           unit=" counts" if options.alpha_cpr else " rad")
        b = numeric_column(frame, options.beta_col, name, rows, limit=MAX_ANGLE / scale_b,
                           unit=" counts" if options.beta_cpr else " rad")
        v = numeric_column(frame, options.v_col, name, rows, limit=MAX_VOLTAGE, unit=" V")
        alpha = np.unwrap(options.alpha_sign * scale_a * a)
        beta = np.unwrap(options.beta_offset + options.beta_sign * scale_b * b)
        d = options.delay
        # The motor sees the command of sample k at sample k + delay.
        segments.append(
            Segment(
                dt,
                alpha[d:],
                beta[d:],
                options.v_sign * v[: n - d],
                name,
                alpha_step=scale_a if options.alpha_cpr else None,
                beta_step=scale_b if options.beta_cpr else None,
                first_row=rows.start + d + 2,
            )
        )
    return segments

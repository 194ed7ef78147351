"""Encoder logs and other CSV tables: reading with checks that name file, column and row.

A log has the columns of SPEC.md: ``t`` [s], ``alpha`` [rad], ``beta`` [rad, 0 =
upright], ``v`` [V], and optionally ``segment``. Extra columns are ignored.
"""

from __future__ import annotations

import io
import math

import numpy as np

from .errors import InputError

LOG_COLUMNS = ("t", "alpha", "beta", "v")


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
        frame = pd.read_csv(io.StringIO(text), comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{where}: not a valid CSV table ({first})") from None
    frame.columns = [str(c).strip() for c in frame.columns]
    return frame


def numeric_column(frame, column: str, where: str) -> np.ndarray:
    """Column ``column`` as finite floats, or an error naming the first bad row.

    Rows are counted as in a spreadsheet: the header is row 1, the first value row 2.
    """
    import pandas as pd

    if column not in frame.columns:
        have = ", ".join(map(str, frame.columns)) or "none"
        raise InputError(f"{where}: missing column '{column}' (columns present: {have})")
    raw = frame[column]
    values = pd.to_numeric(raw, errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(values)
    if bad.any():
        row = int(np.argmax(bad))
        shown = raw.iloc[row]
        what = "is empty" if (isinstance(shown, float) and math.isnan(shown)) else f"holds {shown!r}"
        raise InputError(
            f"{where}: column '{column}', row {row + 2} {what}; expected a finite number"
        )
    return values


def check_time(t: np.ndarray, where: str, column: str = "t", rel_tol: float = 0.05) -> float:
    """Check a time column is strictly increasing and evenly sampled; return the step [s].

    ``rel_tol`` is the largest deviation of any step from the median step, relative.
    """
    if t.size < 2:
        raise InputError(f"{where}: needs at least 2 rows, has {t.size}")
    steps = np.diff(t)
    nonpositive = steps <= 0
    if nonpositive.any():
        row = int(np.argmax(nonpositive)) + 1
        verb = "repeats" if steps[row - 1] == 0 else "goes backwards"
        raise InputError(
            f"{where}: column '{column}', row {row + 2}: time {verb} ({t[row - 1]:g} then {t[row]:g})"
        )
    dt = float(np.median(steps))
    uneven = np.abs(steps - dt) > rel_tol * dt
    if uneven.any():
        row = int(np.argmax(uneven)) + 1
        raise InputError(
            f"{where}: column '{column}', row {row + 2}: sample time {steps[row - 1]:g} s differs "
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
    """

    def __init__(self, dt: float, alpha: np.ndarray, beta: np.ndarray, v: np.ndarray, name: str):
        self.dt = float(dt)
        self.alpha = np.asarray(alpha, dtype=float)
        self.beta = np.asarray(beta, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.name = name

    def __len__(self) -> int:
        return self.alpha.size

    @property
    def angles(self) -> np.ndarray:
        """``[alpha, beta]`` stacked time-first, shape (n, 2)."""
        return np.stack([self.alpha, self.beta], axis=-1)

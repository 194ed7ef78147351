"""Encoder logs: what their columns mean, read into :class:`Segment` experiments; dropped samples.

A log has the columns of docs/contract.md: ``t`` [s], ``alpha`` [rad], ``beta`` [rad, 0 =
upright], ``v`` [V], and optionally ``segment``. Extra columns are ignored. Logs from
real loggers (other names, counts, a pendulum zeroed hanging, wrapped angles, an input
delay, junk samples, several experiments) are read through :class:`LogOptions` by
:func:`read_log`; the CSV text itself is parsed by :mod:`rip_cli.core.csvtable`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.checks import check_sample_time
from rip_cli.core.csvtable import (
    MAX_ANGLE,
    MAX_TIME,
    MAX_VOLTAGE,
    PLAUSIBLE_DT,
    TIME_UNITS,
    TYPICAL_DT,
    check_time,
    columns_text,
    numeric_column,
    read_csv_bytes,
    row_label,
)
from rip_cli.core.defaults import LOG_OPTIONS
from rip_cli.core.errors import InputError
from rip_cli.core.frame import AngleFrame, wrap
from rip_cli.identify.differentiate import encoder_step
from rip_cli.loop.controller_file import check_columns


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
    columns : dict of str to ndarray (n,)
        Other columns read for a controller (references, feedforward), as logged.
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
        columns: dict | None = None,
    ):
        self.dt = float(dt)
        self.alpha = np.asarray(alpha, dtype=float)
        self.beta = np.asarray(beta, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.name = name
        self.alpha_step = alpha_step
        self.beta_step = beta_step
        self.first_row = first_row
        self.columns = {name: np.asarray(values, dtype=float) for name, values in (columns or {}).items()}

    def piece(self, start: int, stop: int, name: str) -> "Segment":
        """Samples ``start:stop`` as a segment of their own (its columns too)."""
        return Segment(self.dt, self.alpha[start:stop], self.beta[start:stop], self.v[start:stop], name,
                       alpha_step=self.alpha_step, beta_step=self.beta_step,
                       first_row=None if self.first_row is None else self.first_row + start,
                       columns={k: c[start:stop] for k, c in self.columns.items()})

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
    time_unit : {"s", "ms", "us"} or None
        Unit of the time column; ``None``: the units row's, else seconds.
    columns : tuple of str
        More numeric columns to read into :attr:`Segment.columns` (a controller's
        references and feedforward).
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
    time_unit: str | None = LOG_OPTIONS["time_unit"]
    columns: tuple = ()

    @property
    def frame(self) -> AngleFrame:
        """How the logged angles and voltage map onto rip's (the sign and offset options)."""
        return AngleFrame(self.alpha_sign, self.beta_sign, self.beta_offset, self.v_sign)

    def check(self) -> "LogOptions":
        """Check every option once; raise :class:`InputError` naming the option."""
        if self.dt is not None:
            check_sample_time(self.dt)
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
        if self.time_unit is not None and self.time_unit not in TIME_UNITS:
            raise InputError(f"--time-unit must be s, ms or us, got {str(self.time_unit)[:20]!r}")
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


def _experiments(frame, options: LogOptions, where: str) -> list[tuple[str | None, int, int]]:
    """``(key, first, stop)`` value-row ranges of each experiment, in file order."""
    column = options.segment_col
    if column is None:
        column = "segment" if "segment" in frame.columns else None
    elif column not in frame.columns:
        have = columns_text(frame)
        raise InputError(f"{where}: missing segment column '{column}' (columns present: {have})")
    if column is None:
        return [(None, 0, len(frame))]
    raw = frame[column]
    missing = (raw.isna() | (raw.astype(str).str.strip() == "")).to_numpy()
    if missing.any():
        row = int(np.argmax(missing))
        raise InputError(f"{where}: column '{column}', row {row_label(frame, row)} is empty; "
                         "every row needs its experiment's key")
    keys = [str(value).strip() for value in raw.tolist()]
    # A float column reads 1 as "1.0": show keys as written by a logger of integers.
    keys = [key[:-2] if key.endswith(".0") and key[:-2].lstrip("-").isdigit() else key for key in keys]
    spans: list[tuple[str | None, int, int]] = []
    start = 0
    for i in range(1, len(keys) + 1):
        if i == len(keys) or keys[i] != keys[start]:
            spans.append((keys[start], start, i))
            start = i
    seen: dict[str | None, int] = {}
    for key, first, _ in spans:
        if key in seen:
            raise InputError(
                f"{where}: column '{column}', row {row_label(frame, first)}: experiment '{str(key)[:40]}' continues after "
                f"other experiments (it began at row {row_label(frame, seen[key])}); rows of one experiment must be "
                "contiguous"
            )
        seen[key] = first
    return spans


_UNIT_WORDS = {"s": "s", "sec": "s", "second": "s", "seconds": "s", "ms": "ms", "msec": "ms",
               "us": "us", "µs": "us", "usec": "us"}


def _time_unit(options: LogOptions, units: dict, where: str) -> tuple[str, bool]:
    """The unit of the time column: --time-unit, else the units row's, else s; and whether it was stated."""
    written = units.get(options.time_col, "").strip().lower() if options.dt is None else ""
    from_row = _UNIT_WORDS.get(written)
    if options.time_unit is not None:
        unit = "us" if options.time_unit == "µs" else options.time_unit
        if from_row is not None and from_row != unit:
            raise InputError(f"{where}: the units row gives column '{options.time_col}' in {written!r} but "
                             f"--time-unit says {options.time_unit}; drop one")
        return unit, True
    if written and from_row is None:
        raise InputError(f"{where}: the units row gives column '{options.time_col}' in {written[:20]!r}; "
                         "rip reads time in s, ms or us (--time-unit)")
    return (from_row or "s"), from_row is not None


def _check_units(units: dict, options: LogOptions, where: str) -> None:
    """A units row that contradicts how the angles and voltage will be read is named."""
    for column, cpr, option in ((options.alpha_col, options.alpha_cpr, "--alpha-cpr"),
                                (options.beta_col, options.beta_cpr, "--beta-cpr")):
        unit = units.get(column, "").strip().lower()
        if not unit:
            continue
        if unit in ("deg", "degree", "degrees", "°"):
            raise InputError(f"{where}: the units row gives column '{column}' in degrees; rip reads radians or "
                             "encoder counts (--counts): convert the column to radians")
        if unit in ("count", "counts", "cnt", "cnts", "ticks") and cpr is None:
            raise InputError(f"{where}: the units row gives column '{column}' in encoder counts; pass --counts CPR "
                             f"(or {option}) with the encoder's counts per revolution")
        if unit in ("rad", "radian", "radians") and cpr is not None:
            raise InputError(f"{where}: the units row gives column '{column}' in radians, but {option}/--counts "
                             "reads it as encoder counts; drop the counts option")
    unit = units.get(options.v_col, "").strip().lower()
    if unit in ("mv", "millivolt", "millivolts"):
        raise InputError(f"{where}: the units row gives column '{options.v_col}' in mV; rip reads volts: "
                         "convert the column to V")


def _check_time_unit(dt: float, unit: str, explicit: bool, where: str, column: str) -> None:
    """A time step far outside a pendulum logger's rates, that another unit explains, is named."""
    low, high = PLAUSIBLE_DT
    if low <= dt <= high:
        return
    raw = dt / TIME_UNITS[unit]
    for other in ("s", "ms", "us"):
        if other != unit and TYPICAL_DT[0] <= raw * TIME_UNITS[other] <= TYPICAL_DT[1]:
            read_as = "--time-unit " + unit if explicit else "seconds"
            raise InputError(
                f"{where}: column '{column}' steps by {raw:g} per sample: {dt:g} s ({1 / dt:.3g} Hz) read as "
                f"{read_as}, not a pendulum logger's rate; the column looks like {other}: pass --time-unit {other}"
            )


def _check_columns(frame, options: LogOptions, where: str) -> None:
    """Every column the options name that the log lacks, named in one message."""
    missing = []  # (what, the column, how to fix it)
    for option, default, column in (
        ("--alpha-col", "alpha", options.alpha_col),
        ("--beta-col", "beta", options.beta_col),
        ("--v-col", "v", options.v_col),
    ):
        if column not in frame.columns:
            fix = f"name yours with {option}" if column == default else f"named by {option}"
            missing.append(("column", column, fix))
    if options.dt is None and options.time_col not in frame.columns:
        missing.append(("time column", options.time_col,
                        "name it with --time-col, or give the sample time with --dt if the log has none"))
    if options.segment_col is not None and options.segment_col not in frame.columns:
        missing.append(("segment column", options.segment_col, "named by --segment-col"))
    if not missing:
        return
    have = columns_text(frame)
    if len(missing) == 1:
        what, column, fix = missing[0]
        fix = f" ({fix})" if fix.startswith("named by") else f"; {fix}"
        raise InputError(f"{where}: missing {what} '{column}' (columns present: {have}){fix}")
    listed = "; ".join(f"{what} '{column}' ({fix})" for what, column, fix in missing)
    raise InputError(f"{where}: missing {len(missing)} columns: {listed} (columns present: {have})")


def read_log(data: bytes, where: str, options: LogOptions | None = None, controller=None) -> list[Segment]:
    """Read an encoder log into one :class:`Segment` per experiment.

    Parameters
    ----------
    data : bytes
        The CSV file.
    where : str
        How to name the file in messages (``"log log.csv"``).
    options : LogOptions
        Column names and conversions (default: rip's own layout).
    controller : rip_cli.loop.controller_file.ControllerSpec, optional
        The controller that ran: every column it reads must be in the log, all missing
        ones named with their keys (:func:`~rip_cli.loop.controller_file.check_columns`).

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
    options = (options or LogOptions()).check()
    frame = read_csv_bytes(data, where)
    if len(frame) == 0:
        raise InputError(f"{where}: has a header but no data rows")
    _check_columns(frame, options, where)
    if controller is not None:
        check_columns(controller, list(frame.columns), where)
    units = frame.attrs.get("units", {})
    time_unit, explicit_unit = _time_unit(options, units, where)
    time_scale = TIME_UNITS[time_unit]
    _check_units(units, options, where)
    dropped = options.skip + options.delay
    scale_a = 2 * math.pi / options.alpha_cpr if options.alpha_cpr else 1.0
    scale_b = 2 * math.pi / options.beta_cpr if options.beta_cpr else 1.0
    segments = []
    log_frame = options.frame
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
            span = (f"row {row_label(frame, first)}" if count == 1
                    else f"rows {row_label(frame, first)}-{row_label(frame, stop - 1)}")
            raise InputError(
                f"{name}: has {count} sample{'s' if count != 1 else ''} ({span}){extra}; "
                f"an experiment needs at least {dropped + 2}"
            )
        if options.dt is None:
            t = numeric_column(frame, options.time_col, name, rows, limit=MAX_TIME / time_scale,
                               unit=f" {time_unit}") * time_scale
            try:
                dt = check_time(t, name, options.time_col, options.time_tolerance,
                                first_row=row_label(frame, rows.start))
            except InputError as exc:
                raise InputError(str(exc) + _segment_hint(frame, options, t, rows.start)) from None
        else:
            dt = float(options.dt)
        a = numeric_column(frame, options.alpha_col, name, rows, limit=MAX_ANGLE / scale_a,
                           unit=" counts" if options.alpha_cpr else " rad")
        b = numeric_column(frame, options.beta_col, name, rows, limit=MAX_ANGLE / scale_b,
                           unit=" counts" if options.beta_cpr else " rad")
        v = numeric_column(frame, options.v_col, name, rows, limit=MAX_VOLTAGE, unit=" V")
        extra_columns = {column: numeric_column(frame, column, name, rows, hint=" (read for the controller)")
                 for column in options.columns}
        if options.dt is None:
            _check_time_unit(dt, time_unit, explicit_unit, name, options.time_col)
            # The contract's sample-time range holds for a time column as for --dt: a
            # 1 ps step is no logger's, and would give a "consistent" rho7 of 1e20.
            check_sample_time(dt, f"{name}: the sample time of column '{options.time_col}'")
        alpha, beta = (np.unwrap(angle) for angle in log_frame.angles(scale_a * a, scale_b * b))
        d = options.delay
        # The motor sees the command of sample k at sample k + delay.
        segments.append(
            Segment(
                dt,
                alpha[d:],
                beta[d:],
                log_frame.voltage(v[: n - d]),
                name,
                alpha_step=scale_a if options.alpha_cpr else None,
                beta_step=scale_b if options.beta_cpr else None,
                first_row=row_label(frame, rows.start + d),
                columns={column: values[: n - d] for column, values in extra_columns.items()},
            )
        )
    return segments


def _segment_hint(frame, options: LogOptions, t: np.ndarray, first: int) -> str:
    """Where time restarts in a file of one experiment: the columns that change there, as
    a ``--segment-col`` advice (a file of several trajectories keyed by a column).

    A column is named when it changes value at every row where time steps back, and
    holds fewer distinct values than a tenth of the rows (a key, not a signal).
    """
    if options.segment_col is not None or len(t) < 3:
        return ""
    back = np.flatnonzero(np.diff(t) < 0) + 1 + first
    if back.size == 0:
        return ""
    taken = {options.time_col, options.alpha_col, options.beta_col, options.v_col, *options.columns}
    keys = []
    for column in frame.columns:
        if column in taken:
            continue
        values = frame[column].astype(str).to_numpy()
        if (np.all(values[back] != values[back - 1]) and len(set(values)) <= max(2, len(values) // 10)):
            keys.append(column)
    if not keys:
        return "; if the file holds several experiments one after another, name the column that keys them " \
               "with --segment-col NAME"
    return (f"; the file holds several experiments, it seems: column '{keys[0]}' changes where time restarts: "
            f"pass --segment-col {keys[0]}")


# --------------------------------------------------------------------------------------
# Dropped samples: jumps no physical motion explains (docs/contract.md, "dropped samples")

#: A step is a jump when it exceeds the mean of its neighbours' steps by this many robust
#: standard deviations of that excess…
DROPOUT_SIGMAS = 8.0
#: …and by this many encoder counts (the excess of smooth motion is a jerk times dt^3,
#: a count or two of quantization; a voltage step adds half its acceleration step dt^2).
DROPOUT_COUNTS = 6.0


@dataclass(frozen=True)
class Dropout:
    """A place where a log lost samples: between ``index - 1`` and ``index`` of a segment."""

    segment: str
    index: int
    row: int | None
    jump: float  # the larger excess step of the two angles [rad]
    angle: str  # "alpha" or "beta"

    def where(self) -> str:
        return f"row {self.row}" if self.row is not None else f"sample {self.index}"


def find_dropouts(seg: Segment) -> list[Dropout]:
    """Jumps between consecutive samples that no physical motion explains.

    The time column of a logger that drops samples stays regular, so the angles are
    the only witness: a step ``d_k = y_{k+1} - y_k`` is compared with the mean of its
    neighbours, ``d_k - (d_{k-1} + d_{k+1}) / 2``, which for any smooth motion is of the
    order of the jerk times ``dt^3`` (and half an acceleration step times ``dt^2`` at a
    voltage step), but is about the velocity times the lost time where samples are
    missing. A step is a jump when that excess beats both :data:`DROPOUT_SIGMAS` robust
    standard deviations of it and :data:`DROPOUT_COUNTS` encoder counts, in either angle.

    Returns
    -------
    list of Dropout
        In sample order; ``index`` is the first sample after the gap.
    """
    n = len(seg)
    if n < 5:
        return []
    candidates = np.zeros(n - 3)
    evidence = np.zeros(n - 3)
    best_angle = np.zeros(n - 3, dtype=int)
    excesses = []
    for j, (values, known) in enumerate(((seg.alpha, seg.alpha_step), (seg.beta, seg.beta_step))):
        d = np.diff(np.asarray(values, dtype=float))
        excess = d[1:-1] - 0.5 * (d[:-2] + d[2:])  # step k + 1, k = 0 … n - 4
        # The spread is a clipped RMS, not the MAD itself: quantized excesses take a few
        # values (0, 1/2, 1 count), so their median absolute deviation jumps in steps and can
        # read 1.5 counts where the true spread is 0.9, hiding a 10-count jump.
        deviation = np.abs(excess - np.median(excess))
        mad = 1.4826 * float(np.median(deviation))
        spread = float(np.sqrt(np.mean(np.minimum(deviation, 5.0 * mad) ** 2)))
        step = known or encoder_step(values)
        threshold = max(DROPOUT_SIGMAS * spread, DROPOUT_COUNTS * (step or 0.0), 1e-9)
        score = np.abs(excess) / threshold
        better = score > candidates
        candidates = np.where(better, score, candidates)
        evidence += score
        best_angle = np.where(better, j, best_angle)
        excesses.append(excess)
    flagged = np.flatnonzero(candidates > 1.0)
    found: list[Dropout] = []
    # A jump also lifts its two neighbours' excess (by half, the other way): keep the
    # peak of each run of flagged steps. Both angles witness the same gap, so the peak is
    # where their scores add up most: an angle whose velocity reverses during the gap
    # shows a kink, as large on the step after the gap as on the gap's own, and alone
    # would place it one sample late; the other angle's spike decides.
    runs = np.split(flagged, np.flatnonzero(np.diff(flagged) > 2) + 1) if flagged.size else []
    for run in runs:
        k = int(run[np.argmax(evidence[run])])
        angle = int(best_angle[k])
        index = k + 2  # the excess at k belongs to step k + 1, which ends at sample k + 2
        found.append(Dropout(
            segment=seg.name, index=index, row=None if seg.first_row is None else seg.first_row + index,
            jump=float(abs(excesses[angle][k])), angle=("alpha", "beta")[angle],
        ))
    return found


#: Largest |beta| [rad] of logs taken while balancing: the pendulum never left the top
#: (``sin(beta)^2 <= 0.09``, so rho3's term is below what the logs resolve).
UPRIGHT_TILT = 0.3


def max_tilt(segments) -> float:
    """The largest |beta| from the upright over ``segments`` [rad], beta wrapped to [-pi, pi)."""
    return max(float(np.max(np.abs(wrap(seg.beta)))) for seg in segments)


def split_at_dropouts(segments) -> tuple[list[Segment], list[Dropout]]:
    """Split every segment where :func:`find_dropouts` finds samples missing.

    Returns
    -------
    pieces : list of Segment
        Continuous pieces, named ``"<segment> part <i>"`` where a segment was split.
    dropouts : list of Dropout
        Every place found, in order.
    """

    pieces: list[Segment] = []
    dropouts: list[Dropout] = []
    for seg in segments:
        found = find_dropouts(seg)
        if not found:
            pieces.append(seg)
            continue
        dropouts += found
        bounds = [0] + [d.index for d in found] + [len(seg)]
        for i, (start, stop) in enumerate(zip(bounds[:-1], bounds[1:]), 1):
            pieces.append(seg.piece(start, stop, f"{seg.name} part {i}"))
    return pieces, dropouts


def dropout_warning(dropouts: list[Dropout], what: str = "the logs") -> list[str]:
    """One warning naming how many jumps were found and where (empty when none)."""
    if not dropouts:
        return []
    experiments = len({d.segment for d in dropouts})
    shown = "; ".join(f"{d.segment} at {d.where()} ({d.angle} jumps {d.jump:.3g} rad)" for d in dropouts[:12])
    more = f"; and {len(dropouts) - 12} more" if len(dropouts) > 12 else ""
    return [
        f"dropped samples: {len(dropouts)} jump{'s' if len(dropouts) != 1 else ''} that no physical motion "
        f"explains in {experiments} experiment{'s' if experiments != 1 else ''} of {what} (the time column is "
        f"regular, the angles are not); each experiment was split there: {shown}{more}"
    ]

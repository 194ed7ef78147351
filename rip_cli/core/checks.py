"""The checks rip applies to what its users give it, each written once.

Every helper names the offending input the way python-control's helpers do ("matrix B
has 3 rows; expected 4") and raises :class:`~rip_cli.core.errors.InputError`; the core and
the command line call these instead of writing their own copy. An option's own bounds
are its spec's, in :mod:`rip_cli.core.options` (the sample time's among them). Parsing of option text
lives here too: nothing a user types is evaluated.
"""

from __future__ import annotations

import math

from rip_cli.core.errors import InputError
from rip_cli.core.options import SAMPLE_TIME

# --------------------------------------------------------------------------------------
# Numbers


def finite_or_none(value) -> float | None:
    """``value`` as a float for JSON, or ``None`` when it is inf or NaN (JSON has neither)."""
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def check_sample_time(dt, name: str | None = None, max_dt: float | None = None) -> float:
    """``dt`` as a float within :data:`rip_cli.core.options.SAMPLE_TIME`'s bounds [s].

    Parameters
    ----------
    dt : float
        The sample time [s].
    name : str, optional
        What the message calls it; by default the option (``dt``, ``--dt`` on the command line).
    max_dt : float, optional
        ``math.inf`` for a step measured from a time column, which need only be positive.

    Raises
    ------
    InputError
        ``"--dt must be between 1e-06 and 1 s, got -1"`` (an :class:`~rip_cli.core.errors.OptionError`
        without ``name``).
    """
    if max_dt is None:
        if name is None:
            return SAMPLE_TIME.check(dt)
        if not SAMPLE_TIME.accepts(dt):
            raise InputError(SAMPLE_TIME.refusal(dt, name))
        return float(dt)
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number of seconds, got {dt!r}") from None
    if not (math.isfinite(dt) and 0 < dt <= max_dt):
        raise InputError(f"{name} must be a positive number of seconds, got {dt:g}")
    return dt


def check_window(window, name: str) -> float:
    """A window length as a positive, finite number of seconds (``--refine-window``, …)."""
    if isinstance(window, bool) or not isinstance(window, (int, float)) or not (math.isfinite(window) and window > 0):
        shown = f"{window:g}" if isinstance(window, (int, float)) and not isinstance(window, bool) else repr(window)
        raise InputError(f"{name} must be a positive number of seconds, got {shown}")
    return float(window)


def window_steps(window: float, dt: float) -> int:
    """Sample steps in a window of ``window`` s at ``dt``: the one unit windows are counted in."""
    return int(round(window / dt))


def spans_window(n_samples: int, window: float, dt: float) -> bool:
    """Whether an experiment of ``n_samples`` samples holds one window of ``window`` s.

    A window of ``L = window_steps(window, dt)`` steps needs ``L + 1`` samples; an
    experiment is checked in this unit everywhere, so one that is skipped as too short
    is never passed on to fail later.
    """
    return n_samples - 1 >= window_steps(window, dt)


# --------------------------------------------------------------------------------------
# Option text


def parse_floats(text: str, option: str, count: int | None = None, complex_ok: bool = False) -> list:
    """Parse comma-separated numbers; nothing the user typed is evaluated.

    Parameters
    ----------
    text : str
        E.g. ``"5,50,0.1,0.5"``, or ``"-3+2j,-3-2j"`` with ``complex_ok``.
    option : str
        The option's name for messages, e.g. ``"--q"``.
    count : int, optional
        How many numbers are required.
    complex_ok : bool
        Accept complex numbers (``j`` or ``i``).
    """
    parts = [p.strip() for p in text.split(",") if p.strip()]
    if count is not None and len(parts) != count:
        raise InputError(f"{option} needs {count} comma-separated numbers, got {len(parts)} in {text[:60]!r}")
    values = []
    for part in parts:
        try:
            value = complex(part.replace("i", "j")) if complex_ok else float(part)
        except ValueError:
            kind = "a number (complex as -3+2j)" if complex_ok else "a number"
            raise InputError(f"{option}: {part[:40]!r} is not {kind}") from None
        if not (math.isfinite(value.real) and math.isfinite(value.imag)):  # a float's imag is 0
            raise InputError(f"{option}: {part[:40]!r} is not finite")
        values.append(value)
    if not values:
        raise InputError(f"{option}: no numbers given")
    return values


def parse_angle(text: str, option: str) -> float:
    """An angle in rad, or ``pi``/``-pi`` (``rad`` suffix allowed); nothing is evaluated."""
    word = text.strip().lower().replace("π", "pi").removesuffix("rad").strip()
    sign = -1.0 if word.startswith("-") else 1.0
    bare = word.lstrip("+-").strip()
    if bare == "pi":
        return sign * math.pi
    try:
        value = float(word)
    except ValueError:
        raise InputError(f"{option}: {text[:60]!r} is not an angle (a number in rad, or pi)") from None
    if not math.isfinite(value):
        raise InputError(f"{option}: {text[:60]!r} is not finite")
    return value


def parse_state(text: str, option: str = "--x0"):
    """Parse ``a,b,ad,bd`` into a state, shape (4,) (numbers only; nothing is evaluated)."""
    import numpy as np  # here, as below: the command line imports this module, rip --help loads no NumPy

    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 4:
        raise InputError(f"{option} needs 4 comma-separated numbers alpha,beta,alpha_dot,beta_dot; got {text[:60]!r}")
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"{option}: {text[:60]!r} is not 4 numbers") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{option}: values must be finite, got {text[:60]!r}")
    return values


# --------------------------------------------------------------------------------------
# Arrays


def check_gains(K, name: str = "gain matrix K", batch: bool = False, n: int = 4):
    """``K`` as a float array for ``u = -K x``: shape (1, n), or (n_plants, n) with ``batch``.

    A flat (n,) is taken as one row.

    Raises
    ------
    InputError
        ``"gain matrix K has shape (2, 3); expected (1, 4) for u = -K x"``, or non-finite values.
    """
    import numpy as np

    K = np.asarray(K, dtype=float)
    if K.shape == (n,):
        K = K[None, :]
    if K.ndim != 2 or K.shape[1] != n or K.shape[0] == 0 or (not batch and K.shape[0] != 1):
        expected = f"(1, {n}) or (n_plants, {n})" if batch else f"(1, {n})"
        raise InputError(f"{name} has shape {K.shape}; expected {expected} for u = -K x")
    if not np.all(np.isfinite(K)):
        raise InputError(f"{name} holds NaN or infinite values")
    return K


def check_segments(segments, purpose: str) -> list:
    """Experiments (``Segment``-like: ``name, dt, alpha, beta, v``) checked once.

    Each must have equal-length, finite ``alpha``, ``beta`` and ``v`` and a positive
    sample time.

    Raises
    ------
    InputError
        ``"log a.csv: column 'beta', sample 7 is not a finite number"``, or no segments.
    """
    import numpy as np

    segments = list(segments) if segments is not None else []
    if not segments:
        raise InputError(f"{purpose} needs at least one log segment; no experiments were given")
    for seg in segments:
        name = getattr(seg, "name", "<segment>")
        n = len(seg.alpha)
        if len(seg.beta) != n or len(seg.v) != n:
            raise InputError(
                f"{name}: alpha, beta and v have {n}, {len(seg.beta)} and {len(seg.v)} samples; "
                "expected equal lengths"
            )
        for column in ("alpha", "beta", "v"):
            values = np.asarray(getattr(seg, column), dtype=float)
            finite = np.isfinite(values)
            if not finite.all():
                raise InputError(f"{name}: column '{column}', sample {int(np.argmax(~finite))} is not a finite number")
        check_sample_time(seg.dt, f"{name}: the sample time", max_dt=math.inf)
    return segments


def lookup_key(document: dict, key: str, source: str):
    """``document[a][b]...`` for ``key = "a.b..."``; an artefact's arrays also answer by bare name."""
    if "arrays" in document and key in document["arrays"]:
        value = document["arrays"][key]
        return value
    value = document
    for i, part in enumerate(key.split(".")):
        if isinstance(value, dict) and part in value:
            value = value[part]
        elif isinstance(value, list) and part.isdigit() and int(part) < len(value):
            value = value[int(part)]
        else:
            have = ", ".join(sorted(map(str, value)))[:200] if isinstance(value, dict) else type(value).__name__
            raise InputError(f"--get {key[:80]}: {source} has no '{'.'.join(key.split('.')[: i + 1])[:80]}' "
                             f"(there: {have})")
    return value

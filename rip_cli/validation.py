"""The checks rip applies to what its users give it, each written once.

Every helper names the offending input the way python-control's helpers do ("matrix B
has 3 rows; expected 4") and raises :class:`~rip_cli.errors.InputError`; the core and
the command line call these instead of writing their own copy. Parsing of option text
lives here too: nothing a user types is evaluated.
"""

from __future__ import annotations

import math

from .errors import InputError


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
        raise InputError(f"{option} needs {count} comma-separated numbers, got {len(parts)} in {text!r}")
    values = []
    for part in parts:
        try:
            value = complex(part.replace("i", "j")) if complex_ok else float(part)
        except ValueError:
            kind = "a number (complex as -3+2j)" if complex_ok else "a number"
            raise InputError(f"{option}: {part!r} is not {kind}") from None
        if not (math.isfinite(value.real) and math.isfinite(value.imag) if complex_ok else math.isfinite(value)):
            raise InputError(f"{option}: {part!r} is not finite")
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
        raise InputError(f"{option}: {text!r} is not an angle (a number in rad, or pi)") from None
    if not math.isfinite(value):
        raise InputError(f"{option}: {text!r} is not finite")
    return value


def parse_state(text: str, option: str = "--x0"):
    """Parse ``a,b,ad,bd`` into a state, shape (4,) (numbers only; nothing is evaluated)."""
    import numpy as np

    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 4:
        raise InputError(f"{option} needs 4 comma-separated numbers alpha,beta,alpha_dot,beta_dot; got {text!r}")
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        raise InputError(f"{option}: {text!r} is not 4 numbers") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{option}: values must be finite, got {text!r}")
    return values


# --------------------------------------------------------------------------------------
# Arrays


def check_gains(K, name: str = "gains K", batch: bool = False):
    """``K`` as a float array for ``u = -K x``: shape (1, 4), or (n_plants, 4) with ``batch``.

    A flat (4,) is taken as one row.

    Raises
    ------
    InputError
        ``"gains K have shape (2, 3); expected (1, 4) for u = -K x"``, or non-finite values.
    """
    import numpy as np

    K = np.asarray(K, dtype=float)
    if K.shape == (4,):
        K = K[None, :]
    if K.ndim != 2 or K.shape[1] != 4 or K.shape[0] == 0 or (not batch and K.shape[0] != 1):
        expected = "(1, 4) or (n_plants, 4)" if batch else "(1, 4)"
        raise InputError(f"{name} have shape {K.shape}; expected {expected} for u = -K x")
    if not np.all(np.isfinite(K)):
        raise InputError(f"{name} hold NaN or infinite values")
    return K

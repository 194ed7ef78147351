"""The user's values and paths as rip's messages quote them: clipped, never dumped.

A message names the file, key or value it is about (docs/contract.md, Every command);
these keep such a quote short whatever the user gave (a huge list, a path of 4000 bytes).
"""

from __future__ import annotations

import math


def size_text(n: float) -> str:
    """A size in bytes as a person reads it: ``512 bytes``, ``3.2 MB``."""
    for unit in ("bytes", "KB", "MB", "GB", "TB"):
        if n < 1024 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1024
    return f"{n:.3g} TB"


def os_error_text(exc: BaseException) -> str:
    """Why the system refused, for a message: the OSError's own words, else its kind."""
    if isinstance(exc, OSError):
        return exc.strerror or type(exc).__name__
    return clip_path(exc, 60)


def clip(value, width: int = 60) -> str:
    """``repr``-like text of a user's value, never longer than ``width`` characters.

    Containers are described, not printed: formatting a YAML alias bomb or a huge list
    would take longer than the command.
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


def percent(value: float, digits: int = 1, rounding: str = "nearest", space: str = "") -> str:
    """``value`` (a fraction) as a percentage that says what it means.

    At least ``digits`` decimals, more (up to 6) when fewer would print a share short of
    1 as 100 % or one above 0 as 0 % (9999 of 10000 plants is 99.99 %, not 100.0 %).
    ``rounding`` ``"down"`` or ``"up"`` rounds the last digit that way, for the bounds of
    an interval (the printed interval then holds the exact one).
    """
    if value is None or not math.isfinite(value):
        return "—"
    for d in range(digits, 7):
        scaled = 100 * value * 10 ** d
        nearest = round(scaled) / 10 ** d  # the digits are those that tell the value from 0 or 100 %
        if not ((value < 1 and nearest >= 100) or (value > 0 and nearest <= 0)):
            break
    n = {"down": math.floor(scaled + 1e-9), "up": math.ceil(scaled - 1e-9)}.get(rounding, round(scaled))
    return f"{n / 10 ** d:.{d}f}{space}%"


def interval(low: float, high: float, digits: int = 1, space: str = "") -> str:
    """A confidence interval of a fraction as ``"99.96% … 100.0%"``: the lower bound rounded
    down, the upper up, each with the digits :func:`percent` needs to tell it from 0 % or
    100 %, and as many as the two need to differ when they do."""
    for d in range(digits, 7):
        lo, hi = percent(low, d, "down", space), percent(high, d, "up", space)
        if lo != hi or low == high:
            break
    return f"{lo} … {hi}"


def check_value(value, unit: str = "", digits: int = 4) -> str:
    """A check's value for a table: ``digits`` digits and its unit, a fraction as %, None as inf."""
    if value is None:
        return "inf"
    if unit == "fraction":
        return percent(value) if digits <= 4 else f"{100 * value:.{digits - 2}g}%"
    text = f"{value:.{digits}g}"
    return f"{text} {unit}" if unit else text


def value_and_limit(value, limit, unit: str = "") -> tuple[str, str]:
    """A check's value and limit, with the digits that tell them apart (a failing 1.00031
    against 1 prints as 1.0003, never as ``1 < 1``)."""
    for digits in range(4, 13):
        shown = check_value(value, unit, digits), check_value(limit, unit, digits)
        if value is None or limit is None or value == limit or shown[0] != shown[1]:
            return shown
    return shown

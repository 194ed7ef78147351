"""The ``RIP_*`` environment variables: one table, one parser (docs/contract.md, Every command).

Every bound a variable overrides is read by :func:`env_number`, the ``--strict`` switch by
:func:`env_flag`; each refuses a value that is not what the table says (a word, NaN, an
infinity, zero or a negative number, a fraction where a count is meant, a figure past the
largest rip takes) with one message naming the variable, the same for all of them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import overload

from rip_cli.core.errors import InputError
from rip_cli.core.messages import clip


@dataclass(frozen=True)
class EnvNumber:
    """What a numeric variable holds: ``what`` (its unit, for messages), whether it is a
    whole count, and the largest value rip takes (beyond it a figure is a typo, and a
    timer or an allocation would overflow on it)."""

    what: str
    whole: bool
    most: float


#: Every numeric RIP_* variable. Megabytes stop at 1e9 (a petabyte); counts at what an
#: int64 (plants, designs) or a sane run (workers, files, YAML values) holds; the Dask
#: timeout at 1e6 s (eleven days; the interval timer takes no more).
VARIABLES: dict[str, EnvNumber] = {
    "RIP_MAX_INPUT_MB": EnvNumber("megabytes", False, 1e9),
    "RIP_MAX_MEMORY_MB": EnvNumber("megabytes", False, 1e9),
    "RIP_MAX_UNPACKED_MB": EnvNumber("megabytes", False, 1e9),
    "RIP_MAX_LOGS_MB": EnvNumber("megabytes", False, 1e9),
    "RIP_MAX_COLUMNS": EnvNumber("columns", True, 1e7),
    "RIP_MAX_LOG_FILES": EnvNumber("log files", True, 1e9),
    "RIP_MAX_PLANTS": EnvNumber("plants", True, 2.0**62),
    "RIP_MAX_DESIGNS": EnvNumber("designs", True, 2.0**62),
    "RIP_MAX_YAML_NODES": EnvNumber("YAML values", True, 2.0**40),
    "RIP_MAX_WORKERS": EnvNumber("worker processes", True, 1e5),
    "RIP_DASK_TIMEOUT": EnvNumber("seconds", False, 1e6),
}
#: Every switch: RIP_STRICT=1 is --strict.
FLAGS = ("RIP_STRICT",)
_TRUE = {"1", "true", "yes", "on"}
_FALSE = {"0", "false", "no", "off", ""}


@overload
def env_number(name: str) -> float | None: ...
@overload
def env_number(name: str, default: float) -> float: ...
@overload
def env_number(name: str, default: None) -> float | None: ...


def env_number(name: str, default: float | None = None) -> float | None:
    """The value of the numeric variable ``name`` (see :data:`VARIABLES`), else ``default``.

    Raises
    ------
    InputError
        The value is no number, not finite, not positive, a fraction of a count, or
        above the table's largest; the message names the variable and what it holds.
    """
    spec = VARIABLES[name]
    text = os.environ.get(name, "").strip()
    if not text:
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    kind = f"a positive whole number of {spec.what}" if spec.whole else f"a positive number of {spec.what}"
    wanted = f"{name} must be {kind}, at most {spec.most:g}, got {clip(text)}"
    if not (math.isfinite(value) and 0 < value <= spec.most):
        raise InputError(wanted)
    if spec.whole and value != math.floor(value):
        raise InputError(wanted)
    return int(value) if spec.whole else value


def env_flag(name: str) -> bool:
    """The switch ``name`` (see :data:`FLAGS`): 1/true/yes/on or 0/false/no/off (any case), unset = off."""
    if name not in FLAGS:
        raise KeyError(name)
    text = os.environ.get(name, "").strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise InputError(f"{name} must be 1 or 0 (true/false, yes/no, on/off), got {clip(os.environ.get(name, ''))}")


def check_environment() -> None:
    """Read every RIP_* variable of the tables once: a bad value is refused when the command
    starts, naming it, even if this command would not have needed it (no command half done first)."""
    for name in VARIABLES:
        env_number(name)
    for name in FLAGS:
        env_flag(name)

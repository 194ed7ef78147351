"""The options rip checks, each described once: field, flag, default, bounds and message.

An :class:`Option` is the one place an option's rules live. The core calls
``OPTION.check(value)`` where it takes the value (``verify(monte_carlo=...)``, a command's
``substeps``...), and the command line builds its typer option from the same spec: its
default, and for whole numbers click parses (``--seed``) the minimum click enforces. A
file key with the same rules (a rig's ``actuator.delay``, a controller file's
``sample_time``) asks the spec for its message with :meth:`Option.refusal`, so the
bounds are still written once.

Names: a refused value raises :class:`~rip_cli.core.errors.OptionError`, an ``InputError``
that carries the option's field (the keyword a Python caller passed: ``monte_carlo``) and
its flag (what a user typed: ``--monte-carlo``). ``str(error)`` names the field, so a
library user reads the name they wrote; the command line prints
``error.command_line_message()``, which names the flag: one ``rip: error:`` line naming
the option and what was expected, exit 1 (docs/contract.md, Exit codes).

The defaults themselves stay in :mod:`rip_cli.core.defaults`, beside those of what is not an
option here (verify's limits, how a log is read); the specs read them, so each default
and each check has one place. ``tests/cli/test_contract_options.py`` holds the CLI's
flags and defaults to docs/contract.md's option tables.

Plain Python, no NumPy: the command line imports this module to build its options, and
``rip --help`` stays fast.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, replace
from typing import Any

from rip_cli.core import defaults as D
from rip_cli.core.errors import OptionError


def _shown(value) -> str:
    """A refused value as the message shows it: a number by ``:g``, anything else by repr."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return str(value)
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return f"{value:g}"
    return repr(value)[:60]


@dataclass(frozen=True)
class Option:
    """One option: its names, its default and the values it accepts.

    Parameters
    ----------
    field : str
        The keyword (or dataclass field) the core takes it as, e.g. ``"monte_carlo"``.
    flag : str
        The command line's flag, e.g. ``"--monte-carlo"``.
    default : object
        Its value when not given (``None``: resolved by the core, e.g. from the rig).
    expected : str
        What the message says a value must be: ``"a whole number of plants >= 0"``.
    whole : bool
        Only whole numbers (``5`` and ``5.0``; never ``True``); checked values are ints.
    low, high : float, optional
        Bounds; ``None`` is unbounded on that side. Values must be finite either way.
    low_open, high_open : bool
        Whether ``low`` (``high``) itself is refused.
    """

    field: str
    flag: str
    default: Any
    expected: str
    whole: bool = False
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False

    def accepts(self, value) -> bool:
        """Whether ``value`` is one this option takes (``None`` is not: callers resolve it first)."""
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        number = float(value)
        if not math.isfinite(number) or (self.whole and not number.is_integer()):
            return False
        if self.low is not None and (number < self.low or (self.low_open and number == self.low)):
            return False
        if self.high is not None and (number > self.high or (self.high_open and number == self.high)):
            return False
        return True

    def refusal(self, value, name: str | None = None) -> str | None:
        """The message refusing ``value`` (naming ``name``, default the field), or ``None`` if accepted.

        For checks that gather several problems (a rig file's keys) before raising one error.
        """
        if self.accepts(value):
            return None
        return f"{self.field if name is None else name} must be {self.expected}, got {_shown(value)}"

    def check(self, value):
        """``value`` as the option takes it (an int when ``whole``, else a float).

        Raises
        ------
        OptionError
            Naming the field (``str``) and the flag (``command_line_message``):
            ``"--monte-carlo must be a whole number of plants >= 0, got -5"``.
        """
        if not self.accepts(value):
            detail = f"must be {self.expected}, got {_shown(value)}"
            raise OptionError(self.field, self.flag, detail)
        return int(value) if self.whole else float(value)


# --------------------------------------------------------------------------------------
# Runs: simulate, verify, sweep, report

#: Every random choice (excitation phases, noise, Monte Carlo draws); click enforces ``low``.
SEED = Option("seed", "--seed", D.SEED, "a whole number >= 0", whole=True, low=0)
#: A run's length: ``rip simulate``'s; ``VERIFY_DURATION`` is each run of verify, sweep and report.
DURATION = Option("duration", "--duration", D.SIMULATE_DURATION_S, "a positive number of seconds",
                  low=0, low_open=True)
VERIFY_DURATION = replace(DURATION, default=D.VERIFY_DURATION_S)
#: Beyond 1000 steps a sample the step is far below what RK4 needs at any rig's rate.
SUBSTEPS = Option("substeps", "--substeps", None, "at least 1 and at most 1000", whole=True, low=1, high=1000)
VELOCITY_CUTOFF = Option("velocity_cutoff", "--velocity-cutoff", D.VELOCITY_CUTOFF_HZ,
                         "a positive frequency (Hz)", low=0, low_open=True)
NOISE_STD = Option("noise_std", "--noise-std", D.NOISE_STD, "zero or positive (rad)", low=0)
#: A rig's, a controller file's or a run's input delay [samples], fractional; beyond 100
#: samples it is a typo (ms for s), not a rig. Not the refinement's delay search, which
#: spans only a few samples beyond ``--delay`` (``windows.REFINE_MAX_DELAY``).
INPUT_DELAY = Option("input_delay", "--input-delay", None, "a number of samples from 0 to 100", low=0, high=100)
#: A sample time [s]: a rig's ``sensors.sample_time``, a controller file's, ``--dt``;
#: below 1 µs or above 1 s it is a typo (ms for s), not a rig.
SAMPLE_TIME = Option("dt", "--dt", None, "between 1e-06 and 1 s", low=1e-6, high=1.0)

#: ``rip simulate``'s excitation: its peak voltage (beyond 1 kV a typo, not an amplifier) and
#: the square wave's frequency.
AMPLITUDE = Option("amplitude", "--amplitude", D.AMPLITUDE_V, "a voltage from 0 to 1000 V", low=0, high=1000)
SQUARE_FREQUENCY = Option("frequency", "--frequency", D.SQUARE_FREQUENCY_HZ, "a positive frequency (Hz)",
                          low=0, low_open=True)
#: What ``rip simulate`` adds that the model lacks: Coulomb friction on the arm, lost samples.
COULOMB = Option("coulomb", "--coulomb", D.COULOMB_NM, "a torque >= 0 (N m)", low=0)
DROPOUTS = Option("dropouts", "--dropouts", D.DROPOUTS, "a whole number of runs >= 0", whole=True, low=0)
#: ``verify --region``'s largest tilt tried: beyond pi/2 the pendulum is below the horizontal.
REGION_MAX = Option("region_max", "--region-max", D.REGION_MAX_RAD, "a tilt between 0 and pi/2 rad",
                    low=0, high=math.pi / 2, low_open=True, high_open=True)

# --------------------------------------------------------------------------------------
# Monte Carlo

MONTE_CARLO = Option("monte_carlo", "--monte-carlo", D.MONTE_CARLO, "a whole number of plants >= 0",
                     whole=True, low=0)
#: ``rip report`` without ``--verify``: a verdict with robustness unless asked otherwise.
REPORT_MONTE_CARLO = replace(MONTE_CARLO, default=D.REPORT_MONTE_CARLO)
#: ``rip sweep`` ranks designs by their Monte Carlo success: it needs at least one plant.
SWEEP_MONTE_CARLO = replace(MONTE_CARLO, default=D.SWEEP_MONTE_CARLO, expected="a whole number of plants >= 1", low=1)
#: ``None`` in the core: :data:`rip_cli.core.defaults.SPREAD` on a rig, the covariance with a model.
SPREAD = Option("spread", "--spread", None, "a fraction in [0, 1)", low=0, high=1, high_open=True)

# --------------------------------------------------------------------------------------
# Identification

#: The logging controller's velocity filter; ``None``: 8 Hz, or estimated with ``--estimate-feedback``.
FEEDBACK_VELOCITY_CUTOFF = Option("feedback_velocity_cutoff", "--feedback-velocity-cutoff", None,
                                  "a positive frequency (Hz)", low=0, low_open=True)

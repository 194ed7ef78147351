"""The exceptions rip raises.

Every message is written for the user: it names the file, key, column or option at
fault and says what was expected. The CLI prints it on one line and exits 1 for every
:class:`RipError` (``docs/contract.md``, exit codes).

Each class also derives from the builtin a library user would catch, as
python-control's ``ControlDimension(ValueError)`` does: bad input is a
:class:`ValueError`, a computation that failed or cannot be trusted an
:class:`ArithmeticError`.

=====================  =============================  ====================================
class                  builtin                        raised when
=====================  =============================  ====================================
InputError             ValueError                     a file, key, column or option is unusable
OptionError            ValueError (Input)             an option's value is outside its bounds
DesignError            ValueError                     the model and the requested design admit no controller
EstimationError        ArithmeticError                an estimate exists but cannot be trusted
NumericalError         ArithmeticError                a computation failed numerically
SimulationDiverged     ArithmeticError (Numerical)    a simulated state overflowed
=====================  =============================  ====================================
"""


class RipError(Exception):
    """Base class of every error rip reports to its user (exit code 1)."""

    def command_line_message(self) -> str:
        """The message as the command line prints it (after ``rip: error:``)."""
        return str(self)


class InputError(RipError, ValueError):
    """A file, key, column or option holds something rip cannot use."""


class OptionError(InputError):
    """An option's value is outside what it accepts (``rip_cli.core.options``).

    The message names the option by its field for a Python caller (``str``:
    ``"monte_carlo must be ..."``) and by its flag on the command line
    (:meth:`command_line_message`: ``"--monte-carlo must be ..."``).

    Attributes
    ----------
    field, flag : str
        The option's keyword in the core and its command-line flag.
    detail : str
        What follows the name: ``"must be a whole number of plants >= 0, got -5"``.
    """

    def __init__(self, field: str, flag: str, detail: str):
        super().__init__(f"{field} {detail}")
        self.field, self.flag, self.detail = field, flag, detail

    def command_line_message(self) -> str:
        return f"{self.flag} {self.detail}"

    def __reduce__(self):
        # Rebuilt from its parts, not from its message (a Dask worker's error is pickled).
        return type(self), (self.field, self.flag, self.detail)


class DesignError(RipError, ValueError):
    """No acceptable controller follows from the model and the requested design."""


class EstimationError(RipError, ArithmeticError):
    """An estimate exists but cannot be trusted (rank-deficient data, unphysical fit)."""


class NumericalError(RipError, ArithmeticError):
    """A computation failed numerically (overflow, divergence), not because of a bad option."""


class SimulationDiverged(NumericalError):
    """The state left the range of floating point: the model is not a physical pendulum.

    Attributes
    ----------
    t : float
        Time of the sample where the state stopped being finite [s].
    """

    def __init__(self, t: float):
        super().__init__(
            f"the simulation diverged at t = {t:.4g} s (the state overflowed); the model's parameters "
            "are not those of a real pendulum, or the step is far too long for them (--substeps)"
        )
        self.t = t

"""The exceptions rip raises.

Every message is written for the user: it names the file, key, column or option at
fault and says what was expected. The CLI prints it on one line and exits 1.
"""


class RipError(Exception):
    """Base class of every error rip reports to its user (exit code 1)."""


class InputError(RipError):
    """A file, key, column or option holds something rip cannot use."""


class EstimationError(RipError):
    """An estimate exists but cannot be trusted (rank-deficient data, unphysical fit)."""


class DesignError(RipError):
    """No acceptable controller follows from the model and the requested design."""

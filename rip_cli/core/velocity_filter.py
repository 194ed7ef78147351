"""The velocity filter: rates from the differences of sampled angles, through one pole.

Every digital controller rip runs, rebuilds or exports estimates its rates the same way::

    d_k = p d_{k-1} + (1 - p) (e_k - e_{k-1}) / T

with ``T`` the sample time and ``p`` the pole. rip's own loop discretizes the low-pass at
a cut-off ``f_c`` [Hz] by matching its pole, ``p = exp(-2 pi f_c T)``; a controller file's
``tau s / (s + tau)`` [tau in rad/s] is discretized backward-Euler, matched or Tustin
(docs/contract.md, "Controller file"): the same recursion with another ``p``. One type,
:class:`VelocityFilter`, holds the pole and the sample time and owns the recursion, its
run over a whole log, how long its start takes to be forgotten and the cut-off of rip's
filter with the same pole.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.errors import InputError

TWO_PI = 2.0 * math.pi
#: How ``tau s / (s + tau)`` may be discretized (docs/contract.md, "Controller file").
DISCRETISATIONS = ("backward-euler", "matched", "tustin")
#: What is left of the filter's start after :meth:`VelocityFilter.settle_samples`.
SETTLE_TOLERANCE = 1e-3


def tau_pole(discretisation: str, tau: float, dt: float) -> float:
    """The pole of ``tau s / (s + tau)`` [tau in rad/s] discretized at ``dt`` [s], unchecked.

    - ``backward-euler``: ``p = 1 / (1 + tau T)``;
    - ``matched``: ``p = exp(-tau T)`` (rip's own filter);
    - ``tustin``: ``p = (2 - tau T) / (2 + tau T)``.

    A pole outside (-1, 1) is returned as computed: the controller file names it
    (:func:`rip_cli.loop.controller_file.pole_refusal`).
    """
    x = tau * dt
    if discretisation == "backward-euler":
        return 1.0 / (1.0 + x)
    if discretisation == "tustin":
        return (2.0 - x) / (2.0 + x)
    return math.exp(-x)


@dataclass(frozen=True)
class VelocityFilter:
    """``d_k = p d_{k-1} + (1 - p) (e_k - e_{k-1}) / T`` (see the module).

    Attributes
    ----------
    pole : float
        ``p`` per sample; a low-pass for ``0 < p < 1``, one that rings (and decays)
        for ``-1 < p < 0``.
    dt : float
        ``T``, the sample time [s].
    """

    pole: float
    dt: float

    # -- building ---------------------------------------------------------------------

    @classmethod
    def from_cutoff(cls, cutoff_hz: float, dt: float) -> "VelocityFilter":
        """rip's matched low-pass at ``cutoff_hz`` [Hz]: ``p = exp(-2 pi f_c T)``."""
        return cls(math.exp(-2.0 * math.pi * cutoff_hz * dt), dt)

    @classmethod
    def from_tau(cls, tau: float, dt: float, discretisation: str = "matched") -> "VelocityFilter":
        """``tau s / (s + tau)`` [tau in rad/s] discretized as :func:`tau_pole` says."""
        if discretisation not in DISCRETISATIONS:
            raise InputError(f"a velocity filter is discretized {', '.join(DISCRETISATIONS)}, "
                             f"not {discretisation!r}")
        return cls(tau_pole(discretisation, tau, dt), dt)

    @classmethod
    def from_pole(cls, pole: float, dt: float) -> "VelocityFilter":
        """The filter of a pole already known (an estimated one, a law's)."""
        return cls(float(pole), dt)

    # -- what it is -------------------------------------------------------------------

    @property
    def cutoff(self) -> float:
        """The cut-off [Hz] of rip's matched filter with this pole (at ``dt``).

        Raises :class:`InputError` for a pole outside (-1, 1), which is no filter.
        """
        pole = self.pole
        if not (-1.0 < pole < 1.0):
            raise InputError(f"a rates' filter pole must lie strictly between -1 and 1, got {pole:g}")
        # A pole at or below 0 rings from sample to sample; it forgets its start at the rate |p|
        # (0: at once, the fastest a matched filter of 1e-300 could match).
        return -math.log(max(abs(pole), 1e-300)) / (TWO_PI * self.dt)

    @property
    def lag(self) -> float:
        """How far behind the true rate the filtered difference is, at low frequency [s].

        Half a sample for the difference, ``p / (1 - p)`` samples for the low-pass (its
        group delay at zero frequency; none for a pole of 0).
        """
        pole = self.pole
        return self.dt * (0.5 + pole / (1.0 - pole))

    def settle_samples(self, tolerance: float = SETTLE_TOLERANCE) -> int:
        """Samples after which the filter's start has decayed below ``tolerance``."""
        magnitude = abs(self.pole)  # a negative pole rings, and decays as |p| ** k
        return 1 if magnitude == 0.0 else int(math.ceil(math.log(tolerance) / math.log(magnitude)))

    # -- running ----------------------------------------------------------------------

    def step(self, d, e, e_last):
        """One sample: ``d_k`` from ``d_{k-1}``, ``e_k`` and ``e_{k-1}`` (arrays broadcast)."""
        p = self.pole
        return p * d + (1.0 - p) * (e - e_last) / self.dt

    def run(self, e, d0=None, e_before=None) -> np.ndarray:
        """The recursion over a whole signal, along axis 0.

        Parameters
        ----------
        e : array_like, shape (n, ...)
            Errors or angles (unwrapped: their differences are the rates) [rad].
        d0, e_before : array_like, shape (...), optional
            The filter's state before sample 0: ``d_{-1}`` (default 0) [rad/s] and
            ``e_{-1}`` (default ``e_0``, a first difference of zero: a controller that
            starts here) [rad].

        Returns
        -------
        ndarray, shape of ``e``
            ``d`` [rad/s].
        """
        # Imported here: scipy.signal costs 0.9 s of start-up and only the offline
        # filtering of whole logs needs it, never a simulation (README, "Import policy").
        from scipy.signal import lfilter

        pole = self.pole
        e = np.asarray(e, dtype=float)
        before = e[:1] if e_before is None else np.asarray(e_before, dtype=float)[None]
        diff = np.diff(np.concatenate([before, e]), axis=0) / self.dt
        zi = pole * (np.zeros_like(e[0]) if d0 is None else np.asarray(d0, dtype=float))
        d, _ = lfilter([1.0 - pole], [1.0, -pole], diff, axis=0, zi=zi[None])
        return d

    def run_from_difference(self, e) -> np.ndarray:
        """:meth:`run` started at the first difference (``d_0 = (e_1 - e_0) / T``).

        How rip reads a controller's rates from a log that rarely starts with the
        controller: the start is unknown, and the first difference is the best guess
        of it; it decays within :meth:`settle_samples`. Fewer than 2 samples give
        zero rates.
        """
        e = np.asarray(e, dtype=float)
        d = np.zeros_like(e)
        if e.shape[0] < 2:
            return d
        first = (e[1] - e[0]) / self.dt
        d[0] = first
        d[1:] = self.run(e[1:], d0=first, e_before=e[0])
        return d

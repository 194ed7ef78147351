"""Smoothing differentiators: small interchangeable strategies behind one interface.

Each estimates a signal and its first two derivatives from uniform samples. The same
linear filter is applied for every order (order 0 is the smoothed signal itself), so a
regression built from them sees one filter on every regressor and on the target.

Data are time-first: ``x`` of shape ``(n_samples,)`` or ``(n_samples, n_features)``.
"""

from __future__ import annotations

import math

import numpy as np

from .errors import InputError


class Differentiator:
    """Interface: ``d(x, dt, order)`` and ``edge(dt)`` (samples lost at each end)."""

    name = "base"

    def d(self, x: np.ndarray, dt: float, order: int) -> np.ndarray:
        """The ``order``-th derivative (0, 1 or 2) of ``x`` sampled every ``dt`` s.

        Parameters
        ----------
        x : ndarray, shape (n_samples,) or (n_samples, n_features)
        dt : float
            Sample time [s].
        order : int
            0 for the smoothed signal, 1 for the rate, 2 for the acceleration.

        Returns
        -------
        ndarray, same shape as ``x``; units of ``x`` per s**order.
        """
        raise NotImplementedError

    def edge(self, dt: float) -> int:
        """Samples at each end of a segment where the estimate is not valid."""
        raise NotImplementedError

    def to_dict(self) -> dict:
        return {"name": self.name}

    def _check(self, x: np.ndarray, dt: float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape[0] < 2 * self.edge(dt) + 1:
            raise InputError(
                f"{x.shape[0]} samples are too few for the {self.name} differentiator, which "
                f"needs at least {2 * self.edge(dt) + 1}"
            )
        return x


class SavitzkyGolay(Differentiator):
    """Local least-squares polynomial fit (Savitzky–Golay), evaluated at the centre.

    Parameters
    ----------
    window : int
        Odd number of samples in each fit.
    polyorder : int
        Degree of the local polynomial (at least 2 for second derivatives).
    """

    name = "savgol"

    def __init__(self, window: int = 31, polyorder: int = 4):
        self.window = window
        self.polyorder = polyorder

    def edge(self, dt: float) -> int:
        return self.window // 2

    def d(self, x, dt, order):
        from scipy.signal import savgol_filter

        if self.window % 2 != 1 or self.window <= self.polyorder or self.polyorder < 2:
            raise InputError(
                f"Savitzky–Golay window {self.window} must be odd and longer than the polynomial "
                f"order {self.polyorder} (>= 2)"
            )
        x = self._check(x, dt)
        return savgol_filter(x, self.window, self.polyorder, deriv=order, delta=dt, axis=0, mode="interp")

    def to_dict(self) -> dict:
        return {"name": self.name, "window": self.window, "polyorder": self.polyorder}

    @classmethod
    def for_signal(cls, dt: float, bandwidth_hz: float = 8.0, polyorder: int = 4) -> "SavitzkyGolay":
        """A window matched to the sample time: it spans about 1.2 periods of ``bandwidth_hz``.

        A Savitzky–Golay filter of degree ``p`` over ``N`` samples passes frequencies up
        to roughly ``(p + 1) / (3.2 N dt)``; spanning a fixed duration keeps that cut-off
        the same at any sample rate, so the derivative noise of a finer clock is averaged
        over more samples instead of amplified.
        """
        span = 1.2 * (polyorder + 1) / (3.2 * bandwidth_hz)
        half = max(polyorder, int(round(span / dt / 2)))
        return cls(window=2 * half + 1, polyorder=polyorder)


class ButterworthDifference(Differentiator):
    """Zero-phase Butterworth low-pass (forward–backward), then central differences.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off of the low-pass [Hz].
    order : int
        Order of the Butterworth prototype (doubled by the forward–backward pass).
    """

    name = "butterworth"

    def __init__(self, cutoff_hz: float = 15.0, order: int = 4):
        self.cutoff_hz = cutoff_hz
        self.order = order

    def edge(self, dt: float) -> int:
        # filtfilt's start-up transient has decayed after a few time constants.
        return max(3, int(math.ceil(3.0 / (self.cutoff_hz * dt))))

    def d(self, x, dt, order):
        from scipy.signal import butter, sosfiltfilt

        nyquist = 0.5 / dt
        if not 0 < self.cutoff_hz < nyquist:
            raise InputError(f"Butterworth cut-off {self.cutoff_hz:g} Hz must lie below Nyquist ({nyquist:g} Hz)")
        x = self._check(x, dt)
        sos = butter(self.order, self.cutoff_hz / nyquist, output="sos")
        y = sosfiltfilt(sos, x, axis=0)
        for _ in range(order):
            y = np.gradient(y, dt, axis=0)
        return y

    def to_dict(self) -> dict:
        return {"name": self.name, "cutoff_hz": self.cutoff_hz, "order": self.order}


DIFFERENTIATORS = {"savgol": SavitzkyGolay, "butterworth": ButterworthDifference}

"""Smoothing differentiators: small interchangeable strategies behind one interface.

Each estimates a signal and its first two derivatives from uniform samples. The same
linear filter is applied for every order (order 0 is the smoothed signal itself), so a
regression built from them sees one filter on every regressor and on the target.

Data are time-first: ``x`` of shape ``(n_samples,)`` or ``(n_samples, n_features)``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from rip_cli.core.checks import check_sample_time
from rip_cli.core.errors import InputError
from rip_cli.core.params import get_params

if TYPE_CHECKING:  # NumPy is imported where the maths runs: rip --help reads the differentiators' names
    import numpy as np

# NumPy and SciPy are imported inside the methods: the command line reads the registry
# (names and summaries for ``--differentiator``) without loading them.

#: Target std of a second-derivative estimate of pure quantization noise [rad/s^2]
#: (:meth:`SavitzkyGolay.for_encoder`). Measured on simulated QUBE and SRV02 logs at
#: 512…4096 counts/rev and 100 Hz…1 kHz: windows meeting it keep the least-squares
#: bias from products of noisy derivatives below 0.3 %.
ACCEL_NOISE = 20.0

#: The strategies by name: what ``rip identify --differentiator`` offers (its choices and
#: help are built from this), filled by :func:`register`.
DIFFERENTIATORS: dict[str, type["Differentiator"]] = {}


def register(cls: type["Differentiator"]) -> type["Differentiator"]:
    """Class decorator: make a strategy available under its ``name``."""
    DIFFERENTIATORS[cls.name] = cls
    return cls


def differentiator_help() -> str:
    """``"savgol: …; butterworth: …"``, the summaries of the registered strategies."""
    return "; ".join(f"{name}: {cls.summary}" for name, cls in DIFFERENTIATORS.items())


def make_differentiator(name: str, option: str = "--differentiator", **params) -> "Differentiator":
    """The strategy registered as ``name``, built with ``params``; an InputError names the choices."""
    cls = DIFFERENTIATORS.get(name)
    if cls is None:
        raise InputError(f"{option}: unknown '{name}' (expected {' or '.join(DIFFERENTIATORS)})")
    return cls(**params)


class Differentiator:
    """Interface of a differentiator; subclasses implement :meth:`_d` and :meth:`edge`.

    The public :meth:`d` checks its arguments and the strategy's settings, then calls
    the strategy's own :meth:`_d` (the template PySINDy's differentiators use), so no
    strategy can skip the checks. Constructors only store settings (scikit-learn):
    :meth:`get_params` returns them, and ``type(d)(**d.get_params())`` rebuilds ``d``.
    """

    #: Registry name, and one line for ``--differentiator``'s help.
    name = "base"
    summary = ""

    def d(self, x, dt: float, order: int):
        """The ``order``-th derivative (0, 1 or 2) of ``x`` sampled every ``dt`` s.

        Parameters
        ----------
        x : array_like, shape (n_samples,) or (n_samples, n_features)
        dt : float
            Sample time [s].
        order : int
            0 for the smoothed signal, 1 for the rate, 2 for the acceleration.

        Returns
        -------
        ndarray, same shape as ``x``; units of ``x`` per s**order.

        Raises
        ------
        InputError
            A bad order or sample time, settings the strategy cannot use at ``dt``, or
            fewer samples than the filter needs.
        """
        import numpy as np

        if isinstance(order, bool) or order not in (0, 1, 2):
            raise InputError(f"the {self.name} differentiator gives derivatives of order 0, 1 or 2, not {order!r}")
        dt = check_sample_time(dt, f"the {self.name} differentiator's sample time", max_dt=math.inf)
        self._check_settings(dt)
        x = np.asarray(x, dtype=float)
        if x.shape[0] < 2 * self.edge(dt) + 1:
            raise InputError(
                f"{x.shape[0]} samples are too few for the {self.name} differentiator, which "
                f"needs at least {2 * self.edge(dt) + 1}"
            )
        return self._d(x, dt, order)

    def _d(self, x, dt: float, order: int):
        """The strategy: ``x`` (checked, float, time-first) differentiated ``order`` times."""
        raise NotImplementedError

    def _check_settings(self, dt: float) -> None:
        """Raise InputError when the settings cannot be used at sample time ``dt``."""

    def edge(self, dt: float) -> int:
        """Samples at each end of a segment where the estimate is not valid."""
        raise NotImplementedError

    def get_params(self) -> dict:
        """The constructor's settings, by name."""
        return get_params(self)

    def to_dict(self) -> dict:
        """``{"name": …, **get_params()}``: what the fit reports and the artefact records."""
        return {"name": self.name, **self.get_params()}

    @classmethod
    def for_identification(cls, filter_cutoff_hz: float, window: int | None = None) -> "Differentiator | None":
        """The strategy as ``rip identify`` uses it before its low-pass at ``filter_cutoff_hz``.

        ``None`` leaves the choice to the identifier, per experiment. ``window`` is
        ``--window`` (Savitzky–Golay only).
        """
        if window is not None:
            raise InputError(f"--window sets the Savitzky-Golay window; it does not apply to --differentiator {cls.name}")
        return cls()


@register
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
    summary = "Savitzky-Golay, its window chosen from the sample time and encoder step (or --window)"

    def __init__(self, window: int = 31, polyorder: int = 4):
        self.window = window
        self.polyorder = polyorder

    def edge(self, dt: float) -> int:
        return self.window // 2

    def _check_settings(self, dt: float) -> None:
        if self.window % 2 != 1 or self.window <= self.polyorder or self.polyorder < 2:
            raise InputError(
                f"Savitzky–Golay window {self.window} must be odd and longer than the polynomial "
                f"order {self.polyorder} (>= 2)"
            )

    def _d(self, x, dt, order):
        from scipy.signal import savgol_filter

        return savgol_filter(x, self.window, self.polyorder, deriv=order, delta=dt, axis=0, mode="interp")

    @classmethod
    def for_identification(cls, filter_cutoff_hz: float, window: int | None = None) -> "SavitzkyGolay | None":
        # None: the identifier picks each experiment's window (for_encoder).
        return None if window is None else cls(window=window)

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

    @classmethod
    def for_encoder(
        cls,
        dt: float,
        step: float | None,
        passband_hz: float = 10.0,
        polyorder: int = 4,
        accel_noise: float | None = None,
        max_gain_error: float = 0.005,
    ) -> "SavitzkyGolay":
        """The window chosen from the sample time and the encoder step.

        The shortest window whose second-derivative estimate of white quantization
        noise (std ``step / sqrt(12)``) has a std of at most ``accel_noise`` rad/s^2
        (default :data:`ACCEL_NOISE`), but never so long that its second-derivative
        gain errs by more than ``max_gain_error`` at ``passband_hz``. Both are computed
        exactly from the filter's coefficients, so the rule holds at any sample rate
        and resolution.

        Meant for use before a low-pass that removes the remaining derivative noise
        (the least-squares identification filters every regressor at a few Hz): the
        window then only has to keep the noise small enough that products of noisy
        estimates (``alpha_dot**2``, ``cos(beta) * alpha_ddot``) stay unbiased, and
        short enough that the derivatives are exact in the band the fit uses.

        Parameters
        ----------
        dt : float
            Sample time [s].
        step : float or None
            Encoder resolution [rad] (see :func:`encoder_step`); 0 or ``None`` for
            noise-free angles, which get the shortest window.
        passband_hz : float
            Highest frequency that must be differentiated accurately [Hz].
        polyorder : int
            Degree of the local polynomial.
        accel_noise : float, optional
            Target noise std of the second derivative [rad/s^2].
        max_gain_error : float
            Largest relative error of the second-derivative gain at ``passband_hz``.
        """
        import numpy as np
        from scipy.signal import savgol_coeffs

        accel_noise = ACCEL_NOISE if accel_noise is None else accel_noise
        sigma = (step or 0.0) / math.sqrt(12.0)
        omega = 2.0 * math.pi * passband_hz * dt

        def noise(half: int) -> float:
            return sigma * float(np.linalg.norm(savgol_coeffs(2 * half + 1, polyorder, deriv=2, delta=dt)))

        def gain_error(half: int) -> float:
            # Symmetric coefficients: the response is real, sum_k c_k cos(k w).
            c = savgol_coeffs(2 * half + 1, polyorder, deriv=2, delta=dt, use="dot")
            k = np.arange(-half, half + 1)
            gain = float(np.sum(c * np.cos(k * omega))) / (-((omega / dt) ** 2))
            return abs(gain - 1.0)

        low = polyorder // 2 + 1  # window polyorder + 3 (odd): the shortest that averages noise
        if omega >= math.pi or noise(low) <= accel_noise or gain_error(low) > max_gain_error:
            return cls(window=2 * low + 1, polyorder=polyorder)
        # Longest window the passband allows (the gain error grows with the window).
        ok = low
        while gain_error(2 * ok) <= max_gain_error and ok < 50_000:
            ok *= 2
        bad = 2 * ok
        while bad - ok > 1:
            mid = (ok + bad) // 2
            ok, bad = (mid, bad) if gain_error(mid) <= max_gain_error else (ok, mid)
        if noise(ok) > accel_noise:
            return cls(window=2 * ok + 1, polyorder=polyorder)
        # Shortest window meeting the noise target (the noise falls with the window).
        bad, good = low, ok
        while good - bad > 1:
            mid = (bad + good) // 2
            bad, good = (bad, mid) if noise(mid) <= accel_noise else (mid, good)
        return cls(window=2 * good + 1, polyorder=polyorder)


@register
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
    summary = "zero-phase Butterworth low-pass, then central differences"

    def __init__(self, cutoff_hz: float = 15.0, order: int = 4):
        self.cutoff_hz = cutoff_hz
        self.order = order

    def edge(self, dt: float) -> int:
        # The start-up transient of each pass decays with the slowest Butterworth pole,
        # whose real part is 2 pi fc sin(pi / (2 order)); wait until it has fallen by
        # 1e4, so that even its second derivative (amplified by (2 pi fc)^2) is small.
        decay = 2.0 * math.pi * self.cutoff_hz * math.sin(math.pi / (2 * self.order))
        return max(3, int(math.ceil(math.log(1e4) / (decay * dt))))

    def _check_settings(self, dt: float) -> None:
        nyquist = 0.5 / dt
        if not 0 < self.cutoff_hz < nyquist:
            raise InputError(f"Butterworth cut-off {self.cutoff_hz:g} Hz must lie below Nyquist ({nyquist:g} Hz)")

    def _d(self, x, dt, order):
        import numpy as np
        from scipy.signal import butter, sosfiltfilt

        sos = butter(self.order, self.cutoff_hz / (0.5 / dt), output="sos")
        y = sosfiltfilt(sos, x, axis=0)
        for _ in range(order):
            y = np.gradient(y, dt, axis=0)
        return y

    @classmethod
    def for_identification(cls, filter_cutoff_hz: float, window: int | None = None) -> "ButterworthDifference":
        super().for_identification(filter_cutoff_hz, window)  # refuses --window
        # Well above the regression's low-pass, so the differentiator adds no lag in its band.
        return cls(cutoff_hz=max(15.0, 3.0 * filter_cutoff_hz))


def encoder_step(x: np.ndarray) -> float:
    """The resolution of sampled angles [rad], read from the samples themselves.

    Quantized angles (every change a whole number of one count, to 1e-3 of it) give
    the count: the greatest common divisor of the changes, which is the smallest change
    unless the angle never moved by a single count. Anything else gives the step of
    a uniform quantizer with the same noise: ``sqrt(12)`` times a robust noise std
    from the fourth differences, which remove a smooth signal down to
    ``x'''' * dt**4``. A constant signal gives 0.

    Parameters
    ----------
    x : ndarray, shape (n_samples,)
        Angle samples [rad].
    """
    import numpy as np

    x = np.asarray(x, dtype=float)
    if x.size < 2:
        return 0.0
    change = np.abs(np.diff(x))
    change = change[change > 1e-12 * (1.0 + float(np.max(np.abs(x))))]
    if change.size == 0:
        return 0.0
    smallest = float(change.min())
    # The count is the greatest common divisor of the changes (the smallest change
    # itself, unless the angle never moved by a single count between samples): Euclid
    # on the distinct changes, with a tolerance for the rounding of a logged decimal.
    tol = 1e-6 * smallest
    distinct = np.sort(change)
    distinct = distinct[np.concatenate([[True], np.diff(distinct) > tol])]
    q = smallest
    for value in distinct[:200].tolist():
        a, b = value, q
        while b > 1e-3 * smallest:
            a, b = b, math.fmod(a, b)
            if b > a - 1e-3 * smallest:
                b = 0.0
        q = a
    ratio = change / q
    if q > 1e-3 * smallest and np.mean(np.abs(ratio - np.round(ratio)) < 1e-3) > 0.99:
        return q
    if x.size < 6:
        return smallest
    d4 = np.diff(x, 4)
    sigma = 1.4826 * float(np.median(np.abs(d4 - np.median(d4)))) / math.sqrt(70.0)
    return math.sqrt(12.0) * sigma

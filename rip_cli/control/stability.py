"""How stable a state-feedback loop is: its poles, their damping, its margins at the plant input.

:func:`analyse` gives the closed loop ``A - B K`` of ``u = -K x``, continuous or sampled
with its delay states, as a :class:`LoopAnalysis`: poles (sorted), stability, and the
:class:`Margins` of the loop broken at the plant input (gain, phase, delay and disk
margins). ``rip design`` reports them (docs/contract.md, rip design) and ``rip report``
shows them for the sampled loop (docs/contract.md, rip report). The computations follow
python-control's (``control.stability_margins``, ``control.disk_margins``); the tests hold
the numbers to it.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

from rip_cli.core.checks import check_gains, finite_or_none
from rip_cli.core.frame import wrap
from rip_cli.plant.linearize import check_system

# --------------------------------------------------------------------------------------
# Margins at the plant input



def _db(factor: float):
    if factor <= 0 or not math.isfinite(factor):
        return None
    return 20.0 * math.log10(factor)


@dataclass
class Margins:
    """Stability margins of the loop broken at the plant input, ``L = K (sI - A)^-1 B``.

    In :meth:`to_dict` an unbounded margin (``inf``) is ``null``.

    Attributes
    ----------
    gain_lower, gain_upper : float
        The loop stays stable for every gain factor ``k`` in ``(gain_lower, gain_upper)``
        on ``u = -k K x``; an open-loop unstable plant has ``gain_lower > 0``;
        ``gain_upper`` may be ``inf``.
    phase : float
        Smallest phase change [deg] at a gain crossover that makes the loop marginal
        (``inf`` without gain crossover); ``phase_frequency`` [rad/s] where it occurs.
    delay : float
        Extra loop delay [s] the loop tolerates before going unstable (``inf`` if none).
    disk : float
        Balanced disk margin ``alpha = 1 / max |S - 1/2|`` (skew 0), with the gain factors
        ``disk_gain = (1 - alpha/2)/(1 + alpha/2) … (1 + alpha/2)/(1 - alpha/2)`` and the
        phase ``disk_phase`` [deg] it guarantees together; ``disk_frequency`` [rad/s].
    """

    gain_lower: float
    gain_upper: float
    phase: float
    phase_frequency: float | None
    delay: float
    disk: float
    disk_gain: tuple[float, float]
    disk_phase: float
    disk_frequency: float

    def to_dict(self) -> dict:
        return {
            "gain_lower": self.gain_lower,
            "gain_upper": finite_or_none(self.gain_upper),
            "gain_lower_db": _db(self.gain_lower),
            "gain_upper_db": _db(self.gain_upper),
            "phase_deg": finite_or_none(self.phase),
            "phase_frequency": self.phase_frequency,
            "delay_s": finite_or_none(self.delay),
            "disk": self.disk,
            "disk_gain": [self.disk_gain[0], finite_or_none(self.disk_gain[1])],
            "disk_gain_db": finite_or_none(20.0 * math.log10(self.disk_gain[1])) if self.disk_gain[1] > 0 else None,
            "disk_phase_deg": self.disk_phase,
            "disk_frequency": self.disk_frequency,
            "at": "plant input",
        }


def _bilinear(p: np.ndarray, degree: int) -> np.ndarray:
    """``(1 - w)^m p((1 + w)/(1 - w))``: maps the unit circle in z onto the imaginary axis in w.

    ``p`` and the result are coefficient arrays, highest power first.
    """
    P = np.polynomial.polynomial
    low = p[::-1]  # lowest power first
    out = np.zeros(1)
    for k, coefficient in enumerate(low):
        term = P.polymul(P.polypow([1.0, 1.0], k), P.polypow([1.0, -1.0], degree - k))
        out = P.polyadd(out, coefficient * term)
    return out[::-1]


def _on_axis(p: np.ndarray) -> np.ndarray:
    """Coefficients (highest first, complex) of ``nu -> p(j nu)``."""
    degree = len(p) - 1
    return np.array([c * 1j ** (degree - i) for i, c in enumerate(p)])


def _real_roots(coefficients: np.ndarray) -> np.ndarray:
    """Real, non-negative roots of a real polynomial (highest first), polished by Newton."""
    c = np.asarray(coefficients, dtype=float)
    if c.size == 0 or not np.any(c):
        return np.zeros(0)
    # Leading coefficients that are rounding noise would add spurious huge roots.
    c = c[np.argmax(np.abs(c) > 1e-13 * np.abs(c).max()):]
    if c.size < 2:
        return np.zeros(0)
    roots = np.roots(c)
    scale = np.maximum(1.0, np.abs(roots))
    real = roots[np.abs(roots.imag) <= 1e-6 * scale].real
    dc = np.polyder(c)
    for _ in range(3):
        slope = np.polyval(dc, real)
        step = np.where(slope != 0, np.polyval(c, real) / np.where(slope != 0, slope, 1.0), 0.0)
        real = real - step
    return np.unique(np.round(real[real >= -1e-9 * np.maximum(1.0, np.abs(real))].clip(min=0.0), 12))


def _golden_max(f, lo: float, hi: float, iterations: int = 60) -> tuple[float, float]:
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = f(c), f(d)
    for _ in range(iterations):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = f(c)
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = f(d)
    x = (a + b) / 2.0
    return x, f(x)


def margins(A, B, K, dt: float | None = None) -> Margins:
    """Gain, phase, delay and disk margins of ``u = -K x`` at the plant input.

    Parameters
    ----------
    A : (n, n), B : (n, 1), K : (1, n)
        Continuous (``dt`` None) or discrete (``dt`` in seconds) model and gain; for a
        delayed discrete loop pass the augmented model and ``[K, 0…0]``.

    Notes
    -----
    ``L = b/a`` with ``a = det(sI - A)`` and ``b = det(sI - A + BK) - a``, exact for a
    single input. A discrete loop is first mapped to the ``w`` plane by the bilinear map,
    which carries the unit circle onto the imaginary axis exactly, so one crossover
    computation serves both. Gain margins are the gain factors ``-1/L`` where ``L`` is
    real and negative on the stability boundary; the interval around 1 is the one
    reported. The disk margin is a grid search over frequency refined by golden section.
    """
    A, B = check_system(A, B)
    n = A.shape[0]
    K = check_gains(K, n=n)
    a = np.poly(A).real
    c = np.poly(A - B @ K).real
    b = c - a
    b[0] = 0.0
    discrete = dt is not None and dt > 0
    unit = dt if discrete and dt is not None else 1.0

    if discrete:
        num, den = _bilinear(b, n), _bilinear(a, n)
    else:
        num, den = b, a
    N, D = _on_axis(num), _on_axis(den)
    gain_lower, gain_upper = _gain_margins(N, D, a, b, discrete)
    phase, phase_frequency, delay = _phase_margins(N, D, discrete, unit)
    alpha, g_min, g_max, disk_phase, disk_frequency = _disk_margin(A, B, K, a, c, discrete, unit)
    return Margins(
        gain_lower=float(gain_lower), gain_upper=float(gain_upper), phase=float(phase),
        phase_frequency=phase_frequency, delay=float(delay), disk=float(alpha),
        disk_gain=(float(max(g_min, 0.0)), float(g_max)), disk_phase=float(disk_phase),
        disk_frequency=float(disk_frequency),
    )


def _loop_value(N, D, nu):
    """``L = N / D`` at ``nu`` on the boundary (inf where ``D`` vanishes)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.polyval(N, nu) / np.polyval(D, nu)


def _gain_margins(N, D, a, b, discrete: bool) -> tuple[float, float]:
    """The gain factors around 1 that bring the loop to the stability boundary: ``(lower, upper)``.

    At the phase crossovers ``Im(N conj(D)) = 0`` ``L = N/D`` is real; each negative one
    gives the factor ``-1/L``; a discrete loop's Nyquist frequency ``z = -1`` too.
    """
    boundary_gains = []
    for nu in _real_roots(np.polymul(N, np.conj(D)).imag):
        den_value = np.polyval(D, nu)
        if abs(den_value) < 1e-12 * max(1.0, float(abs(np.polyval(N, nu)))):
            continue  # a pole of L on the boundary (the arm's integrator): gain 0
        value = _loop_value(N, D, nu)
        if np.isfinite(value) and value.real < 0:
            boundary_gains.append(-1.0 / value.real)
    if discrete:
        value_at_nyquist = np.polyval(b, -1.0) / np.polyval(a, -1.0) if np.polyval(a, -1.0) != 0 else math.inf
        if math.isfinite(value_at_nyquist) and value_at_nyquist < 0:
            boundary_gains.append(-1.0 / value_at_nyquist)
    below = [g for g in boundary_gains if g < 1.0]
    above = [g for g in boundary_gains if g > 1.0]
    return (max(below) if below else 0.0), (min(above) if above else math.inf)


def _phase_margins(N, D, discrete: bool, unit: float) -> tuple[float, float | None, float]:
    """Phase margin [deg], its frequency [rad/s] and delay margin [s], at the gain crossovers ``|N| = |D|``."""
    phase, phase_frequency, delay = math.inf, None, math.inf
    crossover = np.polysub(np.polymul(N, np.conj(N)), np.polymul(D, np.conj(D))).real
    for nu in _real_roots(crossover):
        value = _loop_value(N, D, nu)
        if not np.isfinite(value):
            continue
        angle = cmath.phase(value) + math.pi  # rotation that takes L to -1
        wrapped = float(wrap(angle))
        omega = 2.0 * math.atan(nu) / unit if discrete else nu
        if abs(math.degrees(wrapped)) < phase:
            phase, phase_frequency = abs(math.degrees(wrapped)), float(omega)
        lag = angle % (2 * math.pi)
        if omega > 0:
            delay = min(delay, lag / omega)
    return phase, phase_frequency, delay


def _disk_margin(A, B, K, a, c, discrete: bool, unit: float) -> tuple[float, float, float, float, float]:
    """The disk margin ``alpha``, its gain interval ``(g_min, g_max)``, phase [deg] and frequency [rad/s].

    ``alpha = 1 / max |S - 1/2|`` with ``S = 1/(1 + L) = a/c``: a grid over frequency, then
    golden section about its peak.
    """
    def distance(x):  # x = log10(omega) (continuous) or the angle theta (discrete)
        if discrete:
            z = cmath.exp(1j * x)
            s_value = np.polyval(a, z) / np.polyval(c, z)
        else:
            s = 1j * 10.0**x
            s_value = np.polyval(a, s) / np.polyval(c, s)
        return abs(s_value - 0.5)

    if discrete:
        grid = np.concatenate([[0.0], np.logspace(-6, math.log10(math.pi), 1500)])
        z = np.exp(1j * grid)
        values = np.abs(np.polyval(a, z) / np.polyval(c, z) - 0.5)
    else:
        scales = np.abs(np.concatenate([np.linalg.eigvals(A), np.linalg.eigvals(A - B @ K)]))
        scales = scales[scales > 0]
        lo = math.log10(scales.min()) - 3 if scales.size else -3.0
        hi = math.log10(scales.max()) + 3 if scales.size else 3.0
        grid = np.linspace(lo, hi, 1500)
        s = 1j * 10.0**grid
        values = np.abs(np.polyval(a, s) / np.polyval(c, s) - 0.5)
    i = int(np.argmax(values))
    x_best, peak = _golden_max(distance, grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)])
    if values[i] > peak:
        x_best, peak = grid[i], values[i]
    alpha = 1.0 / peak
    half = alpha / 2.0
    g_min = (1.0 - half) / (1.0 + half)
    g_max = (1.0 + half) / (1.0 - half) if half < 1.0 else math.inf
    disk_phase = 90.0 if not math.isfinite(g_max) else math.degrees(math.acos(min(1.0, (1 + g_min * g_max) / (g_min + g_max))))
    disk_frequency = x_best / unit if discrete else 10.0**x_best
    return alpha, g_min, g_max, disk_phase, disk_frequency


# --------------------------------------------------------------------------------------
# Closed-loop analysis and the result


def pole_damping(poles, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Damping ratio and natural frequency [rad/s] of each pole (``s = ln(z)/dt`` if discrete).

    A discrete pole at ``z = 0`` has no finite equivalent: damping 1, frequency ``inf``.
    """
    p = np.asarray(poles, dtype=complex)
    if dt:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(p != 0, np.log(np.where(p != 0, p, 1.0)) / dt, -np.inf)
    else:
        s = p
    wn = np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), np.where(s.real <= 0, 1.0, -1.0))
    zeta = np.where(np.isinf(wn), 1.0, zeta)
    return zeta.real, wn


@dataclass
class LoopAnalysis:
    """The closed loop ``A - B K`` in one domain: poles, stability and margins.

    ``dt`` is 0 for continuous time; a discrete loop with input delay has
    ``4 + ceil(delay)`` poles, the delay states included (a fractional delay is the
    split hold of :func:`rip_cli.plant.linearize.fractional_delay`).
    """

    poles: np.ndarray
    dt: float
    delay: int | float
    margins: Margins | None  # None for a loop that is not stable: margins are undefined

    @property
    def stable(self) -> bool:
        """Asymptotically stable, with a hair of tolerance so that a pole that is 0 (or
        on the unit circle) by structure but not quite by rounding counts as marginal."""
        if self.dt:
            return bool(np.max(np.abs(self.poles)) < 1.0 - 1e-9)
        return bool(np.max(self.poles.real) < -1e-9 * max(1.0, float(np.max(np.abs(self.poles)))))

    @property
    def stability_measure(self) -> float:
        """Largest ``|z|`` (discrete) or largest real part [1/s] (continuous)."""
        return float(np.max(np.abs(self.poles))) if self.dt else float(np.max(self.poles.real))

    def to_dict(self) -> dict:
        zeta, wn = pole_damping(self.poles, self.dt or None)
        return {
            "dt": self.dt,
            "delay": self.delay,
            "poles": [[float(p.real), float(p.imag)] for p in self.poles],
            "damping": [float(z) for z in zeta],
            "natural_frequency": [finite_or_none(w) for w in wn],
            "stable": self.stable,
            "spectral_radius" if self.dt else "max_real_part": self.stability_measure,
            "margins": None if self.margins is None else self.margins.to_dict(),
        }


def analyse(A, B, K, dt: float | None = None, delay: int | float = 0) -> LoopAnalysis:
    """Closed-loop poles and margins of ``u = -K x``.

    For a delayed discrete loop, ``A`` and ``B`` are the augmented model of
    :func:`rip_cli.plant.linearize.discretize` (whole or fractional ``delay`` [samples]) and
    ``K`` acts on the first states only.
    Margins are computed for a stable loop only (``None`` otherwise).
    """
    A, B = check_system(A, B)
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if K.shape[1] < A.shape[0]:
        K = np.hstack([K, np.zeros((1, A.shape[0] - K.shape[1]))])
    K = check_gains(K, n=A.shape[0])
    poles = np.linalg.eigvals(A - B @ K)
    order = np.lexsort((-poles.imag, -np.abs(poles))) if dt else np.lexsort((-poles.imag, -poles.real))
    delay = int(delay) if float(delay).is_integer() else float(delay)
    loop = LoopAnalysis(poles=poles[order], dt=float(dt or 0.0), delay=delay, margins=None)
    if loop.stable:
        loop.margins = margins(A, B, K, dt)
    return loop


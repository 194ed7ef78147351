"""State feedback ``u = -K x`` for the linear model (9-18): LQR, pole placement, DLQR.

Plain functions in python-control's style (:func:`lqr`, :func:`dlqr`, :func:`place`)
return a :class:`Design`: the gain, the closed-loop poles with damping and natural
frequency, and stability margins at the plant input. :func:`design_for` is what
``rip design`` runs: it picks the method, samples the model when asked, and checks the
loop as it will run, sample-and-hold and input delay included.

Why not python-control at run time: ``import control`` alone takes 1.0–1.5 s here (it
pulls in ``scipy.signal``, ``scipy.stats`` and ``matplotlib``), the whole 1.5 s budget
of ``rip design`` (``bench/bench_design.py`` measures both). The computations are the
ones it would run — SciPy's Riccati solvers, which ``control.lqr``/``control.dlqr``
call when Slycot is absent; crossover frequencies from polynomial roots, as
``control.stability_margins`` finds them; the disk margin of ``control.disk_margins``
— and the tests hold the numbers here to python-control's.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import numpy as np

from .artefacts import Provenance, read_input_bytes
from .defaults import LQR_Q, LQR_R
from .errors import DesignError, InputError
from .export import c_header, export_requirements
from .linearize import N_STATES, STATE_NAMES, augment_delay, check_system, controllability, discretize, load_linear, zoh
from .rig import load_rig
from .validation import check_gains, check_sample_time, finite_or_none

#: Default LQR weights: diag(Q) on [alpha, beta, alpha_dot, beta_dot] and R on the voltage.
DEFAULT_Q, DEFAULT_R = LQR_Q, LQR_R

# --------------------------------------------------------------------------------------
# Validation


def _check_gain(K, n: int) -> np.ndarray:
    return check_gains(K, n=n)


def check_weights(Q, R, n: int, names: tuple[str, str] = ("matrix Q", "matrix R")) -> tuple[np.ndarray, np.ndarray]:
    """``Q`` (n, n) symmetric positive semi-definite and ``R`` (1, 1) positive.

    ``Q`` may be given as its diagonal. ``names`` are how messages call them (the
    options ``--q``, ``--r`` when the weights come from the command line).

    Raises
    ------
    InputError
        Naming the matrix and what is wrong with it.
    """
    q_name, r_name = names
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    if Q.ndim == 1:
        Q = np.diag(Q)
    if Q.shape != (n, n):
        raise InputError(f"{q_name} has shape {Q.shape}; expected ({n}, {n}), one weight per state")
    if R.shape != (1, 1):
        raise InputError(f"{r_name} has shape {R.shape}; expected (1, 1), one weight for the voltage")
    for name, M in ((q_name, Q), (r_name, R)):
        if not np.all(np.isfinite(M)):
            raise InputError(f"{name} holds NaN or infinite values")
    if not np.allclose(Q, Q.T, rtol=1e-12, atol=0.0):
        raise InputError(f"{q_name} is not symmetric")
    eig = np.linalg.eigvalsh(Q)
    if eig.min() < -1e-12 * max(1.0, abs(eig).max()):
        raise InputError(
            f"{q_name} weights must be zero or positive ({q_name} is not positive semi-definite: "
            f"smallest eigenvalue {eig.min():.4g})"
        )
    if not R[0, 0] > 0:
        raise InputError(f"{r_name} must be positive (it weights the voltage), got {R[0, 0]:.4g}")
    return Q, R


def check_poles(poles, n: int) -> np.ndarray:
    """``n`` poles, complex ones in conjugate pairs (repeats allowed)."""
    p = np.asarray(poles, dtype=complex).ravel()
    if p.size != n:
        raise InputError(f"{p.size} poles given; expected {n}, one per state")
    if not np.all(np.isfinite(p)):
        raise InputError("poles must be finite")
    unmatched = list(p[np.abs(p.imag) > 1e-12 * np.maximum(1.0, np.abs(p))])
    while unmatched:
        pole = unmatched.pop(0)
        partner = next((i for i, q in enumerate(unmatched) if abs(q - pole.conjugate()) <= 1e-9 * max(1.0, abs(pole))), None)
        if partner is None:
            raise InputError(
                f"pole {_cfmt(pole)} has no conjugate partner {_cfmt(pole.conjugate())}: complex "
                "poles of a real system come in conjugate pairs"
            )
        unmatched.pop(partner)
    return p


def _cfmt(z: complex) -> str:
    return f"{z.real:g}{z.imag:+g}j"


def _require_controllable(A, B, what: str) -> None:
    rank, cond = controllability(A, B)
    if rank < A.shape[0]:
        raise DesignError(
            f"the {what} is not controllable: its controllability matrix has rank {rank} of "
            f"{A.shape[0]} (condition number {cond:.3g}); no state feedback can place every pole"
        )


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
    K = _check_gain(K, n)
    a = np.poly(A).real
    c = np.poly(A - B @ K).real
    b = c - a
    b[0] = 0.0
    discrete = dt is not None and dt > 0
    unit = dt if discrete else 1.0

    if discrete:
        num, den = _bilinear(b, n), _bilinear(a, n)
    else:
        num, den = b, a
    N, D = _on_axis(num), _on_axis(den)

    def loop(nu):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.polyval(N, nu) / np.polyval(D, nu)

    def omega_of(nu):
        return 2.0 * math.atan(nu) / unit if discrete else nu

    # Phase crossovers: Im(N conj(D)) = 0, L = N/D real there.
    boundary_gains = []
    for nu in _real_roots(np.polymul(N, np.conj(D)).imag):
        den_value = np.polyval(D, nu)
        if abs(den_value) < 1e-12 * max(1.0, abs(np.polyval(N, nu))):
            continue  # a pole of L on the boundary (the arm's integrator): gain 0
        value = loop(nu)
        if np.isfinite(value) and value.real < 0:
            boundary_gains.append(-1.0 / value.real)
    if discrete:
        value_at_nyquist = np.polyval(b, -1.0) / np.polyval(a, -1.0) if np.polyval(a, -1.0) != 0 else math.inf
        if math.isfinite(value_at_nyquist) and value_at_nyquist < 0:
            boundary_gains.append(-1.0 / value_at_nyquist)
    below = [g for g in boundary_gains if g < 1.0]
    above = [g for g in boundary_gains if g > 1.0]
    gain_lower = max(below) if below else 0.0
    gain_upper = min(above) if above else math.inf

    # Gain crossovers |N| = |D|: phase and delay margins.
    phase, phase_frequency, delay = math.inf, None, math.inf
    crossover = np.polysub(np.polymul(N, np.conj(N)), np.polymul(D, np.conj(D))).real
    for nu in _real_roots(crossover):
        value = loop(nu)
        if not np.isfinite(value):
            continue
        angle = cmath.phase(value) + math.pi  # rotation that takes L to -1
        wrapped = (angle + math.pi) % (2 * math.pi) - math.pi
        omega = omega_of(nu)
        if abs(math.degrees(wrapped)) < phase:
            phase, phase_frequency = abs(math.degrees(wrapped)), float(omega)
        lag = angle % (2 * math.pi)
        if omega > 0:
            delay = min(delay, lag / omega)

    # Disk margin: the peak of |S - 1/2| = |1/(1 + L) - 1/2| over frequency.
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
    return Margins(
        gain_lower=float(gain_lower), gain_upper=float(gain_upper), phase=float(phase),
        phase_frequency=phase_frequency, delay=float(delay), disk=float(alpha),
        disk_gain=(float(max(g_min, 0.0)), float(g_max)), disk_phase=float(disk_phase),
        disk_frequency=float(disk_frequency),
    )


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
    split hold of :func:`rip_cli.linearize.fractional_delay`).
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
    :func:`rip_cli.linearize.discretize` (whole or fractional ``delay`` [samples]) and
    ``K`` acts on the first states only.
    Margins are computed for a stable loop only (``None`` otherwise).
    """
    A, B = check_system(A, B)
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if K.shape[1] < A.shape[0]:
        K = np.hstack([K, np.zeros((1, A.shape[0] - K.shape[1]))])
    K = _check_gain(K, A.shape[0])
    poles = np.linalg.eigvals(A - B @ K)
    order = np.lexsort((-poles.imag, -np.abs(poles))) if dt else np.lexsort((-poles.imag, -poles.real))
    delay = int(delay) if float(delay).is_integer() else float(delay)
    loop = LoopAnalysis(poles=poles[order], dt=float(dt or 0.0), delay=delay, margins=None)
    if loop.stable:
        loop.margins = margins(A, B, K, dt)
    return loop


@dataclass
class Design:
    """A state-feedback design ``u = -K x``.

    Attributes
    ----------
    K : ndarray, shape (1, 4)
        Gain [V/rad, V/rad, V s/rad, V s/rad].
    method : str
        ``"lqr"``, ``"dlqr"``, ``"place"`` or ``"place-discrete"``.
    loop : LoopAnalysis
        The loop in the design's own domain (a discrete one with its delay states).
    sampled : LoopAnalysis or None
        A continuous design run as the digital loop it becomes (sample-and-hold at the
        model's ``dt``, its input delay included), when the model has a sample time.
    settings : dict
        What was asked for (weights, poles), for the record.
    notes : list of str
    """

    K: np.ndarray
    method: str
    loop: LoopAnalysis
    sampled: LoopAnalysis | None = None
    settings: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    @property
    def dt(self) -> float:
        """Sample time the gains were designed for [s]; 0 for a continuous design."""
        return self.loop.dt

    @property
    def closed_loop_poles(self) -> np.ndarray:
        return self.loop.poles

    @property
    def margins(self) -> Margins:
        return self.loop.margins

    @property
    def run_loop(self) -> LoopAnalysis:
        """The loop as the controller will run it: ``sampled`` if known, else ``loop``."""
        return self.sampled or self.loop

    def to_dict(self) -> dict:
        """The ``--json`` object of ``rip design`` (the keys of docs/contract.md first)."""
        loop = self.loop.to_dict()
        return {
            "K": [float(k) for k in self.K[0]],
            "closed_loop_poles": loop["poles"],
            "method": self.method,
            "dt": self.dt,
            "delay": self.loop.delay,
            "states": list(STATE_NAMES),
            "damping": loop["damping"],
            "natural_frequency": loop["natural_frequency"],
            "stable": loop["stable"],
            "margins": loop["margins"],
            "sampled": None if self.sampled is None else self.sampled.to_dict(),
            "settings": self.settings,
            "notes": list(self.notes),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the ``rip.gains/1`` artefact."""
        arrays = {
            "K": self.K,
            "dt": np.array(self.dt),
            # The digital loop the gains were checked as: sample time and input delay.
            "checked_dt": np.array(self.run_loop.dt),
            "delay": np.array(self.run_loop.delay),
            "closed_loop_poles": np.column_stack([self.loop.poles.real, self.loop.poles.imag]),
            "method": np.array(self.method),
        }
        if "Q" in self.settings:
            arrays["Q"] = np.diag(self.settings["Q"]) if np.ndim(self.settings["Q"]) == 1 else np.asarray(self.settings["Q"])
            arrays["R"] = np.atleast_2d(self.settings["R"])
        if "poles" in self.settings:
            arrays["requested_poles"] = np.asarray(self.settings["poles"], dtype=float)
        return arrays


def _finish(K, method: str, A, B, dt, delay, settings, what: str, augmented=None) -> Design:
    """Analyse the loop (delay states included) and refuse one that is not stable.

    ``augmented`` is the sampled model with its delay states, when the caller has it
    (a fractional delay needs the continuous model to sample: see :func:`delayed`).
    """
    K = _check_gain(K, N_STATES)
    if dt and delay:
        A, B = augmented if augmented is not None else augment_delay(A, B, delay)
    loop = analyse(A, B, K, dt, delay)
    design = Design(K=K, method=method, loop=loop, settings=settings)
    if not loop.stable:
        raise DesignError(_unstable_message(what, loop))
    return design


def _unstable_message(what: str, loop: LoopAnalysis) -> str:
    worst = loop.poles[np.argmax(np.abs(loop.poles) if loop.dt else loop.poles.real)]
    if loop.dt:
        where = f"pole {_cfmt(worst)} has |z| = {abs(worst):.6g}, not inside the unit circle"
        if loop.delay:
            where += f" (the {loop.delay}-sample input delay included)"
        return f"{what} leaves the sampled closed loop unstable at dt = {loop.dt:g} s: {where}"
    return (
        f"{what} leaves the closed loop unstable: pole {_cfmt(worst)} (real part {worst.real:.3g}) "
        "is not in the open left half-plane"
    )


# --------------------------------------------------------------------------------------
# The designs


def lqr(A, B, Q, R) -> Design:
    """Continuous-time LQR: minimises the integral of ``x' Q x + u' R u``.

    Parameters
    ----------
    A : (4, 4), B : (4, 1)
    Q : (4, 4) or (4,) diagonal, positive semi-definite
    R : (1, 1) or float, positive

    Returns
    -------
    Design
        ``K = R^-1 B' P`` with ``P`` the stabilising solution of the Riccati equation.

    Raises
    ------
    DesignError
        Uncontrollable model, or weights that leave a marginal mode unpenalised (the
        Riccati solution then does not stabilise, e.g. ``q1 = 0`` with the arm's
        integrator).
    """
    A, B, Q, R, P, settings = _riccati(A, B, Q, R, discrete=False)
    K = np.linalg.solve(R, B.T @ P)
    return _finish(K, "lqr", A, B, None, 0, settings, _lqr_what(Q))


def _riccati(A, B, Q, R, discrete: bool):
    """The checked model and weights, the stabilising Riccati solution ``P``, and the settings.

    Raises
    ------
    InputError, DesignError
        Bad matrices or weights; an uncontrollable model; no stabilising solution.
    """
    from scipy.linalg import solve_continuous_are, solve_discrete_are

    if discrete:
        label, names, what = "DLQR", ("Ad", "Bd"), "sampled linear model"
    else:
        label, names, what = "LQR", ("A", "B"), "linear model"
    A, B = check_system(A, B, names, n=N_STATES)
    Q, R = check_weights(Q, R, N_STATES)
    _require_controllable(A, B, what)
    try:
        P = (solve_discrete_are if discrete else solve_continuous_are)(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DesignError(f"{label}: the Riccati equation has no stabilising solution ({exc})") from None
    settings = {"Q": np.diag(Q).tolist() if np.allclose(Q, np.diag(np.diag(Q))) else Q.tolist(), "R": float(R[0, 0])}
    return A, B, Q, R, P, settings


def dlqr(Ad, Bd, Q, R, dt: float | None = None, delay: int | float = 0, augmented=None) -> Design:
    """Discrete-time LQR: minimises the sum of ``x' Q x + u' R u`` over samples.

    Parameters
    ----------
    Ad : (4, 4), Bd : (4, 1)
        Zero-order-hold model of the plant (without delay states).
    Q, R : as for :func:`lqr`.
    dt : float, optional
        Sample time [s], for frequencies and the artefact; without it frequencies are
        per sample.
    delay : int or float
        Input delay [samples]. The gain acts on the plant states only (``K`` stays
        (1, 4)); the closed loop is analysed, and must be stable, with the delay states.
    augmented : (Ad_aug, Bd_aug), optional
        The sampled model with its delay states (:func:`delayed`); required for a
        fractional ``delay``, built from ``Ad``, ``Bd`` for a whole one.

    Returns
    -------
    Design
    """
    Ad, Bd, Q, R, P, settings = _riccati(Ad, Bd, Q, R, discrete=True)
    K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
    design = _finish(K, "dlqr", Ad, Bd, dt or 1.0, delay, settings, _lqr_what(Q, "DLQR"), augmented)
    if dt is None:
        design.notes.append("no sample time given: frequencies are per sample (as if dt = 1 s)")
    return design


def _lqr_what(Q, name: str = "LQR") -> str:
    hint = ""
    if Q[0, 0] == 0:
        hint = " (q1 = 0 leaves the arm angle unweighted, and the arm alone has a pole at 0: give q1 > 0)"
    return f"the {name} gain{hint}"


def ackermann(A, B, poles) -> np.ndarray:
    """The unique single-input gain ``K`` (1, n) with ``eig(A - B K) = poles``.

    Ackermann's formula ``K = e_n' C^-1 phi(A)``, ``C`` the controllability matrix and
    ``phi`` the desired characteristic polynomial. It depends on the poles only through
    ``phi``, so repeated poles are no special case.
    """
    A, B = check_system(A, B)
    n = A.shape[0]
    p = check_poles(poles, n)
    phi = np.poly(p).real
    columns = [B]
    for _ in range(n - 1):
        columns.append(A @ columns[-1])
    C = np.hstack(columns)
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    row = np.linalg.solve(C.T, e_n)
    phi_A = np.zeros_like(A)
    for coefficient in phi:  # Horner: phi(A) = (((A + c1) A + c2) A + …)
        phi_A = phi_A @ A + coefficient * np.eye(n)
    return (row @ phi_A)[None, :]


def place(A, B, poles, dt: float | None = None, delay: int | float = 0, augmented=None) -> Design:
    """Pole placement by Ackermann's formula (single input).

    Parameters
    ----------
    A : (4, 4), B : (4, 1)
        Continuous model, or with ``dt`` the zero-order-hold model (``Ad``, ``Bd``).
    poles : sequence of 4 complex
        Desired closed-loop poles (s-plane, or z-plane with ``dt``); complex ones in
        conjugate pairs; repeats allowed.
    dt : float, optional
        Discrete design at this sample time [s].
    delay : int or float
        Input delay [samples] of a discrete design; the delay states are not placed
        (``K`` acts on the plant states) but the loop is analysed with them.
    augmented : (Ad_aug, Bd_aug), optional
        As for :func:`dlqr`.

    Notes
    -----
    Why not ``control.place``: it calls ``scipy.signal.place_poles``, whose robust
    eigenstructure algorithms (Kautsky–Nichols–Van Dooren, Tits–Yang) use the freedom a
    multi-input ``B`` gives and refuse any pole repeated more than ``rank(B)`` times —
    for this single-input plant, any repeated pole. With one input the gain is unique
    anyway, so there is no freedom to optimise and Ackermann's formula computes it
    directly; for four states its conditioning is that of the controllability matrix,
    which :func:`rip_cli.linearize.controllability` reports. (``control.acker`` is the same
    formula; importing python-control would cost more than the whole command.)

    Raises
    ------
    InputError
        Wrong number of poles or a lone complex pole.
    DesignError
        Uncontrollable model, or a requested pole outside the stable region.
    """
    A, B = check_system(A, B, n=N_STATES)
    p = check_poles(poles, N_STATES)
    _require_stable_poles(p, discrete=bool(dt))
    _require_controllable(A, B, "sampled linear model" if dt else "linear model")
    K = ackermann(A, B, p)
    # Ackermann's formula is exact in exact arithmetic only: poles far faster than the
    # plant make the controllability matrix ill-conditioned and the result meaningless.
    closed = A - B @ K
    # Poles of magnitude 1e300 overflow the gain: no eigenvalues to compute, nothing placed.
    achieved = np.linalg.eigvals(closed) if np.all(np.isfinite(closed)) else np.full(N_STATES, np.nan + 0j)
    if not np.all(np.isfinite(achieved)) or _pole_set_error(achieved, p) > 1e-3:
        _, cond = controllability(A, B)
        raise DesignError(
            f"the requested poles cannot be placed accurately on this model (they came out as "
            f"{', '.join(_cfmt(z) for z in np.sort_complex(achieved))}; controllability matrix condition "
            f"number {cond:.3g}): ask for slower poles"
        )
    settings = {"poles": [[float(q.real), float(q.imag)] for q in p]}
    method = "place-discrete" if dt else "place"
    return _finish(K, method, A, B, dt, delay, settings, "the placed gain", augmented)


def _pole_set_error(achieved: np.ndarray, requested: np.ndarray) -> float:
    """Relative distance between two pole sets, through their characteristic polynomials.

    Comparing coefficients avoids matching poles one to one, which is ill-posed for
    repeated poles (a four-fold pole splits by the fourth root of the rounding error).
    """
    a, r = np.real_if_close(np.poly(achieved)), np.real(np.poly(requested))
    return float(np.max(np.abs(a - r) / np.maximum(np.abs(r), 1e-300 + np.abs(r).max() * 1e-12)))


def _require_stable_poles(poles: np.ndarray, discrete: bool) -> None:
    for pole in poles:
        if (abs(pole) >= 1.0) if discrete else (pole.real >= 0.0):
            region = "inside the unit circle" if discrete else "in the open left half-plane"
            raise DesignError(f"requested pole {_cfmt(pole)} is not {region}: the closed loop would be unstable")


# --------------------------------------------------------------------------------------
# What `rip design` runs


def design_for(
    model,
    q=None,
    r=None,
    poles=None,
    discrete: bool = False,
    dt: float | None = None,
) -> Design:
    """Design gains for a :class:`~rip_cli.linearize.LinearModel` the way ``rip design`` does.

    Parameters
    ----------
    model : LinearModel
    q : sequence of 4, optional
        Diagonal of Q (default :data:`DEFAULT_Q`); LQR unless ``poles`` is given.
    r : float, optional
        R (default :data:`DEFAULT_R`).
    poles : sequence of 4 complex, optional
        Closed-loop poles in the s-plane; with ``discrete`` they are placed at
        ``z = exp(p dt)``.
    discrete : bool
        Design on the zero-order-hold model: DLQR, or placement in the z-plane.
    dt : float, optional
        Sample time of a discrete design [s] (default: the model's).

    Returns
    -------
    Design
        Whatever the method, the loop as it will run is checked: a continuous design on
        a model with a sample time is analysed as the sampled loop with its input delay
        (``Design.sampled``), and an unstable one is refused.

    Raises
    ------
    InputError, DesignError
    """
    if poles is not None and (q is not None or r is not None):
        raise InputError("give either LQR weights (--q/--r) or --poles, not both")
    notes: list[str] = []
    sample_dt, delay, Ad, Bd = model.dt, model.delay, model.Ad, model.Bd
    if dt is not None:
        if model.dt is None or abs(dt - model.dt) > 1e-12 * model.dt:
            Ad, Bd = zoh(model.A, model.B, dt)
            if model.dt is not None and delay:
                notes.append(f"the model's delay of {delay} sample(s) is kept at the new dt = {dt:g} s")
        sample_dt = dt
    if discrete and sample_dt is None:
        raise InputError(
            "--discrete needs a sample time: the linear model has none; give --dt or run "
            "rip linearize with --dt"
        )
    augmented = None if sample_dt is None else delayed(model, sample_dt)
    if poles is not None:
        p = check_poles(poles, N_STATES)
        _require_stable_poles(p, discrete=False)  # in the s-plane, as the user gave them
        if discrete:
            z = np.exp(p * sample_dt)
            notes.append(f"s-plane poles placed at z = exp(p dt), dt = {sample_dt:g} s")
            design = place(Ad, Bd, z, dt=sample_dt, delay=delay, augmented=augmented)
            design.settings["s_poles"] = [[float(v.real), float(v.imag)] for v in p]
        else:
            design = place(model.A, model.B, p)
    else:
        Q, R = check_weights(DEFAULT_Q if q is None else q, DEFAULT_R if r is None else r, N_STATES,
                             names=("--q", "--r"))
        design = (dlqr(Ad, Bd, Q, R, dt=sample_dt, delay=delay, augmented=augmented) if discrete
                  else lqr(model.A, model.B, Q, R))
    if not discrete and sample_dt is not None:
        design.sampled = analyse(*augmented, design.K, sample_dt, delay)
        if not design.sampled.stable:
            raise DesignError(
                _unstable_message(f"the continuous {design.method} gain", design.sampled)
                + "; design with --discrete or ask for slower poles"
            )
    design.notes.extend(notes)
    return design


def delayed(model, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The sampled model of ``model`` at ``dt`` with its input delay's states.

    The linear artefact's own when ``dt`` is its sample time (:attr:`LinearModel.augmented`:
    its ``Ad``, ``Bd``, and the split hold of a fractional delay); else sampled anew from
    the continuous ``A``, ``B`` (:func:`rip_cli.linearize.discretize`), the delay kept in samples.
    """
    if model.dt is not None and abs(dt - model.dt) <= 1e-12 * model.dt:
        return model.augmented
    return discretize(model.A, model.B, dt, model.delay)


def compare_controller(model, design: Design, spec) -> dict:
    """A lab's controller (a controller file) on the loop the new design runs as, beside it.

    The law ``u = -(G . [e, d]) + ff`` is the state feedback ``K_rip`` in rip's frame
    (:meth:`rip_cli.controller.ControllerSpec.rip_gains`); it is analysed as the design is,
    with the same sampled model and input delay (docs/contract.md, design), so poles,
    stability and margins of the two read side by side. Both are state feedback of the
    same states: the rates' filters are the loop's (verify runs each with its own).

    Returns
    -------
    dict
        ``source``, ``K`` (4,), ``stable``, ``poles``, ``margins``, ``spectral_radius``
        or ``max_real_part``, ``dt``, ``delay`` (:meth:`LoopAnalysis.to_dict`), and
        ``sample_time`` (the file's).
    """
    run = design.run_loop
    K = np.asarray(spec.rip_gains(), dtype=float).reshape(1, 4)
    A, B = delayed(model, run.dt) if run.dt else (model.A, model.B)
    loop = analyse(A, B, K, run.dt or None, run.delay if run.dt else 0)
    return {"source": spec.source, "K": [float(k) for k in K[0]], "sample_time": spec.sample_time, **loop.to_dict()}


# --------------------------------------------------------------------------------------
# From files: what ``rip design`` runs


@dataclass
class DesignRun:
    """A design made from a linear artefact, with what it was made from.

    Attributes
    ----------
    design : Design
    linear : artefacts.Artefact
        The ``rip.linear/1`` artefact designed on.
    provenance : artefacts.Provenance
    rig : Rig or None
        The rig file given (``--rig``), for the C header.
    """

    design: Design
    linear: object
    provenance: object
    rig: object = None
    velocity_cutoff: float | None = None
    #: ``design --compare CTRL.yaml``: the lab's controller on the same loop (:func:`compare_controller`).
    compare: dict | None = None

    def meta(self) -> dict:
        """The meta of the ``rip.gains/1`` artefact."""
        d = self.design
        return self.provenance.meta(method=d.method, settings=d.settings, dt=d.dt, delay=d.run_loop.delay)

    def header(self, gains_sha256: str | None, modes=None, initial_mode: str = "") -> tuple[str, list[str]]:
        """The C controller of the gains (see :func:`rip_cli.export.c_header`).

        ``modes`` and ``initial_mode`` add controller modes (e.g. a swing-up) to the
        balance mode; by default the controller is the balance mode alone.
        """
        return c_header(self.design, self.rig, gains_sha256, self.linear, velocity_cutoff=self.velocity_cutoff,
                        modes=modes, initial_mode=initial_mode)


def design_from_file(linear_file, *, q=None, r=None, poles=None, discrete: bool = False, dt: float | None = None,
                     lqr: bool = False, rig_file=None, export_c=None,
                     velocity_cutoff: float | None = None, compare=None) -> DesignRun:
    """Load a linear artefact and design on it as ``rip design`` does: its one core call.

    Parameters
    ----------
    linear_file : path
        ``rip.linear/1`` artefact (``-`` = standard input).
    q, r, poles, discrete, dt
        As in :func:`design_for`.
    lqr : bool
        ``--lqr`` was given (it contradicts ``poles``).
    rig_file : path, optional
        Rig file for the header (recorded in the provenance).
    export_c : path, optional
        Where the header will go: checked before any work is done.
    velocity_cutoff : Hz, optional
        The controller's velocity filter for the header (default: verify's).
    compare : path, optional
        A controller file (the lab's controller) analysed beside the design (role ``compare``).

    Raises
    ------
    InputError, DesignError
    """
    from pathlib import Path

    if lqr and poles is not None:
        raise InputError("--lqr and --poles ask for different designs; give one of them")
    if dt is not None:
        dt = check_sample_time(dt)
    rig = None
    if export_c is not None:
        export_c = Path(export_c)
        if rig_file is None:
            raise InputError(
                "--export-c needs --rig RIG.yaml: the header carries the encoder counts-to-radian "
                "scales and v_max of the rig"
            )
        if not export_c.parent.is_dir():
            raise InputError(f"--export-c {export_c}: directory {export_c.parent} does not exist")
    if rig_file is not None:
        rig = load_rig(rig_file)
        if export_c is not None:
            export_requirements(rig)
    spec = None
    if compare is not None:
        from .controller import load_controller

        spec = load_controller(compare)
    model, artefact = load_linear(linear_file)
    result = design_for(model, q=q, r=r, poles=poles, discrete=discrete, dt=dt)
    provenance = Provenance()
    provenance.add_artefact(artefact)
    if rig is not None:
        provenance.add_file(rig_file, read_input_bytes(rig_file, "rig file"))
    compared = None
    if spec is not None:
        provenance.add_file(compare, read_input_bytes(compare, "controller file"), role="compare")
        compared = compare_controller(model, result, spec)
        run_dt = result.run_loop.dt
        if run_dt and abs(spec.sample_time - run_dt) > 1e-9 * run_dt:
            result.notes.append(f"the compared controller runs at {spec.sample_time:g} s, the design at {run_dt:g} s: "
                                "it is analysed at the design's")
    return DesignRun(result, artefact, provenance, rig, velocity_cutoff, compared)

"""State feedback ``u = -K x`` for the linear model (9-18): LQR, pole placement, DLQR.

Plain functions in python-control's style (:func:`lqr`, :func:`dlqr`, :func:`place`)
return a :class:`Design`: the gain, the closed-loop poles with damping and natural
frequency, and stability margins at the plant input (:mod:`rip_cli.control.stability`
analyses the loop). :func:`design_for` is what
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

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_continuous_are, solve_discrete_are

from rip_cli.control.sampled_loop import SampledPlant
from rip_cli.control.stability import LoopAnalysis, Margins, analyse
from rip_cli.core.checks import check_gains
from rip_cli.core.defaults import LQR_Q, LQR_R
from rip_cli.core.errors import DesignError, InputError
from rip_cli.plant.linearize import (
    N_STATES,
    STATE_NAMES,
    augment_delay,
    check_system,
    controllability,
    discretize,
    zoh,
)

#: Default LQR weights: diag(Q) on [alpha, beta, alpha_dot, beta_dot] and R on the voltage.
DEFAULT_Q, DEFAULT_R = LQR_Q, LQR_R

# --------------------------------------------------------------------------------------
# Checks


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
# The result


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
    def margins(self) -> Margins | None:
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
    which :func:`rip_cli.plant.linearize.controllability` reports. (``control.acker`` is the same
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
    """Design gains for a :class:`~rip_cli.plant.linearize.LinearModel` the way ``rip design`` does.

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
    # The loop as it will run: the one sampled loop (control.sampled_loop) every command analyses.
    plant = None if sample_dt is None else SampledPlant.of_matrices(model.A, model.B, sample_dt, delay,
                                                                   augmented=delayed(model, sample_dt))
    augmented = None if plant is None else (plant.Ad, plant.Bd)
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
    if not discrete and plant is not None:
        design.sampled = plant.analyse(design.K)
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
    the continuous ``A``, ``B`` (:func:`rip_cli.plant.linearize.discretize`), the delay kept in samples.
    """
    if model.dt is not None and abs(dt - model.dt) <= 1e-12 * model.dt:
        return model.augmented
    return discretize(model.A, model.B, dt, model.delay)


def compare_controller(model, design: Design, spec) -> dict:
    """A lab's controller (a controller file) on the loop the new design runs as, beside it.

    The law ``u = -(G . [e, d]) + ff`` is the state feedback ``K_rip`` in rip's frame
    (:meth:`rip_cli.loop.controller_file.ControllerSpec.rip_gains`); it is analysed as the design is,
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

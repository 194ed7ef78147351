"""The linear model about the upright: (9-14)…(9-18), and its zero-order-hold sample.

Linearizing (9-6) about ``x = 0`` and dividing by ``rho1`` gives (9-14),

    alpha'' - sigma2 beta'' + sigma3 alpha' = sigma4 v,
    sigma2 = rho2/rho1,  sigma3 = rho4/rho1,  sigma4 = rho6/rho1,

and linearizing (9-7) gives (9-15). The notes write (9-15) with the symbols
``rho1, rho2, rho3``, but those are the ``rho2, rho5, rho7`` of (9-7) (docs/contract.md). This
module only ever indexes the ``rho`` vector of (9-6)/(9-7), so the two meanings of
"rho1" never meet:

    -rho2 alpha'' + beta'' + rho5 beta' - rho7 beta = 0.

State ``x = [alpha, beta, alpha_dot, beta_dot]`` (rad, rad/s), input ``u = v_s`` (V).
SciPy's ``expm`` does the zero-order hold (the computation behind python-control's
``c2d(..., 'zoh')``) so ``rip design`` need not import python-control, whose import
alone takes most of the command's time budget.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rip_cli.artefacts.linear import LinearArtefact
from rip_cli.core.checks import check_sample_time, finite_or_none
from rip_cli.core.errors import InputError
from rip_cli.core.options import INPUT_DELAY
from rip_cli.plant.model import RHO_NAMES, consistency_problems

STATE_NAMES = ("alpha", "beta", "alpha_dot", "beta_dot")
SIGMA_NAMES = ("sigma2", "sigma3", "sigma4")
#: What each sigma is, for tables and JSON (docs/contract.md: print them under their own names).
SIGMA_DEFINITIONS = {"sigma2": "rho2/rho1", "sigma3": "rho4/rho1", "sigma4": "rho6/rho1"}
N_STATES = 4


# --------------------------------------------------------------------------------------
# Checks (one place, messages naming the matrix)


def rho_vector(rho) -> np.ndarray:
    """``rho`` as a float array of shape (7,), or an InputError."""
    r = np.asarray(rho, dtype=float)
    if r.shape != (7,):
        raise InputError(f"rho has shape {r.shape}; expected (7,) = rho1…rho7")
    if not np.all(np.isfinite(r)):
        raise InputError("rho holds NaN or infinite values")
    return r


#: Largest magnitude of an entry of A or B taken as a model; beyond it the numerics of
#: LQR and placement fail (a pendulum's entries are below 1e4).
MAX_ENTRY = 1e10


def check_system(A, B, names: tuple[str, str] = ("A", "B"), n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (n, n) and single-input ``B`` (n, 1) as float arrays.

    Raises
    ------
    InputError
        Naming the matrix: "matrix B has 3 rows; expected 4".
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    name_a, name_b = names
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise InputError(f"matrix {name_a} has shape {A.shape}; expected a square matrix")
    size = A.shape[0] if n is None else n
    if A.shape[0] != size:
        raise InputError(f"matrix {name_a} has {A.shape[0]} rows; expected {size}")
    if B.ndim == 1:
        B = B[:, None]
    if B.ndim != 2 or B.shape[0] != size:
        rows = B.shape[0] if B.ndim else 0
        raise InputError(f"matrix {name_b} has {rows} rows; expected {size}")
    if B.shape[1] != 1:
        raise InputError(f"matrix {name_b} has {B.shape[1]} columns; expected 1 (one input, the voltage)")
    for name, M in ((name_a, A), (name_b, B)):
        if not np.all(np.isfinite(M)):
            raise InputError(f"matrix {name} holds NaN or infinite values")
        largest = float(np.abs(M).max()) if M.size else 0.0
        if largest > MAX_ENTRY:
            raise InputError(
                f"matrix {name} has an entry of {largest:.3g}; a linearized pendulum has none above {MAX_ENTRY:.0e}"
            )
    return A, B


def check_delay(delay, fractional: bool = False):
    """A delay in samples: an int, or (``fractional``) a float when it is not whole."""
    try:
        value = float(delay)
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(delay, bool) or not INPUT_DELAY.accepts(value):
        kind = "a number" if fractional else "a whole number"
        raise InputError(f"input delay must be {kind} of samples, 0 to {INPUT_DELAY.high:g}, got {delay!r}")
    if value.is_integer():
        return int(value)
    if not fractional:
        raise InputError(f"input delay must be a whole number of samples, 0 to {INPUT_DELAY.high:g}, got {delay!r} "
                         "(a fractional delay is in the sampled model of rip linearize, not yet in design: "
                         "give linearize --delay N)")
    return value


# --------------------------------------------------------------------------------------
# (9-14)…(9-18)


def sigmas(rho) -> dict[str, float]:
    """The coefficients of (9-14): ``sigma2 = rho2/rho1``, ``sigma3 = rho4/rho1``, ``sigma4 = rho6/rho1``.

    Parameters
    ----------
    rho : array_like, shape (7,)
        ``rho1…rho7`` of (9-6)/(9-7).

    Returns
    -------
    dict
        ``{"sigma2": …, "sigma3": …, "sigma4": …}`` (sigma3 in 1/s, sigma4 in rad/(V s^2)).
    """
    r = rho_vector(rho)
    rho1 = r[0]
    if not rho1 > 0:
        raise InputError(f"rho1 = {rho1:.4g} must be positive: it is the arm's normalized inertia")
    return {"sigma2": r[1] / rho1, "sigma3": r[3] / rho1, "sigma4": r[5] / rho1}


def state_matrices(rho) -> tuple[np.ndarray, np.ndarray]:
    """``A`` and ``B`` of (9-18) from ``rho``, via (9-16)/(9-17).

    Parameters
    ----------
    rho : array_like, shape (7,)

    Returns
    -------
    A : ndarray, shape (4, 4)
        With ``a31 = a41 = 0`` (no arm stiffness, docs/contract.md).
    B : ndarray, shape (4, 1)
        ``[0, 0, b3, b4]``.

    Raises
    ------
    InputError
        ``rho1 <= 0``, or ``rho1 = rho2^2`` so the inertia matrix of (9-16) is singular.
    """
    r = rho_vector(rho)
    s = sigmas(r)
    # (9-15) in the indices of (9-7): its "rho1, rho2, rho3" are rho2, rho5, rho7.
    rho2, rho5, rho7 = r[1], r[4], r[6]
    M = np.array([[1.0, -s["sigma2"]], [-rho2, 1.0]])
    det = 1.0 - s["sigma2"] * rho2  # = (rho1 - rho2^2) / rho1
    if not abs(det) > 1e-12:
        raise InputError(
            f"rho1 = {r[0]:.6g} equals rho2^2 = {rho2**2:.6g}: the inertia matrix of (9-16) is "
            "singular, so (9-17) has no solution"
        )
    damping = np.diag([-s["sigma3"], -rho5])
    stiffness = np.array([[0.0, 0.0], [0.0, rho7]])
    drive = np.array([[s["sigma4"]], [0.0]])
    rhs = np.linalg.solve(M, np.hstack([stiffness, damping, drive]))
    A = np.zeros((N_STATES, N_STATES))
    A[0, 2] = A[1, 3] = 1.0
    A[2:, :2] = rhs[:, 0:2]
    A[2:, 2:] = rhs[:, 2:4]
    B = np.zeros((N_STATES, 1))
    B[2:, 0] = rhs[:, 4]
    return A, B


def controllability(A, B) -> tuple[int, float]:
    """Rank and 2-norm condition number of ``[B, AB, …, A^(n-1) B]``.

    The rank uses NumPy's default SVD tolerance; the condition number (``inf`` when
    singular) says how close to uncontrollable the model is in its own units.
    """
    A, B = check_system(A, B)
    n = A.shape[0]
    columns = [B]
    for _ in range(n - 1):
        columns.append(A @ columns[-1])
    C = np.hstack(columns)
    sv = np.linalg.svd(C, compute_uv=False)
    rank = int(np.linalg.matrix_rank(C))
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    return rank, cond


def zoh(A, B, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization ``(Ad, Bd)`` of ``(A, B)`` at ``dt`` seconds.

    ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``, the same computation as
    python-control's ``c2d(sys, dt, 'zoh')``.
    """
    # Imported here: scipy.linalg costs 0.2 s of start-up that a simulation
    # from a rig file never uses (README, "Import policy").
    from scipy.linalg import expm

    A, B = check_system(A, B)
    dt = check_sample_time(dt)
    n = A.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = A
    block[:n, n:] = B
    E = expm(block * dt)
    return E[:n, :n], E[:n, n:]


def augment_delay(Ad, Bd, delay: int) -> tuple[np.ndarray, np.ndarray]:
    """Add ``delay`` states holding the commands still on their way to the motor.

    With ``u[k]`` reaching the plant ``d`` samples late, ``x[k+1] = Ad x[k] + Bd u[k-d]``.
    The augmented state is ``z = [x, u[k-d], …, u[k-1]]``, so
    ``z[k+1] = Ad_aug z[k] + Bd_aug u[k]``. ``u = -K x`` acts through ``[K, 0…0]``.

    Returns
    -------
    Ad_aug : ndarray, shape (n + d, n + d)
    Bd_aug : ndarray, shape (n + d, 1)
    """
    Ad, Bd = check_system(Ad, Bd, ("Ad", "Bd"))
    d = check_delay(delay)
    if d == 0:
        return Ad.copy(), Bd.copy()
    n = Ad.shape[0]
    Ad_aug = np.zeros((n + d, n + d))
    Ad_aug[:n, :n] = Ad
    Ad_aug[:n, n] = Bd[:, 0]  # the oldest pending command drives the plant
    for i in range(d - 1):
        Ad_aug[n + i, n + i + 1] = 1.0  # the queue moves up one place each sample
    Bd_aug = np.zeros((n + d, 1))
    Bd_aug[-1, 0] = 1.0  # today's command joins the end of the queue
    return Ad_aug, Bd_aug


def split_hold(A, B, dt: float, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The input matrices of a sample whose command changes ``fraction`` of the way in.

    With the command of the previous sample acting over ``[0, f dt)`` and the new one
    over ``[f dt, dt)`` (the modified z-transform of a fractional delay),
    ``x[k+1] = Ad x[k] + B_old u_old + B_new u_new`` with
    ``B_new = Gamma((1 - f) dt)`` and ``B_old = expm(A (1 - f) dt) Gamma(f dt)``,
    ``Gamma(t) = int_0^t expm(A s) ds B``; ``B_old + B_new`` is the plain ZOH ``Bd``.

    Returns
    -------
    B_new, B_old : ndarray, shape (n, 1)
    """
    A, B = check_system(A, B)
    late = (1.0 - fraction) * dt
    Ad_late, B_new = zoh(A, B, late) if late > 0 else (np.eye(A.shape[0]), np.zeros_like(B))
    B_old = Ad_late @ zoh(A, B, fraction * dt)[1] if fraction > 0 else np.zeros_like(B)
    return B_new, B_old


def fractional_delay(A, B, dt: float, delay: float) -> tuple[np.ndarray, np.ndarray]:
    """The sampled model with an input delay of ``delay = n + f`` samples, ``0 < f < 1``.

    State ``z = [x, u[k-n-1], …, u[k-1]]`` (``n + 1`` delay states): over sample ``k``
    the plant sees ``u[k-n-1]`` for ``f dt`` and ``u[k-n]`` for the rest (see
    :func:`split_hold`), so ``x[k+1] = Ad x + B_old u[k-n-1] + B_new u[k-n]`` and the
    queue moves up one place, ``u[k]`` joining it. ``u = -K x`` acts through ``[K, 0…0]``.
    A whole ``delay`` gives :func:`augment_delay`'s model.
    """
    delay = check_delay(delay, fractional=True)
    Ad, Bd = zoh(A, B, dt)
    if isinstance(delay, int):
        return augment_delay(Ad, Bd, delay)
    whole = int(math.floor(delay))
    B_new, B_old = split_hold(A, B, dt, delay - whole)
    n, m = Ad.shape[0], whole + 1
    Ad_aug = np.zeros((n + m, n + m))
    Ad_aug[:n, :n] = Ad
    Ad_aug[:n, n] = B_old[:, 0]
    Bd_aug = np.zeros((n + m, 1))
    if whole:
        Ad_aug[:n, n + 1] = B_new[:, 0]
    else:
        Bd_aug[:n, 0] = B_new[:, 0]  # no whole sample: the new command acts within this one
    for i in range(m - 1):
        Ad_aug[n + i, n + i + 1] = 1.0
    Bd_aug[-1, 0] = 1.0
    return Ad_aug, Bd_aug


def discretize(A, B, dt: float, delay: float = 0) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold at ``dt``, then ``delay`` samples of input delay as extra states.

    A fractional delay adds ``ceil(delay)`` states (:func:`fractional_delay`).

    Parameters
    ----------
    A : array_like, shape (4, 4)
    B : array_like, shape (4, 1)
    dt : float
        Sample time [s].
    delay : int
        Samples between a command and the motor seeing it.

    Returns
    -------
    Ad : ndarray, shape (4 + delay, 4 + delay)
    Bd : ndarray, shape (4 + delay, 1)
        Without delay, the plain ZOH model; with it, the augmented model of
        :func:`augment_delay` (its top-left block is the plain one).
    """
    if not float(delay).is_integer():
        return fractional_delay(A, B, dt, delay)
    Ad, Bd = zoh(A, B, dt)
    return augment_delay(Ad, Bd, int(delay))


def delayed_gain(K, n: int) -> np.ndarray:
    """``[K, 0…0]`` (1, n): ``K`` (1, 4) on the plant's states, nothing on the delay states
    that :func:`discretize` adds (``n = 4 + ceil(delay)``)."""
    K_aug = np.zeros((1, n))
    K_aug[0, :N_STATES] = np.asarray(K, dtype=float).ravel()
    return K_aug


def sampled_closed_loop(Ad, Bd, K) -> np.ndarray:
    """``Ad - Bd [K, 0…0]`` (n, n): the state matrix of the sampled loop ``u = -K x``.

    ``Ad``, ``Bd`` are :func:`discretize`'s (delay states included); the one assembly of
    the sampled closed loop, used by :class:`rip_cli.control.sampled_loop.SampledPlant`
    (design, verify, sweep, report) and the swing-up's catch test
    (:func:`rip_cli.loop.swingup_law.arm_prediction`).
    """
    Ad, Bd = np.asarray(Ad, dtype=float), np.asarray(Bd, dtype=float)
    return Ad - Bd @ delayed_gain(K, Ad.shape[0])


# --------------------------------------------------------------------------------------
# The result


def _pairs(values) -> list[list[float]]:
    return [[float(np.real(v)), float(np.imag(v))] for v in values]


def _sorted_eigenvalues(M) -> np.ndarray:
    ev = np.linalg.eigvals(M)
    return ev[np.lexsort((ev.imag, -ev.real))]


@dataclass
class LinearModel:
    """The linear model about the upright, continuous and (optionally) sampled.

    Attributes
    ----------
    A : (4, 4), B : (4, 1)
        Continuous model (9-18).
    rho : (7,) or None
        The parameters it came from (None for a model read from matrices only).
    dt : float or None
        Sample time of the discrete model [s].
    delay : int or float
        Input delay of the discrete model [samples]; fractional from an identified delay.
    Ad : (4, 4), Bd : (4, 1)
        ZOH model of the plant alone (None without ``dt``).
    Ad_aug : (4+ceil(delay), 4+ceil(delay)), Bd_aug : (4+ceil(delay), 1)
        The same with the delay states (equal to Ad, Bd when ``delay == 0``).
    notes : list of str
        Where ``dt`` and ``delay`` came from, for the user.
    """

    A: np.ndarray
    B: np.ndarray
    rho: np.ndarray | None = None
    dt: float | None = None
    delay: int | float = 0
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)

    def __post_init__(self):
        self.A, self.B = check_system(self.A, self.B, n=N_STATES)
        self.delay = check_delay(self.delay, fractional=True)
        if self.dt is None:
            if self.delay:
                raise InputError("an input delay needs a sample time (dt) to count its samples in")
            self.Ad = self.Bd = None
        else:
            self.dt = check_sample_time(self.dt)
            if self.Ad is None or self.Bd is None:
                self.Ad, self.Bd = zoh(self.A, self.B, self.dt)
            self.Ad, self.Bd = check_system(self.Ad, self.Bd, ("Ad", "Bd"), n=N_STATES)

    @property
    def discrete(self) -> bool:
        return self.dt is not None

    @property
    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """``(Ad_aug, Bd_aug)``: the discrete model with its delay states."""
        if self.dt is None:
            raise InputError("the linear model has no discrete part (no sample time)")
        if isinstance(self.delay, float):
            return fractional_delay(self.A, self.B, self.dt, self.delay)
        return augment_delay(self.Ad, self.Bd, self.delay)

    @property
    def eigenvalues(self) -> np.ndarray:
        return _sorted_eigenvalues(self.A)

    @property
    def sigma(self) -> dict[str, float] | None:
        return None if self.rho is None else sigmas(self.rho)

    def controllability(self) -> tuple[int, float]:
        return controllability(self.A, self.B)

    def to_dict(self) -> dict:
        """The ``--json`` object of ``rip linearize`` (the keys of docs/contract.md first)."""
        rank, cond = self.controllability()
        out = {
            "sigma": self.sigma,
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "eigenvalues": _pairs(self.eigenvalues),
            "controllable": rank == N_STATES,
            "controllability": {"rank": rank, "condition_number": finite_or_none(cond)},
            "sigma_definitions": SIGMA_DEFINITIONS,
            "states": list(STATE_NAMES),
            "rho": None if self.rho is None else dict(zip(RHO_NAMES, map(float, self.rho))),
            "consistent": None if self.rho is None else not consistency_problems(self.rho),
            "warnings": [] if self.rho is None else consistency_problems(self.rho),
            "notes": list(self.notes),
            "discrete": None,
        }
        if self.discrete:
            assert self.Ad is not None and self.Bd is not None  # __post_init__ sets them with dt
            Ad_aug, Bd_aug = self.augmented
            d_rank, d_cond = controllability(self.Ad, self.Bd)
            out["discrete"] = {
                "dt": self.dt,
                "delay": self.delay,
                "Ad": self.Ad.tolist(),
                "Bd": self.Bd.tolist(),
                "eigenvalues": _pairs(_sorted_eigenvalues(self.Ad)),
                "controllable": d_rank == N_STATES,
                "controllability": {"rank": d_rank, "condition_number": finite_or_none(d_cond)},
                "Ad_aug": Ad_aug.tolist(),
                "Bd_aug": Bd_aug.tolist(),
            }
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the ``rip.linear/1`` artefact."""
        arrays: dict[str, np.ndarray] = {"A": self.A, "B": self.B}
        if self.rho is not None:
            arrays["rho"] = self.rho
            sigma = sigmas(self.rho)
            arrays["sigma"] = np.array([sigma[name] for name in SIGMA_NAMES])
        if self.discrete:
            assert self.Ad is not None and self.Bd is not None  # __post_init__ sets them with dt
            Ad_aug, Bd_aug = self.augmented
            arrays.update(
                Ad=self.Ad, Bd=self.Bd, dt=np.array(self.dt), delay=np.array(self.delay),
                Ad_aug=Ad_aug, Bd_aug=Bd_aug,
            )
        return arrays

    @classmethod
    def from_artefact(cls, linear: LinearArtefact) -> "LinearModel":
        """Rebuild from a loaded ``rip.linear/1`` artefact (:func:`rip_cli.artefacts.linear.load_linear`)."""
        if linear.dt is None:
            return cls(A=linear.A, B=linear.B, rho=linear.rho)
        return cls(A=linear.A, B=linear.B, rho=linear.rho, dt=linear.dt, delay=linear.delay, Ad=linear.Ad,
                   Bd=linear.Bd)


def linearize(rho, dt: float | None = None, delay: int | float = 0, notes: list[str] | None = None) -> LinearModel:
    """The linear model (9-18) of ``rho`` about the upright, sampled at ``dt`` if given.

    Parameters
    ----------
    rho : array_like, shape (7,)
    dt : float, optional
        Sample time of the zero-order-hold model [s].
    delay : int or float
        Input delay of the discrete model [samples, fractional from an identified delay]; needs ``dt``.
    notes : list of str, optional
        Remarks carried to the output (where ``dt``/``delay`` came from).

    Returns
    -------
    LinearModel
    """
    r = rho_vector(rho)
    A, B = state_matrices(r)
    return LinearModel(A=A, B=B, rho=r, dt=dt, delay=delay, notes=list(notes or []))


"""The nonlinear model of the notes: (9-1)…(9-7).

The physical parameters (:class:`Plant`) and the normalized form (9-6)/(9-7) in ``rho``,
which is (9-3) divided by ``J1 + phi3``, the one form rip simulates. The physical form
(9-1)/(9-3) (inertia and Coriolis matrices, gravity) is written independently in the tests
(``tests/plant/physical_form.py``), which hold the two equal (docs/contract.md, "Exact
cross-check").

State ``x = [alpha, beta, alpha_dot, beta_dot]`` (rad, rad/s), ``beta = 0`` upright,
input ``u = v_s`` (V). Arrays are laid out with the state last, ``(..., 4)``, so a
single state, a trajectory ``(n_samples, 4)`` and a batch ``(n_samples, n_plants, 4)``
all go through the same functions.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from rip_cli.core.errors import InputError

#: Plant parameters in the order of docs/contract.md, with their units.
PLANT_UNITS = {
    "J0": "kg m^2",
    "J1": "kg m^2",
    "m1": "kg",
    "L0": "m",
    "l1": "m",
    "C0": "N m s/rad",
    "C1": "N m s/rad",
    "k": "N m/A",
    "R": "ohm",
    "J_M": "kg m^2",
    "B_M": "N m s/rad",
    "g": "m/s^2",
}
PLANT_KEYS = tuple(PLANT_UNITS)


@dataclass(frozen=True)
class Plant:
    """Physical parameters of (9-1)…(9-3), SI units.

    Fields may be floats (one plant) or arrays of a common shape (a batch of plants,
    for Monte Carlo); :meth:`phi` and :meth:`rho` broadcast over them.
    """

    J0: Any
    J1: Any
    m1: Any
    L0: Any
    l1: Any
    C0: Any
    C1: Any
    k: Any
    R: Any
    J_M: Any
    B_M: Any
    g: Any = 9.81

    def phi(self) -> np.ndarray:
        """Lumped parameters phi1…phi7 of (9-4), shape ``(..., 7)``."""
        # As float64 arrays, so absurd values overflow to inf (and are then refused)
        # instead of raising from Python float arithmetic.
        J0, J1, m1, L0, l1, C0, C1, k, R, J_M, B_M, g = (
            np.asarray(getattr(self, key), dtype=float) for key in PLANT_KEYS
        )
        with np.errstate(over="ignore", invalid="ignore"):
            return np.stack(
                np.broadcast_arrays(
                    J_M + J0 + m1 * L0**2,
                    m1 * L0 * l1,
                    m1 * l1**2,
                    C0 + k**2 / R - B_M,
                    C1,
                    k / R,
                    m1 * g * l1,
                ),
                axis=-1,
            )

    def rho(self) -> np.ndarray:
        """Normalized parameters ``rho_k = phi_k / (J1 + phi3)``, shape ``(..., 7)``."""
        phi = self.phi()
        with np.errstate(over="ignore", invalid="ignore"):
            return phi / (np.asarray(self.J1, dtype=float) + phi[..., 2])[..., None]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def scaled(self, factors: dict[str, np.ndarray]) -> "Plant":
        """A plant (or batch) with some parameters multiplied by ``factors[key]``."""
        unknown = set(factors) - set(PLANT_KEYS)
        if unknown:
            raise InputError(f"unknown plant parameter(s) {sorted(unknown)}")
        values = self.as_dict()
        for key, factor in factors.items():
            values[key] = values[key] * np.asarray(factor, dtype=float)
        return Plant(**values)



RHO_NAMES = tuple(f"rho{k}" for k in range(1, 8))
#: rho3 = m1 l1^2 / (J1 + m1 l1^2) of a uniform rod pivoted at its end (J1 = m1 l1^2 / 3):
#: what rip holds for a rho3 the logs cannot show and nothing else gives.
UNIFORM_ROD_RHO3 = 0.75


def rho_accelerations(r, beta, alpha_dot, beta_dot, u, sin=np.sin, cos=np.cos):
    """Solve (9-6)/(9-7) for ``(alpha_ddot, beta_ddot)``.

    Written once for both scalars and arrays: pass ``math.sin``/``math.cos`` and
    floats for the single-run integrator, NumPy arrays (any broadcastable shapes)
    otherwise.

    Parameters
    ----------
    r : sequence of 7
        ``rho1…rho7``, each a float or an array broadcastable with the state.
    beta, alpha_dot, beta_dot : float or ndarray
        Pendulum angle [rad, 0 = upright] and the two rates [rad/s].
    u : float or ndarray
        Motor voltage [V].

    Returns
    -------
    alpha_ddot, beta_ddot : float or ndarray
        Accelerations [rad/s^2].
    """
    r1, r2, r3, r4, r5, r6, r7 = r
    s = sin(beta)
    c = cos(beta)
    sc = s * c
    # Normalized inertia matrix [[m11, -q], [-q, 1]] with q = rho2 cos(beta); its
    # determinant rho1 + rho3 s^2 - rho2^2 c^2 is positive for any physical rho.
    # Terms are grouped to keep the array operations few: this is the hot loop of
    # every batch simulation.
    m11 = r1 + r3 * s * s
    q = r2 * c
    f1 = r6 * u - alpha_dot * (r4 + 2.0 * r3 * sc * beta_dot) - r2 * s * beta_dot * beta_dot
    f2 = (r3 * sc * alpha_dot) * alpha_dot - r5 * beta_dot + r7 * s
    inv_det = 1.0 / (m11 - q * q)
    return (f1 + q * f2) * inv_det, (m11 * f2 + q * f1) * inv_det


def accelerations(rho, x, u) -> np.ndarray:
    """Accelerations of the normalized model (9-6)/(9-7).

    Parameters
    ----------
    rho : array_like, shape (..., 7)
    x : array_like, shape (..., 4)
        ``[alpha, beta, alpha_dot, beta_dot]``.
    u : array_like, shape (...)
        Voltage [V].

    Returns
    -------
    ndarray, shape (..., 2)
        ``[alpha_ddot, beta_ddot]`` [rad/s^2].
    """
    rho = np.asarray(rho, dtype=float)
    x = np.asarray(x, dtype=float)
    r = tuple(rho[..., k] for k in range(7))
    return np.stack(rho_accelerations(r, x[..., 1], x[..., 2], x[..., 3], np.asarray(u, float)), axis=-1)


def consistency_problems(rho) -> list[str]:
    """What stops ``rho`` (shape (7,)) from being a pendulum; empty when it is one.

    docs/contract.md: the inertia matrix is positive definite for every beta exactly when
    ``rho1 > rho2^2`` (with ``rho3 >= 0``); damping ``rho4, rho5`` and gains
    ``rho6, rho7`` are positive on any real rig. In the notes' sign convention
    ``rho2 = m1 L0 l1 / (J1 + m1 l1^2)`` is positive too: a negative one is a
    pendulum encoder counting the other way round.
    """
    r = np.asarray(rho, dtype=float).reshape(7)
    problems = []
    if not np.all(np.isfinite(r)):
        return ["rho has non-finite entries"]
    with np.errstate(over="ignore"):  # rho2^2 of an absurd rho2 is inf, not an error
        r = [np.float64(v) for v in r]  # type: ignore[assignment]  # numpy scalars
        r2_squared = r[1] ** 2
    if not r[0] > r2_squared:
        problems.append(
            f"rho1 = {r[0]:.4g} is not above rho2^2 = {r2_squared:.4g}: the inertia matrix is not "
            "positive definite"
        )
    if not r[1] > 0 and r[6] < 0:
        # beta read pi off flips sin(beta) and cos(beta): rho2 and rho7 change sign together.
        problems.append(f"rho2 = {r[1]:.4g} and rho7 = {r[6]:.4g} are both negative: the pendulum angle is "
                        "zeroed hanging down, not upright (beta = 0 upright)")
    elif abs(r[1]) < np.finfo(float).tiny:
        # Zero (or below the normal floats) is no sign flip: the coupling vanished.
        problems.append(
            f"rho2 = {r[1]:.4g} is not positive: the pendulum does not couple to the arm (rho2 = m1 L0 l1 / "
            "(J1 + m1 l1^2) is zero: a mass or a length of zero, or too small to compute with)"
        )
    elif not r[1] > 0:
        problems.append(
            f"rho2 = {r[1]:.4g} is not positive: the pendulum angle counts the other way round "
            "relative to the arm (the notes' convention makes rho2 = m1 L0 l1 / (J1 + m1 l1^2) > 0)"
        )
    if r[2] < 0:
        problems.append(f"rho3 = {r[2]:.4g} is negative: the arm inertia would shrink with the swing")
    for k, what in ((3, "arm damping"), (4, "pendulum damping"), (5, "motor gain"), (6, "gravity term")):
        if not r[k] > 0:
            problems.append(f"rho{k + 1} = {r[k]:.4g} is not positive ({what})")
    return problems


def physical_mask(rho) -> np.ndarray:
    """``(n,)`` bool: which rows of ``rho`` (n, 7) are a pendulum.

    :func:`consistency_problems` for a whole batch (tests hold the two equal): finite,
    ``rho1 > rho2^2``, ``rho2 > 0``, ``rho3 >= 0``, and ``rho4…rho7 > 0``.
    """
    rho = np.atleast_2d(np.asarray(rho, dtype=float))
    with np.errstate(invalid="ignore", over="ignore"):
        return (
            np.all(np.isfinite(rho), axis=1)
            & (rho[:, 0] > rho[:, 1] ** 2)
            & (rho[:, 1] > 0)
            & (rho[:, 2] >= 0)
            & np.all(rho[:, 3:7] > 0, axis=1)
        )

"""The physical form (9-1)/(9-3) of the notes, written independently of rip's normalized
form (9-6)/(9-7) (:mod:`rip_cli.plant.model`): the tests' oracle, which they hold rip's
model to (docs/contract.md, "Exact cross-check"). Only tests use it, so it lives here."""

from __future__ import annotations

import numpy as np

from rip_cli.plant.model import Plant


def mass_matrix(plant: Plant, beta) -> np.ndarray:
    """Inertia matrix ``M(beta)`` of (9-3) (rotor inertia included), shape ``(..., 2, 2)``."""
    beta = np.asarray(beta, dtype=float)
    s, c = np.sin(beta), np.cos(beta)
    m11 = plant.J_M + plant.J0 + plant.m1 * plant.L0**2 + plant.m1 * plant.l1**2 * s**2
    m12 = -plant.m1 * plant.L0 * plant.l1 * c
    m22 = plant.J1 + plant.m1 * plant.l1**2 + 0.0 * s
    m11, m12, m22 = np.broadcast_arrays(m11, m12, m22)
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, m22], -1)], -2)


def coriolis_matrix(plant: Plant, beta, alpha_dot, beta_dot) -> np.ndarray:
    """Centrifugal/Coriolis matrix ``B`` of (9-1) (no friction), shape ``(..., 2, 2)``.

    With it, ``(1/2) dM/dt - B`` is skew-symmetric, the property the notes state.
    """
    beta, alpha_dot, beta_dot = np.broadcast_arrays(*(np.asarray(v, float) for v in (beta, alpha_dot, beta_dot)))
    s, c = np.sin(beta), np.cos(beta)
    ml2 = plant.m1 * plant.l1**2
    mLl = plant.m1 * plant.L0 * plant.l1
    b11 = ml2 * beta_dot * s * c
    b12 = ml2 * alpha_dot * s * c + mLl * beta_dot * s
    b21 = -ml2 * alpha_dot * s * c
    b22 = 0.0 * s
    b11, b12, b21, b22 = np.broadcast_arrays(b11, b12, b21, b22)
    return np.stack([np.stack([b11, b12], -1), np.stack([b21, b22], -1)], -2)


def physical_accelerations(plant: Plant, x, u) -> np.ndarray:
    """Accelerations of (9-3) from the physical parameters, by solving ``M q'' = rhs``.

    Independent of :func:`accelerations` on purpose: tests hold the two equal.

    Parameters
    ----------
    plant : Plant
        Floats, or arrays broadcastable with ``x[..., 0]``.
    x : array_like, shape (..., 4)
    u : array_like, shape (...)

    Returns
    -------
    ndarray, shape (..., 2)
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    beta, alpha_dot, beta_dot = x[..., 1], x[..., 2], x[..., 3]
    qd = np.stack([alpha_dot, beta_dot], axis=-1)
    M = mass_matrix(plant, beta)
    Bc = coriolis_matrix(plant, beta, alpha_dot, beta_dot)
    # (9-3): the motor (9-2) adds (C0 + k^2/R - B_M) to the arm's damping.
    arm_damping = plant.C0 + plant.k**2 / plant.R - plant.B_M
    friction = np.stack(np.broadcast_arrays(arm_damping * alpha_dot, plant.C1 * beta_dot), axis=-1)
    gravity = np.stack(np.broadcast_arrays(0.0 * beta, -plant.m1 * plant.g * plant.l1 * np.sin(beta)), axis=-1)
    drive = np.stack(np.broadcast_arrays(plant.k / plant.R * u, 0.0 * u), axis=-1)
    rhs = drive - friction - gravity - np.einsum("...ij,...j->...i", Bc, qd)
    M, rhs = np.broadcast_arrays(M, rhs[..., None])
    return np.linalg.solve(M, rhs)[..., 0]


def rho_mass_matrix(rho, beta) -> np.ndarray:
    """Normalized inertia matrix of (9-6)/(9-7), ``[[rho1 + rho3 s^2, -rho2 c], [-rho2 c, 1]]``."""
    rho = np.asarray(rho, dtype=float)
    beta = np.asarray(beta, dtype=float)
    s, c = np.sin(beta), np.cos(beta)
    m11 = rho[..., 0] + rho[..., 2] * s**2
    m12 = -rho[..., 1] * c
    m11, m12 = np.broadcast_arrays(m11, m12)
    return np.stack([np.stack([m11, m12], -1), np.stack([m12, np.ones_like(m11)], -1)], -2)

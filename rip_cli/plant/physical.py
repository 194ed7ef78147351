"""Physical rho: the unconstrained coordinates the refinement searches in, and a start moved into the set.

docs/contract.md ("Where the notes' notation needs care", physical consistency) calls
rho physical when every entry is positive and ``rho1 > rho2^2`` (a positive definite
inertia matrix). The refinement
(:mod:`rip_cli.identify.refine`) searches over ::

    rho2 = exp(theta2), rho1 = rho2^2 + exp(theta1), rho_k = exp(theta_k) (k = 3…7)

so that every iterate is a pendulum; :func:`physical_start` moves an unphysical start
(the least squares can land there) to a nearby pendulum.
"""

from __future__ import annotations

import numpy as np

from rip_cli.core.errors import InputError
from rip_cli.plant.model import consistency_problems

#: ``rho1 / rho2^2 = (J_M + J0 + m1 L0^2)(J1 + m1 l1^2) / (m1 L0 l1)^2`` is at least
#: 4/3 for a uniform rod on a massless arm (J1 = m1 l1^2 / 3), and more for any real
#: rig (3.1 QUBE, 2.6 SRV02): where an unphysical rho0 must be moved, rho1 goes
#: there, not just above rho2^2, where the inertia matrix is nearly singular and the
#: simulation stiff.
RHO1_FLOOR = 4.0 / 3.0


def rho_to_theta(rho) -> np.ndarray:
    """Unconstrained coordinates of a physical ``rho``.

    Parameters
    ----------
    rho : array_like, shape (..., 7)
        Must satisfy ``rho1 > rho2^2`` and ``rho2…rho7 > 0``.

    Returns
    -------
    ndarray, shape (..., 7)
        ``[log(rho1 - rho2^2), log rho2, …, log rho7]``.
    """
    rho = np.asarray(rho, dtype=float)
    theta = np.empty_like(rho)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta[..., 0] = np.log(rho[..., 0] - rho[..., 1] ** 2)
        theta[..., 1:] = np.log(rho[..., 1:])
    return theta


def theta_to_rho(theta) -> np.ndarray:
    """Inverse of :func:`rho_to_theta`; any finite ``theta`` (..., 7) gives a physical rho."""
    theta = np.asarray(theta, dtype=float)
    with np.errstate(over="ignore"):
        rho = np.exp(theta)
        rho[..., 0] = rho[..., 1] ** 2 + rho[..., 0]
    return rho


def theta_jacobian(theta) -> np.ndarray:
    """``d rho / d theta`` at ``theta`` (7,), shape (7, 7), for the delta method."""
    theta = np.asarray(theta, dtype=float).reshape(7)
    e = np.exp(theta)
    G = np.diag(e)
    G[0, 1] = 2.0 * e[1] ** 2
    return G


def physical_start(rho0) -> tuple[np.ndarray, list[str]]:
    """A physical starting point near ``rho0`` and notes on what had to change.

    The least squares can land outside the physical set (the bias this refinement is
    there to remove); the fit then starts from the nearest sensible pendulum: entries
    that are not positive are raised to 1 % of their magnitude (or of rho's scale), and
    ``rho1`` to :data:`RHO1_FLOOR` ``* rho2^2``.

    Raises
    ------
    InputError
        ``rho0`` is not 7 finite numbers.
    """
    rho = np.asarray(rho0, dtype=float)
    if rho.shape != (7,) or not np.all(np.isfinite(rho)):
        raise InputError(f"the starting rho must be 7 finite numbers, got {np.array2string(np.asarray(rho0))}")
    problems = consistency_problems(rho)
    if not problems:
        return rho.copy(), []
    start = rho.copy()
    scale = float(np.max(np.abs(rho))) or 1.0
    for k in range(1, 7):
        if not start[k] > 0:
            start[k] = 0.01 * (abs(start[k]) or 0.01 * scale)
    if not start[0] > start[1] ** 2:
        start[0] = RHO1_FLOOR * start[1] ** 2
    notes = [f"the starting rho was not physical ({p}); the fit started from a projected rho" for p in problems]
    return start, notes

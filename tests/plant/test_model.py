"""Exact identities of the model: (9-3) from physical parameters equals (9-6)/(9-7) in rho."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.loop.closed_loop import open_loop
from rip_cli.plant.model import accelerations, consistency_problems, rho_accelerations
from tests.plant.physical_form import coriolis_matrix, mass_matrix, physical_accelerations, rho_mass_matrix

finite = dict(allow_nan=False, allow_infinity=False)


def random_states(rng, n):
    x = np.empty((n, 4))
    x[:, 0] = rng.uniform(-10, 10, n)
    x[:, 1] = rng.uniform(-2 * np.pi, 2 * np.pi, n)
    x[:, 2:] = rng.normal(0, 8, (n, 2))
    return x


def test_rho_form_equals_physical_form_at_random_states(qube_rig, srv02_rig, rng):
    for rig in (qube_rig, srv02_rig):
        x = random_states(rng, 500)
        u = rng.uniform(-10, 10, 500)
        np.testing.assert_allclose(
            accelerations(rig.plant.rho(), x, u), physical_accelerations(rig.plant, x, u), rtol=1e-10, atol=1e-9
        )


@settings(max_examples=80, deadline=None)
@given(
    beta=st.floats(-10, 10, **finite),
    ad=st.floats(-50, 50, **finite),
    bd=st.floats(-50, 50, **finite),
    u=st.floats(-12, 12, **finite),
    scale=st.floats(0.5, 2.0, **finite),
)
def test_rho_form_equals_physical_form_property(qube_rig, beta, ad, bd, u, scale):
    plant = qube_rig.plant.scaled({"m1": scale, "C1": scale, "B_M": 1.0})
    x = np.array([0.3, beta, ad, bd])
    np.testing.assert_allclose(
        accelerations(plant.rho(), x, u), physical_accelerations(plant, x, u), rtol=1e-9, atol=1e-8
    )


def test_batches_of_plants_and_states(qube_rig, rng):
    n = 64
    factors = {key: rng.uniform(0.7, 1.3, n) for key in ("J0", "J1", "m1", "L0", "l1", "C0", "C1", "k", "R")}
    plants = qube_rig.plant.scaled(factors)
    x = random_states(rng, n)
    u = rng.uniform(-5, 5, n)
    batch = accelerations(plants.rho(), x, u)
    assert batch.shape == (n, 2)
    np.testing.assert_allclose(batch, physical_accelerations(plants, x, u), rtol=1e-10, atol=1e-9)
    for i in range(0, n, 16):
        one = qube_rig.plant.scaled({k: v[i] for k, v in factors.items()})
        np.testing.assert_allclose(batch[i], accelerations(one.rho(), x[i], u[i]), rtol=1e-12)
    # Trajectory-shaped input: (n_samples, n_plants, 4).
    xx = np.broadcast_to(x, (3, n, 4))
    assert accelerations(plants.rho(), xx, u).shape == (3, n, 2)


def test_scalar_path_matches_array_path(qube_rig, rng):
    rho = qube_rig.plant.rho()
    x = random_states(rng, 20)
    u = rng.uniform(-5, 5, 20)
    for xi, ui in zip(x, u):
        scalar = rho_accelerations(tuple(rho), xi[1], xi[2], xi[3], ui, math.sin, math.cos)
        np.testing.assert_allclose(scalar, accelerations(rho, xi, ui), rtol=1e-13)


def test_mass_matrix_symmetric_positive_definite(qube_rig, srv02_rig, rng):
    for rig in (qube_rig, srv02_rig):
        beta = rng.uniform(-np.pi, np.pi, 1000)
        M = mass_matrix(rig.plant, beta)
        np.testing.assert_array_equal(M, np.swapaxes(M, -1, -2))
        assert np.all(np.linalg.eigvalsh(M) > 0)
        # The normalized matrix of (9-6)/(9-7) is M scaled by 1/(J1 + phi3).
        scale = rig.plant.J1 + rig.plant.phi()[2]
        np.testing.assert_allclose(rho_mass_matrix(rig.plant.rho(), beta), M / scale, rtol=1e-13)


def test_half_mdot_minus_b_is_skew_along_trajectories(qube_rig, rng):
    """(1/2) dM/dt - B is skew-symmetric along real trajectories (dM/dt by differences)."""
    rho = qube_rig.plant.rho()
    dt = 1e-4
    for _trial in range(3):
        x0 = random_states(rng, 1)[0] * [1, 1, 0.2, 0.2]
        # A smooth input: a new random value every step would make the third derivative of
        # beta impulsive and the central difference of M only first-order accurate.
        v = 3.0 * np.sin(2 * np.pi * rng.uniform(0.5, 3) * np.arange(2000) * dt)
        x = open_loop(rho, x0, v, dt, 1)
        M = mass_matrix(qube_rig.plant, x[:, 1])
        Mdot = (M[2:] - M[:-2]) / (2 * dt)
        mid = x[1:-1]
        B = coriolis_matrix(qube_rig.plant, mid[:, 1], mid[:, 2], mid[:, 3])
        S = 0.5 * Mdot - B
        scale = np.abs(B).max()
        np.testing.assert_allclose(S + np.swapaxes(S, -1, -2), 0.0, atol=1e-5 * scale)
        z = rng.normal(size=(S.shape[0], 2))
        z /= np.linalg.norm(z, axis=1, keepdims=True)
        np.testing.assert_allclose(np.einsum("ni,nij,nj->n", z, S, z), 0.0, atol=1e-5 * scale)


def test_energy_is_conserved_without_friction_and_input(qube_rig):
    """With C0 = C1 = 0, k^2/R cancelled by B_M, and u = 0, kinetic + potential energy is constant."""
    p = qube_rig.plant
    frictionless = p.scaled({"C0": 0.0, "C1": 0.0}).__class__(**{**p.as_dict(), "C0": 0.0, "C1": 0.0, "B_M": p.k**2 / p.R})
    rho = frictionless.rho()
    assert rho[3] == pytest.approx(0.0, abs=1e-15) and rho[4] == 0.0
    x = open_loop(rho, [0.0, 0.3, 0.0, 0.0], np.zeros(5000), 1e-3, 2)
    Mn = rho_mass_matrix(rho, x[:, 1])
    qd = x[:, 2:]
    energy = 0.5 * np.einsum("ni,nij,nj->n", qd, Mn, qd) + rho[6] * np.cos(x[:, 1])
    assert np.ptp(x[:, 1]) > 5  # it fell and swung through the bottom
    assert np.ptp(energy) < 1e-7 * rho[6]


def test_consistency_of_shipped_rigs(qube_rig, srv02_rig):
    assert consistency_problems(qube_rig.plant.rho()) == []
    assert consistency_problems(srv02_rig.plant.rho()) == []


@pytest.mark.parametrize(
    "index, value, message",
    [
        (0, 0.5, "rho1 = 0.5 is not above rho2^2"),
        (1, -0.9, "rho2 = -0.9 is not positive: the pendulum angle counts the other way round"),
        (2, -0.1, "rho3 = -0.1 is negative"),
        (3, -1.0, "rho4 = -1 is not positive"),
        (4, 0.0, "rho5 = 0 is not positive"),
        (5, -2.0, "rho6 = -2 is not positive"),
        (6, -100.0, "rho7 = -100 is not positive"),
        (1, float("nan"), "non-finite"),
    ],
)
def test_consistency_problems_named(qube_rig, index, value, message):
    rho = qube_rig.plant.rho().copy()
    rho[index] = value
    problems = consistency_problems(rho)
    assert any(message in p for p in problems), problems


@settings(max_examples=100, deadline=None)
@given(r1=st.floats(0.01, 10, **finite), r2=st.floats(0, 3, **finite), r3=st.floats(0, 2, **finite),
       beta=st.floats(-np.pi, np.pi, **finite))
def test_rho1_above_rho2_squared_is_positive_definiteness(r1, r2, r3, beta):
    """docs/contract.md: the normalized inertia matrix is PD for all beta exactly when rho1 > rho2^2."""
    rho = np.array([r1, r2, r3, 1, 1, 1, 1.0])
    eig = np.linalg.eigvalsh(rho_mass_matrix(rho, beta))
    if r1 > r2**2 * (1 + 1e-9):
        assert eig.min() > 0
    # At beta = 0 the determinant is rho1 - rho2^2, so PD at all beta implies rho1 > rho2^2.
    det0 = np.linalg.det(rho_mass_matrix(rho, 0.0))
    assert det0 == pytest.approx(r1 - r2**2, abs=1e-9)

"""The linear model (9-14)…(9-18): Jacobians of both nonlinear forms, ZOH, delay states, `rip linearize`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.artefacts.linear import load_linear
from rip_cli.artefacts.store import save_artefact
from rip_cli.core.errors import InputError
from rip_cli.plant import linearize as lin
from rip_cli.plant.model import accelerations
from tests.conftest import QUBE, SRV02
from tests.plant.physical_form import physical_accelerations


def numeric_jacobian(f, h=1e-6):
    """Central-difference Jacobian of ``f(x (4,), u) -> (2,)`` at the upright rest."""
    J = np.zeros((2, 5))
    for i in range(5):
        e = np.zeros(5)
        e[i] = h
        J[:, i] = (np.asarray(f(e[:4], e[4])) - np.asarray(f(-e[:4], -e[4]))) / (2 * h)
    return J[:, :4], J[:, 4:]


def test_sigmas_are_the_ratios_of_9_14():
    rho = np.array([3.0, 0.9, 0.7, 9.0, 0.4, 36.0, 110.0])
    assert lin.sigmas(rho) == {"sigma2": 0.9 / 3.0, "sigma3": 9.0 / 3.0, "sigma4": 36.0 / 3.0}


def test_state_matrices_closed_form_of_9_17():
    # (9-17) written out with M^-1 = [[1, sigma2], [rho2, 1]] / det, det = 1 - sigma2 rho2, and
    # the "rho1, rho2, rho3" of (9-15) read as rho2, rho5, rho7.
    r1, r2, r3, r4, r5, r6, r7 = 3.05, 0.988, 0.75, 9.09, 0.376, 37.6, 114.1
    s2, s3, s4 = r2 / r1, r4 / r1, r6 / r1
    det = 1 - s2 * r2
    A, B = lin.state_matrices([r1, r2, r3, r4, r5, r6, r7])
    expected_A = np.array(
        [
            [0, 0, 1, 0],
            [0, 0, 0, 1],
            [0, s2 * r7 / det, -s3 / det, -s2 * r5 / det],
            [0, r7 / det, -r2 * s3 / det, -r5 / det],
        ]
    )
    np.testing.assert_allclose(A, expected_A, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(B[:, 0], [0, 0, s4 / det, r2 * s4 / det], rtol=1e-13)
    assert A[2, 0] == 0 and A[3, 0] == 0  # a31 = a41 = 0
    assert B.shape == (4, 1) and A.shape == (4, 4)


@pytest.mark.parametrize("rig_path", [QUBE, SRV02])
def test_A_B_equal_jacobian_of_physical_model_9_3(rig_path):
    """The exact cross-check of docs/contract.md: (9-18) from rho of (9-4) is the Jacobian of (9-3)
    from the physical parameters."""
    from rip_cli.plant.rig import load_rig

    plant = load_rig(rig_path).plant
    A, B = lin.state_matrices(plant.rho())
    Ja, Jb = numeric_jacobian(lambda x, u: physical_accelerations(plant, x, u))
    np.testing.assert_allclose(A[2:], Ja, rtol=1e-7, atol=1e-7 * np.abs(A).max())
    np.testing.assert_allclose(B[2:], Jb, rtol=1e-7)
    np.testing.assert_array_equal(A[:2], [[0, 0, 1, 0], [0, 0, 0, 1]])


@settings(max_examples=40, deadline=None)
@given(
    base=st.tuples(
        st.floats(1.5, 6.0), st.floats(0.2, 1.1), st.floats(0.0, 2.0), st.floats(0.1, 20.0),
        st.floats(0.01, 2.0), st.floats(5.0, 60.0), st.floats(20.0, 200.0),
    )
)
def test_A_B_equal_jacobian_of_rho_model(base):
    """A and B are the Jacobian of the nonlinear (9-6)/(9-7) at the upright, for any physical rho."""
    rho = np.array(base)
    if rho[0] <= 1.05 * rho[1] ** 2:
        rho[0] = 1.5 * rho[1] ** 2 + 0.1
    A, B = lin.state_matrices(rho)
    Ja, Jb = numeric_jacobian(lambda x, u: accelerations(rho, x, u))
    np.testing.assert_allclose(A[2:], Ja, rtol=1e-6, atol=1e-7 * np.abs(A).max())
    np.testing.assert_allclose(B[2:], Jb, rtol=1e-6, atol=1e-9)


def test_singular_or_malformed_rho_is_an_input_error():
    with pytest.raises(InputError, match="singular"):
        lin.state_matrices([1.0, 1.0, 0.5, 1, 1, 1, 1])
    with pytest.raises(InputError, match=r"shape \(6,\)"):
        lin.state_matrices([1.0] * 6)
    with pytest.raises(InputError, match="rho1"):
        lin.sigmas([0.0, 0.5, 0.5, 1, 1, 1, 1])


def test_check_system_names_the_matrix():
    with pytest.raises(InputError, match="matrix B has 3 rows; expected 4"):
        lin.check_system(np.eye(4), np.ones((3, 1)))
    with pytest.raises(InputError, match="matrix A"):
        lin.check_system(np.ones((4, 3)), np.ones((4, 1)))


def test_zoh_matches_python_control_and_the_simulator(qube_rig):
    import control

    from rip_cli.loop.closed_loop import open_loop

    rho = qube_rig.plant.rho()
    A, B = lin.state_matrices(rho)
    dt = 0.002
    Ad, Bd = lin.discretize(A, B, dt)
    ref = control.c2d(control.ss(A, B, np.eye(4), 0), dt, "zoh")
    np.testing.assert_allclose(Ad, ref.A, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Bd, ref.B, rtol=1e-12, atol=1e-15)
    # One sample of the nonlinear simulator with the voltage held: x1 = Ad x0 + Bd u to
    # first order in the amplitude, the same hold convention as the simulator's.
    rng = np.random.default_rng(1)
    eps = 1e-6
    x0 = eps * rng.normal(size=(5, 4))
    u = eps * rng.normal(size=5)
    x1 = open_loop(rho, x0, u[None, :], dt, substeps=8)[1]
    predicted = x0 @ Ad.T + u[:, None] * Bd[:, 0]
    np.testing.assert_allclose(x1, predicted, rtol=0, atol=1e-9 * eps)


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_states_replay_a_delayed_input(delay):
    A, B = lin.state_matrices([3.05, 0.988, 0.75, 9.09, 0.376, 37.6, 114.1])
    Ad_aug, Bd_aug = lin.discretize(A, B, 0.01, delay=delay)
    Ad, Bd = lin.discretize(A, B, 0.01)
    assert Ad_aug.shape == (4 + delay, 4 + delay) and Bd_aug.shape == (4 + delay, 1)
    np.testing.assert_array_equal(Ad_aug[:4, :4], Ad)
    rng = np.random.default_rng(delay)
    u = rng.normal(size=30)
    z = np.zeros(4 + delay)
    x = np.zeros(4)
    for k in range(30):
        z = Ad_aug @ z + Bd_aug[:, 0] * u[k]
        x = Ad @ x + Bd[:, 0] * (u[k - delay] if k >= delay else 0.0)
        np.testing.assert_allclose(z[:4], x, rtol=1e-12, atol=1e-14)


def test_controllability_rank_and_an_uncoupled_pendulum():
    A, B = lin.state_matrices([3.05, 0.988, 0.75, 9.09, 0.376, 37.6, 114.1])
    rank, cond = lin.controllability(A, B)
    assert rank == 4 and 1 < cond < 1e6
    # rho2 = 0: the arm no longer moves the pendulum, whose modes the voltage cannot reach.
    model = lin.linearize([3.05, 0.0, 0.75, 9.09, 0.376, 37.6, 114.1])
    assert model.controllability()[0] == 2
    assert model.to_dict()["controllable"] is False


def test_linear_model_dict_and_artefact_round_trip(tmp_path, srv02_rig):
    model = lin.linearize(srv02_rig.plant.rho(), dt=0.002, delay=1)
    d = model.to_dict()
    assert set(d["sigma"]) == {"sigma2", "sigma3", "sigma4"}
    assert np.array(d["A"]).shape == (4, 4) and np.array(d["B"]).shape == (4, 1)
    assert all(len(pair) == 2 for pair in d["eigenvalues"]) and d["controllable"] is True
    assert d["discrete"]["delay"] == 1 and np.array(d["discrete"]["Ad_aug"]).shape == (5, 5)
    json.dumps(d, allow_nan=False)
    path = tmp_path / "lin.npz"
    save_artefact(path, "rip.linear/1", model.arrays(), {})
    artefact = load_linear(path)
    again = lin.LinearModel.from_artefact(artefact)
    np.testing.assert_array_equal(again.A, model.A)
    np.testing.assert_array_equal(again.Ad, model.Ad)
    assert again.dt == 0.002 and again.delay == 1
    np.testing.assert_array_equal(again.augmented[0], artefact.artefact["Ad_aug"])


# --------------------------------------------------------------------------------------
# rip linearize

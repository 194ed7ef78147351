"""State feedback: gains against python-control, margins against python-control and the
eigenvalues they predict, delay states, the C header, and `rip design` / `rip show`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.control import design as D
from rip_cli.control.stability import pole_damping
from rip_cli.core.errors import DesignError, InputError
from rip_cli.plant import linearize as lin
from tests.conftest import QUBE, SRV02

DT = 0.002
Q = np.diag(D.DEFAULT_Q)
R = np.eye(1)


@pytest.fixture(scope="module")
def plants():
    from rip_cli.plant.rig import load_rig

    return {name: lin.state_matrices(load_rig(path).plant.rho()) for name, path in (("qube", QUBE), ("srv02", SRV02))}


@pytest.fixture(scope="module")
def control():
    return pytest.importorskip("control")


# --------------------------------------------------------------------------------------
# Gains against python-control


@pytest.mark.parametrize("name", ["qube", "srv02"])
def test_lqr_and_dlqr_equal_python_control(plants, control, name):
    A, B = plants[name]
    design = D.lqr(A, B, Q, R)
    K_ref, _, poles_ref = control.lqr(A, B, Q, R)
    np.testing.assert_allclose(design.K, K_ref, rtol=1e-9)
    np.testing.assert_allclose(np.sort_complex(design.closed_loop_poles), np.sort_complex(poles_ref), rtol=1e-8)
    assert design.K.shape == (1, 4) and design.method == "lqr" and design.dt == 0.0

    Ad, Bd = lin.zoh(A, B, DT)
    discrete = D.dlqr(Ad, Bd, Q, R, dt=DT)
    Kd_ref, _, _ = control.dlqr(Ad, Bd, Q, R)
    np.testing.assert_allclose(discrete.K, Kd_ref, rtol=1e-9)
    assert discrete.method == "dlqr" and discrete.dt == DT
    assert np.all(np.abs(discrete.closed_loop_poles) < 1)
    # At 500 Hz the DLQR gain is close to the continuous one.
    np.testing.assert_allclose(discrete.K, design.K, rtol=0.05)


@pytest.mark.parametrize("name", ["qube", "srv02"])
def test_place_equals_python_control(plants, control, name):
    A, B = plants[name]
    distinct = [-3 + 2j, -3 - 2j, -10, -20]
    np.testing.assert_allclose(D.place(A, B, distinct).K, control.place(A, B, distinct), rtol=1e-9)
    repeated = [-5, -5, -5, -5]
    with pytest.raises(ValueError, match="repeated more than rank"):  # why we use Ackermann
        control.place(A, B, repeated)
    design = D.place(A, B, repeated)
    np.testing.assert_allclose(design.K[0], np.ravel(control.acker(A, B, repeated)), rtol=1e-9)
    np.testing.assert_allclose(np.poly(A - B @ design.K), np.poly(repeated), rtol=1e-10)


@st.composite
def pole_sets(draw):
    """Four poles: 0, 1 or 2 conjugate pairs, the rest real; optionally all repeats of the first."""
    re = st.floats(-60.0, -0.5)
    pairs = draw(st.integers(0, 2))
    poles = []
    for _ in range(pairs):
        pole = complex(draw(re), draw(st.floats(0.1, 40.0)))
        poles += [pole, pole.conjugate()]
    poles += [complex(draw(re)) for _ in range(4 - 2 * pairs)]
    if draw(st.booleans()):  # repeated poles, which control.place refuses
        poles = poles[:2] * 2 if pairs else [poles[0]] * 4
    return poles


@settings(max_examples=60, deadline=None)
@given(poles=pole_sets())
def test_ackermann_places_random_pole_sets(plants, poles):
    A, B = plants["qube"]
    K = D.ackermann(A, B, poles)
    # Compare characteristic polynomials: repeated poles make the eigenvalues themselves
    # ill-conditioned, the polynomial is not.
    want = np.poly(poles).real
    got = np.poly(A - B @ K).real
    np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-9 * np.abs(want).max())


def test_place_in_the_z_plane(plants):
    A, B = plants["srv02"]
    Ad, Bd = lin.zoh(A, B, DT)
    s = np.array([-4 + 3j, -4 - 3j, -15, -15])
    z = np.exp(s * DT)
    design = D.place(Ad, Bd, z, dt=DT)
    np.testing.assert_allclose(np.poly(Ad - Bd @ design.K), np.poly(z).real, atol=1e-9)
    assert design.method == "place-discrete"


# --------------------------------------------------------------------------------------
# Margins


@pytest.mark.parametrize("name", ["qube", "srv02"])
def test_continuous_margins_equal_python_control(plants, control, name):
    A, B = plants[name]
    design = D.lqr(A, B, Q, R)
    m = design.margins
    loop = control.ss(A, B, design.K, 0)
    gm, pm, _, _, wgc, _ = control.stability_margins(loop, returnall=True)
    assert m.gain_lower == pytest.approx(min(gm), rel=1e-6)
    assert m.phase == pytest.approx(min(pm), rel=1e-6) and m.phase_frequency == pytest.approx(wgc[0], rel=1e-6)
    dm, dgm, dpm = control.disk_margins(loop, np.logspace(-2, 3, 20000))
    assert m.disk == pytest.approx(dm, rel=1e-6)
    assert 20 * math.log10(m.disk_gain[1]) == pytest.approx(dgm, rel=1e-5)
    assert m.disk_phase == pytest.approx(dpm, rel=1e-5)
    # LQR's guarantees at the plant input: gain margin [1/2, inf), phase margin >= 60 deg.
    assert m.gain_lower <= 0.5 and math.isinf(m.gain_upper) and m.phase >= 60.0
    assert m.delay == pytest.approx(math.radians(m.phase) / m.phase_frequency, rel=1e-9)


def _spectral_radius(Aa, Ba, Ka, k):
    return np.abs(np.linalg.eigvals(Aa - k * Ba @ Ka)).max()


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_discrete_margins_are_where_the_eigenvalues_say(plants, control, delay):
    A, B = plants["qube"]
    Ad, Bd = lin.zoh(A, B, DT)
    design = D.dlqr(Ad, Bd, Q, R, dt=DT, delay=delay)
    assert design.K.shape == (1, 4) and len(design.closed_loop_poles) == 4 + delay
    Aa, Ba = lin.augment_delay(Ad, Bd, delay)
    Ka = np.hstack([design.K, np.zeros((1, delay))])
    np.testing.assert_allclose(
        np.sort_complex(design.closed_loop_poles), np.sort_complex(np.linalg.eigvals(Aa - Ba @ Ka)), atol=1e-12
    )
    m = design.margins
    # The gain interval: stable just inside both ends, unstable just outside.
    for k, inside in ((m.gain_lower, 1.0001), (m.gain_upper, 0.9999)):
        assert _spectral_radius(Aa, Ba, Ka, k * inside) < 1 < _spectral_radius(Aa, Ba, Ka, k / inside)
    # The phase margin is the rotation of L that reaches -1 at the gain crossover.
    z = np.exp(1j * m.phase_frequency * DT)
    L = (Ka @ np.linalg.solve(z * np.eye(4 + delay) - Aa, Ba))[0, 0]
    assert abs(L) == pytest.approx(1.0, abs=1e-9)
    assert m.phase == pytest.approx(abs(math.degrees(np.angle(-L))), abs=1e-6)
    dm, _, dpm = control.disk_margins(control.ss(Aa, Ba, Ka, 0, DT), np.linspace(1e-3, math.pi / DT, 15000))
    assert m.disk == pytest.approx(dm, rel=1e-5) and m.disk_phase == pytest.approx(dpm, rel=1e-4)


def test_delay_margin_predicts_the_delay_that_destabilises(plants):
    A, B = plants["qube"]
    Ad, Bd = lin.zoh(A, B, DT)
    margin = D.dlqr(Ad, Bd, Q, R, dt=DT).margins.delay
    critical = math.ceil(margin / DT)
    assert D.dlqr(Ad, Bd, Q, R, dt=DT, delay=critical - 1).loop.stable
    with pytest.raises(DesignError, match=f"{critical}-sample input delay included"):
        D.dlqr(Ad, Bd, Q, R, dt=DT, delay=critical)


def test_pole_damping_continuous_and_discrete():
    zeta, wn = pole_damping([-3 + 4j, -2])
    np.testing.assert_allclose(zeta, [0.6, 1.0])
    np.testing.assert_allclose(wn, [5.0, 2.0])
    zeta_d, wn_d = pole_damping(np.exp(np.array([-3 + 4j, -2]) * DT), DT)
    np.testing.assert_allclose(zeta_d, [0.6, 1.0], rtol=1e-12)
    np.testing.assert_allclose(wn_d, [5.0, 2.0], rtol=1e-12)


# --------------------------------------------------------------------------------------
# Refusals


def test_uncontrollable_and_unstable_designs_are_design_errors(plants):
    model = lin.linearize([3.05, 0.0, 0.75, 9.09, 0.376, 37.6, 114.1])
    with pytest.raises(DesignError, match="not controllable.*rank 2 of 4"):
        D.lqr(model.A, model.B, Q, R)
    A, B = plants["qube"]
    with pytest.raises(DesignError, match="pole 1\\+0j is not in the open left half-plane"):
        D.place(A, B, [1, -2, -3, -4])
    with pytest.raises(DesignError, match="q1 = 0"):
        D.lqr(A, B, np.diag([0.0, 1.0, 0.0, 0.0]), R)


def test_bad_weights_and_poles_are_input_errors(plants):
    A, B = plants["qube"]
    with pytest.raises(InputError, match=r"matrix Q has shape \(3, 3\)"):
        D.lqr(A, B, np.diag([1.0, 1.0, 1.0]), R)
    with pytest.raises(InputError, match=r"matrix R must be positive \(it weights the voltage\), got -1"):
        D.lqr(A, B, Q, -1.0)
    with pytest.raises(InputError, match="not positive semi-definite"):
        D.lqr(A, B, np.diag([1.0, -1.0, 0.0, 0.0]), R)
    with pytest.raises(InputError, match="no conjugate partner"):
        D.place(A, B, [-3 + 2j, -1, -2, -4])
    with pytest.raises(InputError, match="3 poles given; expected 4"):
        D.place(A, B, [-1, -2, -3])
    with pytest.raises(InputError, match="matrix B has 3 rows; expected 4"):
        D.lqr(A, B[:3], Q, R)


# --------------------------------------------------------------------------------------
# rip design / rip show


def test_poles_too_fast_for_the_numerics_are_refused(plants):
    A, B = plants["qube"]
    with pytest.raises(DesignError, match="cannot be placed accurately"):
        D.place(A, B, [-1e4, -2e4, -3e4, -4e4])

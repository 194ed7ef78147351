"""The simulator: accuracy against DOP853, the batch path, actuator, encoders, excitations."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from rip_cli.core.errors import InputError
from rip_cli.loop.closed_loop import open_loop
from rip_cli.loop.integrate import default_substeps, quantize
from rip_cli.loop.simulate import (
    EXCITATIONS,
    excitation,
    read_excitation,
    simulate_rig,
)
from rip_cli.plant.model import accelerations


def dop853(rho, x0, t_eval, u=lambda t: 0.0):
    def rhs(t, x):
        return np.concatenate([x[2:], accelerations(rho, x, u(t))])

    sol = solve_ivp(rhs, (t_eval[0], t_eval[-1]), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval)
    return sol.y.T


def test_default_substeps_keep_step_at_most_1ms():
    assert default_substeps(0.001) == 1
    assert default_substeps(0.002) == 2
    assert default_substeps(0.0025) == 3
    assert default_substeps(1e-4) == 1


def test_rk4_matches_dop853_over_10s_of_large_swings(qube_rig):
    """Accuracy: 1e-6 rad over 10 s of full swings, at the default substeps, 1 kHz."""
    rho = qube_rig.plant.rho()
    dt = 1e-3
    x0 = np.array([0.0, 0.05, 0.0, 0.0])  # falls from near upright, swings through the bottom
    t = np.arange(10001) * dt
    ours = open_loop(rho, x0, np.zeros(10000), dt, default_substeps(dt))
    ref = dop853(rho, x0, t)
    assert np.ptp(ref[:, 1]) > 5.0 and np.abs(ref[:, 3]).max() > 15  # really large swings
    assert np.abs(ours[:, :2] - ref[:, :2]).max() < 1e-6


def test_rk4_with_held_input_matches_dop853_per_sample(qube_rig, rng):
    rho = qube_rig.plant.rho()
    dt = 2e-3
    v = rng.uniform(-6, 6, 500)
    x0 = np.array([0.0, np.pi - 1.0, 0.0, 0.0])
    ours = open_loop(rho, x0, v, dt, default_substeps(dt))
    x = x0.copy()
    worst = 0.0
    for k, u in enumerate(v):
        sol = solve_ivp(lambda t, s: np.concatenate([s[2:], accelerations(rho, s, u)]), (0, dt), x,
                        method="DOP853", rtol=1e-12, atol=1e-12)
        x = sol.y[:, -1]
        worst = max(worst, np.abs(x[:2] - ours[k + 1, :2]).max())
    assert worst < 1e-6


def test_rk4_is_fourth_order(qube_rig):
    rho = qube_rig.plant.rho()
    x0 = [0.0, 0.5, 1.0, -2.0]
    v = np.full(50, 2.0)
    ref = open_loop(rho, x0, v, 0.01, 256)
    errors = [np.abs(open_loop(rho, x0, v, 0.01, sub) - ref).max() for sub in (2, 4, 8)]
    # Halving the step divides the global error by 2^4.
    assert 13 < errors[0] / errors[1] < 18
    assert 13 < errors[1] / errors[2] < 18


def test_batch_equals_single_runs(qube_rig, srv02_rig, rng):
    rho = np.stack([qube_rig.plant.rho(), srv02_rig.plant.rho(), qube_rig.plant.scaled({"m1": 1.2}).rho()])
    x0 = np.array([[0, np.pi, 0, 0], [0.1, 0.2, 0, 1], [0, -0.5, 2, 0]], dtype=float)
    v = rng.uniform(-4, 4, (300, 3))
    batch = open_loop(rho, x0, v, 2e-3, 2)
    assert batch.shape == (301, 3, 4)
    for i in range(3):
        np.testing.assert_allclose(batch[:, i], open_loop(rho[i], x0[i], v[:, i], 2e-3, 2), rtol=1e-12, atol=1e-12)
    shared = open_loop(rho[0], x0[:1], v[:, 0], 2e-3, 2)
    np.testing.assert_allclose(shared[:, 0], batch[:, 0], rtol=1e-12, atol=1e-12)


def test_quantize_to_whole_counts():
    step = 2 * np.pi / 2048
    angle = np.linspace(-7, 7, 1001)
    q = quantize(angle, step)
    np.testing.assert_allclose(q / step, np.round(q / step), atol=1e-9)
    assert np.abs(q - angle).max() <= step / 2 + 1e-12
    assert quantize(angle, None) is angle


@pytest.mark.parametrize("kind", EXCITATIONS)
def test_excitations(kind):
    n, dt = 5000, 2e-3
    v = excitation(kind, n, dt, 3.0, seed=1)
    assert v.shape == (n,)
    assert np.all(np.isfinite(v))
    assert np.abs(v).max() <= 3.0 + 1e-12
    if kind != "zero":
        assert np.abs(v).max() > 2.9
    np.testing.assert_array_equal(v, excitation(kind, n, dt, 3.0, seed=1))
    if kind in ("multisine", "prbs"):
        assert not np.array_equal(v, excitation(kind, n, dt, 3.0, seed=2))


def test_multisine_stays_in_band():
    n, dt = 10000, 1e-3
    v = excitation("multisine", n, dt, 1.0, seed=3, band=(0.5, 4.0))
    spectrum = np.abs(np.fft.rfft(v)) ** 2
    f = np.fft.rfftfreq(n, dt)
    inside = (f >= 0.5 - 1e-9) & (f <= 4.0 + 1e-9)
    assert spectrum[inside].sum() > 0.999 * spectrum.sum()


def test_unknown_excitation():
    with pytest.raises(InputError, match="unknown excitation 'sine'"):
        excitation("sine", 10, 1e-3, 1.0)


def test_simulated_log_is_quantized_and_saturated(qube_rig):
    sim = simulate_rig(qube_rig, 2.0, v=np.full(1000, 25.0), excitation_name="step")
    steps = 2 * np.pi / 2048
    np.testing.assert_allclose(sim.alpha / steps, np.round(sim.alpha / steps), atol=1e-9)
    np.testing.assert_allclose(sim.beta / steps, np.round(sim.beta / steps), atol=1e-9)
    assert sim.v.max() == 10.0 and sim.saturated.all()
    assert sim.to_dict()["saturation_fraction"] == 1.0
    assert sim.t.size == 1000 and sim.t[1] == pytest.approx(0.002)


def test_delay_shifts_the_input(qube_rig):
    from dataclasses import replace

    v = excitation("prbs", 500, 0.002, 2.0, seed=4)
    plain = simulate_rig(qube_rig, 1.0, v=v, quantized=False)
    delayed_rig = replace(qube_rig, actuator=replace(qube_rig.actuator, delay=2))
    delayed = simulate_rig(delayed_rig, 1.0, v=v, quantized=False)
    np.testing.assert_array_equal(delayed.v, plain.v)  # the log holds the command
    shifted = simulate_rig(qube_rig, 1.0, v=np.concatenate([[0, 0], v[:-2]]), quantized=False)
    np.testing.assert_allclose(delayed.alpha, shifted.alpha, atol=1e-14)
    assert np.abs(delayed.alpha - plain.alpha).max() > 1e-4


def test_noise_is_seeded(qube_rig):
    v = np.zeros(200)
    a = simulate_rig(qube_rig, 0.4, v=v, noise_std=0.01, seed=5, quantized=False)
    b = simulate_rig(qube_rig, 0.4, v=v, noise_std=0.01, seed=5, quantized=False)
    c = simulate_rig(qube_rig, 0.4, v=v, noise_std=0.01, seed=6, quantized=False)
    np.testing.assert_array_equal(a.beta, b.beta)
    assert not np.array_equal(a.beta, c.beta)
    assert 0.005 < np.std(a.beta - np.pi) < 0.02


@pytest.mark.parametrize("duration", [0.0, -1.0, float("nan"), float("inf"), 0.001])
def test_nonsense_durations(qube_rig, duration):
    with pytest.raises(InputError, match="duration"):
        simulate_rig(qube_rig, duration, v=np.zeros(10))


def test_replay_is_zero_order_hold():
    data = b"t,v\n0,1\n0.01,2\n0.02,-3\n"
    v = read_excitation(data, "replay.csv", 15, 0.002)
    np.testing.assert_array_equal(v, [1] * 5 + [2] * 5 + [-3] * 5)


@pytest.mark.parametrize(
    "data, message",
    [
        (b"t,u\n0,1\n1,2\n", "missing column 'v'"),
        (b"t,v\n0,1\n1,abc\n", "column 'v', row 3 holds 'abc'"),
        (b"t,v\n0,1\n1,nan\n", "column 'v', row 3"),
        (b"t,v\n0,1\n0,2\n", "time repeats"),
        (b"", "is empty"),
    ],
)
def test_replay_errors(data, message):
    with pytest.raises(InputError, match=message):
        read_excitation(data, "replay.csv", 10, 0.002)


@settings(max_examples=25, deadline=None)
@given(beta0=st.floats(-3.0, 3.0), amp=st.floats(0, 12), seed=st.integers(0, 100))
def test_simulation_stays_finite_and_bounded(qube_rig, beta0, amp, seed):
    v = excitation("prbs", 400, 0.002, amp, seed=seed)
    sim = simulate_rig(qube_rig, 0.8, v=v, x0=(0.0, beta0, 0.0, 0.0))
    assert np.all(np.isfinite(sim.x))
    assert np.abs(sim.v).max() <= qube_rig.actuator.v_max

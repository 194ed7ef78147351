"""The closed loop (rip_cli/loop/closed_loop.py): one object every command runs, controllers with modes."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rip_cli.core.errors import InputError
from rip_cli.loop.closed_loop import DT_RTOL, ClosedLoop, timing_mismatches
from rip_cli.loop.controllers import Controller, StateFeedback
from rip_cli.plant.rig import Actuator, Sensors
from tests.conftest import QUBE

K_QUBE = np.array([[-2.236, 49.121, -1.854, 4.294]])


def test_the_default_velocity_cutoff_is_the_one_in_defaults(qube_rig):
    """Every run's default velocity filter is defaults.VELOCITY_CUTOFF_HZ."""
    import inspect

    from rip_cli.core import defaults
    from rip_cli.loop.feedback import controller_estimate
    from rip_cli.loop.simulate import simulate_rig

    assert ClosedLoop.from_rig(qube_rig, StateFeedback(K_QUBE)).settings()["velocity_cutoff"] == defaults.VELOCITY_CUTOFF_HZ
    for fn in (simulate_rig, controller_estimate):
        assert inspect.signature(fn).parameters["velocity_cutoff"].default == defaults.VELOCITY_CUTOFF_HZ
    # 8 Hz at 2 ms: the pole of the courseware's 50 rad/s filter.
    assert ClosedLoop.from_rig(qube_rig, StateFeedback(K_QUBE)).velocity_cutoff == 8.0


def test_first_command_is_minus_K_x_on_ideal_sensors():
    """Known answer: at sample 0 the velocities are 0 and the reading is the state."""
    loop = ClosedLoop(Sensors(sample_time=0.002), Actuator(), StateFeedback(K_QUBE), quantized=False)
    rho = np.array([2.0, 1.0, 0.3, 3.0, 0.01, 40.0, 300.0])
    x0 = np.array([[0.1, -0.05, 2.0, 3.0], [0.0, 2 * np.pi + 0.02, 0.0, 0.0]])
    result = loop.run(rho, x0, 3)
    # Rates are not measured yet (0); beta 2 pi + 0.02 is seen wrapped as 0.02.
    expected = -(K_QUBE[0, 0] * x0[:, 0] + K_QUBE[0, 1] * np.array([-0.05, 0.02]))
    np.testing.assert_allclose(result.v[0], expected, rtol=1e-12)
    assert result.mode is None and result.x.shape == (3, 2, 4) and result.measured.shape == (3, 2, 2)


def test_per_plant_gains_equal_separate_runs(qube_rig):
    loop = ClosedLoop.from_rig(qube_rig, np.vstack([K_QUBE, 0.5 * K_QUBE]))
    x0 = np.array([[0.0, 0.1, 0.0, 0.0], [0.0, -0.1, 0.0, 0.0]])
    both = loop.run(qube_rig.plant.rho(), x0, 500)
    for i, factor in enumerate((1.0, 0.5)):
        alone = ClosedLoop.from_rig(qube_rig, factor * K_QUBE).run(qube_rig.plant.rho(), x0[i], 500)
        np.testing.assert_array_equal(alone.x[:, 0], both.x[:, i])
        np.testing.assert_array_equal(alone.v[:, 0], both.v[:, i])


def test_saturation_delay_and_record_false(qube_rig):
    rig_actuator = Actuator(v_max=1.0, delay=2)
    loop = ClosedLoop(qube_rig.sensors, rig_actuator, StateFeedback(K_QUBE))
    seen = []
    result = loop.run(qube_rig.plant.rho(), [[0.0, 0.3, 0.0, 0.0]], 50,
                      monitor=lambda k, x, v, s, mode: seen.append((k, v.copy(), s.copy(), mode.copy())))
    assert np.all(np.abs(result.v) <= 1.0) and result.saturated.any()
    # The first two samples the motor sees nothing: the pendulum falls freely.
    free = ClosedLoop(qube_rig.sensors, rig_actuator, StateFeedback(0 * K_QUBE)).run(
        qube_rig.plant.rho(), [[0.0, 0.3, 0.0, 0.0]], 3)
    np.testing.assert_array_equal(result.x[:3], free.x[:3])
    assert [k for k, *_ in seen] == list(range(50))
    np.testing.assert_array_equal(np.array([v for _, v, _, _ in seen]), result.v)
    assert all(m.dtype == np.int8 and m.tolist() == [0] for *_, m in seen)
    quiet = loop.run(qube_rig.plant.rho(), [[0.0, 0.3, 0.0, 0.0]], 50, record=False)
    assert quiet.x.shape == (0, 1, 4) and quiet.v.shape == (0, 1)


class TwoModes:
    """A toy controller with modes: push (mode 0) until |beta| < 0.2, then balance (mode 1)."""

    n_modes = 2

    def __init__(self, K):
        self.balance = StateFeedback(K)
        self.calls = []

    def initial_mode(self, x_hat):
        return np.where(np.abs(x_hat[:, 1]) < 0.2, 1, 0).astype(np.int8)

    def command(self, k, x_hat, mode):
        self.calls.append(k)
        mode = np.where((mode == 0) & (np.abs(x_hat[:, 1]) < 0.2), 1, mode).astype(np.int8)
        u, _ = self.balance.command(k, x_hat, mode)
        return np.where(mode == 1, u, 0.5), mode


def test_a_controller_with_modes_plugs_in_and_its_modes_are_recorded(qube_rig):
    controller = TwoModes(K_QUBE)
    assert isinstance(controller, Controller) and isinstance(StateFeedback(K_QUBE), Controller)
    loop = ClosedLoop.from_rig(qube_rig, controller)
    result = loop.run(qube_rig.plant.rho(), [[0.0, 0.1, 0.0, 0.0], [0.0, 0.5, 0.0, 0.0]], 400)
    assert controller.calls == list(range(400))
    assert result.mode.shape == (400, 2) and result.mode.dtype == np.int8
    assert result.mode[:, 0].tolist() == [1] * 400  # caught from the start
    assert result.mode[0, 1] == 0 and np.all(result.v[result.mode == 0] == 0.5)
    # Once balancing, the commands are the balance controller's.
    balance = result.mode == 1
    assert balance.any() and np.all(np.abs(result.v[balance]) <= qube_rig.actuator.v_max)


def test_a_diverging_plant_is_frozen_not_poisoning_the_batch(qube_rig):
    loop = ClosedLoop.from_rig(qube_rig, np.vstack([K_QUBE, -1e4 * K_QUBE]))
    rho = qube_rig.plant.rho()
    wild = rho.copy()
    wild[6] *= 1e6  # a violently unstable candidate
    result = loop.run(np.vstack([rho, wild]), [[0.0, 0.1, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0]], 400)
    assert result.diverged.tolist() == [False, True]
    assert np.all(np.isfinite(result.x))
    assert abs(result.x[-1, 0, 1]) < 0.05  # the good plant still balances


def test_from_rig_checks_the_gains_timing_with_one_tolerance(qube_rig):
    dt = qube_rig.sensors.sample_time
    assert ClosedLoop.from_rig(qube_rig, K_QUBE, gains_dt=dt * (1 + 0.1 * DT_RTOL)).warnings == ()
    assert ClosedLoop.from_rig(qube_rig, K_QUBE, gains_dt=0.0, gains_delay=5).warnings == ()  # continuous design
    (message,) = ClosedLoop.from_rig(qube_rig, K_QUBE, gains_dt=dt * (1 + 10 * DT_RTOL)).warnings
    assert "designed for dt" in message and str(QUBE.name) in message
    (message,) = ClosedLoop.from_rig(qube_rig, K_QUBE, gains_dt=dt, gains_delay=1).warnings
    assert "input delay of 1 sample(s)" in message and "actuator.delay = 0" in message
    assert len(timing_mismatches(dt, 0, 0.001, 2)) == 2


def test_from_rig_names_what_is_missing_or_wrong(qube_rig):
    no_actuator = dataclasses.replace(qube_rig, actuator=None)
    with pytest.raises(InputError, match="actuator"):
        ClosedLoop.from_rig(no_actuator, K_QUBE, purpose="verify")
    ideal = ClosedLoop.from_rig(no_actuator, K_QUBE, require_actuator=False)
    assert ideal.actuator == Actuator() and ideal.delay == 0
    with pytest.raises(InputError, match=r"gain matrix K has shape \(1, 3\); expected"):
        ClosedLoop.from_rig(qube_rig, np.ones((1, 3)))
    with pytest.raises(InputError, match="^velocity_cutoff must be a positive"):
        ClosedLoop.from_rig(qube_rig, K_QUBE, velocity_cutoff=-1.0)
    with pytest.raises(InputError, match="^substeps must be at least 1 and at most 1000"):
        ClosedLoop.from_rig(qube_rig, K_QUBE, substeps=0)
    with pytest.raises(InputError, match="^noise_std must be zero or positive"):
        ClosedLoop.from_rig(qube_rig, K_QUBE, noise_std=float("nan"))
    loop = ClosedLoop.from_rig(qube_rig, K_QUBE)
    assert loop.substeps == 2 and loop.settings()["v_max"] == 10.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        loop.substeps = 3


# --------------------------------------------------------------------------------------
# One loop for every run: open loop is a replay, the stepper is one


@dataclasses.dataclass
class _SampleBySample:
    """The replay of ``v`` as a controller that reads the encoders: the loop's per-sample path."""

    v: np.ndarray
    n_modes: int = 1

    def initial_mode(self, x_hat):
        return np.zeros(x_hat.shape[0], dtype=np.int8)

    def command(self, k, x_hat, mode):
        return np.broadcast_to(self.v[k], (x_hat.shape[0],)), mode


@pytest.mark.parametrize("n_plants", [1, 3])
def test_a_replay_run_in_one_go_is_the_run_sample_by_sample(qube_rig, n_plants):
    """Open loop is driven in one go (commands known in advance) and read afterwards: the
    same states, readings (noise drawn in the same order), clamp and delay as the loop
    stepping sample by sample, to the last bit."""
    from rip_cli.loop.controllers import KnownInput

    rng = np.random.default_rng(1)
    n = 400
    v = rng.uniform(-15, 15, (n, n_plants))  # beyond v_max: the clamp acts
    rho = qube_rig.plant.rho() * (1 + 0.05 * rng.normal(size=(n_plants, 7)))
    x0 = np.column_stack([np.zeros(n_plants), np.full(n_plants, np.pi - 0.3), np.zeros((n_plants, 2))])
    runs = []
    for controller in (KnownInput(v), _SampleBySample(v)):
        loop = ClosedLoop.from_rig(qube_rig, controller, noise_std=1e-3, input_delay=1.4, coulomb_v=0.2)
        runs.append(loop.run(rho, x0, n, seed=3))
    one_go, stepped = runs
    for name in ("x", "measured", "v", "saturated", "x_end", "diverged_at"):
        np.testing.assert_array_equal(getattr(one_go, name), getattr(stepped, name), err_msg=name)
    assert one_go.saturated.any()


def test_one_plant_in_floats_is_the_batch_in_arrays(qube_rig):
    """The stepper's float path (one plant) and array path (a batch) are the same RK4, delay
    schedule and divergence guard."""
    from rip_cli.loop.closed_loop import open_loop

    rng = np.random.default_rng(2)
    rho = np.vstack([qube_rig.plant.rho(), [1e-6, 1.0, 0.0, -50.0, -50.0, 1.0, 1.0]])  # the second diverges
    x0 = np.array([[0.0, 3.0, 0.0, 0.0], [0.0, 0.1, 0.0, 0.0]])
    v = rng.normal(0, 2, (3000, 2))
    batch = open_loop(rho, x0, v, 0.002, 2, delay=[0.6, 0.6], history=np.ones((1, 2)))
    for i in range(2):
        single = open_loop(rho[i], x0[i], v[:, i], 0.002, 2, delay=0.6, history=[1.0])
        np.testing.assert_allclose(batch[:, i], single, rtol=1e-13, atol=1e-13, equal_nan=True)
    assert np.isfinite(batch[:, 0]).all() and np.isnan(batch[-1, 1]).all()


def test_every_loop_made_checks_the_gains_timing(qube_rig):
    """The timing check belongs to the loop itself: a loop built from its sections warns too."""
    loop = ClosedLoop(sensors=qube_rig.sensors, actuator=qube_rig.actuator, controller=StateFeedback(K_QUBE),
                      gains_dt=0.001, gains_delay=0)
    assert len(loop.warnings) == 1 and "designed for dt = 0.001 s" in loop.warnings[0]

"""Effects beyond the seed's seven rho, replayed and fitted in closed loop (bench/fidelity_effects.py,
which bench/bench_fidelity.py measures with), on a real QUBE-Servo 2 balancing run of
data/qube2_decar_upright/ (docs/contract.md, "Closed-loop validation")."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from bench.fidelity_effects import ReplayWindows, fit_replay, log_zeros, simulate_effects, simulate_linear
from rip_cli.core.errors import InputError
from rip_cli.identify.files import controller_log_options, read_controller_log
from rip_cli.identify.logs import LogOptions
from rip_cli.identify.replay import replay_fit
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controller_file import load_controller
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.linearize import state_matrices
from tests.conftest import ROOT

RUN = ROOT / "data" / "qube2_decar_upright" / "qube_20230915T145025_926_571_972.csv.gz"
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
#: A model the refinement gives on these logs (rip identify --refine, every fourth run held out).
RHO = np.array([3.4866, 0.99802, 0.79622, 0.12926, 0.22417, 76.404, 93.760])
OFFSET = 0.00327


@pytest.fixture(scope="module")
def run():
    spec = load_controller(CONTROLLER)
    options = controller_log_options(LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input"), spec)
    segments = read_controller_log(gzip.decompress(RUN.read_bytes()), f"log {RUN}", options, spec)
    return segments, LinearLaw.from_spec(spec)


@pytest.fixture(scope="module")
def short(run):
    """Four windows of 0.5 s, for the fits."""
    segments, law = run
    win = ReplayWindows.cut(segments, law, 0.5)
    keep = np.arange(0, win.count, win.count // 4)[:4]
    return ReplayWindows(dt=win.dt, length=win.length, x0=win.x0[keep], y=win.y[keep],
                         history=win.history[:, keep], replay=win.replay.take(keep),
                         names=[win.names[i] for i in keep], step=win.step)


def test_without_effects_the_replay_is_the_validations_to_rounding(run):
    """No effect: the same windows, the same simulation and the same fit as replay_fit."""
    segments, law = run
    win = ReplayWindows.cut(segments, law, 2.0)
    for delay, offset in ((0.0, 0.0), (0.0, OFFSET), (0.6, OFFSET)):
        ref = replay_fit(RHO, segments, law, 2.0, delay=delay, beta_offset=offset)
        predicted = simulate_effects(RHO, win, delay=delay, beta_offset=offset)[0]
        assert win.count == ref.windows == 7
        assert np.max(np.abs(predicted + [0.0, offset] - ref.predicted)) < 1e-9
        np.testing.assert_allclose(win.score(predicted), ref.fit, atol=1e-9)


def test_coulomb_friction_is_the_integrators(run):
    """Coulomb friction in volts is what rip's loop simulates with coulomb_v (rk4_step)."""
    segments, law = run
    win = ReplayWindows.cut(segments, law, 2.0)
    cuts = [(segments[0], np.arange(2000, 2000 + win.count * win.length, win.length))]
    loop = ClosedLoop.ideal(win.dt, law.replay(cuts, win.length), coulomb_v=0.4)
    history = win.history
    expected = loop.run(RHO, win.x0, win.length, history=history).states()[1:, :, :2]
    predicted = simulate_effects(RHO, win, coulomb_v=0.4)[0]
    assert np.max(np.abs(np.transpose(expected, (1, 0, 2)) - predicted)) < 1e-9
    assert np.max(np.abs(predicted - simulate_effects(RHO, win)[0])) > 1e-3  # it acts


def test_a_lag_is_continuous_at_zero_and_several_models_run_as_one(run):
    segments, law = run
    win = ReplayWindows.cut(segments, law, 1.0)
    batch = simulate_effects(np.tile(RHO, (3, 1)), win, lag_ms=[0.0, 1e-7, 5.0], beta_offset=OFFSET)
    alone = simulate_effects(RHO, win, lag_ms=5.0, beta_offset=OFFSET)[0]
    assert np.max(np.abs(batch[1] - batch[0])) < 1e-8
    assert np.max(np.abs(batch[2] - alone)) < 1e-12
    assert np.max(np.abs(batch[2] - batch[0])) > 1e-3


def test_the_linear_plant_of_the_model_replays_as_the_model_near_the_top(run):
    """At the top the seed's linearization replays the balancing loop within a point of its model."""
    segments, law = run
    win = ReplayWindows.cut(segments, law, 2.0)
    A, B = state_matrices(RHO)
    linear = win.score(simulate_linear(np.concatenate([A[2], A[3], B[2:, 0]]), win, beta_offset=OFFSET)[0])
    nonlinear = win.score(simulate_effects(RHO, win, beta_offset=OFFSET)[0])
    assert np.all(np.abs(linear - nonlinear) < 1.0)


def test_the_quantized_reading_changes_the_loop_by_counts(run):
    segments, law = run
    win = ReplayWindows.cut(segments, law, 2.0)
    plain = simulate_effects(RHO, win, beta_offset=OFFSET)[0]
    counted = simulate_effects(RHO, win, beta_offset=OFFSET, quantized=True)[0]
    gap = np.max(np.abs(counted - plain))
    assert 1e-5 < gap < 0.2


@pytest.mark.slow
def test_the_replay_fit_recovers_a_known_coulomb_friction_and_lag(short):
    """Windows replayed with 0.3 V of Coulomb friction and a 2 ms lag: the fit finds them."""
    truth = simulate_effects(RHO, short, coulomb_v=0.3, lag_ms=2.0, beta_offset=OFFSET)[0]
    known = ReplayWindows(dt=short.dt, length=short.length, x0=short.x0, y=truth, history=short.history,
                          replay=short.replay, names=short.names, step=short.step)

    def simulate(theta, win):
        theta = np.atleast_2d(theta)
        return simulate_effects(RHO, win, coulomb_v=theta[:, 0], lag_ms=theta[:, 1], beta_offset=OFFSET)

    result = fit_replay(simulate, [0.1, 0.5], known, lower=[0.0, 0.0], upper=[5.0, 50.0], scale=[0.1, 1.0])
    assert result.converged, result.message
    np.testing.assert_allclose(result.theta, [0.3, 2.0], rtol=1e-3)
    assert np.all(result.fit > 99.9)


def test_each_logs_zero_is_read_from_its_head_and_acts_as_the_models_offset(run):
    """log_zeros: minus the logged pendulum's mean over 2-4 s; a log's zero replays as the same model offset."""
    segments, law = run
    zeros = log_zeros(segments)
    assert zeros[0] == pytest.approx(-np.mean(segments[0].beta[1000:2000]), abs=1e-15)
    assert 0.0 < zeros[0] < 0.01  # a few encoder counts (3.07 mrad each) on this run
    own = ReplayWindows.cut(segments, law, 2.0, zeros=[OFFSET])
    plain = ReplayWindows.cut(segments, law, 2.0)
    np.testing.assert_array_equal(own.zero, np.full(own.count, OFFSET))
    np.testing.assert_allclose(simulate_effects(RHO, own)[0], simulate_effects(RHO, plain, beta_offset=OFFSET)[0],
                               atol=1e-12)
    with pytest.raises(InputError, match="pendulum zero"):
        log_zeros([segments[0].piece(0, 1500, "short")])


def test_an_arm_spring_is_the_linear_plants_a31_a41_along_the_input(run):
    """A torque -k alpha on the arm in volts enters (9-18) as a31 = -k b3, a41 = -k b4."""
    segments, law = run
    win = ReplayWindows.cut(segments, law, 2.0)
    A, B = state_matrices(RHO)
    k = 0.4
    theta = np.concatenate([A[2], A[3], B[2:, 0]])
    theta[0], theta[4] = -k * B[2, 0], -k * B[3, 0]
    linear = win.score(simulate_linear(theta, win, beta_offset=OFFSET)[0])
    sprung = simulate_effects(RHO, win, spring_v=k, beta_offset=OFFSET)[0]
    plain = simulate_effects(RHO, win, beta_offset=OFFSET)[0]
    assert np.all(np.abs(linear - win.score(sprung)) < 1.0)
    assert np.max(np.abs(sprung[..., 0] - plain[..., 0])) > 0.01  # it moves the arm by more than 3 counts

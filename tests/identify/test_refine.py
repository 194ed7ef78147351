"""Output-error refinement (multiple shooting, rip_cli/identify/refine.py) over the windows of rip_cli/identify/windows.py,
and validation by windowed prediction (rip_cli/identify/prediction.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import EstimationError, InputError
from rip_cli.identify import prediction, refine, refine_scipy, windows
from rip_cli.identify.logs import Segment
from rip_cli.loop import simulate
from rip_cli.plant import physical
from rip_cli.plant.model import RHO_NAMES, consistency_problems


def simulated_segment(rig, duration, name, kind="chirp", amplitude=3.0, band=(0.3, 3.0), seed=0,
                      quantized=True):
    """A log of ``rig`` as a Segment (voltage shifted by the rig's input delay).

    The default chirp (3 V, 0.3 -> 3 Hz) swings the shipped rigs 1.1-1.4 rad from hanging in 4 s.
    """
    dt = rig.sensors.sample_time
    n = simulate.n_samples(duration, dt)
    v = simulate.excitation(kind, n, dt, amplitude, seed=seed, band=band)
    sim = simulate.simulate_rig(rig, duration, v=v, quantized=quantized)
    delay = rig.actuator.delay if rig.actuator else 0
    applied = np.concatenate([np.zeros(delay), sim.v])[:n]
    return Segment(dt, sim.alpha, sim.beta, applied, name)


def perturbed(rho, seed=3):
    """True rho off by 5-10 % in random directions (independent of the least squares)."""
    rng = np.random.default_rng(seed)
    return rho * (1 + rng.choice([-1.0, 1.0], 7) * rng.uniform(0.05, 0.10, 7))


@pytest.fixture(scope="module")
def qube_log(qube_rig):
    """4 s of the shipped QUBE (500 Hz, 2048 cpr) as two segments of 2 s."""
    seg = simulated_segment(qube_rig, 4.0, "qube")
    half = len(seg) // 2
    return [
        Segment(seg.dt, seg.alpha[:half], seg.beta[:half], seg.v[:half], "log.csv segment 1"),
        Segment(seg.dt, seg.alpha[half:], seg.beta[half:], seg.v[half:], "log.csv segment 2"),
    ]


@pytest.fixture(scope="module")
def qube_fit(qube_rig, qube_log):
    return refine.OutputErrorRefiner().fit(qube_log, perturbed(qube_rig.plant.rho()))


# --------------------------------------------------------------------------------------
# Round trips: simulate -> refine recovers the true rho


def test_round_trip_recovers_true_rho(qube_rig, qube_fit):
    true = qube_rig.plant.rho()
    error = qube_fit.rho_ / true - 1
    # From 5-10 % off to within 1 % on 4 s (measured: <= 0.34 %; the bench's 20 s logs
    # reach 0.11 %). The least squares on such a log is several % off on rho5.
    assert np.all(np.abs(error) < 0.01), error
    z = (qube_fit.rho_ - true) / qube_fit.std_
    assert np.all(np.abs(z) < 6), z
    assert qube_fit.windows_ == 8  # 4 + 4 windows of 0.5 s from the two segments
    assert qube_fit.window_s_ == pytest.approx(0.5)
    for angle in ("alpha", "beta"):
        assert qube_fit.fit_after_[f"{angle}_nrmse"] < 0.2 * qube_fit.fit_before_[f"{angle}_nrmse"]
        # What is left is the quantization: one count of 2048 is 3.07 mrad, std / sqrt(12).
        assert qube_fit.fit_after_[f"{angle}_rmse"] < 1.5 * (2 * math.pi / 2048) / math.sqrt(12)
    assert not consistency_problems(qube_fit.rho_)
    assert qube_fit.warnings_ == []


def test_round_trip_second_rig_with_input_delay(srv02_rig):
    """SRV02 as shipped: 4096 cpr, 500 Hz, one sample of delay (the segment's v is shifted)."""
    segment = simulated_segment(srv02_rig, 4.0, "srv02")
    true = srv02_rig.plant.rho()
    fit = refine.OutputErrorRefiner().fit([segment], perturbed(true, seed=5))
    assert np.all(np.abs(fit.rho_ / true - 1) < 0.01), fit.rho_ / true - 1


def test_covariance_and_intervals_are_consistent(qube_fit):
    cov = qube_fit.rho_cov_
    assert cov.shape == (7, 7)
    np.testing.assert_allclose(cov, cov.T, rtol=1e-10, atol=0)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    np.testing.assert_allclose(qube_fit.std_, np.sqrt(np.diag(cov)))
    np.testing.assert_allclose(qube_fit.ci95_[:, 0], qube_fit.rho_ - 1.96 * qube_fit.std_)
    np.testing.assert_allclose(qube_fit.ci95_[:, 1], qube_fit.rho_ + 1.96 * qube_fit.std_)


def test_to_dict_is_json_with_the_contract_keys(qube_fit):
    data = json.loads(json.dumps(qube_fit.to_dict(), allow_nan=False))
    for key in ("rho", "std", "ci95", "fit_before", "fit_after", "windows", "window_s", "nfev", "warnings"):
        assert key in data
    assert list(data["rho"]) == list(RHO_NAMES) == list(data["std"])
    assert data["rho"]["rho3"] == pytest.approx(qube_fit.rho_[2])
    assert set(data["fit_after"]) == {"alpha_rmse", "alpha_nrmse", "beta_rmse", "beta_nrmse"}
    assert data["windows"] == 8 and data["consistent"] is True and data["converged"] is True


@pytest.mark.slow
def test_unphysical_start_is_moved_into_the_physical_set_and_repaired(qube_rig, qube_log):
    true = qube_rig.plant.rho()
    start = true.copy()
    start[0] = 0.9 * start[1] ** 2  # inertia matrix not positive definite
    start[4] = -0.2  # negative pendulum damping
    fit = refine.OutputErrorRefiner().fit(qube_log, start)
    assert not consistency_problems(fit.rho0_)
    assert len(fit.warnings_) == 2 and all("not physical" in w for w in fit.warnings_)
    assert "rho1" in fit.warnings_[0] and "rho5" in fit.warnings_[1]
    assert np.all(np.abs(fit.rho_ / true - 1) < 0.01)


def test_measured_initial_angles_stay_fixed_when_asked(qube_rig, qube_log):
    fit = refine.OutputErrorRefiner(window=1.0, free_angles=False).fit(qube_log, qube_rig.plant.rho())
    # Two windows of 500 steps cover each 1000-sample segment: they start at 0 and 499.
    measured = np.array([[seg.alpha[i], seg.beta[i]] for seg in qube_log for i in (0, 499)])
    assert fit.windows_ == 4
    np.testing.assert_array_equal(fit.x0_[:, :2], measured)
    assert np.all(np.abs(fit.rho_ / qube_rig.plant.rho() - 1) < 0.02)


# --------------------------------------------------------------------------------------
# The pieces: Jacobian, initial-state fit, reparametrisation


def test_batch_jacobian_matches_scipy_finite_differences(qube_rig, qube_log):
    """The one-batch sparse Jacobian equals column-by-column differences of the residuals."""
    from scipy.optimize._numdiff import approx_derivative

    short = [Segment(s.dt, s.alpha[:121], s.beta[:121], s.v[:121], s.name) for s in qube_log]
    win = windows.cut_windows(short, 0.1, None, "test")
    assert win.count == 6
    ref = refine.OutputErrorRefiner()
    p = np.concatenate([physical.rho_to_theta(qube_rig.plant.rho() * 1.03), win.x0.ravel()])
    base = refine_scipy.flat_residuals(ref, p, win)
    J = refine_scipy.sparse_jacobian(ref, p, win, base).toarray()
    J_ref = approx_derivative(lambda q: refine_scipy.flat_residuals(ref, q, win), p, method="3-point")
    scale = np.max(np.abs(J_ref), axis=0)
    assert np.all(scale > 0)
    np.testing.assert_allclose(J / scale, J_ref / scale, atol=2e-4)
    # Structure: a window's initial state has no effect on other windows' residuals.
    rows_per_window = win.length * 2
    for w in range(win.count):
        cols = 7 + 4 * w + np.arange(4)
        outside = np.ones(J.shape[0], bool)
        outside[w * rows_per_window:(w + 1) * rows_per_window] = False
        assert np.all(J_ref[np.ix_(outside, cols)] == 0)


def test_initial_velocity_fit_recovers_true_velocities(qube_rig):
    """On ideal angles and the true model, the fitted window velocities are the true ones."""
    rig = qube_rig
    dt = rig.sensors.sample_time
    n = simulate.n_samples(2.0, dt)
    v = simulate.excitation("chirp", n, dt, 3.0, band=(0.3, 3.0))
    sim = simulate.simulate_rig(rig, 2.0, v=v, quantized=False)
    win = windows.cut_windows([Segment(dt, sim.alpha, sim.beta, sim.v, "ideal")], 0.25, None, "test")
    starts = win.starts
    x = windows.fit_window_states(rig.plant.rho(), win, win.x0, win.length)
    np.testing.assert_allclose(x[:, 2:], sim.x[starts, 2:], rtol=0, atol=1e-6)
    # The Savitzky-Golay start it began from was much further off.
    assert np.max(np.abs(win.x0[:, 2:] - sim.x[starts, 2:])) > 1e-3


physical_rho = st.tuples(
    st.floats(1e-3, 1e3),  # rho2
    st.floats(1e-6, 10.0),  # (rho1 - rho2^2) / rho2^2
    *[st.floats(1e-4, 1e4)] * 5,  # rho3 … rho7
).map(lambda t: np.array([t[0] ** 2 * (1 + t[1]), t[0], *t[2:]]))


@settings(max_examples=60, deadline=None)
@given(physical_rho)
def test_reparametrisation_round_trip(rho):
    theta = physical.rho_to_theta(rho)
    assert np.all(np.isfinite(theta))
    np.testing.assert_allclose(physical.theta_to_rho(theta), rho, rtol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-8.0, 8.0), min_size=7, max_size=7))
def test_every_theta_is_a_pendulum(theta):
    rho = physical.theta_to_rho(np.array(theta))
    assert consistency_problems(rho) == []
    assert rho[0] > rho[1] ** 2


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7))
def test_theta_jacobian_matches_differences(theta):
    theta = np.array(theta)
    G = physical.theta_jacobian(theta)
    h = 1e-6
    G_fd = np.stack([(physical.theta_to_rho(theta + h * e) - physical.theta_to_rho(theta - h * e)) / (2 * h)
                     for e in np.eye(7)], axis=1)
    np.testing.assert_allclose(G, G_fd, rtol=1e-6, atol=1e-9)


def test_physical_start_leaves_a_pendulum_alone_and_moves_the_rest(qube_rig):
    rho = qube_rig.plant.rho()
    start, notes = physical.physical_start(rho)
    np.testing.assert_array_equal(start, rho)
    assert notes == []
    bad = rho.copy()
    bad[2], bad[3] = -0.5, 0.0
    start, notes = physical.physical_start(bad)
    assert not consistency_problems(start)
    assert start[2] == pytest.approx(0.005) and start[3] > 0
    np.testing.assert_array_equal(start[[0, 1, 4, 5, 6]], rho[[0, 1, 4, 5, 6]])
    assert len(notes) == 2


@pytest.mark.parametrize("rho0", [[1.0] * 6, [1, 1, 1, math.nan, 1, 1, 1], [[1] * 7]])
def test_starting_rho_must_be_seven_finite_numbers(qube_log, rho0):
    with pytest.raises(InputError, match="starting rho must be 7 finite numbers"):
        refine.OutputErrorRefiner().fit(qube_log, rho0)


# --------------------------------------------------------------------------------------
# Validation


@pytest.fixture(scope="module")
def held_out(qube_rig):
    """A different experiment: 3 s of multisine, not used by any fit here."""
    return [simulated_segment(qube_rig, 3.0, "held-out.csv", kind="multisine", amplitude=5.0,
                              band=(0.2, 3.0), seed=4)]


def test_validate_true_model_predicts_better_than_a_wrong_one(qube_rig, held_out):
    true = qube_rig.plant.rho()
    wrong = true * np.array([1, 1, 1, 1, 1, 1, 1.03])  # gravity term 3 % off
    good = prediction.validate(true, held_out, 0.5)
    bad = prediction.validate(wrong, held_out, 0.5)
    assert good.windows == bad.windows == 6
    assert good.head_s == pytest.approx(0.1)
    # Measured: beta 0.0012 (quantization) against 0.026.
    assert good.to_dict()["beta_nrmse_mean"] < 0.005
    assert bad.to_dict()["beta_nrmse_mean"] > 5 * good.to_dict()["beta_nrmse_mean"]
    assert np.all(bad.nrmse[:, 1] > good.nrmse[:, 1])


def test_validate_ranks_the_refined_model_above_its_start(qube_fit, held_out):
    refined = prediction.validate(qube_fit.rho_, held_out, 1.0).to_dict()
    start = prediction.validate(qube_fit.rho0_, held_out, 1.0).to_dict()
    for angle in ("alpha", "beta"):
        assert refined[f"{angle}_nrmse_worst"] < start[f"{angle}_nrmse_worst"]
        assert refined[f"{angle}_nrmse_mean"] <= refined[f"{angle}_nrmse_worst"]


def test_validate_to_dict_is_json(qube_rig, held_out):
    result = prediction.validate(qube_rig.plant.rho(), held_out, 0.5)
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert data["windows"] == 6 and data["window_s"] == pytest.approx(0.5)
    assert data["diverged_windows"] == 0
    assert data["beta_worst_window"]["segment"] == "held-out.csv"
    assert 0 <= data["beta_worst_window"]["t_start"] <= 2.5
    assert "fitted" in data["initial_velocity"]


def test_validate_reports_a_diverging_model_without_crashing(qube_rig, held_out):
    runaway = qube_rig.plant.rho()
    runaway[3] = -1e4  # arm "damping" that feeds energy in: overflows within a window
    data = json.loads(json.dumps(prediction.validate(runaway, held_out, 0.5).to_dict(), allow_nan=False))
    assert data["diverged_windows"] == 6
    assert data["beta_nrmse_worst"] is None


# --------------------------------------------------------------------------------------
# Bad input


def test_too_short_segment_is_an_error_naming_it(qube_log):
    short = Segment(qube_log[0].dt, qube_log[0].alpha[:100], qube_log[0].beta[:100], qube_log[0].v[:100],
                    "run2.csv segment 3")
    with pytest.raises(InputError, match=r"run2\.csv segment 3: 100 samples .* shorter than one window of 0\.5 s"):
        refine.OutputErrorRefiner().fit([qube_log[0], short], np.ones(7))
    with pytest.raises(InputError, match=r"run2\.csv segment 3: .* for validation"):
        prediction.validate(np.ones(7), [short], 0.5)


def test_mixed_sample_times_are_an_error(qube_log):
    other = Segment(0.001, qube_log[1].alpha, qube_log[1].beta, qube_log[1].v, "fast.csv")
    with pytest.raises(InputError, match=r"fast\.csv: sample time 0\.001 s differs"):
        refine.OutputErrorRefiner().fit([qube_log[0], other], np.ones(7))


def test_bad_segment_data_are_errors(qube_log):
    seg = qube_log[0]
    beta = seg.beta.copy()
    beta[7] = math.nan
    with pytest.raises(InputError, match=r"nan\.csv: column 'beta', sample 7 is not a finite number"):
        prediction.validate(np.ones(7), [Segment(seg.dt, seg.alpha, beta, seg.v, "nan.csv")], 0.5)
    with pytest.raises(InputError, match=r"cut\.csv: alpha, beta and v have"):
        prediction.validate(np.ones(7), [Segment(seg.dt, seg.alpha, seg.beta, seg.v[:-1], "cut.csv")], 0.5)
    with pytest.raises(InputError, match="at least one log segment"):
        refine.OutputErrorRefiner().fit([], np.ones(7))


@pytest.mark.parametrize("window, match", [(0.01, "holds 5 samples"), (0.0, "positive number"),
                                           (math.inf, "positive number")])
def test_bad_window_is_an_error(qube_log, window, match):
    with pytest.raises(InputError, match=match):
        refine.OutputErrorRefiner(window=window).fit(qube_log, np.ones(7))


def test_bad_settings_are_errors(qube_log, qube_rig):
    rho = qube_rig.plant.rho()
    with pytest.raises(InputError, match="unknown refinement Jacobian 'exact'"):
        refine.OutputErrorRefiner(jacobian="exact").fit(qube_log, rho)
    with pytest.raises(InputError, match="substeps must be a whole number"):
        refine.OutputErrorRefiner(substeps=0).fit(qube_log, rho)
    with pytest.raises(InputError, match="head must be a fraction"):
        prediction.validate(rho, qube_log, 0.5, head=0.0)
    with pytest.raises(InputError, match="7 finite numbers"):
        prediction.validate(rho[:6], qube_log, 0.5)


def test_a_log_where_nothing_moves_is_an_estimation_error(qube_rig):
    n = 600
    still = Segment(0.002, np.zeros(n), np.full(n, math.pi), np.zeros(n), "still.csv")
    with pytest.raises(EstimationError, match="rank deficient.*excite the rig"):
        refine.OutputErrorRefiner().fit([still], qube_rig.plant.rho())

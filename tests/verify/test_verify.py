"""`rip verify`: the realistic closed loop, its checks, Monte Carlo robustness, region, CLI.

Runs are kept short (2-3 s instead of the default 10 s) so the file stays fast.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import EstimationError, InputError
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controllers import StateFeedback
from rip_cli.plant.linearize import state_matrices
from rip_cli.plant.model import consistency_problems, physical_mask
from rip_cli.verify.balance import verify
from rip_cli.verify.batches import Limits
from rip_cli.verify.plants import SPREAD_KEYS, IdentifiedModel, draw_rho

SHORT = dict(duration=3.0, limits=Limits(settle_time=1.5))
BRIEF = dict(duration=2.0, limits=Limits(settle_time=1.0))
Q = np.diag([5.0, 50.0, 1.0, 1.0])


def lqr_gains(rig):
    """Continuous LQR on (9-18) of the rig, cross-checked against python-control."""
    import control

    from rip_cli.control.design import lqr

    A, B = state_matrices(rig.plant.rho())
    K = lqr(A, B, Q, 1.0).K
    K_control, _, _ = control.lqr(A, B, Q, 1.0)
    np.testing.assert_allclose(K, K_control, rtol=1e-8)
    return K


@pytest.fixture(scope="module")
def qube_K(qube_rig):
    return lqr_gains(qube_rig)


def _loop(rig, K):
    """The loop verify runs, with its defaults, for a reference run."""
    return ClosedLoop(rig.sensors, rig.actuator, StateFeedback(K))


def with_actuator(rig, **kw):
    return dataclasses.replace(rig, actuator=dataclasses.replace(rig.actuator, **kw))


# --------------------------------------------------------------------------------------
# The checks on the nominal plant


@pytest.mark.parametrize("rig_name", ["qube_rig", "srv02_rig"])
def test_good_lqr_gains_pass(rig_name, request):
    import control

    rig = request.getfixturevalue(rig_name)
    K = lqr_gains(rig)
    result = verify(K, rig, **SHORT)
    assert result.passed, result.failed
    names = [c.name for c in result.checks]
    assert names == ["upright", "settled", "arm_excursion", "saturation", "discrete_stability"]
    upright = result.check("upright")
    assert 0.1 <= upright.value < 0.11  # the largest default tilt, hardly exceeded (SRV02's delay)
    assert result.check("settled").value < 0.01
    # The spectral radius against python-control's ZOH, with the delay (SRV02: one
    # sample) built independently as x[k+1] = Ad x[k] - Bd K x[k-d].
    A, B = state_matrices(rig.plant.rho())
    sysd = control.c2d(control.ss(A, B, np.eye(4), 0), rig.sensors.sample_time, "zoh")
    d = rig.actuator.delay
    if d == 0:
        loop = sysd.A - sysd.B @ K
    else:
        loop = np.block([[sysd.A, -sysd.B @ K], [np.eye(4), np.zeros((4, 4))]])
    radius = np.abs(np.linalg.eigvals(loop)).max()
    assert result.check("discrete_stability").value == pytest.approx(radius, rel=1e-9)
    out = result.to_dict()
    assert json.loads(json.dumps(out, allow_nan=False)) == out
    assert out["passed"] is True and len(out["nominal"]) == 4


def test_metrics_equal_the_traces(qube_rig, qube_K):
    """The on-the-fly peaks are the peaks of the kept traces, sample for sample."""
    result = verify(qube_K * 0.6, qube_rig, x0=[[0, 0.2, 0, 0], [0.3, -0.1, 0, 1.0]], **BRIEF)
    x = result.nominal.x
    settle = int(round(1.0 / qube_rig.sensors.sample_time))
    m = result.nominal_metrics
    np.testing.assert_array_equal(m.max_abs_beta, np.abs(x[:, :, 1]).max(axis=0))
    np.testing.assert_array_equal(m.settled_beta, np.abs(x[settle:, :, 1]).max(axis=0))
    np.testing.assert_array_equal(m.max_abs_alpha, np.abs(x[:, :, 0]).max(axis=0))
    np.testing.assert_array_equal(m.saturation, result.nominal.saturated.mean(axis=0))
    # And the traces are the closed loop's own.
    ref = _loop(qube_rig, qube_K * 0.6).run(qube_rig.plant.rho(), result.x0, x.shape[0])
    np.testing.assert_array_equal(ref.x, x)
    np.testing.assert_array_equal(ref.v, result.nominal.v)


@pytest.mark.parametrize("factor", [-1.0, 1e-3])
def test_absurd_gains_fail(qube_rig, qube_K, factor):
    result = verify(qube_K * factor, qube_rig, **BRIEF)
    assert not result.passed
    assert {"upright", "settled"} <= set(result.failed)
    assert result.check("upright").value > 1.0  # it fell


def test_saturation_catches_an_aggressive_gain_on_a_low_v_max(qube_rig, qube_K):
    rig = with_actuator(qube_rig, v_max=5.0)
    x0 = [[0.0, 0.05, 0.0, 0.0]]
    calm = verify(qube_K, rig, x0=x0, **BRIEF)
    assert calm.passed, calm.failed
    aggressive = verify(qube_K * 5, rig, x0=x0, velocity_cutoff=50.0, **BRIEF)
    # Still balancing, but the quantization noise through 5x the velocity gains (and a
    # velocity filter opened to 50 Hz) keeps the amplifier clamped a third of the time.
    assert aggressive.failed == ["saturation"]
    assert aggressive.check("saturation").value > 0.2


def test_progress_reaches_its_end(qube_rig, qube_K):
    calls = []
    verify(qube_K, qube_rig, duration=2.0, limits=Limits(settle_time=1.0), monte_carlo=3,
           progress=lambda done, total: calls.append((done, total)))
    done = [c[0] for c in calls]
    assert done == sorted(done) and calls[-1][0] == calls[-1][1] and len(calls) > 3
    assert all(d < calls[-1][1] for d in done[:-1])


def test_dt_mismatch_warns(qube_rig, qube_K):
    result = verify(qube_K, qube_rig, gains_dt=0.001, duration=2.0, limits=Limits(settle_time=1.0))
    assert any("designed for dt = 0.001 s" in w for w in result.warnings)
    assert not verify(qube_K, qube_rig, gains_dt=0.002, duration=2.0, limits=Limits(settle_time=1.0)).warnings
    delayed = verify(qube_K, qube_rig, gains_dt=0.002, gains_delay=1, duration=2.0, limits=Limits(settle_time=1.0))
    assert any("input delay of 1 sample(s)" in w for w in delayed.warnings)


# --------------------------------------------------------------------------------------
# Monte Carlo


MC = dict(duration=2.0, limits=Limits(settle_time=1.0), x0=[[0, 0.1, 0, 0], [0, -0.2, 0, 0]])


@pytest.fixture(scope="module")
def monte_carlo(qube_rig, qube_K):
    """Half-strength gains on plants within ±30 %: some pass, some do not."""
    return verify(qube_K * 0.5, qube_rig, monte_carlo=24, spread=0.3, seed=2, keep_plants=True, **MC)


def test_monte_carlo_batch_equals_single_runs(monte_carlo, qube_rig, qube_K):
    mc = monte_carlo.monte_carlo
    assert mc.n_plants == 24 and mc.metrics.max_abs_beta.shape == (48,)
    # The draws are the rig's plant scaled by the reported factors.
    i = 5
    scaled = qube_rig.plant.scaled(dict(zip(mc.parameter_names, mc.parameters[i])))
    np.testing.assert_allclose(mc.rho[i], scaled.rho(), rtol=1e-14)
    assert set(mc.parameter_names) == set(SPREAD_KEYS) - {"B_M"}  # B_M = 0 is not drawn
    assert np.all(np.abs(mc.parameters - 1) <= 0.3)
    # Each plant run alone, one initial state at a time, gives the batch's numbers.
    for i in (0, 7, 23):
        for j, x0 in enumerate(mc.x0):
            run = _loop(qube_rig, qube_K * 0.5).run(mc.rho[i], x0[None], 1000)
            k = i * mc.x0.shape[0] + j
            beta, alpha = run.x[:, 0, 1], run.x[:, 0, 0]
            np.testing.assert_allclose(mc.metrics.max_abs_beta[k], np.abs(beta).max(), rtol=1e-12)
            np.testing.assert_allclose(mc.metrics.settled_beta[k], np.abs(beta[500:]).max(), rtol=1e-12)
            np.testing.assert_allclose(mc.metrics.max_abs_alpha[k], np.abs(alpha).max(), rtol=1e-12)
            assert mc.metrics.saturation[k] == run.saturated[:, 0].mean()


def test_monte_carlo_reports_success_rate_and_worst_case(monte_carlo):
    mc = monte_carlo.monte_carlo
    out = monte_carlo.to_dict()["monte_carlo"]
    ratios = mc.ratios()
    passed = np.all(ratios <= 1, axis=(1, 2))
    assert 0 < passed.sum() < 24  # a mixed sample
    assert out["success_rate"] == pytest.approx(passed.mean())
    check = monte_carlo.check("monte_carlo_success")
    assert check.value == pytest.approx(passed.mean()) and check.passed == (passed.mean() >= 0.95)
    worst = out["worst"]
    # The worst plant fails by the most.
    assert ratios[worst["plant"]].max() == ratios.max()
    assert worst["passed"] is False
    assert worst["value"] is None or worst["value"] > worst["limit"]
    assert set(worst["values"]) == {"upright", "settled", "arm_excursion", "saturation"}
    assert set(worst["parameters"]) == set(mc.parameter_names)
    assert len(worst["largest_deviations"]) == 3
    assert set(out["sensitivity"]) <= set(mc.parameter_names)
    assert sum(out["failures"].values()) >= 24 - passed.sum()
    json.dumps(out, allow_nan=False)


def test_monte_carlo_is_deterministic_per_seed(qube_rig, qube_K):
    kw = dict(monte_carlo=6, spread=0.2, keep_plants=True, **MC)
    a = verify(qube_K, qube_rig, seed=11, **kw)
    b = verify(qube_K, qube_rig, seed=11, **kw)
    c = verify(qube_K, qube_rig, seed=12, **kw)
    assert a.to_dict() == b.to_dict()
    np.testing.assert_array_equal(a.monte_carlo.rho, b.monte_carlo.rho)
    assert not np.allclose(a.monte_carlo.rho, c.monte_carlo.rho)


# --------------------------------------------------------------------------------------
# Plants drawn from an identification's covariance


def test_rho_draws_follow_the_covariance(qube_rig):
    rho = qube_rig.plant.rho()
    std = 0.03 * rho
    corr = np.eye(7)
    corr[0, 1] = corr[1, 0] = 0.8
    cov = corr * np.outer(std, std)
    draws, rejected = draw_rho(IdentifiedModel(rho, cov), 20000, np.random.default_rng(0))
    assert rejected == 0 and draws.shape == (20000, 7)
    np.testing.assert_array_less(np.abs(draws.mean(axis=0) - rho), 4 * std / np.sqrt(20000))
    # Every entry of the covariance, in units of the two standard deviations it joins.
    np.testing.assert_allclose(np.cov(draws.T) / np.outer(std, std), corr, atol=0.05)


def test_wide_covariance_draws_are_rejected_when_unphysical(qube_rig):
    rho = qube_rig.plant.rho()
    cov = np.diag((0.6 * rho) ** 2)  # often negative dampings and gains
    draws, rejected = draw_rho(IdentifiedModel(rho, cov), 500, np.random.default_rng(1))
    assert rejected > 50 and draws.shape == (500, 7) and physical_mask(draws).all()
    with pytest.raises(EstimationError, match="too uncertain"):
        draw_rho(IdentifiedModel(rho, np.diag((50 * rho) ** 2)), 200, np.random.default_rng(1))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-2.0, 4.0, allow_nan=False), min_size=7, max_size=7))
def test_physical_mask_is_consistency_problems_vectorised(values):
    rho = np.array(values)
    assert physical_mask(rho[None])[0] == (not consistency_problems(rho))


# --------------------------------------------------------------------------------------
# Region of attraction


def test_region_is_the_edge_of_what_is_caught(qube_rig, qube_K):
    limits = Limits(settle_time=1.5, min_region=0.2)
    result = verify(qube_K, qube_rig, duration=3.0, limits=limits, region=True, x0=[[0, 0.05, 0, 0]])
    found = result.region
    assert found.bounded and 0.2 < found.max_tilt < 0.8
    assert result.check("region").passed and result.check("region").value == found.max_tilt
    # Caught at the edge, on both sides; missed one resolution step beyond it.
    edge = np.array([found.max_tilt, -found.max_tilt, found.max_tilt + found.resolution,
                     -(found.max_tilt + found.resolution)])
    x0 = np.zeros((4, 4))
    x0[:, 1] = edge
    run = _loop(qube_rig, qube_K).run(qube_rig.plant.rho(), x0, 1500)
    beta = np.abs(run.x[:, :, 1])
    caught = (beta.max(axis=0) < np.pi / 2) & (beta[750:].max(axis=0) <= limits.settle_band)
    assert caught[0] and caught[1] and not (caught[2] and caught[3])


# --------------------------------------------------------------------------------------
# Input errors (core)


def test_core_rejects_bad_inputs(qube_rig, qube_K):
    with pytest.raises(InputError, match=r"shape \(2, 4\); expected \(1, 4\)"):
        verify(np.ones((2, 4)), qube_rig)
    with pytest.raises(InputError, match="no 'sensors' section, which verify needs"):
        verify(qube_K, dataclasses.replace(qube_rig, sensors=None))
    with pytest.raises(InputError, match="no 'actuator' section, which verify needs"):
        verify(qube_K, dataclasses.replace(qube_rig, actuator=None))
    with pytest.raises(InputError, match="starts outside --max-beta"):
        verify(qube_K, qube_rig, x0=[[0, 0.4, 0, 0]])
    with pytest.raises(InputError, match="--settle-time"):
        verify(qube_K, qube_rig, duration=2.0)  # settles from 3 s by default
    with pytest.raises(InputError, match="^spread must be a fraction"):
        verify(qube_K, qube_rig, monte_carlo=2, spread=1.5)
    with pytest.raises(InputError, match="--max-saturation"):
        verify(qube_K, qube_rig, limits=Limits(max_saturation=0.0))
    with pytest.raises(InputError, match="^monte_carlo must be a whole number"):
        verify(qube_K, qube_rig, monte_carlo=-1)
    with pytest.raises(InputError, match="0,0.1,0,0: .* starts outside --max-beta 0.08"):
        verify(qube_K, qube_rig, limits=Limits(max_beta=0.08))  # the default tilts, too
    with pytest.raises(InputError, match="^region_max must be a tilt"):
        verify(qube_K, qube_rig, region=True, region_max=2.0)


# --------------------------------------------------------------------------------------
# The command


def test_cli_defaults_are_the_cores(qube_K):
    import typer

    from rip_cli.cli.app import app

    command = typer.main.get_command(app).commands["verify"]
    defaults = {p.name: p.default for p in command.params}
    for field in dataclasses.fields(Limits):
        if field.name in defaults:
            assert defaults[field.name] == field.default, field.name
    from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ

    assert defaults["duration"] == 10.0 and defaults["velocity_cutoff"] == VELOCITY_CUTOFF_HZ
    for name in ("simulate", "report"):
        params = {p.name: p.default for p in typer.main.get_command(app).commands[name].params}
        assert params["velocity_cutoff"] == VELOCITY_CUTOFF_HZ, name


def test_spread_without_monte_carlo_warns(qube_rig, qube_K):
    result = verify(qube_K, qube_rig, x0=[[0.0, 0.05, 0.0, 0.0]], spread=0.2, **BRIEF)
    assert any("--spread only shapes the Monte Carlo draws" in w for w in result.warnings)

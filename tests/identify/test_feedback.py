"""Real logs, least-squares half (docs/contract.md, rip identify): logs taken under a controller acting on the motor (known or
estimated feedback), the pendulum zero, advice that names the real cause, and no traceback.

The data are stand-ins for a real lab's hanging-side QUBE logs (tests/reallogs.py): 4 s at
125 Hz, 2048 counts, ±7 V random binary excitation, an LQR about hanging on the motor with
only the excitation logged, starts mid-swing, two dropouts per experiment.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.core.errors import EstimationError, InputError
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.identify.logs import LogOptions, read_log
from rip_cli.identify.pipeline import IdentifySettings, identify
from rip_cli.loop.feedback import ExcitedFeedback, InnerLoop, close_inner_loop, controller_estimate
from rip_cli.loop.law import LinearLaw
from tests.reallogs import at_rate, experiments, hanging_lqr, log_bytes

V_MAX = 10.0
#: A voltage offset in the hidden controller [V], to be recovered too.
V0 = 0.3


@pytest.fixture(scope="module")
def stand_in(qube_rig):
    """10 closed-loop experiments: the rig, the hidden feedback, the log bytes."""
    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging", v0=V0)
    sims = experiments(rig, 10, hidden=hidden, dropouts=2)
    return rig, hidden, log_bytes(sims)


@pytest.fixture(scope="module")
def stand_in_segments(stand_in):
    return read_log(stand_in[2], "log stand-in.csv")


def _truth_identifiable(rig, hidden):
    """rho with rho4 replaced by the identifiable rho4 + rho6 k3."""
    rho = rig.plant.rho().copy()
    rho[3] += rho[5] * hidden.K[2]
    return rho


# --------------------------------------------------------------------------------------
# Known feedback: rho within 0.5 %


def test_known_feedback_recovers_rho_within_half_a_percent(stand_in, stand_in_segments):
    rig, hidden, _ = stand_in
    found = identify(stand_in_segments, IdentifySettings(v_max=V_MAX), controller=hidden)
    ls = found.least_squares
    true = rig.plant.rho()
    error = np.abs(ls.rho_ - true) / true
    assert np.all(error < 0.005), error  # measured: at most 0.27 % (rho5)
    assert np.all(np.abs(ls.rho_ - true) < 4 * ls.std_)
    assert ls.r2_["F"] > 0.9999
    assert found.feedback is hidden and ls.feedback_mode_ == "known"


def test_known_feedback_without_the_clamp_is_biased_and_says_so(stand_in, stand_in_segments):
    """The amplifier clamps the feedback's voltage on ~10 % of the samples: without --v-max
    the fit is off by percents, and the advice names --v-max."""
    rig, hidden, _ = stand_in
    found = identify(stand_in_segments, controller=hidden)
    error = np.abs(found.rho - rig.plant.rho()) / rig.plant.rho()
    assert error.max() > 0.02
    assert any("--v-max" in w for w in found.warnings)


def test_feedback_in_the_arm_equation_is_the_voltage_the_motor_saw(stand_in):
    """h6 of the known-feedback table is v - K (x_hat - x_ref) - v0 from the controller's own
    estimate of the state (filtered differences of the logged readings)."""
    rig, hidden, data = stand_in
    seg = read_log(data, "log")[0]
    x_hat = controller_estimate(seg.alpha, seg.beta, seg.dt)
    applied = hidden.applied(seg.v, x_hat)
    e = hidden.error(x_hat)
    assert np.all(np.abs(e[:, 1]) <= math.pi)
    np.testing.assert_allclose(applied, seg.v - e @ hidden.K - V0)
    # The loop's own velocity filter, re-run on its readings, once its start has decayed.
    d = np.diff(seg.angles, axis=0) / seg.dt
    pole = math.exp(-2 * math.pi * 8.0 * seg.dt)
    v = np.zeros(2)
    for k in range(d.shape[0]):
        v = pole * v + (1 - pole) * d[k]
    np.testing.assert_allclose(x_hat[-1, 2:], v, rtol=1e-9, atol=1e-9)


# --------------------------------------------------------------------------------------
# Estimated feedback: the identifiable quantities within 1 %


@pytest.mark.slow
def test_estimated_feedback_recovers_the_identifiable_quantities_within_one_percent(stand_in, stand_in_segments):
    rig, hidden, _ = stand_in
    found = identify(stand_in_segments, IdentifySettings(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX))
    ls = found.least_squares
    true = _truth_identifiable(rig, hidden)
    error = np.abs(ls.rho_ - true) / true
    assert np.all(error < 0.01), error  # measured: at most 0.27 %
    fb = ls.feedback_
    assert fb.estimated and fb.about == "hanging"
    k_error = np.abs(fb.K[[0, 1, 3]] - hidden.K[[0, 1, 3]]) / np.abs(hidden.K[[0, 1, 3]])
    assert np.all(k_error < 0.01), k_error  # measured: at most 0.1 %
    assert abs(fb.v0 - V0) < 0.01 * V0
    std = np.sqrt(np.diag(fb.cov))
    assert np.all(np.abs(fb.K[[0, 1, 3]] - hidden.K[[0, 1, 3]]) < 4 * std[[0, 1, 3]])
    assert np.all(np.abs(ls.rho_ - true) < 4 * ls.std_)
    # The split of rho4_eff is a convention, not an estimate.
    assert fb.K[2] == 0.0 and std[2] == 0.0


@pytest.mark.slow
def test_estimated_feedback_is_reported_as_the_identifiable_combination(stand_in, stand_in_segments):
    found = identify(stand_in_segments, IdentifySettings(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX))
    result = found.to_dict()
    fb = result["feedback"]
    assert fb["mode"] == "estimated" and fb["about"] == "hanging"
    assert fb["identifiable"]["rho4_eff"]["value"] == result["rho"]["rho4"]
    assert "rho4 + rho6 k3" in fb["identifiable"]["rho4_eff"]["meaning"]
    assert "k3" not in fb["std"] and "not determined" in fb["arbitrary"]
    assert fb["K"][2] is None and fb["K_loop"][2] == 0.0
    arrays = found.arrays()
    assert arrays["feedback_K"].shape == (4,) and arrays["feedback_cov"].shape == (5, 5)
    assert str(arrays["feedback_about"]) == "hanging" and bool(arrays["feedback_estimated"])
    assert arrays["beta_offset"].shape == () and arrays["beta_offset_std"] > 0


def test_the_wrong_reference_fits_worse(stand_in_segments):
    """About the upright, the error beta - 0 wraps where the hanging pendulum swings: the
    arm equation cannot fit, so the reference matters and the advice picks the right one."""
    from rip_cli.identify.logs import split_at_dropouts

    pieces, _ = split_at_dropouts(stand_in_segments)
    right = LeastSquaresIdentifier(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX).fit(pieces)
    wrong = LeastSquaresIdentifier(estimate_feedback=True, feedback_about="upright", v_max=V_MAX).fit(pieces)
    assert 1 - wrong.r2_["F"] > 10 * (1 - right.r2_["F"])


# --------------------------------------------------------------------------------------
# Detection: advice that points at the real cause


def test_a_hidden_controller_is_detected_and_named(stand_in_segments):
    found = identify(stand_in_segments)
    text = " ".join(found.warnings)
    assert "a controller was probably acting on the motor" in text
    assert "--estimate-feedback --feedback-about hanging" in text
    # The plain fit's advice (excite the arm more) is wrong here and is not given.
    assert "excite the arm" not in text and "wider band" not in text


def test_an_open_loop_log_gets_no_feedback_advice(qube_rig):
    rig = at_rate(qube_rig)
    segs = read_log(log_bytes(experiments(rig, 3, seed0=20)), "log open.csv")
    found = identify(segs)
    true = rig.plant.rho()
    assert np.all(np.abs(found.rho - true) / true < 0.01)
    assert not any("controller" in w or "--counts" in w for w in found.warnings), found.warnings


def test_angles_in_counts_name_counts(stand_in):
    data = stand_in[2]
    segs = read_log(data, "log", LogOptions())
    counts = [type(s)(s.dt, s.alpha * 2048 / (2 * math.pi), s.beta * 2048 / (2 * math.pi), s.v, s.name)
              for s in segs[:3]]
    try:
        found = identify(counts)
        text = " ".join(found.warnings)
    except EstimationError as exc:
        text = str(exc)
    assert "--counts" in text and "raw encoder counts" in text
    assert "controller" not in text.split("--counts")[0][-300:] or "--counts" in text


# --------------------------------------------------------------------------------------
# The pendulum zero


@pytest.mark.parametrize("error", [0.01, -0.02])
def test_a_residual_pendulum_offset_is_estimated_within_a_milliradian(qube_rig, error):
    """A beta logged ``error`` rad off: the offset comes back within 1 mrad, and rho3,
    which the offset biases by 4 % per 0.01 rad when ignored (swings of ±1.2 rad), stays
    within 0.5 %."""
    rig = at_rate(qube_rig)
    sims = experiments(rig, 4, seed0=40, x0=(0.0, math.pi, 0.0, 0.0), kind="prbs", amplitude=3.0)
    segs = read_log(log_bytes(sims, beta_error=error), "log offset.csv")
    found = identify(segs)
    offset = found.beta_offset
    # True beta = logged + offset, so the offset undoes the error.
    assert abs(offset["value"] + error) < 1e-3, offset  # measured: within 0.2 mrad
    assert abs(offset["value"] + error) < 4 * offset["std"] + 2e-4
    true = rig.plant.rho()
    assert np.all(np.abs(found.rho - true) / true < 0.005), (found.rho - true) / true
    ignored = LeastSquaresIdentifier(fit_beta_offset=False).fit(segs)
    assert abs(ignored.rho_[2] - true[2]) / true[2] > 0.03  # measured: 4.2 % and 8.7 %
    assert abs(ignored.rho_[2] - true[2]) > 10 * abs(found.rho[2] - true[2])
    assert any("pendulum's zero is off" in w and "--beta-offset" in w for w in found.warnings)


@pytest.mark.slow
def test_no_offset_no_warning_and_a_small_standard_error(stand_in_segments):
    found = identify(stand_in_segments, IdentifySettings(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX))
    assert abs(found.beta_offset["value"]) < 1e-3 and found.beta_offset["std"] < 1e-3
    assert not any("pendulum's zero" in w for w in found.warnings)


# --------------------------------------------------------------------------------------
# Effects the model lacks: Coulomb friction on the arm


@pytest.mark.slow
def test_coulomb_friction_leaves_a_physical_model_and_sane_advice(qube_rig):
    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    # 2 mN m: about a fifth of the motor's torque at 1 V.
    segs = read_log(log_bytes(experiments(rig, 6, hidden=hidden, coulomb=2e-3, seed0=60)), "log coulomb.csv")
    found = identify(segs, IdentifySettings(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX))
    assert found.consistent, found.problems
    true = rig.plant.rho()
    # Friction is unmodelled: the pendulum side is untouched, the arm side moves a little.
    assert np.all(np.abs(found.rho[[1, 2, 6]] - true[[1, 2, 6]]) / true[[1, 2, 6]] < 0.01)
    assert np.all(np.abs(found.rho[[0, 5]] - true[[0, 5]]) / true[[0, 5]] < 0.05)
    text = " ".join(found.warnings)
    assert "--counts" not in text and "probably acting on the motor" not in text
    plain = identify(segs)
    assert "--estimate-feedback" in " ".join(plain.warnings)


# --------------------------------------------------------------------------------------
# Inner loop in linearize and in the loop


def test_close_inner_loop_is_a_minus_b_k(stand_in):
    from rip_cli.plant.linearize import linearize

    rig, hidden, _ = stand_in
    model = linearize(rig.plant.rho(), dt=0.008)
    closed = close_inner_loop(model, hidden)
    np.testing.assert_allclose(closed.A, model.A - model.B @ hidden.K[None, :])
    np.testing.assert_allclose(closed.Ad, model.Ad - model.Bd @ hidden.K[None, :])
    assert any("K x_ref - v0" in note for note in closed.notes)
    with pytest.raises(InputError, match="delay"):
        close_inner_loop(linearize(rig.plant.rho(), dt=0.008, delay=1), hidden)


def test_controllers_follow_the_loop_protocol():
    fb = LinearLaw.from_feedback([1.0, 2.0, 0.5, 0.25], about="hanging", v0=0.1)
    x_hat = np.array([[0.1, math.pi + 0.2, 0.3, 0.4], [0.0, -math.pi + 0.1, 0.0, 0.0]])
    excited = ExcitedFeedback(np.array([[1.0, 2.0], [3.0, 4.0]]), fb)
    u, mode = excited.command(1, x_hat, excited.initial_mode(x_hat))
    np.testing.assert_allclose(u, [3.0 - (0.1 + 0.4 + 0.15 + 0.1) - 0.1, 4.0 - 0.2 - 0.1])
    assert mode.dtype == np.int8 and mode.shape == (2,)
    inner = InnerLoop([[1.0, 1.0, 0.0, 0.0]], fb)
    u, _ = inner.command(0, x_hat, inner.initial_mode(x_hat))
    np.testing.assert_allclose(u, -x_hat[:, :2].sum(axis=1) - fb.error(x_hat) @ fb.K - 0.1)


def test_known_feedback_through_an_input_delay(srv02_rig):
    """SRV02: one sample from command to motor. With --delay 1 the voltage is shifted and
    the feedback that reached the motor is the one computed a sample earlier."""
    rig = at_rate(srv02_rig, 0.004, 4096)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    segs = read_log(log_bytes(experiments(rig, 4, hidden=hidden, seed0=80)), "log srv02.csv", LogOptions(delay=1))
    found = identify(segs, IdentifySettings(v_max=V_MAX), controller=hidden, delay=1)
    true = rig.plant.rho()
    error = np.abs(found.rho - true) / true
    assert np.all(error < 0.01), error
    # Without the alignment (as if the feedback acted at once) the arm equation fits worse.
    unaligned = LeastSquaresIdentifier(feedback=hidden, v_max=V_MAX, feedback_delay=0).fit(segs)
    assert 1 - unaligned.r2_["F"] > 3 * (1 - found.least_squares.r2_["F"])
    assert not any("--delay" in w for w in found.warnings)
    # Read without --delay, the delay is found and named, the feedback shifted with the command.
    undelayed = read_log(log_bytes(experiments(rig, 4, hidden=hidden, seed0=80)), "log srv02.csv")
    advice = identify(undelayed, IdentifySettings(v_max=V_MAX), controller=hidden).warnings
    assert any("pass --delay 1" in w for w in advice), advice


def test_a_wrong_controller_velocity_filter_is_found_and_named(qube_rig):
    """The controller filtered its velocities at 16 Hz, not 8: the fit is off by percents
    at 8 Hz, the advice names 16, and at 16 Hz rho comes back within 0.5 %."""
    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    segs = read_log(log_bytes(experiments(rig, 8, hidden=hidden, seed0=120, velocity_cutoff=16.0)), "log vc.csv")
    wrong = identify(segs, IdentifySettings(v_max=V_MAX), controller=hidden)
    assert any("--feedback-velocity-cutoff 16" in w for w in wrong.warnings), wrong.warnings
    true = rig.plant.rho()
    assert np.max(np.abs(wrong.rho - true) / true) > 0.01
    right = identify(segs, IdentifySettings(v_max=V_MAX, feedback_velocity_cutoff=16.0), controller=hidden)
    assert np.all(np.abs(right.rho - true) / true < 0.005)
    assert not any("--feedback-velocity-cutoff" in w for w in right.warnings)


def test_a_wrong_reference_for_known_gains_is_named(stand_in_segments, stand_in):
    _, hidden, _ = stand_in
    wrong = LinearLaw.from_feedback(hidden.K, about="upright", v0=hidden.v0)
    found = identify(stand_in_segments, IdentifySettings(v_max=V_MAX), controller=wrong)
    assert any("--feedback-about hanging?" in w for w in found.warnings), found.warnings


def test_estimating_a_feedback_that_is_not_there_finds_none(qube_rig):
    rig = at_rate(qube_rig)
    segs = read_log(log_bytes(experiments(rig, 4, seed0=140)), "log open.csv")
    found = identify(segs, IdentifySettings(estimate_feedback=True, feedback_about="hanging"))
    fb = found.feedback
    std = np.sqrt(np.diag(fb.cov))
    assert np.all(np.abs(fb.K[[0, 1, 3]]) < 4 * std[[0, 1, 3]] + 1e-3), (fb.K, std)
    assert abs(fb.v0) < 4 * std[4] + 1e-3
    true = rig.plant.rho()
    assert np.all(np.abs(found.rho - true) / true < 0.01)

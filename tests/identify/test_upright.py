"""Identification under the lab's own controller, on the real QUBE-Servo 2 balancing logs in
data/qube2_decar_upright/, and on simulated hanging-side logs whose controller filters its rates
otherwise than rip's loop (docs/contract.md, "Identifying under the lab's controller" and
"Closed-loop validation").
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from rip_cli.identify.files import identify_logs
from rip_cli.identify.logs import LogOptions
from rip_cli.plant.rig import load_rig
from tests.conftest import QUBE, ROOT, run_rip

DATA = ROOT / "data" / "qube2_decar_upright"
LOGS = sorted(str(p) for p in DATA.glob("*.csv.gz"))
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]
OPTIONS = LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input")
FIT, HELD = LOGS[:4], LOGS[4:]


@pytest.fixture(scope="module")
def least_squares():
    """The two stages alone on four real runs, the datasheet as the first auxiliary model."""
    result, _ = identify_logs(FIT, OPTIONS, controller=CONTROLLER, compare=QUBE)
    return result


def test_the_plain_least_squares_is_biased_by_the_controller_and_the_instruments_are_not(least_squares):
    """The voltage is almost a function of the state: plain least squares makes no pendulum of
    the arm equation; the instrumental-variable estimate has the datasheet's order of magnitude."""
    plain = least_squares.plain_least_squares
    assert any("rho1" in p for p in plain.problems_) or plain.rho_[5] < 5.0
    rho = least_squares.rho
    datasheet = load_rig(QUBE).plant.rho()
    assert rho[0] > rho[1] ** 2  # an inertia matrix
    assert datasheet[5] / 3 < rho[5] < 3 * datasheet[5]  # the motor gain
    assert abs(rho[1] / datasheet[1] - 1) < 0.15  # rho2, from the pendulum equation
    estimator = least_squares.to_dict()["least_squares_estimator"]
    assert estimator["name"] == "instrumental variables"
    assert any("biased by the controller" in w for w in least_squares.warnings)


@pytest.fixture(scope="module")
def refined(tmp_path_factory):
    """``rip identify`` as the README's walk-through runs it: four runs fitted, two held out."""
    out = tmp_path_factory.mktemp("upright") / "rho.npz"
    args = ["identify", *FIT, *READ, "--controller", str(CONTROLLER), "--refine", "--compare", str(QUBE),
            "--validate", HELD[0], "--validate", HELD[1], "--validate-window", "2", "--json", "-o", str(out)]
    result = run_rip(*args)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout), out


@pytest.mark.slow
def test_the_refined_model_replays_held_out_balancing_far_better_than_the_datasheet(refined):
    d, _ = refined
    assert d["consistent"] and d["refine"]["converged"], d["refine"]["verdict"]
    fit, datasheet = d["validation"], d["compare"]["validation"]
    assert fit["method"] == "closed-loop replay" and fit["window_s"] == pytest.approx(2.0)
    assert fit["start_s"] == pytest.approx(4.0) and fit["diverged_windows"] == 0
    # The bar for logs of another controller (>= 70 %), met here on held-out runs of this one.
    assert fit["alpha_fit"] >= 70 and fit["beta_fit"] >= 70, fit
    # The datasheet balances, but its pendulum's replay is poor: the model adds ~70 points.
    assert fit["beta_fit"] > datasheet["beta_fit"] + 40, (fit, datasheet)
    # The PD's loop is stable on both models (its sampled linear loop about the upright): a poor
    # replay is a model that drifts, not a loop that runs away, and the JSON says which.
    assert 0.9 < fit["loop_spectral_radius"] < 1.0 and 0.9 < datasheet["loop_spectral_radius"] < 1.0
    # At the top rho3 is mostly its prior's (the datasheet's 0.75 ± 2 %), said so, not held.
    assert any("is mostly its prior's, 0.75 ± 0.015" in w for w in d["warnings"])
    assert abs(d["rho"]["rho3"] - 0.75) < 3 * 0.015 and 0.0 < d["std"]["rho3"] <= 0.015


@pytest.mark.slow
def test_the_labs_controller_verifies_on_the_identified_model(refined):
    _, model = refined
    result = run_rip("verify", str(CONTROLLER), "--rig", str(QUBE), "--model", str(model), "--monte-carlo", "20",
                     "--json")
    assert result.exit_code == 0, result.stderr
    d = json.loads(result.stdout)
    assert d["passed"] and d["controller"]["K"] == [-2.0, 35.0, -2.0, 3.0]
    # The loop's velocity filter is the controller's (backward Euler, 50 rad/s at 500 Hz).
    pole = 1 / (1 + 50 * 0.002)
    assert d["loop"]["velocity_cutoff"] == pytest.approx(-math.log(pole) / (2 * math.pi * 0.002))


# --------------------------------------------------------------------------------------
# Error paths


@pytest.mark.parametrize("extra, message", [
    (["--alpha-sign", "-1"], "--alpha-sign -1 but angles.alpha_sign is 1"),
    (["--delay", "1"], "the controller's delay is its file's 'delay'"),
    (["--estimate-feedback"], "give one of them"),
    (["--v-max", "10"], "--v-max with --controller: the controller file says its clamp ('v_max')"),
    (["--feedback-velocity-cutoff", "5"], "--feedback-velocity-cutoff with --controller"),
])
def test_log_options_that_contradict_the_controller_are_refused(extra, message):
    result = run_rip("identify", LOGS[0], *READ, "--controller", str(CONTROLLER), *extra)
    assert result.exit_code == 1 and message in result.stderr and "Traceback" not in result.stderr


def test_without_a_rig_the_instruments_need_a_pendulum_to_replay_on():
    """The plain least squares of balancing logs is no pendulum: it cannot seed the replay."""
    result = run_rip("identify", *FIT, *READ, "--controller", str(CONTROLLER))
    assert result.exit_code == 1 and "--compare RIG.yaml" in result.stderr and "not a pendulum" in result.stderr


def test_a_controller_of_another_sample_time_or_column_is_refused(tmp_path):
    text = CONTROLLER.read_text()
    other_rate = tmp_path / "fast.yaml"
    other_rate.write_text(text.replace("sample_time: 0.002", "sample_time: 0.001"))
    result = run_rip("identify", LOGS[0], *READ, "--controller", str(other_rate))
    assert result.exit_code == 1 and "sample_time 0.001" in result.stderr
    other_column = tmp_path / "column.yaml"
    other_column.write_text(text.replace("feedforward: feedforward", "feedforward: ff_volts"))
    result = run_rip("identify", LOGS[0], *READ, "--controller", str(other_column))
    assert result.exit_code == 1 and "'ff_volts'" in result.stderr


@pytest.mark.parametrize("extra, flag", [(["--x0", "hanging"], "--x0 hanging"),
                                         (["--velocity-cutoff", "8"], "--velocity-cutoff"),
                                         (["--inner-loop"], "--inner-loop")])
def test_verify_of_a_controller_file_refuses_the_options_of_gains(extra, flag):
    result = run_rip("verify", str(CONTROLLER), "--rig", str(QUBE), *extra)
    assert result.exit_code == 1 and flag in result.stderr and "controller file" in result.stderr


# --------------------------------------------------------------------------------------
# Hanging side: a controller whose rates' filter is backward Euler at 50 rad/s, at 125 Hz

DT = 0.008
TAU = 50.0


@pytest.fixture(scope="module")
def backward_euler_log(tmp_path_factory):
    """40 s at 125 Hz under a hidden LQR about hanging whose velocity filter is backward Euler
    (simulated by rip's loop at the same pole: the recursions are the same)."""
    from tests.reallogs import hanging_lqr

    folder = tmp_path_factory.mktemp("be")
    rig = folder / "qube125.yaml"
    rig.write_text(Path(QUBE).read_text().replace("sample_time: 0.002", f"sample_time: {DT}"))
    K = hanging_lqr(load_rig(rig).plant.rho())
    cutoff = -math.log(1 / (1 + TAU * DT)) / (2 * math.pi * DT)
    log = folder / "log.csv"
    result = run_rip("simulate", str(rig), "-o", str(log), "--duration", "40", "--seed", "3", "--excitation", "prbs",
                     "--amplitude", "7", "--band", "0.5,10", "--hidden-gains", ",".join(f"{k:.6g}" for k in K),
                     "--velocity-cutoff", f"{cutoff!r}", "--quiet")
    assert result.exit_code == 0, result.stderr
    controller = folder / "ctrl.yaml"
    controller.write_text(f"sample_time: {DT}\nlaw: state-feedback\nK: [{', '.join(f'{k:.6g}' for k in K)}]\n"
                          f"velocity: {{filter: backward-euler, tau: {TAU}}}\nreference: {{alpha: 0, beta: {math.pi!r}}}\n"
                          "v_max: 10\nvoltage: excitation\n")
    return log, controller, load_rig(rig).plant.rho(), cutoff


def _errors(d, true):
    return np.array([d["rho"][f"rho{i}"] for i in range(1, 8)]) / true - 1


def test_estimate_feedback_estimates_the_filter_with_the_gains(backward_euler_log):
    log, _, true, cutoff = backward_euler_log
    result = run_rip("identify", str(log), "--estimate-feedback", "--feedback-about", "hanging", "--v-max", "10",
                     "--json")
    assert result.exit_code == 0, result.stderr
    d = json.loads(result.stdout)
    err = _errors(d, true)
    assert np.all(np.abs(err[[0, 1, 2, 4, 5, 6]]) < 0.01), err  # rho4 holds the feedback's k3
    assert d["feedback"]["velocity_cutoff_estimated"]
    assert d["feedback"]["velocity_cutoff_hz"] == pytest.approx(cutoff, rel=0.02)


def test_rips_own_filter_assumed_misses_and_the_controller_file_does_not(backward_euler_log):
    log, controller, true, _ = backward_euler_log
    K = ",".join(str(k) for k in [float(x) for x in controller.read_text().split("[")[1].split("]")[0].split(",")])
    assumed = run_rip("identify", str(log), "--feedback", K, "--feedback-about", "hanging", "--v-max", "10", "--json")
    right = run_rip("identify", str(log), "--controller", str(controller), "--json")
    assert assumed.exit_code == 0 and right.exit_code == 0, right.stderr
    wrong_err = _errors(json.loads(assumed.stdout), true)
    right_err = _errors(json.loads(right.stdout), true)
    assert np.max(np.abs(wrong_err)) > 0.015  # rip's 8 Hz filter for 6.7 Hz: rho1, rho4 off by percents
    assert np.all(np.abs(right_err) < 0.005), right_err
    assert json.loads(right.stdout)["least_squares_estimator"]["name"] == "least squares"


def test_a_controller_file_without_its_filter_has_the_pole_estimated(backward_euler_log, tmp_path):
    log, controller, true, cutoff = backward_euler_log
    text = "\n".join(line for line in controller.read_text().splitlines() if not line.startswith("velocity"))
    unfiltered = tmp_path / "nofilter.yaml"
    unfiltered.write_text(text + "\n")
    result = run_rip("identify", str(log), "--controller", str(unfiltered), "--json")
    assert result.exit_code == 0, result.stderr
    d = json.loads(result.stdout)
    assert d["controller"]["pole_estimated"]
    assert d["controller"]["pole"] == pytest.approx(1 / (1 + TAU * DT), rel=2e-3)
    assert np.all(np.abs(_errors(d, true)) < 0.005)


@pytest.mark.slow
def test_a_new_design_is_compared_with_the_labs_controller_and_reported(refined, tmp_path):
    d, model = refined
    linear, gains, page = tmp_path / "linear.npz", tmp_path / "gains.npz", tmp_path / "report.html"
    assert run_rip("linearize", str(model), "-o", str(linear), "--dt", "0.002", "--quiet").exit_code == 0
    designed = run_rip("design", str(linear), "-o", str(gains), "--discrete", "--compare", str(CONTROLLER), "--json")
    assert designed.exit_code == 0, designed.stderr
    compared = json.loads(designed.stdout)["compare"]
    assert compared["K"] == [-2.0, 35.0, -2.0, 3.0] and compared["stable"] and compared["margins"] is not None
    report = run_rip("report", "--gains", str(gains), "--rig", str(QUBE), "--model", str(model), "--monte-carlo", "5",
                     "--compare", str(CONTROLLER), "-o", str(page), "--json")
    assert report.exit_code == 0, report.stderr
    summary = json.loads(report.stdout)["summary"]
    # The report replays the closed loop on the model's own held-out logs, as identify scored them.
    assert summary["validation_fit"]["beta"] == pytest.approx(d["validation"]["beta_fit"] / 100, abs=1e-9)
    assert summary["compare"]["K"] == [-2.0, 35.0, -2.0, 3.0]
    assert "Beside the lab's controller" in page.read_text()


@pytest.mark.slow
def test_held_out_logs_of_another_controller_are_replayed_with_theirs(tmp_path):
    """--validate-controller: the held-out logs' own controller is replayed; a different one changes
    the score, the same one written again does not; angles read otherwise are refused."""
    args = ["identify", *FIT[:2], *READ, "--controller", str(CONTROLLER), "--compare", str(QUBE),
            "--refine", "--refine-max-nfev", "5", "--validate", HELD[0], "--validate-window", "2", "--json"]
    same = tmp_path / "same.yaml"
    same.write_text(CONTROLLER.read_text())
    softer = tmp_path / "softer.yaml"
    softer.write_text(CONTROLLER.read_text().replace("kp: {alpha: 2.0, beta: 35.0}", "kp: {alpha: 1.0, beta: 25.0}"))
    flipped = tmp_path / "flipped.yaml"
    flipped.write_text(CONTROLLER.read_text().replace("beta_sign: -1", "beta_sign: 1"))
    base = json.loads(run_rip(*args).stdout)["validation"]
    again = run_rip(*args, "--validate-controller", str(same))
    assert again.exit_code == 0, again.stderr
    assert json.loads(again.stdout)["validation"]["beta_fit"] == pytest.approx(base["beta_fit"], abs=1e-9)
    other = json.loads(run_rip(*args, "--validate-controller", str(softer)).stdout)["validation"]
    assert abs(other["beta_fit"] - base["beta_fit"]) > 1.0  # not the controller that ran: a worse replay
    refused = run_rip(*args, "--validate-controller", str(flipped))
    assert refused.exit_code == 1 and "angles.beta_sign" in refused.stderr


@pytest.mark.slow
def test_the_report_replays_held_out_logs_with_their_own_controller(refined, tmp_path):
    d, model = refined
    linear, gains = tmp_path / "linear.npz", tmp_path / "gains.npz"
    assert run_rip("linearize", str(model), "-o", str(linear), "--dt", "0.002", "--quiet").exit_code == 0
    assert run_rip("design", str(linear), "-o", str(gains), "--discrete", "--quiet").exit_code == 0
    softer = tmp_path / "softer.yaml"
    softer.write_text(CONTROLLER.read_text().replace("kp: {alpha: 2.0, beta: 35.0}", "kp: {alpha: 1.0, beta: 25.0}"))
    fits = []
    for extra in ([], ["--validate-controller", str(CONTROLLER)], ["--validate-controller", str(softer)]):
        page = tmp_path / f"report{len(fits)}.html"
        result = run_rip("report", "--gains", str(gains), "--rig", str(QUBE), "--model", str(model), "--monte-carlo",
                         "3", "--validate", *HELD[:1], *extra, "-o", str(page), "--json")
        assert result.exit_code == 0, result.stderr
        fits.append(json.loads(result.stdout)["summary"]["validation_fit"]["beta"])
    assert fits[0] == pytest.approx(fits[1], abs=1e-12)
    assert abs(fits[2] - fits[0]) > 0.01

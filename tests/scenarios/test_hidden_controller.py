"""The hidden controller estimated whole (docs/contract.md, "closed-loop logs").

The simulated case of :mod:`tests.hidden_case`: hanging-side logs at 250 Hz under an arm
LQR ``K = [5, -1, 0.4, -0.2]`` whose rates go through a backward-Euler 50 rad/s filter (the
matched 7.25 Hz), half a sample of input delay, only the excitation logged. With
``--estimate-feedback --refine --refine-delay`` the refinement estimates the controller's
gains (its alpha-rate gain too, which the least squares folds into rho4), offset and pole
with rho and the delay, from the logs alone. Before, the least squares' pole (5.85 Hz here)
and its folded k3 were held: rho1 came out 11 % off, rho3 6 %, rho5 5 %.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rip_cli.identify.logs import read_log
from rip_cli.identify.pipeline import IdentifySettings, identify
from tests.hidden_case import CUTOFF_HZ, DELAY, POLE, V_MAX, K, hidden_logs

#: A refinement of a few seconds on 12 runs: left out of the fast subset.
pytestmark = pytest.mark.slow

SETTINGS = dict(estimate_feedback=True, feedback_about="hanging", v_max=V_MAX, refine=True, refine_delay=True)


@pytest.fixture(scope="module")
def case(qube_rig):
    rig, data = hidden_logs(qube_rig)
    return rig, data


def test_every_rho_but_rho4_within_1_percent_and_the_pole_within_2(case):
    rig, data = case
    found = identify(read_log(data, "log hidden.csv"), IdentifySettings(**SETTINGS))
    ref = found.refiner
    assert ref.converged_, ref.verdict_
    error = found.rho / rig.plant.rho() - 1
    assert np.all(np.abs(np.delete(error, 3)) < 0.01), error
    assert abs(ref.pole_ / POLE - 1) < 0.02, (ref.pole_, POLE)
    assert abs(ref.velocity_cutoff_ / CUTOFF_HZ - 1) < 0.02, ref.velocity_cutoff_
    # The least squares' start was off (its own search of the pole, k3 folded into rho4):
    # the refinement moved it, which a held pole and k3 could not.
    assert abs(found.least_squares.velocity_cutoff / CUTOFF_HZ - 1) > 0.05
    assert found.least_squares.feedback_.K[2] == 0.0
    # The gains, the alpha-rate one included, and the delay.
    fb = found.feedback
    assert np.allclose(fb.K, K, rtol=0.02, atol=0.01), fb.K
    assert abs(fb.K[2] - K[2]) < 0.02, fb.K
    assert abs(ref.delay_ - DELAY) < 0.1, ref.delay_
    # With their joint covariance: positive variances, the errors within a few of its standard errors.
    cov = np.array(ref.hidden_["cov"], dtype=float)
    assert ref.hidden_["cov_names"] == ["k1", "k2", "k3", "k4", "v0", "pole", "delay"]
    assert cov.shape == (7, 7) and np.allclose(cov, cov.T) and np.all(np.diag(cov) > 0)
    std = np.sqrt(np.diag(cov))
    assert abs(ref.pole_ - POLE) < 6 * std[5] + 1e-4, (ref.pole_, std[5])
    assert fb.cov is not None and fb.cov.shape == (5, 5)
    # rho4 is the arm's own damping now, not rho4 + rho6 k3.
    assert abs(found.rho[3] / rig.plant.rho()[3] - 1) < 0.05, found.rho[3]


def test_the_command_line_reports_the_controller_whole(case, tmp_path, rip):
    rig, data = case
    log = tmp_path / "hidden.csv"
    log.write_bytes(data)
    out = tmp_path / "rho.npz"
    result = rip("identify", log, "--segment-col", "segment", "--estimate-feedback", "--feedback-about", "hanging",
                 "--v-max", "10", "--refine", "--refine-delay", "--json", "-o", out)
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    feedback = report["feedback"]
    assert feedback["mode"] == "estimated" and feedback["source"] == "refine"
    assert all(isinstance(k, float) for k in feedback["K"]) and abs(feedback["K"][2] - K[2]) < 0.02
    assert abs(feedback["pole"] / POLE - 1) < 0.02
    assert feedback["velocity_cutoff_estimated"] and feedback["velocity_cutoff_std_hz"] > 0
    assert set(feedback["std"]) == {"k1", "k2", "k3", "k4", "v0", "pole"}
    assert len(feedback["cov"]) == len(feedback["cov_names"]) == 7
    assert "arbitrary" not in feedback and "rho4" in feedback["identifiable"]
    assert report["refine"]["feedback"]["estimated"] is True
    # The artefact's inner loop is the refined controller, its cut-off the refined one.
    from rip_cli.artefacts.store import load_artefact

    arrays = load_artefact(out, "rip.rho/1").arrays
    assert np.allclose(arrays["feedback_K"], feedback["K"])
    assert math.isclose(float(arrays["feedback_velocity_cutoff"]), feedback["velocity_cutoff_hz"])
    shown = rip("show", out)
    assert shown.exit_code == 0 and "not identifiable" not in shown.stdout


def test_logs_without_a_controller_keep_the_least_squares_one(qube_rig):
    """Open-loop logs under --estimate-feedback: no rate gains, so no filter to tell k3 from rho4 (the
    joint fit drifts along that valley without converging); the refinement keeps the least squares'
    controller, says so, and rho comes out as without the joint estimate."""
    from tests.reallogs import at_rate, experiments, log_bytes

    rig = at_rate(qube_rig)
    segments = read_log(log_bytes(experiments(rig, 4, seed0=5)), "log open.csv")
    found = identify(segments, IdentifySettings(estimate_feedback=True, feedback_about="hanging", refine=True))
    assert found.refiner.converged_ and not found.refiner.fit_feedback and found.refiner.feedback_ is None
    assert any("could not be estimated whole" in w for w in found.warnings), found.warnings
    assert np.all(np.abs(found.rho / rig.plant.rho() - 1) < 0.01)
    assert found.to_dict()["feedback"]["K"][2] is None  # k3 folded into rho4, as before

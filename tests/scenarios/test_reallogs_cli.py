"""Real logs from the command line: `rip simulate`'s real-log effects, `rip identify
--feedback/--estimate-feedback`, the rho artefact's inner loop in `show` and `linearize
--inner-loop`, and no traceback from any numeric failure."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.artefacts.store import load_artefact, save_artefact
from rip_cli.identify.logs import read_log
from rip_cli.loop.closed_loop import open_loop
from tests.conftest import QUBE
from tests.reallogs import at_rate, experiments, hanging_lqr, log_bytes

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

K_HANG = "1,-1.2269,0.34307,-0.11416"  # hanging_lqr of the QUBE, rounded


@pytest.fixture(scope="module")
def closed_log(tmp_path_factory, qube_rig):
    from rip_cli.loop.law import LinearLaw

    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    path = tmp_path_factory.mktemp("closed") / "closed.csv"
    path.write_bytes(log_bytes(experiments(rig, 6, hidden=hidden, dropouts=1, seed0=11)))
    return path, hidden


def _simulate_args(tmp_path, name, *extra):
    out = tmp_path / name
    return out, ["simulate", QUBE, "-o", out, "--duration", "2", "--excitation", "prbs", "--amplitude", "7",
                 "--band", "0.5,10", "--seed", "3", "--json", *extra]


# --------------------------------------------------------------------------------------
# rip simulate


def test_simulate_hidden_controller_logs_only_the_excitation(rip, tmp_path):
    plain, args = _simulate_args(tmp_path, "plain.csv")
    assert rip(*args).exit_code == 0
    hidden, args = _simulate_args(tmp_path, "hidden.csv", "--hidden-gains", K_HANG, "--hidden-about", "hanging")
    result = rip(*args)
    assert result.exit_code == 0, result.stderr
    summary = result.json()
    assert summary["hidden_feedback"]["about"] == "hanging" and summary["closed_loop"]
    a, b = read_log(plain.read_bytes(), "a")[0], read_log(hidden.read_bytes(), "b")[0]
    np.testing.assert_allclose(a.v, b.v)  # the same excitation is logged...
    assert np.abs(a.alpha - b.alpha).max() > 0.1  # ...but the arm moved otherwise


def test_simulate_dropouts_random_start_and_coulomb(rip, tmp_path):
    out, args = _simulate_args(tmp_path, "real.csv", "--dropouts", "2", "--x0", "random", "--coulomb", "0.002")
    result = rip(*args)
    assert result.exit_code == 0, result.stderr
    summary = result.json()
    assert summary["samples"] == 1000 and len(summary["dropouts"]) == 2
    assert summary["coulomb_nm"] == 0.002
    assert summary["x0"] != [0.0, math.pi, 0.0, 0.0]
    seg = read_log(out.read_bytes(), "log")[0]
    assert len(seg) == 1000
    again = rip(*args)
    assert again.json()["x0"] == summary["x0"]  # deterministic for a seed


def test_coulomb_friction_is_integrated_accurately_and_brakes_the_arm(qube_rig):
    rho = qube_rig.plant.rho()
    c = 0.002 * qube_rig.plant.R / qube_rig.plant.k
    v = np.zeros(500)
    x0 = (0.0, math.pi, 3.0, 0.0)
    coarse = open_loop(rho, x0, v, 0.002, 2, coulomb_v=c)
    fine = open_loop(rho, x0, v, 0.002, 32, coulomb_v=c)
    assert np.abs(coarse - fine).max() < 1e-6  # the smooth sign keeps RK4 fourth-order
    free = open_loop(rho, x0, v, 0.002, 2)
    assert abs(coarse[-1, 0]) < abs(free[-1, 0]) - 0.05 and abs(coarse[-1, 2]) < 0.05


def test_simulate_feedback_and_its_hidden_aliases_are_one_option(rip, tmp_path):
    """``--feedback K --feedback-about R --feedback-v0 V`` is identify's vocabulary; the older
    ``--hidden-gains``, ``--hidden-about`` and ``--hidden-v0`` are its documented aliases
    (docs/contract.md, rip simulate): the same log, byte for byte."""
    new, args = _simulate_args(tmp_path, "new.csv", "--feedback", K_HANG, "--feedback-about", "hanging",
                               "--feedback-v0", "0.25")
    assert rip(*args).exit_code == 0
    old, args = _simulate_args(tmp_path, "old.csv", "--hidden-gains", K_HANG, "--hidden-about", "hanging",
                               "--hidden-v0", "0.25")
    assert rip(*args).exit_code == 0
    plain, args = _simulate_args(tmp_path, "plain.csv")
    assert rip(*args).exit_code == 0
    assert new.read_bytes() == old.read_bytes() != plain.read_bytes()


def test_simulate_refuses_hidden_gains_with_gains_and_bad_values(rip, tmp_path):
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": np.ones((1, 4)), "dt": np.array(0.002)}, {})
    _, args = _simulate_args(tmp_path, "x.csv", "--hidden-gains", K_HANG, "--gains", gains)
    result = rip(*args)
    assert result.exit_code == 1 and "give one of them" in result.stderr
    for extra, message in ((["--hidden-gains", "1,2"], "--feedback"), (["--coulomb", "-1"], "--coulomb"),
                           (["--dropouts", "500"], "--dropouts"), (["--hidden-about", "sideways"], "--feedback-about")):
        if extra[0] != "--hidden-gains" and extra[0] != "--hidden-about":
            _, args = _simulate_args(tmp_path, "x.csv", *extra)
        else:
            _, args = _simulate_args(tmp_path, "x.csv", *(extra if extra[0] == "--hidden-gains"
                                                           else ["--hidden-gains", K_HANG, *extra]))
        result = rip(*args)
        assert result.exit_code == 1 and message in result.stderr and "Traceback" not in result.stderr, extra


# --------------------------------------------------------------------------------------
# rip identify with a feedback


def test_identify_known_feedback_from_numbers_and_from_gains(rip, closed_log, tmp_path, qube_rig):
    log, hidden = closed_log
    out = tmp_path / "rho.npz"
    result = rip("identify", log, "-o", out, "--feedback", ",".join(repr(k) for k in hidden.K.tolist()),
                 "--feedback-about", "hanging", "--v-max", "10", "--json")
    assert result.exit_code == 0, result.stderr
    found = result.json()
    true = qube_rig.plant.rho()
    rho = np.array([found["rho"][f"rho{k}"] for k in range(1, 8)])
    std = np.array([found["std"][f"rho{k}"] for k in range(1, 8)])
    assert np.all(np.abs(rho - true) < 4 * std)  # 6 experiments: the 0.5 % test is in test_feedback.py
    assert found["feedback"]["mode"] == "known" and found["feedback"]["v_max"] == 10.0
    art = load_artefact(out, "rip.rho/1")
    np.testing.assert_allclose(art.arrays["feedback_K"], hidden.K)
    assert str(art.arrays["feedback_about"]) == "hanging" and not bool(art.arrays["feedback_estimated"])
    assert art.meta["feedback"]["mode"] == "known"
    gains = tmp_path / "inner.npz"
    save_artefact(gains, "rip.gains/1", {"K": hidden.K[None, :], "dt": np.array(0.008)}, {})
    again = rip("identify", log, "--feedback", gains, "--feedback-about", "hanging", "--v-max", "10", "--json")
    assert again.exit_code == 0, again.stderr
    assert again.json()["rho"] == found["rho"]
    # No --feedback-about: the side the logs sit on, here the hanging rest (docs/contract.md,
    # rip identify), not the upright, about which beta's error would wrap at ±pi on every sample.
    sided = rip("identify", log, "--feedback", gains, "--v-max", "10", "--json")
    assert sided.exit_code == 0, sided.stderr
    assert sided.json()["rho"] == found["rho"] and sided.json()["feedback"]["about"] == "hanging"


def test_identify_estimated_feedback_prints_the_identifiable_combination(rip, closed_log, tmp_path):
    log, _ = closed_log
    out = tmp_path / "rho.npz"
    result = rip("identify", log, "-o", out, "--estimate-feedback", "--feedback-about", "hanging", "--v-max", "10")
    assert result.exit_code == 0, result.stderr
    text = result.stdout + result.stderr
    assert "rho4_eff (arm damping incl. feedback)" in text
    assert "not identifiable" in text and "k3 = 0 by" in text
    shown = rip("show", out)
    assert shown.exit_code == 0
    assert "inner loop (estimated feedback on the motor)" in shown.stdout and "not identifiable" in shown.stdout
    assert "pendulum zero offset" in shown.stdout


def test_identify_feedback_option_errors(rip, closed_log):
    log, _ = closed_log
    for args, message in (
        (["--feedback", "1,2,3"], "--feedback"),
        (["--feedback", K_HANG, "--estimate-feedback"], "give one of them"),
        (["--estimate-feedback", "--feedback-about", "sideways"], "--feedback-about"),
        (["--estimate-feedback", "--v-max", "-3"], "--v-max"),
        (["--estimate-feedback", "--feedback-velocity-cutoff", "0"], "--feedback-velocity-cutoff"),
    ):
        result = rip("identify", log, *args)
        assert result.exit_code == 1, args
        assert message in result.stderr and result.stderr.count("\n") == 1, result.stderr


def test_linearize_inner_loop(rip, closed_log, tmp_path):
    log, _ = closed_log
    rho_file = tmp_path / "rho.npz"
    assert rip("identify", log, "-o", rho_file, "--estimate-feedback", "--feedback-about", "hanging",
               "--v-max", "10", "-q").exit_code == 0
    plain = rip("linearize", rho_file, "-o", tmp_path / "a.npz", "--json").json()
    inner = rip("linearize", rho_file, "-o", tmp_path / "b.npz", "--inner-loop", "--dt", "0.008", "--json").json()
    K = load_artefact(rho_file, "rip.rho/1").arrays["feedback_K"]
    A, B = np.array(plain["A"]), np.array(plain["B"])
    np.testing.assert_allclose(np.array(inner["A"]), A - B @ K[None, :], atol=1e-12)
    assert any("inner loop closed" in w for w in inner.get("notes", [])) or inner["A"] != plain["A"]
    no_loop = tmp_path / "plain.npz"
    assert rip("identify", log, "-o", no_loop, "--allow-inconsistent", "-q").exit_code == 0
    result = rip("linearize", no_loop, "-o", tmp_path / "c.npz", "--inner-loop")
    assert result.exit_code == 1 and "holds no inner loop" in result.stderr


# --------------------------------------------------------------------------------------
# No traceback


def test_a_numeric_failure_is_one_error_line_and_writes_nothing(rip, closed_log, tmp_path, monkeypatch):
    log, _ = closed_log
    out = tmp_path / "rho.npz"

    def broken(*args, **kwargs):
        raise np.linalg.LinAlgError("SVD did not converge")

    monkeypatch.setattr(np.linalg, "svd", broken)
    result = rip("identify", log, "-o", out, "--filter-cutoff", "15")
    assert result.exit_code == 1
    assert result.stderr.startswith("rip: error: the identification failed numerically (LinAlgError: SVD did not")
    assert result.stderr.count("\n") == 1 and not out.exists()


def test_non_finite_regressors_are_an_estimation_error():
    from rip_cli.core.errors import EstimationError
    from rip_cli.identify.regression import solve_regression

    X = np.ones((10, 2))
    X[3, 1] = np.inf
    with pytest.raises(EstimationError, match="not finite"):
        solve_regression(X, np.ones(10), ["a", "b"], ["rho1", "rho4"])


def test_simulate_an_identified_plant_with_its_inner_loop(rip, closed_log, tmp_path):
    """The identified plant + inner loop reproduces the log it was identified from."""
    log, _ = closed_log
    rho_file = tmp_path / "rho.npz"
    assert rip("identify", log, "-o", rho_file, "--estimate-feedback", "--feedback-about", "hanging",
               "--v-max", "10", "-q").exit_code == 0
    out, args = _simulate_args(tmp_path, "m.csv", "--model", rho_file, "--inner-loop")
    result = rip(*args)
    assert result.exit_code == 0, result.stderr
    summary = result.json()
    assert summary["inner_loop"] and summary["hidden_feedback"]["about"] == "hanging"
    K = load_artefact(rho_file, "rip.rho/1").arrays["feedback_K"]
    np.testing.assert_allclose(summary["hidden_feedback"]["K"], K)
    # Against the true plant under the true hidden loop, same excitation: the same motion.
    truth, args = _simulate_args(tmp_path, "t.csv", "--hidden-gains", K_HANG, "--hidden-about", "hanging")
    assert rip(*args).exit_code == 0
    a, b = read_log(out.read_bytes(), "a")[0], read_log(truth.read_bytes(), "b")[0]
    assert np.sqrt(np.mean((a.beta - b.beta) ** 2)) < 0.05
    result = rip("simulate", QUBE, "-o", tmp_path / "x.csv", "--inner-loop")
    assert result.exit_code == 1 and "--model" in result.stderr


def test_design_on_the_inner_loop_and_verify_with_it(rip, qube_rig, tmp_path):
    """An arm-centring inner loop (a reference fed to an inner loop) identified from its
    logs, the balance gains designed on A - B K_inner, verified with the loop running."""
    from rip_cli.loop.law import LinearLaw

    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback([1.5, 0.0, 0.05, 0.0], about="upright")
    log = tmp_path / "inner.csv"
    log.write_bytes(log_bytes(experiments(rig, 6, hidden=hidden, seed0=90)))
    rho_file, lin, gains = tmp_path / "rho.npz", tmp_path / "lin.npz", tmp_path / "gains.npz"
    found = rip("identify", log, "-o", rho_file, "--estimate-feedback", "--v-max", "10", "--json")
    assert found.exit_code == 0, found.stderr
    K = np.array(found.json()["feedback"]["K_loop"])
    assert abs(K[0] - 1.5) < 0.015 and abs(K[1]) < 0.02 and abs(K[3]) < 0.005
    assert rip("linearize", rho_file, "-o", lin, "--inner-loop", "--dt", "0.002", "-q").exit_code == 0  # the rig's rate
    assert rip("design", lin, "-o", gains, "--discrete", "-q").exit_code == 0
    result = rip("verify", gains, "--rig", QUBE, "--model", rho_file, "--inner-loop", "--json")
    assert result.exit_code == 0, result.stdout[-2000:] + result.stderr
    assert result.json()["passed"]
    missing = rip("verify", gains, "--rig", QUBE, "--inner-loop")
    assert missing.exit_code == 1 and "--inner-loop needs --model" in missing.stderr


def test_a_malformed_inner_loop_in_an_artefact_is_named(rip, tmp_path, qube_rig):
    rho = qube_rig.plant.rho()
    bad = tmp_path / "bad.npz"
    save_artefact(bad, "rip.rho/1", {"rho": rho, "rho_cov": np.eye(7) * 1e-8, "feedback_K": np.ones(3),
                                     "feedback_about": np.array("hanging")}, {})
    result = rip("linearize", bad, "-o", tmp_path / "l.npz", "--inner-loop")
    assert result.exit_code == 1 and "feedback_K" in result.stderr and "Traceback" not in result.stderr
    wrong = tmp_path / "wrong.npz"
    save_artefact(wrong, "rip.rho/1", {"rho": rho, "rho_cov": np.eye(7) * 1e-8, "feedback_K": np.ones(4),
                                       "feedback_about": np.array("sideways")}, {})
    result = rip("linearize", wrong, "-o", tmp_path / "l.npz", "--inner-loop")
    assert result.exit_code == 1 and "feedback_about" in result.stderr
    assert not (tmp_path / "l.npz").exists()

"""rip show CTRL.yaml (docs/contract.md, Controller file and rip show): tables, --json, --get, errors."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import QUBE, ROOT, run_rip

LAB = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"


def test_show_a_controller_file(rip, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    res = rip("show", LAB)
    assert res.exit_code == 0, res.stderr
    assert f"controller file {LAB}" in res.stdout
    for row in ("backward-euler", "target_theta", "target_alpha", "kp.beta", "applied"):
        assert row in res.stdout
    assert "u = -K x in rip's frame" in res.stdout


def test_show_json_and_get(rip):
    doc = rip("show", LAB, "--json").json()
    assert doc["law"] == "pd" and doc["kp"] == {"alpha": 2.0, "beta": 35.0} and doc["kd"] == {"alpha": 2.0, "beta": 3.0}
    assert doc["angles"] == {"alpha_sign": 1, "beta_sign": -1, "beta_offset": 0.0, "v_sign": 1}
    assert doc["velocity"]["filter"] == "backward-euler" and doc["velocity"]["pole"] == 1 / 1.1
    assert doc["rip_gains"] == [-2.0, 35.0, -2.0, 3.0] and doc["gains"] == [2.0, 35.0, 2.0, 3.0]
    assert doc["columns"] == ["target_theta", "target_alpha", "feedforward"] and doc["warnings"] == []
    assert rip("show", LAB, "--get", "velocity.tau").stdout == "50.0\n"
    assert rip("show", LAB, "--get", "reference.alpha").stdout == "target_theta\n"
    res = rip("show", LAB, "--get", "velocity.cutoff")
    assert res.exit_code == 1 and "has no 'velocity.cutoff' (there: filter, pole, tau)" in res.stderr


def test_a_rig_file_still_shows_as_a_rig(rip):
    assert rip("show", QUBE, "--json").json()["name"] == "qube-servo-2"


def test_a_bad_controller_file_exits_1_naming_every_key(rip, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sample_time: 0.002\nlaw: pd\nkp: {alpha: 2, beta: 35}\nkd: {alpha: 2}\n"
                   "velocity: {filter: euler, tau: 50}\nangles: {beta_sign: 0}\nvoltage: commanded\n")
    res = rip("show", bad)
    assert res.exit_code == 1 and res.stdout == ""
    line = res.stderr.strip()
    assert line.startswith(f"rip: error: controller file {bad}: 4 problems:") and "\n" not in line
    for key in ("'angles.beta_sign' must be 1 or -1", "'kd.beta'", "'velocity.filter' must be one of",
                "'voltage' must be one of applied, excitation"):
        assert key in line


def test_warnings_are_printed_and_refused_by_strict(rip, tmp_path):
    ringing = tmp_path / "ringing.yaml"
    ringing.write_text("sample_time: 0.002\nK: [1, 2, 3, 4]\nlaw: state-feedback\nvelocity: {filter: tustin, tau: 2000}\n")
    res = rip("show", ringing, "--json")
    assert res.exit_code == 0 and "negative pole" in res.stderr
    assert any("negative pole" in w for w in res.json()["warnings"])
    assert rip("show", ringing, "--strict").exit_code == 1


def test_a_controller_file_given_as_a_rig_is_named(rip, tmp_path):
    res = rip("simulate", LAB, "-o", tmp_path / "log.csv")
    assert res.exit_code == 1
    assert "is a YAML controller file, not a YAML rig file (arguments swapped?)" in res.stderr
    assert not (tmp_path / "log.csv").exists()


def test_simulate_runs_the_lab_controller_with_its_own_filter(rip, tmp_path, qube_rig):
    """simulate --gains CTRL.yaml (docs/contract.md, rip simulate): every logged command is
    the file's law on the logged readings, its rates through its own filter from rest."""
    import pandas as pd

    from rip_cli.loop.controller_file import load_controller
    from rip_cli.loop.law import LinearLaw

    ctrl = "configs/controllers/qube_decar_pd.yaml"
    res = rip("simulate", "configs/qube_servo2.yaml", "-o", tmp_path / "lab.csv", "--gains", ctrl,
              "--x0", "0.1,0.08,0,0", "--duration", "2", "--json")
    assert res.exit_code == 0, res.stderr
    log = pd.read_csv(tmp_path / "lab.csv")
    law = LinearLaw.from_spec(load_controller(ctrl))
    y = log[["alpha", "beta"]].to_numpy()
    d = law.velocity_filter.run(y)
    e = y.copy()
    e[:, 1] = np.remainder(e[:, 1] + np.pi, 2 * np.pi) - np.pi
    u = np.clip(-(e @ law.K[:2] + d @ law.K[2:]), -law.v_max, law.v_max)
    np.testing.assert_allclose(log["v"].to_numpy(), u, rtol=1e-8, atol=1e-8)  # CSV: 10 digits
    assert np.abs(log["beta"].to_numpy()[-100:]).max() < 0.02  # it balances the datasheet rig


def test_identify_names_every_missing_controller_column_with_its_key(tmp_path):
    """The contract's message (docs/contract.md, Controller file): key, column, log, all at once."""
    data = ROOT / "data" / "qube2_decar_upright"
    log = str(sorted(data.glob("*.csv.gz"))[0])
    controller = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
    text = controller.read_text()
    old = "reference: {alpha: target_theta, beta: target_alpha}"
    assert old in text
    broken = tmp_path / "columns.yaml"
    broken.write_text(text.replace(old, "reference: {alpha: nope, beta: target_alpha}").replace(
        "feedforward: feedforward ", "feedforward: ff_volts "))
    res = run_rip("identify", log, "--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input",
                  "--controller", broken, "--compare", QUBE, "-o", tmp_path / "rho.npz")
    assert res.exit_code == 1 and not (tmp_path / "rho.npz").exists()
    assert res.stderr.strip().splitlines() == [
        f"rip: error: controller file {broken}: reference.alpha: column 'nope' not in log {log}; "
        f"feedforward: column 'ff_volts' not in log {log} (columns: t, target_theta, target_alpha, theta, alpha, "
        "control_output, feedforward, plant_input, saturation)"]


def _with_tau(tmp_path, tau: str, velocity_filter: str = "tustin"):
    path = tmp_path / f"tau_{tau}.yaml"
    text = LAB.read_text()
    old = "velocity: {filter: backward-euler, tau: 50.0}"
    assert old in text
    path.write_text(text.replace(old, f"velocity: {{filter: {velocity_filter}, tau: {tau}}}"))
    return path


def _every_command(tmp_path, controller, chain):
    log = str(sorted((ROOT / "data" / "qube2_decar_upright").glob("*.csv.gz"))[0])
    return {
        "show": run_rip("show", controller),
        "design --compare": run_rip("design", chain / "linear.npz", "-o", tmp_path / "g.npz", "--compare", controller),
        "verify": run_rip("verify", controller, "--rig", QUBE, "--duration", "2", "--settle-time", "1"),
        "simulate --gains": run_rip("simulate", QUBE, "--gains", controller, "-o", tmp_path / "s.csv",
                                    "--duration", "0.5"),
        "identify --controller": run_rip("identify", log, "--alpha-col", "theta", "--beta-col", "alpha", "--v-col",
                                         "plant_input", "--controller", controller, "--compare", QUBE,
                                         "-o", tmp_path / "rho.npz"),
    }


def test_a_negative_pole_is_kept_with_a_warning_by_every_command(tmp_path, chain):
    """tustin, tau 1500 rad/s at 2 ms: pole -0.2, which rings but decays (docs/contract.md, Controller file)."""
    runs = _every_command(tmp_path, _with_tau(tmp_path, "1500"), chain)
    for command, res in runs.items():
        assert "pole must lie" not in res.stderr and "Traceback" not in res.stderr, (command, res.stderr)
    for command in ("show", "design --compare", "verify", "simulate --gains"):
        assert runs[command].exit_code in (0, 3), (command, runs[command].stderr)  # 3: verify's FAILED checks
    assert "negative pole (-0.2)" in runs["show"].stderr
    assert "negative pole (-0.2)" in runs["design --compare"].stderr


@pytest.mark.parametrize("tau, pole, what", [("1e-300", "1", "passes no rate at all"),
                                             ("1e300", "-1", "rings without decaying")])
def test_a_tau_that_makes_no_filter_is_refused_by_every_command_naming_velocity_tau(tmp_path, chain, tau, pole, what):
    controller = _with_tau(tmp_path, tau)
    message = (f"rip: error: controller file {controller}: 'velocity.tau' = {float(tau):g} rad/s gives the tustin "
               f"filter a pole of {pole} at sample_time 0.002 s: it {what} (the pole must lie strictly between "
               "-1 and 1)")
    for command, res in _every_command(tmp_path, controller, chain).items():
        assert res.exit_code == 1 and res.stderr.strip().splitlines() == [message], (command, res.stderr)


def test_a_filter_whose_start_up_outlasts_every_log_is_said_as_that(tmp_path):
    controller = _with_tau(tmp_path, "0.001")
    log = str(sorted((ROOT / "data" / "qube2_decar_upright").glob("*.csv.gz"))[0])
    res = run_rip("identify", log, "--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input",
                  "--controller", controller, "--compare", QUBE)
    assert res.exit_code == 1
    assert (f"controller file {controller}: its tustin velocity filter ('velocity.tau' = 0.001 rad/s, pole 0.999998 "
            "at 0.002 s) takes 3453878 samples (6908 s) to forget its start, more than every log holds (the "
            "longest: 10000 samples)") in res.stderr, res.stderr
    assert "no experiments were given" not in res.stderr

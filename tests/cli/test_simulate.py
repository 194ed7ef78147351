"""`rip simulate` as a user runs it: outputs, --json, stdout, closed loop, and every bad input."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from rip_cli.artefacts.store import save_artefact
from tests.conftest import QUBE, numerical_linearization


def test_writes_spec_log(rip, tmp_path):
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--duration", "2", "--seed", "3")
    assert res.exit_code == 0, res.stderr
    log = pd.read_csv(out)
    assert list(log.columns) == ["t", "alpha", "beta", "v"]
    assert len(log) == 1000
    assert log["t"].iloc[1] == pytest.approx(0.002)
    assert log["beta"].iloc[0] == pytest.approx(np.pi, abs=2 * np.pi / 2048)
    assert "samples" in res.stdout and "1000" in res.stdout


def test_json_summary_and_determinism(rip, tmp_path):
    a = rip("simulate", QUBE, "-o", tmp_path / "a.csv", "--duration", "1", "--json", "--seed", "7")
    b = rip("simulate", QUBE, "-o", tmp_path / "b.csv", "--duration", "1", "--json", "--seed", "7")
    summary = a.json()
    assert summary["samples"] == 500 and summary["duration"] == pytest.approx(1.0)
    assert set(summary) >= {"alpha_range", "beta_range", "v_range", "saturation_time"}
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()
    assert a.stdout == b.stdout.replace("b.csv", "a.csv")


def test_stdout_output_is_pure_csv(rip):
    res = rip("simulate", QUBE, "-o", "-", "--duration", "0.2", "--excitation", "chirp")
    assert res.exit_code == 0
    log = pd.read_csv(io.StringIO(res.stdout))
    assert list(log.columns) == ["t", "alpha", "beta", "v"] and len(log) == 100
    assert "samples" in res.stderr  # the summary went to stderr


def test_json_and_stdout_data_conflict(rip):
    res = rip("simulate", QUBE, "-o", "-", "--json")
    # A combination rip refuses, as every refused value (docs/contract.md, Exit codes).
    assert res.exit_code == 1 and "--json and '-o -' both want standard output" in res.stderr


def test_replay_file(rip, tmp_path):
    replay = tmp_path / "cmd.csv"
    replay.write_text("t,v\n0,0\n0.5,3\n1.0,-3\n")
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--excitation", replay, "--duration", "1.5", "--json")
    assert res.exit_code == 0, res.stderr
    v = pd.read_csv(out)["v"].to_numpy()
    np.testing.assert_array_equal(v[:250], 0.0)
    np.testing.assert_array_equal(v[250:500], 3.0)
    np.testing.assert_array_equal(v[500:], -3.0)


def test_no_quantize_and_x0(rip, tmp_path):
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--no-quantize", "--x0", "0,0.3,0,0", "--excitation", "zero",
              "--duration", "0.1")
    assert res.exit_code == 0
    beta = pd.read_csv(out)["beta"].to_numpy()
    assert beta[0] == pytest.approx(0.3) and beta[-1] > 0.3  # falls away from upright, not quantized
    assert not np.allclose(beta / (2 * np.pi / 2048), np.round(beta / (2 * np.pi / 2048)))


def numerical_lqr_gains(rho):
    """LQR gains from a finite-difference Jacobian (independent of rip's linearize)."""
    import control

    A, B = numerical_linearization(rho, np.zeros(4))
    K, _, _ = control.lqr(A, B, np.diag([5.0, 50.0, 1.0, 1.0]), 1.0)
    return np.asarray(K)


def test_closed_loop_with_gains_balances(rip, tmp_path, qube_rig):
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": numerical_lqr_gains(qube_rig.plant.rho()), "dt": np.array(0.0)}, {})
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--gains", gains, "--x0", "0,0.1,0,0", "--duration", "3", "--json")
    assert res.exit_code == 0, res.stderr
    assert res.json()["closed_loop"] is True
    log = pd.read_csv(out)
    assert np.abs(log["beta"]).max() < 0.2
    assert np.abs(log["beta"].to_numpy()[-250:]).max() < 0.02  # settled upright
    # The same gains with the sign flipped drop the pendulum.
    save_artefact(gains, "rip.gains/1", {"K": -numerical_lqr_gains(qube_rig.plant.rho()), "dt": np.array(0.0)}, {})
    rip("simulate", QUBE, "-o", out, "--gains", gains, "--x0", "0,0.1,0,0", "--duration", "3", "--quiet")
    assert np.abs(pd.read_csv(out)["beta"]).max() > 1.0


BAD_RIGS = {
    "missing.yaml": (None, "no such file"),
    "malformed.yaml": ("plant: {J0: 1\n", "not valid YAML"),
    "unknown.yaml": (QUBE.read_text().replace("  g: 9.81", "  g: 9.81\n  mass: 3"), "unknown key 'plant.mass'"),
    "missing_key.yaml": (QUBE.read_text().replace("  R: 8.4 ", "  #R: 8.4 "), "missing required key 'plant.R'"),
    "negative.yaml": (QUBE.read_text().replace("m1: 0.024", "m1: -0.024"), "'plant.m1' must be positive"),
    "zero_dt.yaml": (QUBE.read_text().replace("sample_time: 0.002", "sample_time: 0"), "'sensors.sample_time' must be between"),
    "no_sensors.yaml": (QUBE.read_text().split("sensors:")[0], "has no 'sensors' section, which simulate needs"),
}


@pytest.mark.parametrize("name", sorted(BAD_RIGS))
def test_bad_rig_files(rip, tmp_path, name):
    text, message = BAD_RIGS[name]
    rig = tmp_path / name
    if text is not None:
        rig.write_text(text)
    out = tmp_path / "log.csv"
    out.write_text("previous contents\n")
    res = rip("simulate", rig, "-o", out)
    assert res.exit_code == 1
    assert message in res.stderr and name in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr
    assert out.read_text() == "previous contents\n"  # not destroyed
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted({name, "log.csv"} - ({name} if text is None else set()))


@pytest.mark.parametrize(
    "args, message",
    [
        (["--duration", "0"], "--duration must be a positive number"),
        (["--duration", "-3"], "--duration must be a positive number"),
        (["--duration", "nan"], "--duration must be a positive number"),
        (["--duration", "0.001"], "shorter than two samples"),
        (["--excitation", "sine"], "unknown excitation 'sine'"),
        (["--x0", "0,1,2"], "--x0 needs 4 comma-separated numbers"),
        (["--x0", "0,1,2,__import__('os')"], "--x0"),
        (["--substeps", "0"], "--substeps must be at least 1"),
        (["--substeps", "100000000"], "at most 1000"),
        (["--amplitude", "nan"], "--amplitude must be a voltage"),
        (["--amplitude", "inf"], "--amplitude must be a voltage"),
        (["--amplitude", "-1"], "--amplitude must be a voltage"),
        (["--noise-std", "-1"], "--noise-std must be zero or positive"),
        (["--band", "5,1"], "--band must be two frequencies"),
        (["--gains", "nope.npz"], "no such file"),
    ],
)
def test_bad_options(rip, tmp_path, args, message):
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, *args)
    assert res.exit_code == 1, res.stderr
    assert message in res.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "content, message",
    [
        ("t,u\n0,1\n1,2\n", "missing column 'v'"),
        ("t,v\n0,1\n1,fast\n", "column 'v', row 3 holds 'fast'"),
        ("t,v\n0,1\n1,NaN\n", "column 'v', row 3"),
        ("t,v\n0,1\n1,inf\n", "column 'v', row 3"),
    ],
)
def test_bad_replay_files(rip, tmp_path, content, message):
    replay = tmp_path / "cmd.csv"
    replay.write_text(content)
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--excitation", replay)
    assert res.exit_code == 1
    assert message in res.stderr and "cmd.csv" in res.stderr
    assert not out.exists()


def test_wrong_artefact_as_gains(rip, tmp_path):
    rho = tmp_path / "rho.npz"
    save_artefact(rho, "rip.rho/1", {"rho": np.ones(7), "rho_cov": np.eye(7)}, {})
    res = rip("simulate", QUBE, "-o", tmp_path / "log.csv", "--gains", rho)
    assert res.exit_code == 1 and "is a rip.rho/1 artefact; expected rip.gains/1" in res.stderr


def test_help_has_example_and_imports_nothing_heavy():
    code = (
        "import sys\n"
        "from rip_cli.cli.app import app\n"
        "try:\n"
        "    app(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = [m for m in ('scipy', 'pandas', 'control', 'matplotlib', 'dask', 'distributed') if m in sys.modules]\n"
        "print('HEAVY', heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "HEAVY []" in out
    sim_help = subprocess.run([sys.executable, "-m", "rip_cli", "simulate", "--help"],
                              capture_output=True, text=True, check=True).stdout
    assert "Example:" in sim_help


def test_closed_loop_options_are_checked(rip, tmp_path, qube_rig):
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": numerical_lqr_gains(qube_rig.plant.rho()), "dt": np.array(0.0)}, {})
    for cutoff in ("-1", "0", "nan"):
        res = rip("simulate", QUBE, "-o", tmp_path / "log.csv", "--gains", gains, "--velocity-cutoff", cutoff)
        assert res.exit_code == 1 and "--velocity-cutoff must be a positive frequency" in res.stderr
    assert not (tmp_path / "log.csv").exists()


def test_gains_for_another_timing_warn(rip, tmp_path, qube_rig):
    """simulate --gains shares the loop's one timing check (rip_cli.loop.closed_loop.timing_mismatches)."""
    from rip_cli.loop.registry import gains_controller
    from rip_cli.loop.simulate import simulate_rig

    K_QUBE = np.array([[-2.236, 49.121, -1.854, 4.294]])

    sim = simulate_rig(qube_rig, 0.2, controller=gains_controller(K_QUBE, gains_dt=0.001), x0=(0, 0.05, 0, 0))
    assert sim.closed_loop and any("designed for dt = 0.001 s" in w for w in sim.warnings)
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": K_QUBE, "dt": np.array(0.001), "delay": np.array(1)}, {})
    res = rip("simulate", QUBE, "-o", tmp_path / "log.csv", "--gains", gains, "--x0", "0,0.05,0,0",
              "--duration", "0.2")
    assert res.exit_code == 0, res.stderr
    assert "designed for dt = 0.001 s" in res.stderr and "input delay of 1 sample(s)" in res.stderr

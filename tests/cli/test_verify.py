"""`rip verify` on the command line: options, tables, JSON, exit codes and messages (core: tests/verify/test_verify.py)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from tests.conftest import QUBE, SRV02
from tests.verify.test_verify import qube_K  # noqa: F401  (helpers and fixtures shared with the core tests)


def write_gains(path, K, dt=0.0):
    save_artefact(path, "rip.gains/1", {"K": np.asarray(K, float), "dt": np.array(dt)}, {"tool": "test"})
    return path



def write_rho(path, rho, cov):
    save_artefact(path, "rip.rho/1", {"rho": np.asarray(rho, float), "rho_cov": np.asarray(cov, float)}, {})
    return path



def test_verify_against_an_identified_model(rip, tmp_path, qube_rig, qube_K):
    rho = qube_rig.plant.rho() * 1.02  # an identification a little off the rig file
    cov = np.diag((0.02 * rho) ** 2)
    model = write_rho(tmp_path / "rho.npz", rho, cov)
    gains = write_gains(tmp_path / "gains.npz", qube_K)
    res = rip("verify", gains, "--rig", QUBE, "--model", model, "--monte-carlo", "8", "--duration", "2",
              "--settle-time", "1", "--x0", "0,0.1,0,0", "--json", "--seed", "4")
    assert res.exit_code == 0, res.stderr
    out = res.json()
    assert out["plant"]["kind"] == "identified" and out["plant"]["model"] == str(model)
    assert out["rho"]["rho1"] == pytest.approx(rho[0])
    assert out["monte_carlo"]["source"] == "rho_cov" and out["monte_carlo"]["plants"] == 8
    assert set(out["monte_carlo"]["worst"]["parameters"]) == {f"rho{k}" for k in range(1, 8)}
    # --spread means nothing with a covariance: said, not silently dropped.
    res = rip("verify", gains, "--rig", QUBE, "--model", model, "--monte-carlo", "2", "--spread", "0.2",
              "--duration", "1", "--settle-time", "0.5", "--x0", "0,0.1,0,0", "--json")
    assert "--spread is ignored" in res.stderr



def test_cli_pass_table_plot_and_report(rip, tmp_path, qube_K):
    gains = write_gains(tmp_path / "gains.npz", qube_K)
    plot, report = tmp_path / "out.png", tmp_path / "report.json"
    args = ["verify", gains, "--rig", QUBE, "--duration", "2", "--settle-time", "1", "--monte-carlo", "3"]
    res = rip(*args, "--plot", plot, "--report", report)
    assert res.exit_code == 0, res.stderr
    for word in ("upright", "settled", "arm_excursion", "saturation", "discrete_stability",
                 "monte_carlo_success", "PASSED", "Monte Carlo", "[rad]"):
        assert word in res.stdout
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and plot.stat().st_size > 20000
    as_json = rip(*args, "--json")
    assert as_json.exit_code == 0
    assert json.loads(report.read_text()) == as_json.json()
    out = as_json.json()
    assert out["passed"] is True
    assert all({"name", "passed", "value", "limit"} <= set(c) for c in out["checks"])



def test_cli_failing_gains_exit_3_with_json(rip, tmp_path, qube_K):
    gains = write_gains(tmp_path / "bad.npz", -qube_K, dt=0.001)
    res = rip("verify", gains, "--rig", QUBE, "--duration", "2", "--settle-time", "1", "--x0", "0,0.05,0,0",
              "--json")
    assert res.exit_code == 3
    out = res.json()
    assert out["passed"] is False and "upright" in out["failed"]
    assert any(not c["passed"] for c in out["checks"])
    assert "designed for dt = 0.001 s" in res.stderr
    table = rip("verify", gains, "--rig", QUBE, "--duration", "2", "--settle-time", "1", "--x0", "0,0.05,0,0")
    assert table.exit_code == 3 and "FAILED" in table.stdout and "FAIL" in table.stdout



def test_cli_x0_repeated_and_listed(rip, tmp_path, qube_K):
    gains = write_gains(tmp_path / "gains.npz", qube_K)
    res = rip("verify", gains, "--rig", SRV02, "--duration", "2", "--settle-time", "1",
              "--x0", "0,0.1,0,0;0,-0.1,0,0", "--x0", "0.2,0,0,0.5", "--json")
    assert res.exit_code in (0, 3), res.stderr
    assert [run["x0"] for run in res.json()["nominal"]] == [[0, 0.1, 0, 0], [0, -0.1, 0, 0], [0.2, 0, 0, 0.5]]



def test_cli_errors(rip, tmp_path, qube_rig, qube_K):
    good = write_gains(tmp_path / "good.npz", qube_K)
    base = ["--rig", QUBE]

    wrong_shape = tmp_path / "shape.npz"
    save_artefact(wrong_shape, "rip.gains/1", {"K": np.ones((4, 1)), "dt": np.array(0.0)}, {})
    res = rip("verify", wrong_shape, *base)
    assert res.exit_code == 1 and "'K' has shape (4, 1)" in res.stderr and "(1, 4)" in res.stderr
    assert "Traceback" not in res.stderr

    res = rip("verify", good, *base, "--model", good)  # a gains artefact given as the model
    assert res.exit_code == 1 and "is a rip.gains/1 artefact; expected rip.rho/1" in res.stderr

    linear = tmp_path / "linear.npz"
    save_artefact(linear, "rip.linear/1", {"A": np.eye(4), "B": np.ones((4, 1))}, {})
    res = rip("verify", linear, *base)
    assert res.exit_code == 1 and "expected rip.gains/1" in res.stderr

    import yaml

    for section in ("sensors", "actuator"):
        doc = yaml.safe_load(QUBE.read_text())
        del doc[section]
        rig = tmp_path / f"no_{section}.yaml"
        rig.write_text(yaml.safe_dump(doc))
        res = rip("verify", good, "--rig", rig)
        assert res.exit_code == 1 and f"no '{section}' section, which verify needs" in res.stderr, res.stderr

    bad_rho = write_rho(tmp_path / "bad_rho.npz", qube_rig.plant.rho() * [1, 1, 1, -1, 1, 1, 1], np.zeros((7, 7)))
    res = rip("verify", good, *base, "--model", bad_rho)
    assert res.exit_code == 1 and "not a model of a pendulum" in res.stderr and "rho4" in res.stderr

    not_cov = write_rho(tmp_path / "not_cov.npz", qube_rig.plant.rho(), -np.eye(7))
    res = rip("verify", good, *base, "--model", not_cov)
    assert res.exit_code == 1 and "'rho_cov' has a negative eigenvalue" in res.stderr

    for args, message in (
        (["--x0", "0,0.1,0"], "--x0 needs 4"),
        (["--x0", "0,abc,0,0"], "is not 4 numbers"),
        (["--x0", "0,0.5,0,0"], "starts outside --max-beta"),
        (["--duration", "2"], "--settle-time"),
        (["--spread", "-0.1", "--monte-carlo", "2"], "--spread"),
        (["--velocity-cutoff", "0"], "--velocity-cutoff"),
        (["--plot", str(tmp_path / "out.txt")], ".png, .pdf or .svg"),
        (["--report", str(tmp_path / "missing" / "r.json"), "--duration", "1", "--settle-time", "0.5"],
         "does not exist"),
    ):
        res = rip("verify", good, *base, *args)
        assert res.exit_code == 1, (args, res.stderr)
        assert message in res.stderr, (args, res.stderr)
        assert res.stderr.startswith("rip: error:") and res.stderr.count("\n") == 1

    assert rip("verify", good).exit_code == 2  # --rig is required
    assert rip("verify", good, *base, "--report", "-", "--json").exit_code == 1  # both want stdout
    assert not (tmp_path / "out.txt").exists()


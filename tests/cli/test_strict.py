"""--strict, --quiet and warnings; input size limits; progress; the help's own typical run."""

from __future__ import annotations

import json
import os
import shlex

import pytest

from tests.conftest import QUBE, run_rip

SHORT_VERIFY = ["--duration", "0.4", "--x0", "0,0.05,0,0", "--settle-time", "0.2"]


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    base = tmp_path_factory.mktemp("strict")
    assert run_rip("linearize", QUBE, "-o", base / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", base / "linear.npz", "-o", base / "gains.npz", "-q").exit_code == 0
    far = base / "far.yaml"
    far.write_text(QUBE.read_text().replace("  l1: 0.0645", "  l1: 1000"))
    return base


def test_strict_turns_a_warning_into_exit_1_and_writes_nothing(chain, tmp_path, monkeypatch):
    report = tmp_path / "v.json"
    # --spread without --monte-carlo warns; the checks themselves pass.
    args = ["verify", chain / "gains.npz", "--rig", QUBE, "--spread", "0.2", "--report", report, *SHORT_VERIFY]
    res = run_rip(*args)
    assert res.exit_code == 0 and "warning:" in res.stderr and report.exists()
    report.unlink()
    res = run_rip(*args, "--strict")
    assert res.exit_code == 1 and "--strict" in res.stderr and "nothing was written" in res.stderr
    assert not report.exists()
    monkeypatch.setenv("RIP_STRICT", "1")
    res = run_rip(*args)
    assert res.exit_code == 1 and not report.exists()


@pytest.mark.parametrize("command", [
    lambda d, out: ["linearize", d / "far.yaml", "-o", out],
    lambda d, out: ["simulate", d / "far.yaml", "-o", out, "--duration", "0.2"],
    lambda d, out: ["verify", d / "gains.npz", "--rig", d / "far.yaml", "--report", out, *SHORT_VERIFY],
])
def test_every_command_is_strict_about_rig_warnings(chain, tmp_path, command):
    out = tmp_path / "out.file"
    res = run_rip(*command(chain, out), "--strict")
    assert res.exit_code == 1 and "'plant.l1' = 1000 m is outside" in res.stderr
    assert "(0.01 to 1 m)" in res.stderr and not out.exists()


def test_quiet_never_hides_a_warning_and_json_carries_them(chain, tmp_path):
    res = run_rip("linearize", chain / "far.yaml", "-o", tmp_path / "l.npz", "--quiet")
    assert res.exit_code == 0 and res.stdout == ""
    assert "warning: rig file" in res.stderr and "'plant.l1'" in res.stderr
    res = run_rip("linearize", chain / "far.yaml", "-o", tmp_path / "l.npz", "--json")
    assert any("'plant.l1'" in w for w in res.json()["warnings"])
    res = run_rip("design", chain / "linear.npz", "-o", tmp_path / "g.npz", "--json")
    assert res.json()["warnings"] == []


def test_input_size_limit_is_named_and_can_be_raised(tmp_path, monkeypatch):
    log = tmp_path / "log.csv"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "2", "-q").exit_code == 0
    res = run_rip("identify", log, "--max-input-mb", "0.01")
    assert res.exit_code == 1 and "above the 10.2 KB input limit" in res.stderr and "--max-input-mb" in res.stderr
    monkeypatch.setenv("RIP_MAX_INPUT_MB", "0.01")
    assert "RIP_MAX_INPUT_MB" in run_rip("identify", log).stderr
    assert run_rip("identify", log, "--max-input-mb", "5", "-q").exit_code == 0
    res = run_rip("identify", "/dev/zero", "--max-input-mb", "1")
    assert res.exit_code == 1 and "larger than the 1 MB input limit" in res.stderr


def test_memory_is_estimated_before_a_run(chain, monkeypatch):
    res = run_rip("simulate", QUBE, "-o", "/dev/null", "--duration", "200000")
    assert res.exit_code == 1 and "needs about 93.1 GB of memory" in res.stderr
    # The Monte Carlo runs a chunk at a time: the chunk is what must fit in memory (the
    # plant cap, docs/contract.md, Every command, raised so the memory estimate is reached).
    monkeypatch.setenv("RIP_MAX_PLANTS", str(10**10))
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", str(10**9), "--chunk-size", str(10**9))
    assert res.exit_code == 1 and "TB of memory" in res.stderr and "--chunk-size" in res.stderr
    monkeypatch.delenv("RIP_MAX_PLANTS")
    monkeypatch.setenv("RIP_MAX_MEMORY_MB", "1")
    res = run_rip("simulate", QUBE, "-o", "/dev/null", "--duration", "10")
    assert res.exit_code == 1 and "1 MB is available" in res.stderr


@pytest.mark.slow
def test_progress_is_a_line_per_ten_percent_off_a_terminal(chain, tmp_path):
    args = ["verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "5", "--duration", "6", "--x0", "0,0.05,0,0"]
    res = run_rip(*args, "--json")
    lines = [line for line in res.stderr.splitlines() if line.startswith("progress: verifying")]
    # At most a line per tenth; the Monte Carlo advances by completed chunks, so a run of
    # few chunks may jump several tenths at once.
    percents = [int(line.split()[2].rstrip("%")) for line in lines]
    assert 2 <= len(lines) <= 11 and percents == sorted(set(percents)) and percents[-1] == 100, res.stderr
    assert json.loads(res.stdout)["passed"] is True
    res = run_rip(*args, "--quiet")
    assert res.stderr == ""


def test_simulate_reports_progress_and_the_log_is_the_same(tmp_path):
    """The open-loop run integrates in tenths to report progress: the numbers do not change."""
    res = run_rip("simulate", QUBE, "-o", tmp_path / "a.csv", "--duration", "2")
    lines = [line for line in res.stderr.splitlines() if line.startswith("progress: simulating")]
    assert len(lines) == 10 and lines[-1] == "progress: simulating 100% (1000 of 1000)", res.stderr
    assert run_rip("simulate", QUBE, "-o", tmp_path / "b.csv", "--duration", "2", "--quiet").stderr == ""
    assert (tmp_path / "a.csv").read_bytes() == (tmp_path / "b.csv").read_bytes()


def test_the_helps_typical_run_gives_no_warning(tmp_path, monkeypatch):
    from rip_cli.cli.app import app

    typical = app.info.help.split("Typical run:")[1].strip()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "qube_servo2.yaml").write_bytes(QUBE.read_bytes())
    for command in typical.split("&&"):
        argv = shlex.split(command)
        assert argv[0] == "rip"
        res = run_rip(*argv[1:], "--quiet")
        assert res.exit_code == 0, (command, res.stderr)
        assert "warning" not in res.stderr, (command, res.stderr)
    assert os.path.exists("gains.npz")

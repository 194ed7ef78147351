"""The Makefile as the README uses it, in a fresh copy of the repository's files."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

pytestmark = [pytest.mark.skipif(shutil.which("make") is None, reason="needs GNU make"), pytest.mark.slow]


@pytest.fixture
def clone(tmp_path):
    shutil.copy(ROOT / "Makefile", tmp_path / "Makefile")
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    return tmp_path


def make(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    return subprocess.run(["make", *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=300)


def test_readme_real_log_line_works_verbatim_on_a_fresh_clone(clone):
    """README step 6, dry run: out/<rig> is created, DELAY reaches identify, the user's options win."""
    shutil.copy(clone / "configs" / "srv02_rotpen.yaml", clone / "my_rig.yaml")
    (clone / "bench_log.csv").write_text("t,alpha,beta,v\n")
    res = make(clone, "-n", "demo", "RIG=my_rig.yaml", "LOG=bench_log.csv",
               "IDENTIFY_OPTS=--counts 2048 --beta-offset pi --segment-col run", "DT=0.002", "DELAY=1")
    assert res.returncode == 0, res.stderr
    assert (clone / "out" / "my_rig").is_dir()  # the bug: identify wrote into a missing $(OUT)
    identify = next(line for line in res.stdout.splitlines() if " identify " in line)
    assert identify.startswith("rip identify bench_log.csv -o out/my_rig/rho.npz --delay 1 --counts 2048")
    assert "--validate" not in identify  # a real log has no simulated twin
    assert "rip linearize out/my_rig/rho.npz -o out/my_rig/linear.npz --dt 0.002 --delay 1" in res.stdout
    assert "rip simulate" not in res.stdout


def test_out_dt_and_delay_default_from_the_rig_file(clone):
    res = make(clone, "-n", "demo", "RIG=configs/srv02_rotpen.yaml")
    assert res.returncode == 0, res.stderr
    assert "-o out/srv02_rotpen/log.csv" in res.stdout
    assert "identify out/srv02_rotpen/log.csv -o out/srv02_rotpen/rho.npz --delay 1 " in res.stdout
    assert "--dt 0.002 --delay 1" in res.stdout
    (clone / "configs" / "fast.yaml").write_text(
        (clone / "configs" / "qube_servo2.yaml").read_text().replace("sample_time: 0.002", "sample_time: 1e-3"))
    res = make(clone, "-n", "demo", "RIG=configs/fast.yaml")
    assert "linearize out/fast/rho.npz -o out/fast/linear.npz --dt 0.001 --delay 0" in res.stdout, res.stdout


def test_a_broken_rig_file_stops_make_with_rips_message(clone):
    (clone / "bad.yaml").write_text("plant: {J0: 1\n")
    res = make(clone, "-n", "demo", "RIG=bad.yaml")
    assert res.returncode != 0
    assert "rip: error: rig file bad.yaml: not valid YAML" in res.stderr
    assert "could not read sensors.sample_time from bad.yaml" in res.stderr
    # rip's message once, not once per value read from the rig file.
    res = make(clone, "-n", "demo", "RIG=nope.yaml")
    assert res.returncode != 0 and res.stderr.count("rip: error: rig file nope.yaml: no such file") == 1, res.stderr


def test_chain_runs_then_a_second_make_is_up_to_date_and_options_rerun_only_their_steps(clone):
    target = "out/qube_servo2/linear.npz"
    args = [target, "EXCITE=--duration 2", "VALIDATE_EXCITE=--duration 1.5"]
    res = make(clone, *args)
    assert res.returncode == 0, res.stderr
    assert (clone / target).is_file()
    again = make(clone, *args)
    assert again.returncode == 0 and f"'{target}' is up to date" in again.stdout, again.stdout
    assert make(clone, "-q", *args).returncode == 0
    changed = make(clone, *args, "IDENTIFY_OPTS=--skip 2")
    assert "rip identify" in changed.stdout and "rip simulate" not in changed.stdout
    assert "rip linearize" in changed.stdout


@pytest.mark.parametrize("variable, value", [
    ("RIG", "x; touch pwned #"),
    ("RIG", "configs/`touch pwned`.yaml"),
    ("OUT", "out/$$(touch pwned)"),
    ("LOG", "a|touch pwned"),
])
def test_shell_metacharacters_are_refused_before_anything_runs(clone, variable, value):
    """Even `make -n` runs $(shell ...): the value is refused before any of them."""
    res = make(clone, "-n", "demo", f"{variable}={value}")
    assert res.returncode != 0 and f"{variable}=" in res.stderr and "which the shell would act on" in res.stderr
    assert not (clone / "pwned").exists() and "Traceback" not in res.stderr
    res = make(clone, "clean", f"{variable}={value}")
    assert res.returncode != 0 and not (clone / "pwned").exists()


def test_a_rig_path_with_spaces_works(clone):
    (clone / "my rigs").mkdir()
    shutil.copy(clone / "configs" / "qube_servo2.yaml", clone / "my rigs" / "q 2.yaml")
    res = make(clone, "-n", "demo", "RIG=my rigs/q 2.yaml")
    assert res.returncode == 0, res.stderr
    assert "rip simulate 'my rigs/q 2.yaml' -o 'out/q 2/log.csv'" in res.stdout
    assert "--compare 'my rigs/q 2.yaml' --validate 'out/q 2/validate.csv'" in res.stdout
    assert (clone / "out" / "q 2").is_dir()
    assert "--dt 0.002 --delay 0" in res.stdout  # read from the rig through its quoted path


PASSED = ["RIG", "OUT", "LOG", "VALIDATE_LOG", "RIP", "DT", "DELAY", "EXCITE", "VALIDATE_EXCITE", "Q", "R", "MC",
          "VERIFY_OPTS", "IDENTIFY_OPTS"]


@pytest.mark.parametrize("variable", PASSED)
@pytest.mark.parametrize("sep, name", [("\n", "newline"), ("\t", "tab")])
def test_a_newline_or_tab_in_any_variable_adds_no_command(clone, variable, sep, name):
    """A value split into lines would be one command per line; refused, under -n and for real."""
    value = f"--duration 2{sep}touch PWNED{sep}true"
    for dry in (["-n"], []):
        res = make(clone, *dry, "OUT=out/mk", "DT=0.002", "DELAY=0", f"{variable}={value}", "out/mk/log.csv")
        assert res.returncode != 0, res.stdout
        assert f"{variable}=" in res.stderr and f"holds {name}" in res.stderr, res.stderr
        assert not (clone / "PWNED").exists()


def test_every_value_reaches_the_shell_quoted_word_by_word(clone):
    """Characters the refusal lets through (~, ^, %) still reach rip as literal words."""
    res = make(clone, "-n", "OUT=out/mk", "DT=0.002", "DELAY=0", "EXCITE=--duration 2 ~x ^y",
               "Q=5,50,0.1,0.5", "out/mk/gains.npz")
    assert res.returncode == 0, res.stderr
    assert "-o out/mk/log.csv --duration 2 '~x' '^y' --seed 1" in res.stdout
    assert "--discrete --q 5,50,0.1,0.5 --r 1" in res.stdout


@pytest.mark.parametrize("variable", ["IDENTIFY_ARGS", "VERIFY_ARGS", "q", "qs", "SHELL_CHARS", "unsafe", "RIPQ",
                                      "VALIDATE", "SHELL"])
def test_the_makefiles_own_helpers_cannot_be_replaced_from_the_command_line(clone, variable):
    res = make(clone, "-n", "OUT=out/mk", "DT=0.002", "DELAY=0", f"{variable}=x; touch PWNED", "out/mk/verify.json")
    assert res.returncode == 0, res.stderr
    assert "touch PWNED" not in res.stdout
    res = make(clone, "OUT=out/mk", "DT=0.002", "DELAY=0", f"{variable}=x; touch PWNED", "RIP=true",
               "out/mk/rho.npz")
    assert not (clone / "PWNED").exists(), res.stdout


def test_held_out_logs_reach_identify_when_log_is_real(clone):
    """README step 6: VALIDATE_LOG is identify's --validate for a real LOG, and a prerequisite."""
    for name in ("bench.csv", "held_1.csv", "held_2.csv"):
        (clone / name).write_text("t,alpha,beta,v\n")
    res = make(clone, "-n", "demo", "LOG=bench.csv", "VALIDATE_LOG=held_1.csv held_2.csv", "DT=0.002", "DELAY=0")
    assert res.returncode == 0, res.stderr
    identify = next(line for line in res.stdout.splitlines() if " identify " in line)
    assert identify.endswith("--validate held_1.csv held_2.csv"), identify
    res = make(clone, "-n", "demo", "LOG=bench.csv", "VALIDATE_LOG=missing.csv", "DT=0.002", "DELAY=0")
    assert res.returncode != 0 and "missing.csv" in res.stderr

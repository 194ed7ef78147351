"""Choices rip makes for the user are said (docs/contract.md, rip linearize, The C controller,
Monte Carlo in chunks, on Dask, rip verify, Closed-loop validation)."""

from __future__ import annotations

import shutil

import pytest

from rip_cli.cli.executor import idle_workers_note as _idle_workers_note
from tests.conftest import QUBE, run_rip


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """run_1.csv, run_10.csv, run_11.csv and run_2.csv: short simulated logs of one rig."""
    d = tmp_path_factory.mktemp("runs")
    assert run_rip("simulate", QUBE, "-o", d / "run_1.csv", "--duration", "3", "--seed", "1", "-q").exit_code == 0
    for i, name in enumerate(("run_10.csv", "run_11.csv", "run_2.csv")):
        assert run_rip("simulate", QUBE, "-o", d / name, "--duration", "3", "--seed", str(i + 2), "-q").exit_code == 0
    return d


def test_linearize_says_when_delay_replaces_the_identified_one(logs, tmp_path):
    rho, log = tmp_path / "rho.npz", tmp_path / "log.csv"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "6", "--seed", "1", "-q").exit_code == 0
    res = run_rip("identify", log, "-o", rho, "--feedback", "0.1,0,0,0", "--feedback-about",
                  "hanging", "--refine", "--refine-delay", "-q")
    assert res.exit_code == 0, res.stderr
    refused = run_rip("linearize", rho, "-o", tmp_path / "l.npz", "--inner-loop", "--dt", "0.008")
    assert refused.exit_code == 1 and "give --delay 0" in refused.stderr
    res = run_rip("linearize", rho, "-o", tmp_path / "l.npz", "--inner-loop", "--dt", "0.008", "--delay", "0")
    assert res.exit_code == 0, res.stderr
    lines = [line for line in res.stderr.splitlines() if line.startswith("warning: --delay 0 replaces")]
    assert len(lines) == 1 and "identified input delay of" in lines[0] and "drops it" in lines[0], res.stderr
    # Not said when the delay is the identified one (no --delay).
    res = run_rip("linearize", rho, "-o", tmp_path / "l2.npz", "--dt", "0.008")
    assert "replaces the identified" not in res.stderr


def test_the_c_export_without_an_identification_says_what_it_assumes(tmp_path):
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "-q").exit_code == 0
    res = run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "--discrete", "--export-c",
                  tmp_path / "gains.h", "--rig", QUBE)
    assert res.exit_code == 0, res.stderr
    assert "the pendulum encoder reads 0 upright" in res.stderr and "RIP_BETA_OFFSET_RAD" in res.stderr


def test_verify_names_the_files_it_writes(tmp_path):
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "-q").exit_code == 0
    report, plot = tmp_path / "r.json", tmp_path / "p.png"
    res = run_rip("verify", tmp_path / "gains.npz", "--rig", QUBE, "--duration", "2", "--settle-time", "1",
                  "--report", report, "--plot", plot)
    assert res.exit_code == 0, res.stderr
    assert " ".join(res.stdout.split()).endswith(f"written: {report}, {plot}")  # (wrapped at 80 columns)
    res = run_rip("verify", tmp_path / "gains.npz", "--rig", QUBE, "--duration", "2", "--settle-time", "1")
    assert "written:" not in res.stdout


@pytest.mark.parametrize("plants, chunk, workers, note", [
    (2000, 2000, 2, "2000 Monte Carlo plants are 1 chunk of --chunk-size 2000: 1 of the 2 workers will idle; "
                    "--chunk-size 1000 spreads them over 2"),
    (300, 2000, 4, "300 Monte Carlo plants are 1 chunk of --chunk-size 2000: 3 of the 4 workers will idle; "
                   "--chunk-size 250 spreads them over 2"),
    (4000, 2000, 2, None), (2000, 2000, 1, None), (0, 2000, 2, None), (250, 250, 2, None),
])
def test_fewer_chunks_than_workers_is_noted(plants, chunk, workers, note):
    assert _idle_workers_note(plants, chunk, workers) == (None if note is None else note)


@pytest.mark.slow
def test_a_dask_run_of_one_chunk_on_two_workers_says_so(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setenv("RIP_MAX_WORKERS", "2")
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "-q").exit_code == 0
    res = run_rip("verify", tmp_path / "gains.npz", "--rig", QUBE, "--duration", "1", "--settle-time", "0.5",
                  "--monte-carlo", "300", "--dask", "local:2")
    assert "note: 300 Monte Carlo plants are 1 chunk of --chunk-size 2000: 1 of the 2 workers will idle" in res.stderr


def test_an_unquoted_validate_pattern_that_swallowed_files_is_named(logs, tmp_path):
    """``--validate run_1*.csv`` unquoted: run_1.csv is held out, run_10 and run_11 are fitted."""
    folder = tmp_path / "runs"
    shutil.copytree(logs, folder)
    res = run_rip("identify", folder / "run_2.csv", "--validate", folder / "run_1.csv", folder / "run_10.csv",
                  folder / "run_11.csv", "--json")
    assert res.exit_code == 0, res.stderr
    shown = str(folder / "run_1*.csv")
    warned = [w for w in res.json()["warnings"] if "--validate got one log" in w]
    assert len(warned) == 1 and f"quote the pattern (--validate '{shown}')" in warned[0], res.json()["warnings"]
    # The pattern quoted (or the logs given on purpose, one fitted): nothing said.
    res = run_rip("identify", folder / "run_2.csv", folder / "run_10.csv", "--validate", folder / "run_1.csv",
                  "--json")
    assert not [w for w in res.json()["warnings"] if "--validate got one log" in w]

"""Each input file is read once per run (docs/contract.md, Artefacts): a command that
needs a file's kind, its values and its sha256 gets all three from one read."""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, ROOT, run_rip

CONTROLLER_FILE = ROOT / "configs/controllers/qube_decar_pd.yaml"


@pytest.fixture
def reads(monkeypatch):
    """The inputs read during a test, as ``"what path"``: every input goes through
    :func:`rip_cli.core.inputs.read_limited` (files and standard input alike)."""
    from rip_cli.core import inputs

    seen: list[str] = []
    real = inputs.read_limited

    def counted(handle, limit, where):
        seen.append(where)
        return real(handle, limit, where)

    monkeypatch.setattr(inputs, "read_limited", counted)
    return seen


def _times(reads: list[str], path) -> int:
    return sum(where.endswith(f" {path}") for where in reads)


def test_verify_reads_the_gains_the_rig_and_the_model_once(chain, reads):
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "0", "--json")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, chain / "gains.npz") == 1 and _times(reads, QUBE) == 1, reads


def test_verify_reads_a_controller_file_once(reads):
    res = run_rip("verify", CONTROLLER_FILE, "--rig", QUBE, "--monte-carlo", "0", "--json")
    assert res.exit_code in (0, 3), res.stderr
    assert _times(reads, CONTROLLER_FILE) == 1 and _times(reads, QUBE) == 1, reads


def test_report_reads_the_gains_and_the_rig_once(chain, tmp_path, reads):
    res = run_rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "0",
                  "-o", tmp_path / "report.html", "--quiet")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, chain / "gains.npz") == 1 and _times(reads, QUBE) == 1, reads


def test_design_reads_the_rig_and_the_compared_controller_once(chain, tmp_path, reads):
    res = run_rip("design", chain / "linear.npz", "-o", tmp_path / "gains.npz", "--rig", QUBE,
                  "--export-c", tmp_path / "gains.h", "--compare", CONTROLLER_FILE, "--quiet")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, QUBE) == 1 and _times(reads, CONTROLLER_FILE) == 1, reads
    assert _times(reads, chain / "linear.npz") == 1, reads


def test_linearize_reads_the_rig_once(tmp_path, reads):
    res = run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "--quiet")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, QUBE) == 1, reads


def test_simulate_reads_the_controller_file_once(tmp_path, reads):
    res = run_rip("simulate", QUBE, "--gains", CONTROLLER_FILE, "--duration", "0.2", "-o", tmp_path / "log.csv",
                  "--quiet")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, CONTROLLER_FILE) == 1 and _times(reads, QUBE) == 1, reads


@pytest.mark.parametrize("path", [QUBE, CONTROLLER_FILE], ids=["rig", "controller"])
def test_show_reads_a_yaml_file_once(path, reads):
    res = run_rip("show", path, "--json")
    assert res.exit_code == 0, res.stderr
    assert _times(reads, path) == 1, reads

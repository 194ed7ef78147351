"""Nothing injected, nothing believed: printed names escaped, verify reports re-derived, YAML 1.2.

docs/contract.md: Every command (control characters), rip report (re-derived verdict),
Rig file (YAML 1.2 numbers).
"""

from __future__ import annotations

import json
import math

import pytest

from rip_cli.identify.delays import fractional_shift
from tests.conftest import QUBE, run_rip

ESC = "\x1b"


def rig_with(tmp_path, filename: str, **replace) -> str:
    """The QUBE rig file with ``key: value`` lines replaced (``name``, ``alpha_cpr``, ``delay``...)."""
    lines = []
    for line in QUBE.read_text().splitlines():
        key = line.strip().split(":")[0]
        if key in replace:
            indent = line[: len(line) - len(line.lstrip())]
            line = f"{indent}{key}: {replace.pop(key)}"
        lines.append(line)
    path = tmp_path / filename
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------------------
# Control characters in printed names


def test_an_escape_sequence_in_a_rig_name_is_printed_escaped(tmp_path):
    rig = rig_with(tmp_path, "rig.yaml", name='"evil\\e[2J\\e]0;title\\x07"')
    for args in (["show", rig], ["simulate", rig, "-o", tmp_path / "log.csv", "--duration", "0.5"],
                 ["show", rig, "--get", "name"]):
        res = run_rip(*args)
        assert res.exit_code == 0, res.stderr
        assert ESC not in res.stdout + res.stderr and "\x07" not in res.stdout + res.stderr
        assert "evil\\x1b[2J" in res.stdout + res.stderr
    res = run_rip("show", rig, "--json")
    assert json.loads(res.stdout)["name"] == "evil\x1b[2J\x1b]0;title\x07"  # JSON keeps the value (escaped by JSON)


def test_an_escape_sequence_in_a_file_name_is_printed_escaped(tmp_path):
    missing = tmp_path / f"a{ESC}[2Jb.npz"
    res = run_rip("show", missing)
    assert res.exit_code == 1 and ESC not in res.stderr and "a\\x1b[2Jb.npz: no such file" in res.stderr
    res = run_rip("identify", tmp_path / f"log{ESC}]0;x\x07.csv")
    assert res.exit_code == 1 and ESC not in res.stderr and "\x07" not in res.stderr


def test_a_bidirectional_override_is_escaped(tmp_path):
    rig = rig_with(tmp_path, "rig.yaml", name='"abc\\u202Egnp.exe"')
    res = run_rip("show", rig)
    assert res.exit_code == 0 and "\u202e" not in res.stdout and "abc\\u202egnp.exe" in res.stdout


# --------------------------------------------------------------------------------------
# YAML 1.2 integers


def test_a_leading_zero_is_decimal_not_octal(tmp_path):
    rig = rig_with(tmp_path, "rig.yaml", alpha_cpr="04000")
    res = run_rip("show", rig, "--get", "sensors.alpha_cpr")
    assert res.exit_code == 0 and res.stdout.strip() == "4000"  # YAML 1.1 read 2048
    rig = rig_with(tmp_path, "octal.yaml", alpha_cpr="0o4000")
    assert run_rip("show", rig, "--get", "sensors.alpha_cpr").stdout.strip() == "2048"


def test_sexagesimal_is_text_and_refused_by_its_key(tmp_path):
    rig = rig_with(tmp_path, "rig.yaml", delay="1:00")
    res = run_rip("show", rig)
    assert res.exit_code == 1 and "'actuator.delay'" in res.stderr and "'1:00'" in res.stderr  # YAML 1.1 read 60


def test_yaml_integers_follow_1_2():
    from rip_cli.core.yamlio import load_yaml

    doc = load_yaml("a: 010\nb: 0x1f\nc: -0o17\nd: 1_000\ne: 190:20:30\nf: +7\ng: 0\n", "t")
    assert doc == {"a": 10, "b": 31, "c": -15, "d": 1000, "e": "190:20:30", "f": 7, "g": 0}


# --------------------------------------------------------------------------------------
# rip report re-derives verify's verdict


@pytest.fixture(scope="module")
def verified(tmp_path_factory):
    """Gains that fail one check (a settle band no loop reaches) and their verify report."""
    base = tmp_path_factory.mktemp("verified")
    assert run_rip("linearize", QUBE, "-o", base / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", base / "linear.npz", "-o", base / "gains.npz", "-q").exit_code == 0
    res = run_rip("verify", base / "gains.npz", "--rig", QUBE, "--duration", "2", "--settle-time", "1",
                  "--settle-band", "1e-12", "--report", base / "verify.json", "-q")
    assert res.exit_code == 3, res.stderr
    return base


def _report(base, tmp_path, edit) -> dict:
    data = json.loads((base / "verify.json").read_text())
    edit(data)
    path = tmp_path / "forged.json"
    path.write_text(json.dumps(data))
    res = run_rip("report", "--gains", base / "gains.npz", "--rig", QUBE, "--verify", path,
                  "-o", tmp_path / "r.html", "--json")
    assert res.exit_code == 0, res.stderr
    return res.json()


def _forge_pass(data):
    data["passed"] = True
    for check in data["checks"]:
        check["passed"] = True


@pytest.mark.parametrize("edit", [
    _forge_pass,
    lambda d: [d.update(passed="yes"), [c.update(passed="yes") for c in d["checks"]]],
    lambda d: [d.update(passed=math.nan), [c.update(passed=math.nan) for c in d["checks"]]],
], ids=["true", "yes", "nan"])
def test_a_forged_pass_is_not_verified(verified, tmp_path, edit):
    result = _report(verified, tmp_path, edit)
    assert result["verdict"] == "mismatch" and result["verify_passed"] is False
    assert any("check 'settled' says passed" in m and "fails" in m for m in result["mismatches"])


def test_an_honest_report_keeps_its_verdict(verified, tmp_path):
    result = _report(verified, tmp_path, lambda d: None)
    assert result["verdict"] == "failed" and not result["mismatches"]


@pytest.mark.slow
def test_a_monte_carlo_whose_counts_disagree_is_not_verified(tmp_path):
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "-q").exit_code == 0
    assert run_rip("verify", tmp_path / "gains.npz", "--rig", QUBE, "--duration", "2", "--settle-time", "1",
                   "--monte-carlo", "5", "--report", tmp_path / "verify.json", "-q").exit_code == 0
    result = _report(tmp_path, tmp_path, lambda d: d["monte_carlo"].update(passed_plants=1))
    assert result["verdict"] == "mismatch"
    assert any("1 of 5 plants passed but a success rate of 1" in m for m in result["mismatches"])


@pytest.mark.parametrize("edit", [
    lambda d: d.update(warnings=[{"a": 1}]),
    lambda d: d.update(mismatches="none"),
    lambda d: d["checks"][0].update(value=math.nan),
], ids=["dict-warning", "text-mismatches", "nan-value"])
def test_a_malformed_verify_report_is_one_error(verified, tmp_path, edit):
    data = json.loads((verified / "verify.json").read_text())
    edit(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    res = run_rip("report", "--gains", verified / "gains.npz", "--rig", QUBE, "--verify", path, "-o", tmp_path / "r.html")
    assert res.exit_code == 1 and "malformed entries" in res.stderr and len(res.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "r.html").exists()


# --------------------------------------------------------------------------------------
# The delay search on a log whose misfit keeps falling at the search's edge


@pytest.mark.parametrize("unexplained, best", [
    ({0: 1.0, 1: 0.5, 2: 0.2}, 1),  # a raw-counts log: the neighbour below the "best"
    ({3: 0.9, 4: 0.3, 5: 0.01}, 4),
    ({0: 1.0, 1: 0.1, 2: 0.9}, 1),
])
def test_the_fractional_shift_stays_within_half_a_sample(unexplained, best):
    vertex = fractional_shift(unexplained, best)
    assert best - 0.5 <= vertex <= best + 0.5 and (vertex * 2).is_integer()

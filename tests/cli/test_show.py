"""rip show: an artefact's whole lineage, a rig file, one value for scripts (--get)."""

from __future__ import annotations

import json

from tests.conftest import QUBE, SRV02


def test_show_prints_the_lineage_back_to_the_log(rip, tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "400")  # long temporary paths on one line each
    log, rho, linear, gains = (tmp_path / name for name in ("log.csv", "rho.npz", "linear.npz", "gains.npz"))
    assert rip("simulate", QUBE, "-o", log, "--duration", "4", "-q").exit_code == 0
    assert rip("identify", log, "-o", rho, "-q").exit_code == 0
    assert rip("linearize", rho, "-o", linear, "--dt", "0.002", "-q").exit_code == 0
    assert rip("design", linear, "-o", gains, "-q").exit_code == 0
    res = rip("show", gains)
    assert res.exit_code == 0
    text = res.stdout
    assert "lineage" in text
    # gains <- linear (its input: rho.npz) <- rho (its input: log.csv, with its sha256)
    lineage = text[text.index("lineage"):]
    assert lineage.count("made by") == 2
    assert lineage.index("rho.npz  rip.rho/1") < lineage.index("log.csv  file  sha256")


def test_show_a_rig_file_and_get_one_value(rip):
    assert rip("show", SRV02, "--get", "sensors.sample_time").stdout == "0.002\n"
    assert rip("show", SRV02, "--get", "actuator.delay").stdout == "1\n"
    assert rip("show", QUBE, "--get", "name").stdout == "qube-servo-2\n"
    assert rip("show", QUBE, "--json").json()["plant"]["m1"] == 0.024
    res = rip("show", QUBE, "--get", "sensors.rate")
    assert res.exit_code == 1 and "has no 'sensors.rate' (there: alpha_cpr, beta_cpr, sample_time)" in res.stderr


def test_get_on_an_artefact(rip, tmp_path):
    gains = tmp_path / "g.npz"
    assert rip("linearize", QUBE, "-o", tmp_path / "l.npz", "-q").exit_code == 0
    assert rip("design", tmp_path / "l.npz", "-o", gains, "-q").exit_code == 0
    assert rip("show", gains, "--get", "schema").stdout == "rip.gains/1\n"
    assert len(json.loads(rip("show", gains, "--get", "K").stdout)[0]) == 4
    assert rip("show", gains, "--get", "meta.inputs.0.schema").stdout == "rip.linear/1\n"

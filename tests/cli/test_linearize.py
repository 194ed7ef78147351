"""`rip linearize` on the command line: options, tables, JSON, exit codes and messages (core: tests/plant/test_linearize.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.store import load_artefact, save_artefact
from rip_cli.core.inputs import sha256_bytes
from rip_cli.plant import linearize as lin
from tests.conftest import QUBE, SRV02


def test_cli_from_rig_uses_its_sample_time_and_delay(rip, tmp_path):
    out = tmp_path / "lin.npz"
    res = rip("linearize", SRV02, "-o", out, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert set(d) >= {"sigma", "A", "B", "eigenvalues", "controllable"}
    assert d["discrete"]["dt"] == 0.002 and d["discrete"]["delay"] == 1
    assert any("sample_time" in n for n in d["notes"]) and any("actuator.delay" in n for n in d["notes"])
    artefact = load_artefact(out, "rip.linear/1")
    assert artefact["A"].shape == (4, 4) and artefact["B"].shape == (4, 1)
    assert artefact["Ad"].shape == (4, 4) and artefact["Bd"].shape == (4, 1)
    assert float(artefact["dt"]) == 0.002 and artefact["Ad_aug"].shape == (5, 5)
    assert artefact.meta["inputs"][0]["sha256"] == sha256_bytes(SRV02.read_bytes())
    from rip_cli.plant.rig import load_rig

    A, _ = lin.state_matrices(load_rig(SRV02).plant.rho())
    np.testing.assert_allclose(artefact["A"], A)



def test_cli_overrides_and_tables(rip, tmp_path):
    res = rip("linearize", SRV02, "-o", tmp_path / "lin.npz", "--dt", "0.01", "--delay", "0")
    assert res.exit_code == 0, res.stderr
    for word in ("sigma2", "rho2/rho1", "sigma4", "rho6/rho1", "controllable", "condition number", "Ad"):
        assert word in res.stdout
    artefact = load_artefact(tmp_path / "lin.npz", "rip.linear/1")
    assert float(artefact["dt"]) == 0.01 and int(artefact["delay"]) == 0



def test_cli_from_rho_artefact_keeps_lineage(rip, tmp_path, qube_rig):
    rho_path = tmp_path / "rho.npz"
    rho = qube_rig.plant.rho()
    save_artefact(rho_path, "rip.rho/1", {"rho": rho, "rho_cov": np.eye(7) * 1e-6}, {"tool": "rip", "note": "identified"})
    out = tmp_path / "lin.npz"
    res = rip("linearize", rho_path, "-o", out, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["discrete"] is None
    assert d["sigma"]["sigma2"] == pytest.approx(rho[1] / rho[0], rel=1e-14)
    artefact = load_artefact(out, "rip.linear/1")
    assert "dt" not in artefact.arrays
    assert artefact.meta["lineage"][0]["note"] == "identified"
    assert artefact.meta["inputs"][0]["schema"] == "rip.rho/1"



def test_cli_errors(rip, tmp_path, qube_rig):
    lin_path = tmp_path / "lin.npz"
    assert rip("linearize", QUBE, "-o", lin_path).exit_code == 0
    # a linear artefact where a rho artefact is expected
    res = rip("linearize", lin_path, "-o", tmp_path / "x.npz")
    assert res.exit_code == 1 and "rip.linear/1" in res.stderr and "expected rip.rho/1" in res.stderr
    rho_path = tmp_path / "rho.npz"
    save_artefact(rho_path, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-6}, {})
    res = rip("linearize", rho_path, "-o", tmp_path / "x.npz", "--delay", "2")
    assert res.exit_code == 1 and "--delay 2 needs a sample time" in res.stderr
    res = rip("linearize", QUBE, "-o", tmp_path / "x.npz", "--dt", "-0.1")
    assert res.exit_code == 1 and "--dt must be between 1e-06 and 1 s" in res.stderr
    res = rip("linearize", tmp_path / "missing.npz", "-o", tmp_path / "x.npz")
    assert res.exit_code == 1 and "no such file" in res.stderr
    assert not (tmp_path / "x.npz").exists()
    save_artefact(rho_path, "rip.rho/1", {"rho": np.ones(6)}, {})
    res = rip("linearize", rho_path, "-o", tmp_path / "x.npz")
    assert res.exit_code == 1 and "'rho'" in res.stderr and "(7,)" in res.stderr



def test_cli_warns_on_unphysical_rho(rip, tmp_path, qube_rig):
    rho = qube_rig.plant.rho().copy()
    rho[4] = -0.1  # negative pendulum damping
    rho_path = tmp_path / "rho.npz"
    save_artefact(rho_path, "rip.rho/1", {"rho": rho, "rho_cov": np.eye(7) * 1e-6}, {})
    res = rip("linearize", rho_path, "-o", tmp_path / "lin.npz", "--json")
    assert res.exit_code == 0
    assert res.json()["consistent"] is False and "rho5" in res.stderr


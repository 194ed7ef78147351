"""`rip design` on the command line: options, tables, JSON, exit codes and messages (core: tests/control/test_design.py)."""

from __future__ import annotations

import math
import shutil
import subprocess

import numpy as np
import pytest

from rip_cli.artefacts.gains import load_gains
from rip_cli.artefacts.store import save_artefact
from rip_cli.control import design as D
from tests.conftest import QUBE, SRV02
from tests.control.test_design import Q, R, plants  # noqa: F401  (helpers and fixtures shared with the core tests)


@pytest.fixture
def linear(tmp_path, rip):
    def make(rig=SRV02, *extra):
        path = tmp_path / f"lin-{len(list(tmp_path.iterdir()))}.npz"
        res = rip("linearize", rig, "-o", path, *extra)
        assert res.exit_code == 0, res.stderr
        return path

    return make



def test_cli_lqr_writes_gains_and_checks_the_sampled_loop(rip, tmp_path, linear, plants):
    gains = tmp_path / "gains.npz"
    res = rip("design", linear(), "-o", gains, "--q", "5,50,0.1,0.5", "--r", "1", "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["method"] == "lqr" and len(d["K"]) == 4 and all(len(p) == 2 for p in d["closed_loop_poles"])
    np.testing.assert_allclose(d["K"], D.lqr(*plants["srv02"], Q, R).K[0], rtol=1e-12)
    assert d["sampled"]["delay"] == 1 and len(d["sampled"]["poles"]) == 5 and d["sampled"]["stable"]
    assert {"gain_lower", "gain_upper", "phase_deg", "disk", "disk_phase_deg"} <= set(d["margins"])
    assert d["margins"]["gain_upper"] is None  # unbounded, as JSON null
    loaded = load_gains(gains)
    K, dt, artefact = loaded.K, loaded.dt, loaded.artefact
    np.testing.assert_array_equal(K[0], d["K"])
    assert dt == 0.0 and artefact.meta["inputs"][0]["schema"] == "rip.linear/1"
    assert artefact.meta["lineage"][0]["inputs"][0]["path"].endswith("srv02_rotpen.yaml")



def test_cli_tables(rip, tmp_path, linear):
    res = rip("design", linear(QUBE), "-o", tmp_path / "g.npz")
    assert res.exit_code == 0, res.stderr
    for word in ("K  (u = -K x)", "closed-loop poles", "damping", "phase margin", "disk margin", "as run at dt"):
        assert word in res.stdout, word
    assert rip("design", linear(QUBE), "-o", tmp_path / "g.npz", "--quiet").stdout == ""



def test_cli_discrete_includes_the_delay_states(rip, tmp_path, linear):
    gains = tmp_path / "gains.npz"
    res = rip("design", linear(), "-o", gains, "--discrete", "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["method"] == "dlqr" and d["dt"] == 0.002 and d["delay"] == 1
    assert len(d["closed_loop_poles"]) == 5 and max(math.hypot(*p) for p in d["closed_loop_poles"]) < 1
    loaded = load_gains(gains)
    K, dt = loaded.K, loaded.dt
    assert K.shape == (1, 4) and dt == 0.002
    res = rip("design", linear(), "-o", gains, "--discrete", "--poles", "-3+2j,-3-2j,-12,-12", "--json")
    assert res.exit_code == 0, res.stderr
    assert res.json()["method"] == "place-discrete" and len(res.json()["closed_loop_poles"]) == 5
    res = rip("design", linear(), "-o", gains, "--discrete", "--dt", "0.005", "--json")
    assert res.exit_code == 0 and res.json()["dt"] == 0.005



def test_cli_refuses_a_digital_loop_that_the_delay_breaks(rip, tmp_path, linear):
    lin_path = linear(QUBE, "--delay", "25")
    res = rip("design", lin_path, "-o", tmp_path / "g.npz")
    assert res.exit_code == 1 and "25-sample input delay" in res.stderr and "--discrete" in res.stderr
    assert not (tmp_path / "g.npz").exists()



@pytest.mark.parametrize(
    "args, message",
    [
        (("--q", "1,2,3"), "--q needs 4 comma-separated numbers"),
        (("--q", "1,2,3,__import__('os')"), "is not a number"),
        (("--q", "1,-2,3,4"), "--q weights must be zero or positive"),
        (("--r", "-1"), "--r must be positive"),
        (("--r", "0"), "--r must be positive"),
        (("--poles", "-3+2j,-1,-2,-4"), "no conjugate partner -3-2j"),
        (("--poles", "-3+2j,-3-2j,-1"), "--poles needs 4"),
        (("--poles", "1,-2,-3,-4"), "not in the open left half-plane"),
        (("--poles", "-1,-2,-3,-4", "--q", "1,1,1,1"), "not both"),
        (("--poles", "-1,-2,-3,-4", "--lqr"), "--lqr and --poles"),
        (("--export-c", "gains.h"), "--export-c needs --rig"),
        (("--dt", "-1"), "--dt must be between 1e-06 and 1 s, got -1"),
    ],
)
def test_cli_option_errors(rip, tmp_path, linear, args, message):
    gains = tmp_path / "gains.npz"
    gains.write_bytes(b"previous")
    res = rip("design", linear(), "-o", gains, *args)
    assert res.exit_code == 1, res.stdout
    assert message in res.stderr and "Traceback" not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1
    assert gains.read_bytes() == b"previous"



def test_cli_wrong_artefacts(rip, tmp_path, qube_rig):
    rho_path = tmp_path / "rho.npz"
    save_artefact(rho_path, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-6}, {})
    res = rip("design", rho_path, "-o", tmp_path / "g.npz")
    assert res.exit_code == 1 and "is a rip.rho/1 artefact; expected rip.linear/1" in res.stderr
    bad = tmp_path / "bad.npz"
    save_artefact(bad, "rip.linear/1", {"A": np.eye(4), "B": np.ones((3, 1))}, {})
    res = rip("design", bad, "-o", tmp_path / "g.npz")
    assert res.exit_code == 1 and "'B' has shape (3, 1)" in res.stderr
    res = rip("design", tmp_path / "g.npz", "-o", tmp_path / "g2.npz")
    assert res.exit_code == 1 and "no such file" in res.stderr
    lin_path = tmp_path / "lin.npz"
    assert rip("linearize", rho_path, "-o", lin_path).exit_code == 0
    res = rip("design", lin_path, "-o", tmp_path / "g.npz", "--discrete")
    assert res.exit_code == 1 and "--discrete needs a sample time" in res.stderr



def test_cli_export_c_needs_real_encoders(rip, tmp_path, linear):
    rig = tmp_path / "ideal.yaml"
    rig.write_text(QUBE.read_text().replace("alpha_cpr: 2048", "alpha_cpr: null"))
    res = rip("design", linear(), "-o", tmp_path / "g.npz", "--export-c", tmp_path / "g.h", "--rig", rig)
    assert res.exit_code == 1 and "sensors.alpha_cpr" in res.stderr and "counts per revolution" in res.stderr
    assert not (tmp_path / "g.npz").exists() and not (tmp_path / "g.h").exists()



@pytest.mark.skipif(shutil.which("cc") is None, reason="no system C compiler")
def test_exported_header_compiles_and_carries_the_gains(rip, tmp_path, linear):
    gains, header = tmp_path / "gains.npz", tmp_path / "gains.h"
    res = rip("design", linear(), "-o", gains, "--discrete", "--export-c", header, "--rig", SRV02, "--json")
    assert res.exit_code == 0, res.stderr
    loaded = load_gains(gains)
    K, dt, artefact = loaded.K, loaded.dt, loaded.artefact
    main = tmp_path / "main.c"
    main.write_text(
        '#include <stdio.h>\n#include "gains.h"\n'
        "int main(void) {\n"
        "    const double x[RIP_N_STATES] = {0.0, 0.01, 0.0, 0.0};\n"
        '    printf("%.17g %.17g %.17g %.17g\\n", RIP_K[0], RIP_K[1], RIP_K[2], RIP_K[3]);\n'
        '    printf("%.17g %.17g %.17g %d\\n", RIP_SAMPLE_TIME_S, RIP_ALPHA_RAD_PER_COUNT, RIP_V_MAX_V, RIP_DELAY_SAMPLES);\n'
        '    printf("%s %.17g\\n", RIP_GAINS_SHA256, rip_voltage(x));\n'
        "    return 0;\n}\n"
    )
    exe = tmp_path / "main"
    subprocess.run(
        ["cc", "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", exe, main], check=True, cwd=tmp_path
    )
    lines = subprocess.run([exe], check=True, capture_output=True, text=True).stdout.splitlines()
    np.testing.assert_array_equal([float(v) for v in lines[0].split()], K[0])
    sample_time, scale, v_max, delay = lines[1].split()
    assert float(sample_time) == dt == 0.002 and float(scale) == 2 * math.pi / 4096
    assert float(v_max) == 10.0 and int(delay) == 1
    sha, u = lines[2].split()
    assert sha == artefact.sha256 == res.json()["gains_sha256"]
    assert float(u) == pytest.approx(-K[0, 1] * 0.01, rel=1e-15)



def test_cli_show_dumps_any_artefact(rip, tmp_path, linear):
    gains = tmp_path / "gains.npz"
    lin_path = linear()
    assert rip("design", lin_path, "-o", gains).exit_code == 0
    res = rip("show", gains, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    loaded = load_gains(gains)
    K, dt, artefact = loaded.K, loaded.dt, loaded.artefact
    assert d["schema"] == "rip.gains/1" and d["sha256"] == artefact.sha256
    assert d["arrays"]["K"] == K.tolist() and d["arrays"]["dt"] == dt and d["shapes"]["K"] == [1, 4]
    assert d["meta"]["inputs"][0]["schema"] == "rip.linear/1"
    res = rip("show", lin_path)
    assert res.exit_code == 0 and "rip.linear/1" in res.stdout and "Ad_aug" in res.stdout
    # complex numbers become [re, im]; non-finite numbers mark a damaged artefact
    odd = tmp_path / "odd.npz"
    rho = np.arange(1.0, 8.0)
    save_artefact(odd, "rip.rho/1", {"rho": rho, "rho_cov": np.eye(7), "std": np.array([1 + 2j])}, {})
    d = rip("show", odd, "--json").json()
    assert d["arrays"]["rho"] == rho.tolist() and d["arrays"]["std"] == [[1.0, 2.0]]
    save_artefact(odd, "rip.rho/1", {"rho": np.array([1.0, np.inf, 2, 3, 4, 5, 6]), "rho_cov": np.eye(7)}, {})
    res = rip("show", odd, "--json")
    assert res.exit_code == 1 and "array 'rho' holds NaN or infinite values" in res.stderr
    res = rip("show", QUBE)  # a rig file is shown as one (`rip show RIG.yaml --get KEY`)
    assert res.exit_code == 0 and "sensors.sample_time" in res.stdout
    (tmp_path / "log.npz").write_text("t,alpha,beta,v\n0,0,0,0\n")
    res = rip("show", tmp_path / "log.npz")
    assert res.exit_code == 1 and "not a .npz artefact; it is CSV text" in res.stderr



def test_cli_help_has_examples_and_the_real_defaults(rip):
    res = rip("design", "--help")
    assert res.exit_code == 0 and "Example" in res.stdout
    assert ",".join(f"{v:g}" for v in D.DEFAULT_Q) in res.stdout
    for command in ("linearize", "show"):
        assert "Example" in rip(command, "--help").stdout



def test_cli_export_c_warns_when_the_rig_differs(rip, tmp_path, linear):
    # gains checked without delay (QUBE model), header for a rig with one sample of delay
    res = rip(
        "design", linear(QUBE), "-o", tmp_path / "g.npz", "--export-c", tmp_path / "g.h", "--rig", SRV02, "--json"
    )
    assert res.exit_code == 0, res.stderr
    assert "input delay of 0 sample(s)" in res.stderr and "actuator.delay = 1" in res.stderr
    assert res.json()["header"] == str(tmp_path / "g.h")


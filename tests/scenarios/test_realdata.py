"""The real QUBE-Servo 2 balancing logs of data/qube2_decar_upright/ (their README): read as
rip identify reads them, their sign convention, and the lab controller's file against them."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from rip_cli.core.csvtable import read_csv_bytes
from rip_cli.identify.logs import LogOptions, read_log
from rip_cli.loop.controller_file import check_columns, check_log_timing, load_controller
from tests.conftest import ROOT

DATA = ROOT / "data" / "qube2_decar_upright"
LOGS = sorted(DATA.glob("*.csv.gz"))
LAB = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
#: The options the data's README gives (rip's beta = -alpha, arm = theta).
OPTIONS = ("--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input", "--beta-sign", "-1")
READ_AS = LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input", beta_sign=-1)
COLUMNS = ["t", "target_theta", "target_alpha", "theta", "alpha", "control_output", "feedforward", "plant_input",
           "saturation"]


def test_the_data_travels_with_its_licence_and_readme():
    assert len(LOGS) == 6
    licence = (DATA / "LICENSE").read_text()
    assert licence.startswith("MIT License") and "Copyright (c) 2023 DECAR" in licence
    readme = (DATA / "README.md").read_text()
    assert "decargroup/closed_loop_koopman" in readme and "MIT" in readme
    for log in LOGS:
        assert log.name in readme
        assert log.read_bytes()[:2] == b"\x1f\x8b"  # gzip, as copied
    assert "kp_alpha = 35.0" in (DATA / "controller.toml").read_text()


@pytest.mark.parametrize("log", LOGS, ids=lambda p: p.name[5:20])
def test_each_log_reads_with_the_readmes_options(log):
    data = log.read_bytes()
    frame = read_csv_bytes(data, f"log {log.name}")
    assert list(frame.columns) == COLUMNS  # the space after each comma is not part of the names
    (seg,) = read_log(data, f"log {log.name}", READ_AS)
    assert len(seg) == 10_000 and seg.dt == pytest.approx(0.002, rel=1e-9)
    # rip's beta is minus the log's alpha, and 0 is upright: balanced, it stays near 0.
    np.testing.assert_array_equal(seg.beta, -frame["alpha"].to_numpy(float))
    assert np.abs(seg.beta).max() < 0.2 and np.median(np.abs(seg.beta)) < 0.03
    np.testing.assert_array_equal(seg.alpha, frame["theta"].to_numpy(float))
    np.testing.assert_array_equal(seg.v, frame["plant_input"].to_numpy(float))
    assert np.abs(seg.v).max() <= 10.0


def test_rip_identify_reads_the_folder(rip):
    """The folder through rip identify's own option parsing: six gzip logs, recorded as stored."""
    res = rip("identify", DATA, *OPTIONS, "--json", "--allow-inconsistent", "-q")
    assert res.exit_code == 0, res.stderr
    logs = res.json()["logs"]
    assert [entry["path"] for entry in logs] == [str(p) for p in LOGS]
    assert [entry["samples"] for entry in logs] == [10_000] * 6
    assert [entry["sha256"] for entry in logs] == [hashlib.sha256(p.read_bytes()).hexdigest() for p in LOGS]


def test_the_wrong_sign_reads_the_pendulum_as_it_is_logged():
    """Without --beta-sign -1 beta is the log's alpha: the same magnitudes, the opposite sign."""
    data = LOGS[0].read_bytes()
    (right,) = read_log(data, "log", READ_AS)
    (wrong,) = read_log(data, "log", LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input"))
    np.testing.assert_array_equal(wrong.beta, -right.beta)


def _filtered(x: np.ndarray, p: float, T: float) -> np.ndarray:
    """The controller's rates: ``d_k = p d_{k-1} + (1 - p) (x_k - x_{k-1}) / T`` from ``x_{-1} = d_{-1} = 0``."""
    d = np.zeros_like(x)
    last, rate = 0.0, 0.0
    for k, value in enumerate(x):
        rate = p * rate + (1 - p) * (value - last) / T
        last = value
        d[k] = rate
    return d


@pytest.mark.parametrize("log", LOGS[::2], ids=lambda p: p.name[5:20])
def test_the_controller_file_reproduces_the_logged_voltage_in_rips_frame(log):
    """The lab's PD, as its file states it and mapped to rip's frame (rip_gains), gives the
    logged control_output from rip's angles, and with the feedforward and the clamp the
    plant_input rip reads as v."""
    spec = load_controller(LAB)
    data = log.read_bytes()
    frame = read_csv_bytes(data, "log")
    check_columns(spec, list(frame.columns), f"log {log.name}")
    (seg,) = read_log(data, "log", READ_AS)
    check_log_timing(spec, seg.dt, f"log {log.name}")
    p, T = spec.pole(seg.dt), seg.dt
    x_tilde = np.stack([seg.alpha, seg.beta - spec.beta_offset,
                        _filtered(seg.alpha, p, T), _filtered(seg.beta - spec.beta_offset, p, T)])
    r = np.stack([frame[spec.reference[a]].to_numpy(float) for a in ("alpha", "beta")])
    dr = np.stack([_filtered(row, p, T) for row in r])
    ff = frame[spec.feedforward].to_numpy(float)
    G = spec.gains
    law = -spec.rip_gains() @ x_tilde - spec.v_sign * (G[:2] @ r + G[2:] @ dr)
    np.testing.assert_allclose(law, frame["control_output"].to_numpy(float), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.clip(law + spec.v_sign * ff, -spec.v_max, spec.v_max), seg.v, rtol=0, atol=1e-9)


def test_the_controller_is_of_these_logs_and_not_of_others():
    from rip_cli.core.errors import InputError

    spec = load_controller(LAB)
    with pytest.raises(InputError, match="reference.alpha: column 'target_theta' not in log sim.csv"):
        check_columns(spec, ["t", "alpha", "beta", "v"], "log sim.csv")
    with pytest.raises(InputError, match="sample_time 0.002 s"):
        check_log_timing(spec, 0.001, "log sim.csv")
    assert math.isclose(spec.pole(), 1 / (1 + 50 * 0.002))

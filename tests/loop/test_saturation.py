"""Saturation is counted where the voltage is clamped, whoever clamps it: rip's amplifier,
a controller file's own law clamp ``v_max``, or the swing-up's voltage bound
(docs/contract.md, rip simulate and rip verify; :meth:`ClosedLoop._clamp`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controllers import StateFeedback
from rip_cli.loop.registry import load_controller_source
from tests.conftest import QUBE

ROOT = Path(__file__).resolve().parents[2]
PD = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"


def clamped_controller(tmp_path, v_max: float) -> Path:
    """The DECAR PD file with its law's clamp at ``v_max`` volts (the rig's amplifier is at 10 V)."""
    text = PD.read_text().replace("v_max: 10.0", f"v_max: {v_max}")
    assert f"v_max: {v_max}" in text
    path = tmp_path / "ctrl.yaml"
    path.write_text(text)
    return path


def test_the_loop_counts_the_law_clamp(qube_rig, tmp_path):
    """A law clamping at 2 V under a 10 V amplifier: every sample at ±2 V is saturated, and no other."""
    source = load_controller_source(clamped_controller(tmp_path, 2.0))
    loop = ClosedLoop.from_rig(qube_rig, source.controller, quantized=False)
    result = loop.run(qube_rig.plant.rho(), [0.0, 0.1, 0.0, 0.0], 2000)
    v, saturated = result.v[:, 0], result.saturated[:, 0]
    at_clamp = np.abs(v) == 2.0
    assert at_clamp.sum() > 10  # the test can tell
    assert np.abs(v).max() == 2.0
    np.testing.assert_array_equal(saturated, at_clamp)


def test_the_amplifier_clamp_is_still_counted(qube_rig):
    """Gains (no clamp of their own) beyond the rig's 10 V: counted by the amplifier, as before."""
    loop = ClosedLoop.from_rig(qube_rig, StateFeedback(np.array([[-2.0, 60.0, -1.5, 5.0]])), quantized=False)
    result = loop.run(qube_rig.plant.rho(), [0.0, 0.3, 0.0, 0.0], 500)
    v, saturated = result.v[:, 0], result.saturated[:, 0]
    assert saturated.any()
    np.testing.assert_array_equal(saturated, np.abs(v) == 10.0)


def test_no_clamp_no_saturation(qube_rig, tmp_path):
    """A law whose clamp is never reached counts nothing."""
    source = load_controller_source(clamped_controller(tmp_path, 10.0))
    loop = ClosedLoop.from_rig(qube_rig, source.controller, quantized=False)
    result = loop.run(qube_rig.plant.rho(), [0.0, 0.02, 0.0, 0.0], 500)
    assert np.abs(result.v).max() < 10.0 and not result.saturated.any()


def test_cli_simulate_counts_the_law_clamp(rip, tmp_path):
    ctrl = clamped_controller(tmp_path, 2.0)
    out = tmp_path / "sim.csv"
    result = rip("simulate", QUBE, "--gains", ctrl, "--x0", "0,0.1,0,0", "--duration", "4", "-o", out, "--json")
    assert result.exit_code == 0, result.stderr
    summary = result.json()
    v = pd.read_csv(out)["v"].to_numpy()
    at_clamp = float(np.mean(np.abs(v) >= 2.0))
    assert at_clamp > 0.001
    assert summary["saturation_fraction"] == pytest.approx(at_clamp)
    assert summary["saturation_time"] == pytest.approx(at_clamp * len(v) * 0.002)


def test_cli_verify_counts_the_law_clamp(rip, tmp_path):
    ctrl = clamped_controller(tmp_path, 2.0)
    result = rip("verify", ctrl, "--rig", QUBE, "--json", "--max-saturation", "0.001")
    saturation = next(c for c in result.json()["checks"] if c["name"] == "saturation")
    assert saturation["value"] > 0.001 and not saturation["passed"]
    assert result.exit_code == 3


@pytest.mark.slow
def test_the_swing_up_voltage_check_counts_its_own_bound(qube_rig):
    """The swing-up bounds its voltage at v_max itself (through the arm's acceleration): those
    samples sit at ±v_max and are what its ``voltage`` check counts."""
    from rip_cli.swingup.checks import SwingUpLimits
    from rip_cli.swingup.verify import verify_swingup
    from tests.swingup.test_swingup import design

    K, d = design(qube_rig)
    result = verify_swingup(K, d.params, d.rho, qube_rig, duration=4.0,
                            limits=SwingUpLimits(catch_time=3.0, settle_time=0.5, max_saturation=1.0), seed=4)
    v = np.asarray(result.v)[:, 0]
    v_max = qube_rig.actuator.v_max
    at_bound = np.isclose(np.abs(v), v_max, rtol=1e-9, atol=0.0)
    assert math.isfinite(v_max) and at_bound.sum() > 10
    assert result.check("voltage").value == pytest.approx(at_bound.mean())

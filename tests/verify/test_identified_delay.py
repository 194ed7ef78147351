"""The identified input delay is the plant's: every command that runs an identified model runs
it with its delay (docs/contract.md, rip simulate, rip verify, rip sweep), through the one
loader of ``rip.rho/1`` (:func:`rip_cli.artefacts.rho.load_rho_artefact`) and the one
verification set-up (:func:`rip_cli.verify.engine.set_up`); the sampled loop of a fractional
delay is one (:class:`rip_cli.control.sampled_loop.SampledPlant`) for verify, sweep and the report."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from rip_cli.artefacts.store import save_artefact
from rip_cli.control.sampled_loop import SampledPlant
from rip_cli.verify.plants import IdentifiedModel
from tests.conftest import QUBE

K = np.array([[-2.0, 30.0, -1.5, 2.5]])
DELAY = 1.5


@pytest.fixture
def files(tmp_path, qube_rig):
    """Gains, and the rig's own plant as an identified model with a 1.5-sample delay."""
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": K, "dt": np.array(0.002)}, {})
    rho = tmp_path / "rho.npz"
    save_artefact(rho, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-12,
                                     "delay": np.array(DELAY), "delay_std": np.array(0.01)}, {})
    return gains, rho


def _simulate(rip, tmp_path, name, *args):
    out = tmp_path / f"{name}.csv"
    result = rip("simulate", QUBE, "--gains", tmp_path / "gains.npz", "--x0", "0,0.1,0,0", "--duration", "1",
                 "--no-quantize", "-o", out, "--json", *args)
    assert result.exit_code == 0, result.stderr
    return pd.read_csv(out), result.json()


def test_simulate_model_runs_the_identified_delay(rip, tmp_path, files):
    _, rho = files
    on_model, summary = _simulate(rip, tmp_path, "model", "--model", rho)
    delayed, _ = _simulate(rip, tmp_path, "delayed", "--input-delay", str(DELAY))
    undelayed, _ = _simulate(rip, tmp_path, "rig", "--input-delay", "0")
    pd.testing.assert_frame_equal(on_model, delayed)
    assert np.max(np.abs(on_model["beta"] - undelayed["beta"])) > 1e-4  # the test can tell
    assert any("input delay identified" in w for w in summary["warnings"])
    # A delay given wins over the identified one.
    given, summary = _simulate(rip, tmp_path, "given", "--model", rho, "--input-delay", "0")
    pd.testing.assert_frame_equal(given, undelayed)
    assert not any("input delay identified" in w for w in summary["warnings"])


def test_sweep_with_a_model_runs_and_ranks_on_the_identified_delay(qube_rig, files):
    from rip_cli.verify.sweep import DesignPoint, sweep

    _, rho = files
    model = IdentifiedModel.from_artefact(rho)
    assert model.delay == DELAY
    points = [DesignPoint(K=tuple(K.ravel()))]
    on_model = sweep(points, qube_rig, model, monte_carlo=1, duration=4.0)
    assert on_model.settings["delay"] == DELAY
    row = on_model.rows[0]
    expected = SampledPlant.of_rho(qube_rig.plant.rho(), 0.002, DELAY).spectral_radius(K)
    assert row["spectral_radius"] == pytest.approx(expected, rel=1e-12)
    # Its nominal runs are those of verify on the same model (which runs the delay).
    from rip_cli.verify.balance import verify

    checked = verify(K, qube_rig, model, duration=4.0, gains_dt=0.002)
    assert checked.loop["delay"] == DELAY
    assert row["settling_time"] == pytest.approx(max(r["settling_time"] for r in checked.to_dict()["nominal"]))
    undelayed = sweep(points, qube_rig, IdentifiedModel(model.rho, model.rho_cov), monte_carlo=1, duration=4.0)
    assert undelayed.settings["delay"] == 0 and undelayed.rows[0]["spectral_radius"] != row["spectral_radius"]


def test_sweep_designs_on_the_identified_delay(qube_rig, files):
    """An LQR design of the sweep is rip design's on the model sampled with the fractional delay."""
    from rip_cli.control.design import design_for
    from rip_cli.plant.linearize import linearize
    from rip_cli.verify.sweep import DesignPoint, sweep

    _, rho = files
    model = IdentifiedModel.from_artefact(rho)
    result = sweep([DesignPoint(q=(1.0, 1.0, 1.0, 1.0), r=1.0)], qube_rig, model, monte_carlo=1, duration=4.0)
    design = design_for(linearize(model.rho, dt=0.002, delay=DELAY), q=(1.0, 1.0, 1.0, 1.0), r=1.0)
    row = result.rows[0]
    assert row["error"] is None
    np.testing.assert_allclose([row[k] for k in ("k1", "k2", "k3", "k4")], design.K.ravel(), rtol=1e-12)
    assert row["spectral_radius"] == pytest.approx(
        SampledPlant.of_rho(model.rho, 0.002, DELAY).spectral_radius(design.K), rel=1e-12)


@pytest.mark.slow
def test_verify_hanging_with_a_model_runs_the_identified_delay(qube_rig, files):
    from rip_cli.swingup.checks import SwingUpLimits
    from rip_cli.swingup.verify import verify_swingup
    from tests.swingup.test_swingup import design

    _, rho = files
    model = IdentifiedModel.from_artefact(rho)
    Kb, d = design(qube_rig)
    result = verify_swingup(Kb, d.params, d.rho, qube_rig, model, duration=2.5,
                            limits=SwingUpLimits(catch_time=1.5, settle_time=0.5), seed=4)
    assert result.loop["delay"] == DELAY
    assert any("input delay identified" in w for w in result.warnings)
    stability = result.check("discrete_stability")
    assert stability.value == pytest.approx(SampledPlant.of_rho(model.rho, 0.002, DELAY).spectral_radius(Kb))


def test_the_report_and_verify_agree_on_a_fractional_delay(qube_rig, files):
    """The report's sampled loop is verify's: same delay (1.5, not truncated to 1), same spectral radius."""
    from rip_cli.artefacts.gains import load_gains
    from rip_cli.report.build import build_report

    gains, rho = files
    model = IdentifiedModel.from_artefact(rho)
    report = build_report(load_gains(gains), qube_rig, model, monte_carlo=0, duration=4.0)
    checked = report.summary["verify"]
    from rip_cli.verify.balance import verify

    verified = verify(K, qube_rig, model, duration=4.0, gains_dt=0.002)
    radius = verified.check("discrete_stability").value
    assert report.summary["design"]["spectral_radius"] == pytest.approx(radius, rel=1e-12)
    truncated = SampledPlant.of_rho(model.rho, 0.002, 1).spectral_radius(K)
    assert abs(truncated - radius) > 1e-7 > 1e-12 * radius  # the test can tell 1.5 from int(1.5)
    assert checked["verdict"] in ("passed", "failed")

"""verify's plot explains the command's chatter: the encoders' counts through the velocity filter."""

from __future__ import annotations

import math

import numpy as np
import pytest


@pytest.fixture(scope="module")
def qube_K(qube_rig):
    from rip_cli.control import design as D
    from rip_cli.plant.linearize import discretize, state_matrices

    A, B = state_matrices(qube_rig.plant.rho())
    Ad, Bd = discretize(A, B, 0.002)
    return D.dlqr(Ad, Bd, np.array(D.DEFAULT_Q), D.DEFAULT_R, dt=0.002).K


def test_ripple_is_one_count_through_the_filter(qube_rig, qube_K):
    from rip_cli.verify.balance import verify
    from rip_cli.verify.plot import quantization_ripple

    result = verify(qube_K, qube_rig, duration=5.0)
    ripple = quantization_ripple(result.K, result.loop)
    p = math.exp(-2 * math.pi * 8.0 * 0.002)
    step = 2 * math.pi / 2048
    assert ripple["pole"] == pytest.approx(p, rel=1e-15)
    assert ripple["beta_v"] == pytest.approx(abs(qube_K[0, 1]) * step + abs(qube_K[0, 3]) * (1 - p) * step / 0.002)
    # It is the chatter seen once balanced: the command's steps are multiples of the
    # per-count jumps, and the largest is about one pendulum count's.
    settled = result.nominal.v[result.nominal.t >= 3.0, 0]
    jumps = np.abs(np.diff(settled))
    assert 0.5 * ripple["beta_v"] < jumps.max() < 2.5 * ripple["beta_v"]
    assert quantization_ripple(result.K, {**result.loop, "quantized": False}) is None


def test_plot_zooms_on_the_settled_command_only_when_quantized(qube_rig, qube_K):
    from rip_cli.verify.balance import verify
    from rip_cli.verify.plot import nominal_figure

    fig = nominal_figure(verify(qube_K, qube_rig, duration=5.0))
    assert len(fig.axes) == 4
    title = fig.axes[3].get_title(loc="left")
    assert "count of the pendulum encoder" in title and "8 Hz velocity filter" in title
    ideal = nominal_figure(verify(qube_K, qube_rig, duration=5.0, quantized=False))
    assert len(ideal.axes) == 3


def test_verify_reports_the_interval_and_the_worst_plants(rip, tmp_path, qube_rig, qube_K):
    """verify's JSON and table carry the Monte Carlo success's exact interval and the worst plant."""
    from rip_cli.artefacts.store import save_artefact
    from tests.conftest import QUBE

    gains = tmp_path / "g.npz"
    save_artefact(gains, "rip.gains/1", {"K": qube_K, "dt": np.array(0.002)}, {})
    res = rip("verify", gains, "--rig", QUBE, "--monte-carlo", "6", "--duration", "4", "--json")
    assert res.exit_code == 0, res.stderr
    mc = res.json()["monte_carlo"]
    from scipy.stats import binomtest

    ci = binomtest(mc["passed_plants"], 6).proportion_ci(confidence_level=0.95, method="exact")
    assert mc["success_interval"] == pytest.approx([ci.low, ci.high], rel=1e-9)
    assert 0 <= mc["worst"]["plant"] < 6 and mc["worst"]["check"]
    assert res.json()["mismatches"] == []
    table = rip("verify", gains, "--rig", QUBE, "--monte-carlo", "6", "--duration", "4")
    assert "95% interval" in table.stdout + table.stderr

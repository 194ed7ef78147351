"""One judgement of held-out logs: ``rip report`` scores them as ``rip identify --validate``
did, with the same window (the model's meta ``validate_window``) and the same closed-loop
replay under the logs' controller (docs/contract.md, "Closed-loop validation", rip report;
:func:`rip_cli.identify.prediction.judge_held_out`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rip_cli.core.defaults import VALIDATE_WINDOW_S
from rip_cli.report.build import held_out_window
from tests.conftest import QUBE

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "data" / "qube2_decar_upright"
LAB = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
READ = ("--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input")


@pytest.mark.parametrize("meta, window", [
    ({"validate_window": 0.5}, 0.5),
    ({"validate_window": 2}, 2.0),
    ({}, VALIDATE_WINDOW_S),  # a model written before the window was recorded: identify's default
    ({"validate_window": -1.0}, VALIDATE_WINDOW_S),
    ({"validate_window": True}, VALIDATE_WINDOW_S),
])
def test_the_window_is_identifys(meta, window):
    assert held_out_window(meta) == window


@pytest.mark.slow
def test_the_reports_held_out_figures_are_identifys(rip, tmp_path):
    """The README's balancing logs under the lab's controller: four fitted, two held out, a
    window of 0.5 s (neither identify's default nor the replay's old 2 s)."""
    rho, lin, gains = tmp_path / "rho.npz", tmp_path / "linear.npz", tmp_path / "gains.npz"
    held = str(DATA / "qube_20230915T15*.csv.gz")
    identified = rip("identify", str(DATA / "qube_20230915T14*.csv.gz"), *READ, "--controller", LAB, "--refine",
                     "--compare", QUBE, "--validate", held, "--validate-window", "0.5", "-o", rho, "--json")
    assert identified.exit_code == 0, identified.stderr
    judged = identified.json()["validation"]
    assert judged["method"] == "closed-loop replay" and judged["window_s"] == pytest.approx(0.5)
    assert rip("linearize", rho, "--dt", "0.002", "-o", lin, "-q").exit_code == 0
    assert rip("design", lin, "--discrete", "-o", gains, "-q").exit_code == 0
    report = rip("report", "--gains", gains, "--rig", QUBE, "--model", rho, "--validate", held,
                 "--monte-carlo", "0", "--duration", "4", "-o", tmp_path / "report.html", "--json")
    assert report.exit_code == 0, report.stderr
    shown = report.json()["summary"]["validation_fit"]
    assert shown["windows"] == judged["windows"]
    assert 100.0 * shown["alpha"] == pytest.approx(judged["alpha_fit"], rel=1e-12)
    assert 100.0 * shown["beta"] == pytest.approx(judged["beta_fit"], rel=1e-12)

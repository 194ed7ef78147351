"""`rip report --validate-controller` checks the controller file against the held-out logs as
`rip identify` does, with the same functions (docs/contract.md, rip report and "Closed-loop
validation"): its angles, its sample time and every column it reads."""

from __future__ import annotations

import re

import pytest

from tests.conftest import QUBE, ROOT, run_rip

pytestmark = pytest.mark.slow

DATA = ROOT / "data" / "qube2_decar_upright"
LOGS = sorted(str(p) for p in DATA.glob("*.csv.gz"))
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]

BROKEN = {
    "offset": (("beta_offset: 0}", "beta_offset: 0.3}"),
               "read the angles differently (angles.beta_offset 0.3, not 0)"),
    "rate": (("sample_time: 0.002 ", "sample_time: 0.0021"),
             "its sample time 0.002 s is not the controller's: controller file {file} has sample_time 0.0021 s"),
    "columns": (("reference: {alpha: target_theta, beta: target_alpha}", "reference: {alpha: nope, beta: nope2}"),
                "controller file {file}: reference.alpha: column 'nope' not in validation log {log}; "
                "reference.beta: column 'nope2' not in validation log {log} (columns: t, target_theta"),
}


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """A model identified under the lab's controller (two real runs), its LQR gains."""
    d = tmp_path_factory.mktemp("ctl")
    res = run_rip("identify", *LOGS[:2], *READ, "--controller", CONTROLLER, "--compare", QUBE, "--refine",
                  "--refine-max-nfev", "5", "-o", d / "rho.npz", "-q")
    assert res.exit_code == 0, res.stderr
    assert run_rip("linearize", d / "rho.npz", "-o", d / "linear.npz", "--dt", "0.002", "-q").exit_code == 0
    assert run_rip("design", d / "linear.npz", "-o", d / "gains.npz", "--discrete", "-q").exit_code == 0
    return d


def _broken(d, kind):
    (old, new), message = BROKEN[kind]
    text = CONTROLLER.read_text()
    assert old in text
    path = d / f"{kind}.yaml"
    path.write_text(text.replace(old, new))
    return path, message.format(file=path, log=LOGS[4])


@pytest.mark.parametrize("kind", sorted(BROKEN))
def test_report_refuses_a_validation_controller_identify_refuses(chain, tmp_path, kind):
    path, message = _broken(tmp_path, kind)
    page = tmp_path / "report.html"
    res = run_rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--model", chain / "rho.npz",
                  "--monte-carlo", "0", "--duration", "2", "--validate", LOGS[4], "--validate-controller", path,
                  "-o", page)
    assert res.exit_code == 1 and not page.exists()
    assert res.stderr.strip().splitlines() == [res.stderr.strip()] and message in res.stderr, res.stderr
    # identify, given the same file for the same held-out log, refuses it with the same words.
    res = run_rip("identify", *LOGS[:1], *READ, "--controller", CONTROLLER, "--compare", QUBE,
                  "--validate", LOGS[4], "--validate-controller", path, "-o", tmp_path / "rho.npz")
    assert res.exit_code == 1 and message in res.stderr, res.stderr


def test_the_report_of_balancing_logs_says_what_it_draws_holds_and_was_warned(chain, tmp_path):
    """rho3 mostly its prior's (not held: no "± 0"), identify's warnings shown, the drawn log told
    from the pooled figures."""
    page = tmp_path / "report.html"
    res = run_rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--model", chain / "rho.npz",
                  "--monte-carlo", "0", "--duration", "4", "--validate", LOGS[4], "--validate", LOGS[5], "-o", page)
    assert res.exit_code == 0, res.stderr
    text = page.read_text()
    row = re.search(r"<td class='t'>rho3</td><td>[^<]*</td><td[^>]*>([^<]+)</td>", text)
    assert row is not None and 0 < float(row.group(1)) <= 0.015, row  # its prior's spread, 2 % of 0.75
    assert "held at its start" not in text
    assert "identify's warnings</b> (from the model's meta)" in text and "is mostly its prior&#x27;s" in text
    assert f"The figure draws one log, {LOGS[4]} (fit alpha" in text and "pool every held-out window" in text


def test_the_held_out_figure_is_titled_as_what_it_shows():
    import numpy as np

    from rip_cli.report.figures import validation_figure

    class Replay:  # the fields validation_figure reads
        names = ["validation log a.csv"] * 2
        t_start = np.array([4.0, 6.0])
        measured = predicted = np.zeros((2, 10, 2))
        window_s = 2.0

    fig = validation_figure(Replay(), 0.002, np.array([0.855, 0.772]), first_fit=np.array([0.807, 0.784]),
                            first_name="a.csv", closed_loop=True)
    assert fig._suptitle.get_text().startswith("held-out closed-loop replay")
    assert fig.axes[0].get_title(loc="left") == "alpha (arm): fit this log 80.7 %, all held-out windows 85.5 %"
    assert validation_figure(Replay(), 0.002, np.array([0.5, 0.5]))._suptitle.get_text().startswith(
        "held-out prediction: the model under the logged voltage")


def test_identifys_replay_table_counts_both_models_and_notes_a_runaway_fit():
    import io

    from rich.console import Console

    from rip_cli.cli.render import replay_table

    val = {"alpha_fit": 85.5, "beta_fit": 77.2, "alpha_rmse": 0.1, "beta_rmse": 0.01, "windows": 14,
           "window_s": 2.0, "start_s": 4.0, "diverged_windows": 0}
    nominal = {"alpha_fit": 84.1, "beta_fit": -2807.0, "diverged_windows": 1}
    console = Console(file=io.StringIO(), width=100, color_system=None)
    console.print(replay_table(val, nominal, "qube-servo-2"))
    out = " ".join(console.file.getvalue().split())
    assert "model: 0 diverged; qube-servo-2: 1 diverged" in out
    assert "note: qube-servo-2's replay fit -2807 % is far below 0 %" in out and "the model's replay" not in out

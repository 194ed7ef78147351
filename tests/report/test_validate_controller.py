"""`rip report --validate-controller` checks the controller file against the held-out logs as
`rip identify` does, with the same functions (docs/contract.md, rip report and "Closed-loop
validation"): its angles, its sample time and every column it reads."""

from __future__ import annotations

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

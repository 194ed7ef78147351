"""`rip identify`: the model's own validation decides (docs/contract.md, "rip identify", "The
validation decides"): a held-out fit below the compared rig's or below 0 %, a refinement that
did not converge or predicts the held-out windows worse than its start are warnings, so
``--strict`` exits 1 with nothing written, and ``findings`` in the JSON says which."""

from __future__ import annotations

import pytest
import yaml

from tests.conftest import QUBE


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A log of a rig 40 % heavier in the arm than the datasheet (fitted), and one of the
    datasheet's rig (held out), both 4 s at 500 Hz; and the heavier rig's file."""
    from tests.conftest import run_rip

    base = tmp_path_factory.mktemp("findings")
    rig = yaml.safe_load(QUBE.read_text())
    rig["name"] = "heavy-arm"
    rig["plant"]["J0"] *= 1.4
    rig["plant"]["C0"] *= 2.0
    heavy = base / "heavy.yaml"
    heavy.write_text(yaml.safe_dump(rig))
    for name, source, seed in (("fit.csv", heavy, 1), ("held.csv", QUBE, 2), ("other.csv", heavy, 3)):
        res = run_rip("simulate", source, "-o", base / name, "--duration", 4, "--seed", seed, "-q")
        assert res.exit_code == 0, res.stderr
    return base


def test_a_held_out_fit_below_the_datasheets_is_a_warning_and_strict_refuses_it(rip, logs, tmp_path):
    """Fitted on the heavy rig and scored on the datasheet's: the datasheet predicts its own rig
    better, which the warnings, the findings and --strict say."""
    args = ("identify", logs / "fit.csv", "--validate", logs / "held.csv", "--compare", QUBE)
    res = rip(*args, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    found = d["findings"]["validation_below_compare"]
    assert found["angles"] and all(found["fit"][a] < found["compare_fit"][a] for a in found["angles"])
    (warning,) = [w for w in d["warnings"] if "worse than the nominal model of qube-servo-2" in w]
    # The figures are the table's: the RMSE beside the compared rig's.
    for angle in found["angles"]:
        assert f"{angle} RMSE {d['validation'][f'{angle}_rmse']:.3g} rad against " \
               f"RMSE {d['compare']['validation'][f'{angle}_rmse']:.3g} rad" in warning
    out = tmp_path / "rho.npz"
    res = rip(*args, "--strict", "-o", out)
    assert res.exit_code == 1 and not out.exists()
    assert "worse than the nominal model" in res.stderr


def test_a_model_that_predicts_its_own_rig_better_than_the_datasheet_has_no_finding(rip, logs, tmp_path):
    out = tmp_path / "rho.npz"
    res = rip("identify", logs / "fit.csv", "--validate", logs / "other.csv", "--compare", QUBE, "--json",
              "--strict", "-o", out)
    assert res.exit_code == 0, res.stderr
    assert res.json()["findings"] == {} and out.exists()


def test_a_model_fitted_to_the_compared_rigs_own_logs_has_no_finding(rip, tmp_path):
    """The demo's case: fitted and scored on logs of the datasheet's rig itself, the datasheet is
    the truth and the fit trails it by noise only, which is no finding (docs/contract.md, "The
    validation decides": by more than 1 point)."""
    from rip_cli.identify.findings import MARGIN
    from tests.conftest import run_rip

    for name, seed in (("fit.csv", 11), ("held.csv", 12)):
        assert run_rip("simulate", QUBE, "-o", tmp_path / name, "--duration", 4, "--seed", seed, "-q").exit_code == 0
    res = rip("identify", tmp_path / "fit.csv", "--validate", tmp_path / "held.csv", "--compare", QUBE, "--json",
              "--strict", "-o", tmp_path / "rho.npz")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert "validation_below_compare" not in d["findings"]
    # ... and the margin is what decides it: without it, the same figures would be a finding.
    fits = [100 * (1 - d["validation"][f"{a}_nrmse"]) for a in ("alpha", "beta")]
    nominal = [100 * (1 - d["compare"]["validation"][f"{a}_nrmse"]) for a in ("alpha", "beta")]
    assert all(f > g - MARGIN for f, g in zip(fits, nominal))


def test_the_margin_is_one_point(monkeypatch):
    from types import SimpleNamespace

    from rip_cli.identify import findings

    def replay(a, b):
        return SimpleNamespace(method="closed-loop replay", fit=[a, b])

    assert findings.judge(replay(80.0, 70.0), replay(80.9, 70.5))[0] == {}
    found = findings.judge(replay(80.0, 70.0), replay(81.1, 70.5))[0]["validation_below_compare"]
    assert found["angles"] == ["alpha"]


def test_a_fit_below_zero_is_a_warning(rip, logs, tmp_path):
    """Held-out logs whose voltage is logged negated: the model predicts them worse than standing still."""
    res = rip("identify", logs / "fit.csv", "--validate", logs / "held.csv", "--json")
    assert "validation_below_zero" not in res.json()["findings"]
    flipped = tmp_path / "flipped.csv"
    lines = (logs / "held.csv").read_text().splitlines()
    header = lines[0].split(",")
    col = header.index("v")
    rows = [lines[0]]
    for line in lines[1:]:
        cells = line.split(",")
        try:
            cells[col] = repr(-3.0 * float(cells[col]))
        except ValueError:
            pass
        rows.append(",".join(cells))
    flipped.write_text("\n".join(rows) + "\n")
    res = rip("identify", logs / "fit.csv", "--validate", flipped, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    found = d["findings"]["validation_below_zero"]
    assert found["angles"] and all(found["fit"][a] is None or found["fit"][a] < 0 for a in found["angles"])
    assert any("(a fit below 0 %)" in w and "NRMSE" in w for w in d["warnings"])
    assert rip("identify", logs / "fit.csv", "--validate", flipped, "--strict", "-o", tmp_path / "r.npz").exit_code == 1


def test_an_unconverged_refinement_is_a_finding_naming_the_option(rip, logs, tmp_path):
    out = tmp_path / "rho.npz"
    args = ("identify", logs / "fit.csv", "--refine", "--refine-max-nfev", 1, "--validate", logs / "other.csv")
    res = rip(*args, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["refine"]["converged"] is False and d["findings"]["refine_not_converged"]["nfev"] >= 1
    assert any("raise --refine-max-nfev (now 1)" in w for w in d["warnings"])
    assert rip(*args, "--strict", "-o", out).exit_code == 1 and not out.exists()


def test_a_refinement_that_predicts_the_held_out_logs_worse_than_its_start_says_so(rip, logs):
    """Refined on the heavy rig from the datasheet's start, scored on the datasheet's rig: the
    start predicts those logs better than the refined model."""
    res = rip("identify", logs / "fit.csv", "--refine", "--start", QUBE, "--validate", logs / "held.csv", "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    found = d["findings"]["refine_worse_than_start"]
    assert found["start"] == d["refine"]["start"]
    assert all(found["fit"][a] < found["start_fit"][a] for a in found["angles"])
    assert any("the refinement predicts the held-out logs worse than its start" in w for w in d["warnings"])

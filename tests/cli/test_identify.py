"""`rip identify` on the command line: options, tables, JSON, exit codes and messages (core: tests/identify/test_identify.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.store import load_artefact
from rip_cli.core.csvtable import format_log
from rip_cli.identify.differentiate import ButterworthDifference, SavitzkyGolay
from rip_cli.identify.files import identifier_from_meta
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from rip_cli.plant.model import RHO_NAMES
from rip_cli.report.build import _model_logs
from tests.conftest import QUBE, ROOT
from tests.identify.test_identify import TARGET, log_csv, logs, qube_log, simulate_log  # noqa: F401  (helpers and fixtures shared with the core tests)

CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"


@pytest.fixture(scope="module")
def log_file(qube_log, tmp_path_factory):
    rig, sim = qube_log
    path = tmp_path_factory.mktemp("logs") / "log.csv"
    path.write_bytes(log_csv(sim))
    return path



def test_cli_writes_the_artefact_and_json(rip, log_file, tmp_path, qube_rig):
    out = tmp_path / "rho.npz"
    res = rip("identify", log_file, "-o", out, "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert set(d) >= {"rho", "std", "samples", "fit", "consistent", "warnings"} and d["consistent"] is True
    art = load_artefact(out, "rip.rho/1")
    rho = art.array("rho", (7,))
    assert art.array("rho_cov", (7, 7)).shape == (7, 7)
    np.testing.assert_allclose(rho, [d["rho"][n] for n in RHO_NAMES])
    assert np.all(np.abs(rho - qube_rig.plant.rho()) / qube_rig.plant.rho() <= TARGET)
    import hashlib

    (entry,) = art.meta["inputs"]
    assert entry["sha256"] == hashlib.sha256(log_file.read_bytes()).hexdigest()
    assert art.meta["method"] == "least-squares" and art.meta["consistent"] is True
    assert d["output"] == str(out) and d["logs"][0]["sha256"] == entry["sha256"]



def test_cli_tables_compare_and_stdin(rip, log_file):
    res = rip("identify", "-", "--compare", QUBE, input=log_file.read_bytes())
    assert res.exit_code == 0, res.stderr
    assert "rho1" in res.stdout and "R² pendulum equation" in res.stdout and "nominal" in res.stdout
    res = rip("identify", log_file, "--compare", QUBE, "--json")
    diff = res.json()["compare"]["relative_difference"]
    assert set(diff) == set(RHO_NAMES) and max(abs(v) for v in diff.values()) < 0.02



def test_cli_reads_a_real_loggers_layout(rip, qube_log, tmp_path):
    """Counts, a pendulum zeroed hanging counting the other way, wrapped angles, no time
    column, renamed columns, a 2-sample delay, junk rows and two experiments in one file."""
    import pandas as pd

    rig, sim = qube_log
    cpr = 2048
    counts_a = np.round(sim.alpha / (2 * np.pi / cpr)).astype(int)
    counts_b = np.remainder(-np.round((sim.beta - np.pi) / (2 * np.pi / cpr)).astype(int), cpr)
    n, d, skip = len(sim.v), 2, 3
    half = n // 2
    parts = []
    for key, rows in (("A", slice(0, half)), ("B", slice(half, n))):
        a, b, v = counts_a[rows], counts_b[rows], sim.v[rows]
        m = len(a)
        parts.append(pd.DataFrame({
            "enc0": np.concatenate([np.zeros(skip + d, int), a]),
            "enc1": np.concatenate([np.zeros(skip + d, int), b]),
            "cmd": np.concatenate([np.zeros(skip), v, np.zeros(d)]),
            "run": key,
        }).iloc[: skip + m + d])
    path = tmp_path / "raw.csv"
    pd.concat(parts).to_csv(path, index=False)
    res = rip("identify", path, "--json", "--dt", "0.002", "--alpha-col", "enc0", "--beta-col", "enc1",
              "--v-col", "cmd", "--segment-col", "run", "--counts", str(cpr), "--beta-offset", "pi",
              "--beta-sign", "-1", "--delay", str(d), "--skip", str(skip))
    assert res.exit_code == 0, res.stderr
    got = res.json()
    assert got["segments"] == [f"log {path} segment A", f"log {path} segment B"]
    rho = np.array([got["rho"][n] for n in RHO_NAMES])
    assert np.all(np.abs(rho - rig.plant.rho()) / rig.plant.rho() <= TARGET)
    # Without the options the same file is a clear error, not a table of numbers.
    res = rip("identify", path, "--json")
    assert res.exit_code == 1 and "column 'alpha'" in res.stderr and "--alpha-col" in res.stderr



def test_cli_inconsistent_estimate_exits_1_and_writes_nothing(rip, qube_log, tmp_path):
    rig, sim = qube_log
    cols = sim.columns()
    cols["beta"] = cols["beta"] - np.pi  # a pendulum zeroed hanging, read as if zeroed upright
    path = tmp_path / "hanging0.csv"
    path.write_bytes(format_log(cols))
    out = tmp_path / "rho.npz"
    out.write_bytes(b"previous")
    res = rip("identify", path, "-o", out)
    assert res.exit_code == 1
    assert "not a physical pendulum" in res.stderr and "--allow-inconsistent" in res.stderr
    assert "nothing was written" in res.stderr and "--beta-offset pi" in res.stderr
    assert "rho7" in res.stdout  # the table is still shown
    assert out.read_bytes() == b"previous"
    res = rip("identify", path, "-o", out, "--json")
    assert res.exit_code == 1 and res.json()["consistent"] is False
    res = rip("identify", path, "-o", out, "--allow-inconsistent", "-q")
    assert res.exit_code == 0 and res.stdout == ""
    assert load_artefact(out, "rip.rho/1").meta["consistent"] is False
    # The fix the warning names works.
    assert rip("identify", path, "--beta-offset", "pi", "-q").exit_code == 0



def test_cli_rank_deficient_data_exit_1(rip, qube_rig, tmp_path):
    path = tmp_path / "still.csv"
    path.write_bytes(log_csv(simulate_log(qube_rig, duration=2.0, kind="zero")))
    out = tmp_path / "rho.npz"
    res = rip("identify", path, "-o", out)
    assert res.exit_code == 1 and "the arm never moved" in res.stderr and not out.exists()
    assert "Traceback" not in res.stderr



@pytest.mark.parametrize(
    "args, message",
    [
        (["--differentiator", "spline"], "--differentiator: unknown 'spline'"),
        (["--differentiator", "butterworth", "--window", "31"], "--window sets the Savitzky-Golay window"),
        (["--beta-offset", "half"], "--beta-offset: 'half' is not an angle"),
        (["--delay", "-1"], "--delay must be a whole number"),
        (["--refine-window", "0"], "--refine-window must be a positive"),
        (["--validate-window", "-2"], "--validate-window must be a positive"),
        (["--filter-cutoff", "400"], "well below the Nyquist"),
        (["--alpha-col", "nope"], "missing column 'nope'"),
        # Refused in every mode, also where the option does not act (a controller file).
        (["--controller", CONTROLLER, "--v-max", "-1"], "--v-max must be a positive voltage, got -1"),
    ],
)
def test_cli_bad_options_exit_1_with_one_message(rip, log_file, tmp_path, args, message):
    out = tmp_path / "rho.npz"
    res = rip("identify", log_file, "-o", out, *args)
    assert res.exit_code == 1, res.stdout
    assert message in res.stderr and res.stderr.count("\n") == 1
    assert not out.exists()



def test_cli_bad_files_exit_1(rip, log_file, tmp_path):
    res = rip("identify", tmp_path / "missing.csv")
    assert res.exit_code == 1 and "no such file" in res.stderr
    bad = tmp_path / "bad.csv"
    bad.write_bytes(b"t,alpha,beta,v\n0,0,3,0\n0.002,0,x,0\n")
    res = rip("identify", log_file, bad)
    assert res.exit_code == 1 and f"log {bad}: column 'beta', row 3 holds 'x'" in res.stderr
    res = rip("identify", "-", "--validate", "-", input=b"")
    assert res.exit_code == 1 and "standard input ('-') can be read only once" in res.stderr



def test_cli_help_has_an_example(rip):
    res = rip("identify", "--help")
    assert res.exit_code == 0 and "Example:" in res.stdout and "rip identify log.csv -o rho.npz" in res.stdout



@pytest.mark.slow
def test_cli_refine_and_validate(rip, qube_rig, log_file, tmp_path):
    """--refine puts the refined rho in the artefact and the JSON; --validate scores it."""
    other = tmp_path / "other.csv"
    other.write_bytes(log_csv(simulate_log(qube_rig, duration=3.0, seed=9)))
    out = tmp_path / "rho.npz"
    res = rip("identify", log_file, "-o", out, "--refine", "--validate", other, "--validate-window", "0.5", "--json")
    assert res.exit_code == 0, res.stderr
    d = res.json()
    assert d["method"] == "least-squares + output-error"
    assert d["rho"] == d["refine"]["rho"] and d["std"] == d["refine"]["std"]
    assert set(d["least_squares"]["rho"]) == set(RHO_NAMES)
    art = load_artefact(out, "rip.rho/1")
    np.testing.assert_allclose(art.array("rho", (7,)), [d["refine"]["rho"][n] for n in RHO_NAMES])
    np.testing.assert_allclose(art.array("rho_ls", (7,)), [d["least_squares"]["rho"][n] for n in RHO_NAMES])
    val = d["validation"]
    assert val["window_s"] == pytest.approx(0.5) and val["beta_nrmse"] < 0.05
    res = rip("identify", log_file, "--refine", "--validate", other)
    assert res.exit_code == 0 and "refinement" in res.stdout and "validation" in res.stdout



def test_the_same_log_twice_is_refused(rip, tmp_path, qube_log):
    rig, sim = qube_log
    log = tmp_path / "a.csv"
    log.write_bytes(log_csv(sim))
    copy = tmp_path / "b.csv"
    copy.write_bytes(log_csv(sim))
    res = rip("identify", log, copy, "-o", tmp_path / "rho.npz")
    assert res.exit_code == 1 and "holds the same data as log" in res.stderr
    assert not (tmp_path / "rho.npz").exists()


# --------------------------------------------------------------------------------------
# The settings travel with the artefact: report rebuilds what identify did

@pytest.mark.parametrize("args, expect", [
    ((), LeastSquaresIdentifier(None, 3.0)),
    (("--differentiator", "butterworth", "--filter-cutoff", "4"), LeastSquaresIdentifier(ButterworthDifference(15.0), 4.0)),
    (("--window", "21", "--refine"), LeastSquaresIdentifier(SavitzkyGolay(21), 3.0)),
])
def test_the_artefact_records_the_identifier_and_report_rebuilds_it(rip, logs, tmp_path, args, expect):
    rho = tmp_path / "rho.npz"
    res = rip("identify", logs / "fit.csv", "-o", rho, "--json", *args)
    assert res.exit_code == 0, res.stderr
    meta = load_artefact(rho, "rip.rho/1").meta
    rebuilt = identifier_from_meta(meta)
    assert rebuilt.cutoff_hz == expect.cutoff_hz and rebuilt.filter_order == expect.filter_order
    want = None if expect.differentiator is None else expect.differentiator.to_dict()
    assert (None if rebuilt.differentiator is None else rebuilt.differentiator.to_dict()) == want
    assert (meta["identifier"]["refine"] is not None) == ("--refine" in args)
    if "--refine" in args:
        assert meta["identifier"]["refine"]["window"] == 0.5
    # The report reads the log back the way identify read it: the same fit, to the last digit.
    notes, warnings = [], []
    segments = _model_logs(rho, meta, [str(logs / "fit.csv")], None, notes, warnings)
    assert warnings == []
    refit = rebuilt.fit(segments)
    ls = res.json().get("least_squares", res.json())
    np.testing.assert_array_equal(np.array(list(ls["rho"].values())), refit.rho_)


def test_report_warns_on_a_log_the_model_did_not_come_from(rip, logs, tmp_path):
    rho = tmp_path / "rho.npz"
    assert rip("identify", logs / "fit.csv", "-o", rho, "--quiet").exit_code == 0
    notes, warnings = [], []
    _model_logs(rho, load_artefact(rho, "rip.rho/1").meta, [str(logs / "val.csv")], None, notes, warnings)
    assert len(warnings) == 1 and "is not one" in warnings[0] and "val.csv" in warnings[0]


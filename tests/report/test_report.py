"""`rip report`: the whole chain into one self-contained page, rendered in headless Chromium."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from rip_cli.report.checks import MARGIN_HEADER
from tests.conftest import QUBE

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """log -> rho -> linear -> gains on the QUBE, each through the CLI."""
    from tests.conftest import run_rip

    d = tmp_path_factory.mktemp("chain")
    steps = [
        ("simulate", QUBE, "-o", d / "log.csv", "--duration", "8", "--seed", "1"),
        ("identify", d / "log.csv", "-o", d / "rho.npz"),
        ("linearize", d / "rho.npz", "-o", d / "linear.npz", "--dt", "0.002"),
        ("design", d / "linear.npz", "-o", d / "gains.npz", "--discrete"),
    ]
    for args in steps:
        res = run_rip(*args, "--quiet")
        assert res.exit_code == 0, (args, res.stderr)
    return d


def test_report_has_every_section_and_plot(rip, chain):
    out = chain / "report.html"
    res = rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--model", chain / "rho.npz",
              "--log", chain / "log.csv", "-o", out, "--duration", "5", "--monte-carlo", "8", "--json")
    assert res.exit_code == 0, res.stderr
    # Progress while verify runs and the page is drawn (docs/contract.md, Every command).
    percents = [int(line.split()[2].rstrip("%")) for line in res.stderr.splitlines()
                if line.startswith("progress: reporting ")]
    assert percents == sorted(set(percents)) and len(percents) >= 6 and percents[-1] == 100, res.stderr
    assert any(p < 50 for p in percents) and any(50 < p < 100 for p in percents), res.stderr
    summary = res.json()
    assert summary["sections"] == ["summary", "identification", "validation", "design", "verify", "monte_carlo",
                                   "provenance"]
    assert summary["plots"] == 4 and summary["verify_passed"] is True
    page = out.read_text()
    assert page.count('<img class="plot"') == 4 and page.count("data:image/png;base64,") == 4
    assert "src=\"http" not in page and "<link" not in page  # self-contained
    # The checks' margin reads the same way for both directions: every one of the 8 plants
    # passing against >= 0.95 is all the room there is (docs/contract.md, rip report).
    assert MARGIN_HEADER in page and "monte_carlo_success</td><td>100.0%</td><td>≥ 95.0%</td><td>+100 %</td>" in page
    assert "see the design&#x27;s margins" in page
    # The fit's R² under identify's names, not its JSON keys.
    assert "R² pendulum equation (9-10)" in page and "r2_E" not in page and "r2_F" not in page
    for needle in ("rho1", "95% low", "sampled-loop pole z", "margin at the plant input", "discrete_stability", "Provenance"):
        assert needle in page
    # The provenance chain names the log that gave rho, the rho that gave A, B, and the K.
    for name in ("gains.npz", "linear.npz", "rho.npz", "log.csv"):
        assert name in page
    chain_html = page[page.index("<h2>Provenance</h2>"):]
    where = [chain_html.index(name) for name in ("gains.npz", "linear.npz", "rho.npz", "log.csv")]
    assert where == sorted(where)


def test_report_without_model_or_log(rip, chain):
    out = chain / "plain.html"
    res = rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "-o", out, "--duration", "5",
              "--monte-carlo", "4", "--json")
    assert res.exit_code == 0, res.stderr
    # The gains were designed from rho.npz, not from the rig's plant checked here: as verify, a mismatch.
    assert res.json()["sections"] == ["summary", "warnings", "design", "verify", "monte_carlo", "provenance"]
    assert res.json()["verdict"] == "mismatch" and res.json()["verify_passed"] is False
    res = rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--log", chain / "log.csv", "-o", out)
    assert res.exit_code == 1 and "give the model with --model" in res.stderr


def test_report_errors_leave_no_file(rip, chain, tmp_path):
    out = tmp_path / "r.html"
    res = rip("report", "--gains", chain / "rho.npz", "--rig", QUBE, "-o", out)
    assert res.exit_code == 1 and "expected rip.gains/1" in res.stderr
    assert not out.exists()


def test_report_renders_its_plots_in_chromium(rip, chain, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        if os.environ.get("CI"):
            pytest.fail("CI must install Debian's chromium (see .ci/run)")
        pytest.skip("chromium is not installed")
    out = chain / "render.html"
    assert rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--model", chain / "rho.npz",
               "--log", chain / "log.csv", "-o", out, "--duration", "5", "--monte-carlo", "4",
               "--quiet").exit_code == 0
    dom = subprocess.run(
        [browser, *CHROMIUM_FLAGS, f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000",
         "--dump-dom", out.as_uri()],
        capture_output=True, text=True, timeout=120,
    ).stdout
    # The page's own script counts the pictures that decoded with a real size.
    assert re.search(r'data-plots="4/4"', dom), dom[-500:]
    assert "4 of 4 plots rendered" in dom


def test_report_splits_its_logs_at_dropped_samples_as_identify_does(rip, chain, tmp_path):
    """A held-out log that lost samples: the report names the dropouts (identify's
    warning) and scores the pieces, not a window across the jump."""
    gappy = tmp_path / "gappy.csv"
    res = rip("simulate", QUBE, "-o", gappy, "--duration", "6", "--seed", "2", "--dropouts", "2", "--quiet")
    assert res.exit_code == 0, res.stderr
    out = tmp_path / "report.html"
    res = rip("report", "--gains", chain / "gains.npz", "--rig", QUBE, "--model", chain / "rho.npz",
              "--log", chain / "log.csv", "--validate", gappy, "-o", out, "--duration", "5", "--monte-carlo", "4",
              "--json")
    assert res.exit_code == 0, res.stderr
    dropped = [w for w in res.json()["warnings"] if w.startswith("dropped samples: 2 jumps")]
    assert len(dropped) == 1 and "validation log" in dropped[0], res.json()["warnings"]
    assert "gappy.csv" in dropped[0]

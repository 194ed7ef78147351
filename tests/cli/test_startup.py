"""What a command imports at start-up (README, "Import policy"), and that where an import
sits changes no output byte.

``scipy.signal`` (with ``scipy.stats``, which it pulls in) costs 0.9 s and 75 MiB of start-up,
``scipy.stats`` alone 0.8 s, ``pandas`` 0.25 s (README, "Import policy"). ``rip simulate`` from a
rig file and a plain ``rip verify`` use neither SciPy module (and verify no pandas), so none
may be imported by the time they finish. The same commands run after importing those modules eagerly (the start-up of before)
must write the same bytes.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.verify.montecarlo import CONFIDENCE, clopper_pearson
from tests.conftest import QUBE, ROOT

HEAVY = ("scipy.signal", "scipy.stats", "scipy.optimize", "pandas", "matplotlib")

# Runs rip's app on each argv (separated by '--next') in one process, and prints which heavy
# modules are loaded after each. argv[1] names the modules to import first ('' for none).
RUNNER = """
import json, sys
for name in filter(None, sys.argv[1].split(',')):
    __import__(name)
from rip_cli.cli.app import app
argvs, current = [], []
for a in sys.argv[2:]:
    if a == '--next':
        argvs.append(current); current = []
    else:
        current.append(a)
argvs.append(current)
codes, heavy = [], []
for argv in argvs:
    try:
        app(argv, prog_name='rip')
    except SystemExit as exc:
        codes.append(exc.code)
    heavy.append([m for m in %r if m in sys.modules])
print(json.dumps({'codes': codes, 'heavy': heavy}))
""" % (HEAVY,)


def run_commands(tmp_path, preload: str, tag: str) -> dict:
    """Simulate (open loop, and closed under the chain's gains) and verify (plain and a small
    Monte Carlo) in one fresh interpreter; return the exit codes, heavy modules and outputs."""
    out = tmp_path / tag
    out.mkdir()
    gains = tmp_path / "gains.npz"
    argvs = [  # verify first: what it loads is not hidden by what simulate loaded
        ["verify", gains, "--rig", QUBE, "--json", "--duration", "4"],
        ["verify", gains, "--rig", QUBE, "--json", "--duration", "4", "--monte-carlo", "12", "--seed", "3"],
        ["simulate", QUBE, "-o", out / "open.csv", "-q"],
        ["simulate", QUBE, "-o", out / "closed.csv", "--gains", gains, "--x0", "0,0.05,0,0", "--duration", "2", "-q"],
    ]
    args = [str(a) for argv in argvs for a in [*argv, "--next"]][:-1]
    proc = subprocess.run([sys.executable, "-c", RUNNER, preload, *args], capture_output=True, text=True,
                          cwd=ROOT, check=True)
    lines = proc.stdout.strip().splitlines()
    result = json.loads(lines[-1])
    # The two verify runs print one JSON object each before the runner's own line.
    result["verify"] = [json.loads(line) for line in lines[:-1] if line.startswith("{")]
    result["logs"] = {name: (out / name).read_bytes() for name in ("open.csv", "closed.csv")}
    return result


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from tests.conftest import run_rip

    tmp_path = tmp_path_factory.mktemp("startup")
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "-q").exit_code == 0
    lazy = run_commands(tmp_path, "", "lazy")
    eager = run_commands(tmp_path, "scipy.signal,scipy.stats,scipy.linalg,pandas", "eager")
    return lazy, eager


def test_simulate_and_plain_verify_import_nothing_they_do_not_use(runs):
    lazy, _ = runs
    assert lazy["codes"] == [0, 0, 0, 0], lazy
    plain_verify, monte_carlo, open_loop, closed_loop = lazy["heavy"]
    assert plain_verify == [] and monte_carlo == []
    # The encoder log is written by pandas (core.csvtable.format_log), nothing else is loaded.
    assert open_loop == ["pandas"] and closed_loop == ["pandas"]


def test_where_the_imports_sit_changes_no_output(runs):
    lazy, eager = runs
    assert eager["codes"] == lazy["codes"]
    assert set(eager["heavy"][0]) >= {"scipy.signal", "scipy.stats"}  # the comparison is with the eager start-up
    assert lazy["logs"] == eager["logs"]
    assert len(lazy["verify"]) == 2 and lazy["verify"] == eager["verify"]


def test_the_monte_carlo_interval_is_scipy_stats_clopper_pearson(runs):
    from scipy.stats import beta

    lazy, _ = runs
    mc = lazy["verify"][1]["monte_carlo"]
    k, n = mc["passed_plants"], mc["plants"]
    a = 1 - CONFIDENCE
    want = [0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1)),
            1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))]
    assert n == 12 and mc["success_interval"] == want


@settings(max_examples=300, deadline=None)
@given(n=st.integers(1, 100_000), share=st.floats(0.0, 1.0), confidence=st.sampled_from([0.9, 0.95, 0.99]))
def test_clopper_pearson_equals_the_beta_quantiles_bit_for_bit(n, share, confidence):
    from scipy.stats import beta

    k = int(round(share * n))
    a = 1.0 - confidence
    want = (0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1)),
            1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k)))
    assert clopper_pearson(k, n, confidence) == want


def test_clopper_pearson_known_answers():
    # Clopper & Pearson's exact interval: 0 of n gives (0, 1 - (a/2)^(1/n)), n of n its mirror.
    a = 1 - CONFIDENCE
    assert clopper_pearson(0, 10) == (0.0, pytest.approx(1 - (a / 2) ** (1 / 10), rel=1e-14))
    assert clopper_pearson(10, 10) == (pytest.approx((a / 2) ** (1 / 10), rel=1e-14), 1.0)
    assert clopper_pearson(0, 0) == (0.0, 1.0)
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.18708602844739, abs=1e-12) and hi == pytest.approx(0.81291397155261, abs=1e-12)
    assert np.isclose(lo + hi, 1.0, atol=1e-15)

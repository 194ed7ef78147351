"""What a newcomer meets first: progress, readable tables and help, exit codes, messages.

docs/contract.md, Every command and Exit codes.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.conftest import QUBE, run_rip


def _percents(stderr: str, what: str) -> list[int]:
    return [int(line.split()[-4].rstrip("%")) for line in stderr.splitlines() if line.startswith(f"progress: {what} ")]


def test_a_monte_carlo_of_one_chunk_reports_progress_as_it_runs(chain):
    """Fewer plants than --chunk-size (make demo's case) is one chunk: it still reports its tenths."""
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "250", "--chunk-size", "500",
                  "--duration", "2", "--settle-time", "1", "--x0", "0,0.05,0,0", "--json")
    assert res.exit_code == 0, res.stderr
    percents = _percents(res.stderr, "verifying")
    # The nominal run is 1 of 251 runs: the lines between come from inside the chunk (its
    # samples, every 250 of the run's 1000).
    assert percents == sorted(set(percents)) and percents[-1] == 100, res.stderr
    assert len([p for p in percents if 10 <= p < 95]) >= 3, res.stderr


# --------------------------------------------------------------------------------------
# The report's numbers say what they mean (docs/contract.md, rip report)


@pytest.mark.parametrize("check, expected", [
    # Both directions read the same: > 0 passes, the larger the further from failing.
    ({"name": "monte_carlo_success", "value": 1.0, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, 1.0),
    ({"name": "monte_carlo_success", "value": 0.96, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, 0.2),
    ({"name": "monte_carlo_success", "value": 0.9, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, -1.0),
    ({"name": "upright", "value": 0.05, "limit": 0.2, "comparison": "<=", "unit": "rad"}, 0.75),
    ({"name": "settled", "value": 0.3, "limit": 0.2, "comparison": "<=", "unit": "rad"}, -0.5),
    ({"name": "region", "value": 0.3, "limit": 0.2, "comparison": ">=", "unit": "rad"}, 0.5),
])
def test_a_checks_margin_is_positive_when_it_passes_in_either_direction(check, expected):
    from rip_cli.report.checks import margin

    assert margin(check) == pytest.approx(expected)


def test_the_spectral_radius_has_no_margin_of_its_own():
    from rip_cli.report.checks import margin

    assert margin({"name": "discrete_stability", "value": 0.992, "limit": 1.0, "comparison": "<", "unit": ""}) is None


@pytest.mark.parametrize("passed, plants, low_text", [(10000, 10000, "99.96%"), (9999, 10000, "99.9%"), (95, 100, "88.7%")])
def test_a_success_interval_has_the_digits_that_tell_it_from_100(passed, plants, low_text):
    from rip_cli.core.messages import interval, percent
    from rip_cli.verify.montecarlo import clopper_pearson

    low, high = clopper_pearson(passed, plants)
    text = interval(low, high)
    assert text.startswith(low_text + " … "), text
    # Lower bound rounded down, upper up: the printed interval holds the exact one.
    shown_low = float(text.split()[0].rstrip("%")) / 100
    assert shown_low <= low and low - shown_low < 0.001
    assert percent(passed / plants) != "100.0%" or passed == plants


# --------------------------------------------------------------------------------------
# Logs: quoted text, every missing column at once (docs/contract.md, Encoder log)


def _log_with_text(notes: list[str], sep: str = ",") -> bytes:
    import csv
    import io

    out = io.StringIO()
    writer = csv.writer(out, delimiter=sep, lineterminator="\n")
    writer.writerow(["t", "alpha", "beta", "v", "note"])
    for i, note in enumerate(notes):
        writer.writerow([f"{0.002 * i:.3f}", f"{0.01 * i:g}", "3.1", f"{0.5 * (-1) ** i:g}", note])
    return out.getvalue().encode()


def test_a_quoted_text_column_with_the_separator_in_it_is_read():
    from rip_cli.identify.logs import read_log

    segments = read_log(_log_with_text(["ok, fine"] * 12), "log notes.csv")
    assert len(segments) == 1 and len(segments[0].alpha) == 12 and segments[0].dt == pytest.approx(0.002)
    assert segments[0].alpha[3] == pytest.approx(0.03) and segments[0].first_row == 2




@settings(max_examples=40, deadline=None)
@given(notes=st.lists(st.text(alphabet=st.sampled_from(list('ab ,;"\t.1-')), max_size=12), min_size=4, max_size=12),
       sep=st.sampled_from([",", ";", "\t"]))
def test_any_quoted_text_column_leaves_the_header_where_it_is(notes, sep):
    from rip_cli.identify.logs import read_log

    segments = read_log(_log_with_text(notes, sep), "log notes.csv")
    assert len(segments[0].alpha) == len(notes)
    assert list(segments[0].v) == [0.5 * (-1) ** i for i in range(len(notes))]


def test_every_missing_column_is_named_in_one_message():
    from rip_cli.core.errors import InputError
    from rip_cli.identify.logs import LogOptions, read_log

    with pytest.raises(InputError) as caught:
        read_log(b"time,theta\n0,1\n0.002,2\n", "log lab.csv", LogOptions(segment_col="run"))
    message = str(caught.value)
    for column, option in (("alpha", "--alpha-col"), ("beta", "--beta-col"), ("v", "--v-col"), ("t", "--time-col"),
                           ("run", "--segment-col")):
        assert f"'{column}' (" in message and option in message, message
    assert message.startswith("log lab.csv: missing 5 columns") and "(columns present: time, theta)" in message


# --------------------------------------------------------------------------------------
# One exit-code rule for option values (docs/contract.md, Exit codes)


@pytest.mark.parametrize("option, args", [
    ("--seed", ["simulate", QUBE, "-o", "{out}.csv", "--seed", "-1"]),      # checked by the parser (range)
    ("--seed", ["simulate", QUBE, "-o", "{out}.csv", "--seed", "abc"]),     # checked by the parser (type)
    ("--band", ["simulate", QUBE, "-o", "{out}.csv", "--band", "3,1"]),     # checked by rip
    ("--duration", ["simulate", QUBE, "-o", "{out}.csv", "--duration", "-2"]),
    ("--json", ["simulate", QUBE, "-o", "-", "--json"]),                    # a combination refused
    ("--beta-offset", ["identify", "{log}", "--beta-offset", "up"]),
    ("--delay", ["identify", "{log}", "--delay", "x"]),
    ("--delay", ["linearize", QUBE, "-o", "{out}.npz", "--delay", "-1"]),
    ("--q", ["design", "{linear}", "-o", "{out}.npz", "--q", "1,2,3"]),
    ("--r", ["design", "{linear}", "-o", "{out}.npz", "--r", "nan"]),
    ("--monte-carlo", ["verify", "{gains}", "--rig", QUBE, "--monte-carlo", "-5"]),
    ("--chunk-size", ["verify", "{gains}", "--rig", QUBE, "--chunk-size", "7", "--monte-carlo", "3"]),
    ("--x0", ["verify", "{gains}", "--rig", QUBE, "--x0", "1,2"]),
    ("--q1", ["sweep", "--rig", QUBE, "-o", "{out}.csv", "--q1", "1:2:x"]),
    ("--seed", ["report", "--gains", "{gains}", "--rig", QUBE, "-o", "{out}.html", "--seed", "-3"]),
])
def test_a_bad_option_value_is_exit_1_with_one_line_naming_it(chain, tmp_path, option, args):
    log = tmp_path / "log.csv"
    log.write_text("t,alpha,beta,v\n" + "".join(f"{0.002 * i},0,3.1,0\n" for i in range(50)))
    values = {"out": tmp_path / "out", "log": log, "linear": chain / "linear.npz", "gains": chain / "gains.npz"}
    res = run_rip(*[str(a).format(**values) for a in args])
    assert res.exit_code == 1, (args, res.exit_code, res.stderr)
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rip: error:") and option in lines[0], res.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["log.csv"]


@pytest.mark.parametrize("args", [
    ["simulate", QUBE, "-o", "{out}", "--no-such-option"],
    ["simulate", QUBE],                     # -o is required
    ["simulate", QUBE, "-o"],               # an option without its value
    ["design"],                             # a missing argument
    ["nonsense"],
])
def test_a_command_line_that_does_not_parse_is_exit_2(tmp_path, args):
    res = run_rip(*[str(a).format(out=tmp_path / "out.file") for a in args])
    assert res.exit_code == 2, (args, res.exit_code, res.stderr)
    assert "Error:" in res.stderr and not (tmp_path / "out.file").exists()


# --------------------------------------------------------------------------------------
# Help and tables at 80 columns, off a terminal (COLUMNS=80, output to a pipe)


def _at_80(*args, env_extra=None) -> str:
    import os
    import subprocess
    import sys

    env = {**os.environ, "COLUMNS": "80", **(env_extra or {})}
    env.pop("FORCE_COLOR", None)
    out = subprocess.run([sys.executable, "-m", "rip_cli", *map(str, args)], capture_output=True, text=True,
                         env=env, timeout=600)
    return out.stdout + out.stderr


COMMANDS = ["simulate", "identify", "linearize", "design", "show", "verify", "sweep", "report"]


def test_help_is_whole_at_80_columns():
    """Every option name appears whole, no line is wider than 80, nothing is cut with an ellipsis."""
    import re

    from typer.main import get_command

    from rip_cli.cli.app import app

    group = get_command(app)
    texts = {"": _at_80("--help")}
    texts.update({name: _at_80(name, "--help") for name in COMMANDS})
    for name, text in texts.items():
        assert all(len(line) <= 80 for line in text.splitlines()), (name, max(text.splitlines(), key=len))
        # A name or sentence cut short ends in an ellipsis ("--feedback-velocity-c…", "least...").
        assert not re.search(r"[\w-](…|\.\.\.)(?=\s|$)", text.replace("LOG.csv...", "LOG.csv")), (name, text)
        if name:
            command = group.commands[name]
            for param in command.params:
                for opt in param.opts:
                    if opt.startswith("--"):
                        assert opt in text, (name, opt)
    # Each command's first sentence whole in rip --help.
    assert "verify the loop before it touches hardware" in texts[""].replace("\n ", " ").replace("  ", " ")
    assert "Monte Carlo; rank them." in texts[""]


def _column_text(text: str, title: str) -> str:
    """The value column of a two-column table of ``rip show``, its wrapped lines joined."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(title))
    rule = next(i for i in range(start, len(lines)) if "━" in lines[i])
    cells = []
    for line in lines[rule + 1:]:
        if "│" not in line:
            break
        cells.append(line.split("│", 1)[1].strip())
    return "".join(cells)


@pytest.mark.slow
def test_show_keeps_a_long_lineage_whole_at_80_columns(tmp_path):
    folder = tmp_path / "a_long_folder_name_for_the_lab" / "experiments_of_december_2026"
    folder.mkdir(parents=True)
    linear, gains = folder / "linear_model_sampled_at_two_milliseconds.npz", folder / "gains_of_the_balance_loop.npz"
    # In a process of their own: the artefacts record the command line that made them.
    assert _at_80("linearize", QUBE, "-o", linear, "-q") == "" and linear.exists()
    assert _at_80("design", linear, "-o", gains, "--q", "1,2,3,4", "-q") == "" and gains.exists()
    text = _at_80("show", gains)
    assert all(len(line) <= 80 for line in text.splitlines()), text
    made_by = _column_text(text, "lineage")
    assert f"linearize{QUBE}-o{linear}-q".replace(" ", "") in made_by.replace(" ", ""), text
    own = _column_text(text, "artefact")
    assert f"design{linear}-o{gains}--q1,2,3,4-q" in own.replace(" ", ""), text


@pytest.mark.slow
def test_the_sweep_table_keeps_its_pareto_column_at_80_columns(tmp_path):
    text = _at_80("sweep", "--rig", QUBE, "--q1", "1,5", "--r", "1", "--monte-carlo", "250", "--duration", "1",
                  "--settle-time", "0.5", "-o", tmp_path / "sweep.csv", "--quiet")
    assert text == ""  # --quiet: nothing
    text = _at_80("sweep", "--rig", QUBE, "--q1", "1,5", "--r", "1", "--monte-carlo", "250", "--duration", "1",
                  "--settle-time", "0.5", "-o", tmp_path / "sweep.csv", env_extra={"RIP_NO_PROGRESS": "1"})
    lines = [line for line in text.splitlines() if not line.startswith("progress:")]
    assert all(len(line) <= 80 for line in lines), text
    header = next(line for line in lines if line.startswith("rank"))
    assert header.rstrip().endswith("Pareto") and "…" not in text, text
    rows = [line for line in lines if line[:1].isdigit()]
    assert len(rows) == 2 and sum(line.rstrip().endswith("*") for line in rows) >= 1, text


# --------------------------------------------------------------------------------------
# Out of memory: the advice is the command's own


@pytest.mark.parametrize("target, args, advice", [
    ("rip_cli.identify.files.identify_logs", ["identify", "{log}"], "fewer or shorter logs"),
    ("rip_cli.artefacts.store.load_artefact", ["show", "{gains}"], "--get KEY"),
    ("rip_cli.verify.sweep.grid", ["sweep", "--rig", QUBE, "-o", "{out}.csv"], "sweep fewer designs"),
    ("rip_cli.chain.simulate.simulate_experiment", ["simulate", QUBE, "-o", "{out}.csv"], "shorter --duration"),
])
def test_out_of_memory_says_what_helps_this_command(chain, tmp_path, monkeypatch, target, args, advice):
    import importlib

    def exhausted(*args, **kwargs):
        raise MemoryError

    module, name = target.rsplit(".", 1)
    monkeypatch.setattr(importlib.import_module(module), name, exhausted)
    log = tmp_path / "log.csv"
    log.write_text("t,alpha,beta,v\n0,0,3,0\n0.002,0,3,0\n")
    values = {"out": tmp_path / "out", "log": log, "gains": chain / "gains.npz"}
    res = run_rip(*[str(a).format(**values) for a in args])
    assert res.exit_code == 1 and "needs more memory than this machine has" in res.stderr, res.stderr
    assert advice in res.stderr, res.stderr
    if args[0] != "simulate":
        assert "--duration" not in res.stderr, res.stderr


# --------------------------------------------------------------------------------------
# identify's advice: true to its own statistics, and stable when followed


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """Two 8 s QUBE logs (docs/contract.md, Encoder log): read as written, and with a 2-sample input delay."""
    base = tmp_path_factory.mktemp("advice")
    assert run_rip("simulate", QUBE, "-o", base / "log.csv", "--duration", "8", "--seed", "1", "-q").exit_code == 0
    assert run_rip("simulate", QUBE, "-o", base / "late.csv", "--duration", "8", "--seed", "1", "--input-delay", "2",
                   "-q").exit_code == 0
    return base


def _warnings(*args) -> tuple[int, list[str]]:
    import json

    res = run_rip("identify", *args, "--json")
    return res.exit_code, json.loads(res.stdout)["warnings"] if res.stdout.strip() else [res.stderr]


def test_a_log_zeroed_hanging_is_told_beta_offset_pi_not_a_controller(simulated, tmp_path):
    import pandas as pd

    log = pd.read_csv(simulated / "log.csv")
    log["beta"] = log["beta"] - 3.141592653589793  # an encoder reading 0 hanging
    path = tmp_path / "hanging0.csv"
    log.to_csv(path, index=False)
    code, warnings = _warnings(path)
    text = " ".join(warnings)
    assert code == 1 and "--beta-offset pi" in text, warnings
    assert "--estimate-feedback" not in text and "controller" not in text, warnings
    assert "counts the other way round" not in text, warnings  # that is --beta-sign's symptom
    # No advice says an equation does not fit next to an R² that says it does.
    for warning in warnings:
        for r2 in __import__("re").findall(r"does not \(R² ([0-9.]+)", warning):
            assert float(r2) < 0.99, warning
    assert _warnings(path, "--beta-offset", "pi")[0] == 0


def _junk(path_in, path_out, seed: int = 1) -> None:
    """Ten junk rows at the start: the first samples' readings scattered around the true ones."""
    import numpy as np
    import pandas as pd

    log = pd.read_csv(path_in)
    rng = np.random.default_rng(seed)
    for column, scale in (("alpha", 0.3), ("beta", 0.3), ("v", 5.0)):
        log.loc[:9, column] = log.loc[10, column] * (column != "v") + rng.normal(0, scale, 10)
    log.to_csv(path_out, index=False)


@pytest.mark.parametrize("name, delay", [("log.csv", 0), ("late.csv", 2)])
def test_advice_followed_converges_on_the_truth_and_never_loops(simulated, tmp_path, name, delay):
    """Following every "pass --skip N" / "pass --delay N" leads, without revisiting a setting,
    to a run with nothing more to say, at the log's true delay."""
    import re

    path = tmp_path / f"junk_{name}"
    _junk(simulated / name, path)
    options: dict[str, int] = {}
    tried = []
    for _ in range(4):
        tried.append(dict(options))
        code, warnings = _warnings(path, *[str(a) for k, v in options.items() for a in (k, v)])
        told = {opt: int(value) for w in warnings for opt, value in re.findall(r"pass (--skip|--delay) (\d+)", w)}
        if not told:
            break
        options.update(told)
        assert options not in tried, (tried, warnings)
    else:
        pytest.fail(f"still advising after {tried}")
    assert options.get("--delay", 0) == delay, (tried, warnings)
    assert code == 0

"""`rip identify`'s advice can be followed (docs/contract.md, "rip identify", "Input delay advice"):
each advice names an option that exists, is not already given, and is accepted with the options
given (its command line is run); no two messages of one run contradict; the logs' own structure
(an initial row per trajectory, trajectories keyed by a column) is read; the ``--help``
examples run as written."""

from __future__ import annotations

import os
import re
import shlex
import shutil

import numpy as np
import pytest
import typer

from rip_cli.cli.app import app
from tests.conftest import QUBE, ROOT, run_rip

CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
UPRIGHT = sorted(str(p) for p in (ROOT / "data" / "qube2_decar_upright").glob("*.csv.gz"))
READ = ["--alpha-col", "theta", "--beta-col", "alpha", "--v-col", "plant_input"]


def _options():
    """identify's options: name -> takes a value."""
    command = typer.main.get_command(app).commands["identify"]
    return {opt: not param.is_flag for param in command.params if hasattr(param, "is_flag")
            for opt in param.opts if opt.startswith("--")}


OPTIONS = _options()
# A value written as a placeholder (HZ, CPR, k1,k2,k3,k4, RIG.yaml) is the user's to fill in.
PLACEHOLDER = re.compile(r"^([A-Z][A-Z0-9.]*|k1,.*|.*\.yaml|.*\.npz)$")


def suggestions(warning: str) -> list[list[str]]:
    """The option lines a warning suggests: each run of options after "pass"/"try"/"add",
    with their values; placeholders are left out (the user's to fill in)."""
    found = []
    for match in re.finditer(r"(?:pass|try|add|give|drop|raise) ((?:--[a-z][a-z0-9-]*(?: (?!--)[^\s;,()]+)?(?: |$))+)",
                             warning.replace(" with --", " --") + " "):
        words, line = match.group(1).split(), []
        i = 0
        while i < len(words):
            word = words[i]
            if word.startswith("--") and word in OPTIONS:
                if OPTIONS[word]:
                    value = words[i + 1] if i + 1 < len(words) and not words[i + 1].startswith("--") else None
                    if value is None or PLACEHOLDER.match(value):
                        line = None
                        break
                    line += [word, value]
                    i += 2
                    continue
                line.append(word)
            i += 1
        if line:
            found.append(line)
    return found


def check_consistent(warnings):
    """No two messages of one run contradict: no option both advised and advised against,
    no valued option advised with two values."""
    added, dropped = {}, set()
    for warning in warnings:
        for match in re.finditer(r"\bdrop (--[a-z][a-z0-9-]*)", warning):
            dropped.add(match.group(1))
        for line in suggestions(warning):
            for i, word in enumerate(line):
                if word.startswith("--") and OPTIONS[word]:
                    added.setdefault(word, set()).add(line[i + 1])
                elif word.startswith("--"):
                    added.setdefault(word, set()).add(None)
    assert not dropped & set(added), (dropped, added)
    assert all(len(values) == 1 for values in added.values()), added


def check_advice(args, warnings):
    """Every option named exists; the lines suggested are not given already, and run without being refused."""
    check_consistent(warnings)
    given = [str(a) for a in args]
    for warning in warnings:
        for option in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", warning):
            assert option in OPTIONS, f"{option} (in {warning!r}) is not an option of rip identify"
        for line in suggestions(warning):
            flags = [w for w in line if w.startswith("--")]
            for flag in flags:
                if not OPTIONS[flag]:
                    assert flag not in given, f"{warning!r} advises {flag}, already given"
                else:
                    value = line[line.index(flag) + 1]
                    pairs = list(zip(given, given[1:]))
                    assert (flag, value) not in pairs, f"{warning!r} advises {flag} {value}, already given"
            # Drop an older value of a valued option the advice replaces.
            kept, i = [], 0
            while i < len(given):
                if given[i] in flags and OPTIONS.get(given[i]):
                    i += 2
                    continue
                kept.append(given[i])
                i += 1
            if "drop" in warning[: warning.find(flags[0])].split()[-1:]:
                continue
            res = run_rip(*kept, *line)
            assert res.exit_code != 2, (line, res.stderr)
            for flag in flags:
                assert not (res.exit_code == 1 and flag in res.stderr.split("error:", 1)[-1]), (
                    f"following {warning!r} with {line} is refused: {res.stderr}")


def run_and_check(*args):
    res = run_rip(*args, "--json")
    assert res.exit_code in (0, 1), res.stderr
    warnings = res.json()["warnings"] if res.exit_code == 0 else [res.stderr]
    check_advice(args, warnings)
    return res, warnings


# ----------------------------------------------------------------------------------------
# The logs' own structure: trajectories keyed by a column, an initial row per trajectory.


@pytest.fixture(scope="module")
def trajectories(tmp_path_factory):
    """One file of three 3 s trajectories one after another (time restarting), keyed by a
    'traj' column, each beginning with an all-zero row as some loggers write."""
    base = tmp_path_factory.mktemp("traj")
    header, rows = None, []
    for seed in range(3):
        path = base / f"run{seed}.csv"
        assert run_rip("simulate", QUBE, "-o", path, "--duration", 3, "--seed", seed, "--x0", "random", "-q").exit_code == 0
        lines = path.read_text().splitlines()
        header = lines[0]
        names = header.split(",")
        data = [line for line in lines[1:] if line and not line[0].isalpha()]
        zero = ",".join("0" for _ in names)
        # The run's samples from t = dt on, after the logger's row at t = 0.
        time = names.index("t")
        shifted = [line.split(",") for line in data]
        for cells in shifted:
            cells[time] = repr(float(cells[time]) + 0.002)
        rows += [f"{zero},{seed}"] + [",".join(cells) + f",{seed}" for cells in shifted]
    out = base / "lab.csv"
    out.write_text(f"{header},traj\n" + "\n".join(rows) + "\n")
    return out


def test_time_restarting_with_a_trajectory_column_names_segment_col(trajectories):
    res = run_rip("identify", trajectories)
    assert res.exit_code == 1
    assert "time goes backwards" in res.stderr and "pass --segment-col traj" in res.stderr


def test_an_initial_row_per_trajectory_is_advised_to_skip_and_the_advice_followed_is_quiet(trajectories):
    res, warnings = run_and_check("identify", trajectories, "--segment-col", "traj")
    (first,) = [w for w in warnings if "start with a row that jumps" in w]
    assert first.startswith("3 of 3 experiments") and "all-zero row" in first and first.endswith("pass --skip 1")
    res = run_rip("identify", trajectories, "--segment-col", "traj", "--skip", "1", "--json")
    assert res.exit_code == 0, res.stderr
    assert not [w for w in res.json()["warnings"] if "start with a row" in w or "dropped" in w]


# ----------------------------------------------------------------------------------------
# Advice followed is accepted, in the runs that give advice.


@pytest.fixture(scope="module")
def hidden_log(tmp_path_factory):
    """A hanging-side log under a hidden LQR (only the excitation logged)."""
    path = tmp_path_factory.mktemp("hidden") / "hidden.csv"
    res = run_rip("simulate", QUBE, "-o", path, "--duration", 6, "--excitation", "prbs", "--amplitude", 3,
                  "--hidden-gains", "1,-1.2,0.34,-0.11", "--x0", "random", "--seed", 4, "-q")
    assert res.exit_code == 0, res.stderr
    return path


def test_the_hidden_controllers_advice_is_accepted(hidden_log):
    res, warnings = run_and_check("identify", hidden_log)
    assert any("--estimate-feedback" in w for w in warnings)


def test_the_estimated_controllers_run_advises_nothing_already_given(hidden_log):
    run_and_check("identify", hidden_log, "--estimate-feedback", "--feedback-about", "hanging", "--refine",
                  "--refine-delay", "--refine-max-nfev", 8)


@pytest.fixture(scope="module")
def late_log(tmp_path_factory):
    path = tmp_path_factory.mktemp("late") / "late.csv"
    res = run_rip("simulate", QUBE, "-o", path, "--duration", 4, "--input-delay", 2, "-q")
    assert res.exit_code == 0, res.stderr
    return path


def test_the_delay_advice_is_accepted(late_log):
    res, warnings = run_and_check("identify", late_log)
    assert any("pass --delay 2" in w for w in warnings)


def test_least_squares_poorly_determined_warnings_quote_the_table(tmp_path):
    res = run_rip("identify", *UPRIGHT[:2], *READ, "--controller", CONTROLLER, "--compare", QUBE, "--json",
                  "--allow-inconsistent")
    assert res.exit_code == 0, res.stderr
    assert quoted_relative_errors(res.json()) >= 1


def test_under_the_labs_controller_the_advice_is_accepted_and_consistent(tmp_path):
    """Balancing logs: the advice names the controller file's keys where it sets the angles,
    nothing already given, and the least-squares table says the least squares' consistency."""
    args = ("identify", *UPRIGHT[:2], *READ, "--controller", CONTROLLER, "--refine", "--compare", QUBE,
            "--validate", UPRIGHT[5], "--refine-max-nfev", 10)
    res, warnings = run_and_check(*args)
    d = res.json()
    for warning in warnings:
        assert "--beta-offset" not in warning and "--v-sign" not in warning and "--delay" not in warning
        assert "+ +" not in warning and "+ -" not in warning
    assert quoted_relative_errors(d) >= 1
    table = run_rip(*args).stdout
    consistent = re.search(r"^consistent\s*│\s*(\w+)", table, re.MULTILINE)
    assert consistent and consistent.group(1) == ("yes" if d["least_squares"]["consistent"] else "no")


def quoted_relative_errors(d) -> int:
    """Check that the figures each "poorly determined" warning quotes are the rho table's "rel."
    column (std / |rho| as ``rip identify`` prints it); returns how many warnings were checked."""
    table = {name: f"{d['std'][name] / abs(d['rho'][name]):.2%}" for name in d["rho"]}
    checked = 0
    for warning in d["warnings"]:
        if "poorly determined" in warning:
            quoted = re.findall(r"(\d+\.\d\d%)", warning.split("(std", 1)[1].split(")", 1)[0])
            names = re.findall(r"rho\d", warning.split("poorly", 1)[0])
            assert quoted == [table[n] for n in names], warning
            checked += 1
    return checked


# ----------------------------------------------------------------------------------------
# rip identify --help: its examples run as written.


def _help_examples() -> list[str]:
    text = run_rip("identify", "--help").stdout
    flat = " ".join(text.split())
    return re.findall(r"(rip identify (?!\[)\S+ .*?-o rho\.npz(?: [^A-Z│]*?)?)(?= [A-Z]| Arguments|$)", flat)


@pytest.mark.slow
def test_the_help_examples_run_as_written(tmp_path, hidden_log):
    examples = _help_examples()
    assert len(examples) >= 4, examples
    # The files they name, in a working folder beside the repository's data and configs.
    os.symlink(ROOT / "data", tmp_path / "data")
    os.symlink(ROOT / "configs", tmp_path / "configs")
    for name, seed in (("log.csv", 1), ("other.csv", 2)):
        assert run_rip("simulate", QUBE, "-o", tmp_path / name, "--duration", 4, "--seed", seed, "-q").exit_code == 0
    shutil.copy(hidden_log, tmp_path / "hanging.csv")
    raw = run_rip("simulate", QUBE, "-o", "-", "--duration", 4, "--seed", 3, "--input-delay", 1).stdout.splitlines()
    # A logger's layout: no time column, raw counts, the pendulum zeroed hanging, 5 junk rows.
    names = raw[0].split(",")
    values = np.array([[float(x) for x in line.split(",")] for line in raw[1:] if line and not line[0].isalpha()])
    a, b, v = (values[:, names.index(c)] for c in ("alpha", "beta", "v"))
    counts = np.stack([np.round(a * 2048 / (2 * np.pi)), np.round((b - np.pi) * 2048 / (2 * np.pi)), v], axis=1)
    junk = np.zeros((5, 3))
    (tmp_path / "raw.csv").write_text("alpha,beta,v\n" + "\n".join(
        f"{x:.0f},{y:.0f},{float(z)!r}" for x, y, z in np.concatenate([junk, counts])) + "\n")
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        for example in examples:
            words = shlex.split(example)[1:]
            res = run_rip(*words)
            assert res.exit_code == 0, (example, res.stderr)
    finally:
        os.chdir(cwd)

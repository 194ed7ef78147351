"""Tables never split a number (docs/contract.md, Every command): laid out to the screen,
else printed vertically; checks print value and limit with their units and the digits that
tell them apart."""

from __future__ import annotations

import io
import re

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from rip_cli.cli import render
from rip_cli.core.messages import value_and_limit
from tests.conftest import QUBE, run_rip


def _text(renderable, width: int) -> str:
    console = Console(file=io.StringIO(), width=width, color_system=None, legacy_windows=False)
    console.print(renderable)
    return console.file.getvalue()


numbers = st.floats(allow_nan=False, allow_infinity=False, width=64).filter(lambda v: v == 0 or 1e-300 < abs(v))


@settings(max_examples=60, deadline=None)
@given(rows=st.lists(st.lists(numbers, min_size=1, max_size=9), min_size=1, max_size=6),
       width=st.integers(30, 130), words=st.text("abc ", min_size=0, max_size=60))
def test_every_number_is_printed_whole_on_one_line(rows, width, words):
    n = max(len(row) for row in rows)
    table_rows = [[f"row {i} {words}"] + row + [0.0] * (n - len(row)) for i, row in enumerate(rows)]
    out = _text(render.table("title", ["name"] + [f"column {j} [rad/s]" for j in range(n)], table_rows), width)
    lines = out.splitlines()
    for row in table_rows:
        for value in row[1:]:
            shown = render.fmt(value)
            assert any(re.search(rf"(?<![\w.+-]){re.escape(shown)}(?![\w.])", line) for line in lines), (shown, out)
    assert all(len(line) <= width for line in lines), out


def test_a_table_too_wide_for_its_numbers_goes_vertical():
    matrix = np.array([[8.8486e-05, -2.77161e-06, 4.81939e-06, -1.5e-05, 2.25e-05, 3.125e-05, 4.0625e-05]] * 7)
    out = _text(render.matrix_table("rho_cov (7, 7)", matrix, [str(i) for i in range(7)],
                                    [str(j) for j in range(7)]), 80)
    assert "  1: -2.77161e-06" in out.splitlines() and "  2: 4.81939e-06" in out.splitlines()
    wide = _text(render.matrix_table("rho_cov (7, 7)", matrix, [str(i) for i in range(7)],
                                     [str(j) for j in range(7)]), 140)
    assert "│ -2.77161e-06 │" in wide  # a table when it fits


def test_rip_show_piped_prints_rho_cov_whole(tmp_path):
    log, rho = tmp_path / "log.csv", tmp_path / "rho.npz"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "4", "-q").exit_code == 0
    assert run_rip("identify", log, "-o", rho, "-q").exit_code == 0
    res = run_rip("show", rho)
    assert res.exit_code == 0
    cov = np.load(rho)["rho_cov"]
    lines = res.stdout.splitlines()
    for value in cov.ravel():
        assert any(render.fmt(float(value)) in line for line in lines), (render.fmt(float(value)), res.stdout)
    assert all(len(line) <= 80 for line in lines)


def test_a_failing_value_is_never_printed_equal_to_its_limit():
    assert value_and_limit(1.00031, 1.0) == ("1.0003", "1")
    assert value_and_limit(0.1, 0.35, "rad") == ("0.1 rad", "0.35 rad")
    assert value_and_limit(0.9499, 0.95, "fraction") == ("94.99%", "95%")
    assert value_and_limit(1.0, 1.0) == ("1", "1")
    rows = [["discrete_stability", *value_and_limit(1.00031, 1.0), "[red]FAIL[/]", "max |z| of the sampled loop"]]
    out = _text(render.checks_table("verify", [[r[0], r[1], f"< {r[2]}", r[3], r[4]] for r in rows]), 80)
    assert "1.0003" in out and "< 1" in out


def test_user_facing_names_in_identify_design_and_sweep_tables(tmp_path):
    assert run_rip("linearize", QUBE, "-o", tmp_path / "linear.npz").exit_code == 0
    res = run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "--discrete")
    assert "disk margin alpha" not in res.stdout and "disk margin (disk size)" in res.stdout
    res = run_rip("sweep", "--rig", QUBE, "-o", tmp_path / "sweep.csv", "--q1", "1,5", "--monte-carlo", "4",
                  "--duration", "2", "--settle-time", "1")
    assert res.exit_code == 0, res.stderr
    assert "t_s [s]" not in res.stdout and "t_settle: the nominal runs' largest settling time" in " ".join(
        res.stdout.split())
    designs = sorted(int(line.split(",")[0]) for line in (tmp_path / "sweep.csv").read_text().splitlines()[1:])
    assert designs == [1, 2]
    log = tmp_path / "log.csv"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "4", "-q").exit_code == 0
    res = run_rip("identify", log)
    assert "largest swing from rest (rad, at most" in res.stdout and "π/2)" in res.stdout

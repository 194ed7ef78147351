"""Terminal tables (rip_cli/cli/render.py): what a user reads, rendered from the JSON summaries."""

from __future__ import annotations

import io
import math

import numpy as np
from rich.console import Console

from rip_cli.cli import render


def text(*renderables) -> str:
    console = Console(file=io.StringIO(), width=160, color_system=None, highlight=False)
    for item in renderables:
        console.print(item)
    return console.file.getvalue()


def test_table_prints_title_columns_and_values_as_written():
    out = text(render.table("Gains [V/rad]", ["", "value [V]"], [["k1", 1.23456789], ["ok", True], ["u", "[V]"]]))
    lines = out.splitlines()
    assert lines[0] == "Gains [V/rad]"
    assert "value [V]" in out and "1.23457" in out and "yes" in out
    assert "[V]" in lines[-1]  # units are text, not rich markup


def test_fmt_and_check_values():
    assert render.fmt(0.1 + 0.2) == "0.3" and render.fmt(False) == "no" and render.fmt(3) == "3"
    assert render.check_value(None) == "inf"
    assert render.check_value(0.1234, "fraction") == "12.3%"
    assert render.check_value(0.123456, "rad") == "0.1235 rad"


def test_json_array_has_no_nan_or_infinity():
    assert render.json_array(np.array([1.0, math.inf, math.nan])) == [1.0, None, None]
    assert render.json_array(np.array([1 + 2j])) == [[1.0, 2.0]]
    assert render.json_array(np.array(["a"])) == ["a"]
    assert render.nan_to_none([[math.nan, 2.0]]) == [[None, 2.0]]


def test_matrix_table_rows_and_columns():
    out = text(render.matrix_table("A (2, 2)", np.array([[1.0, 2.0], [3.0, 4.0]]), ["r0", "r1"], ["c0", "c1"]))
    rows = {line.split()[0]: [cell for cell in line.split()[1:] if cell != "│"] for line in out.splitlines()[1:]
            if line.split() and line.split()[0] in ("r0", "r1")}
    assert rows == {"r0": ["1", "2"], "r1": ["3", "4"]}


def test_verify_tables_show_verdict_and_failed_check(qube_rig):
    """A real verify summary with a failed check: the verdict, the check and its limit."""
    from rip_cli.verify.balance import verify
    from rip_cli.verify.batches import Limits

    K = np.array([[-2.236, 49.121, -1.854, 4.294]])
    summary = verify(K, qube_rig, duration=1.0, x0=[[0, 0.1, 0, 0]],
                     limits=Limits(settle_time=0.5, settle_band=1e-6)).to_dict()
    assert not summary["passed"] and "settled" in summary["failed"]
    out = text(*render.verify_tables(summary))
    assert "FAILED" in out and "FAIL" in out
    settled = next(line for line in out.splitlines() if line.strip().startswith("settled"))
    assert "≤ 1e-06 rad" in settled and "FAIL" in settled

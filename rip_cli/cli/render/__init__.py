"""Rendering of the commands' results as tables for a terminal, one module per command.

Each function takes what a command's core call returned (mostly its ``to_dict()``, the
``--json`` output) and returns rich renderables; nothing here computes a result or
prints. The command modules import this package at their top, so Rich, NumPy and the core
modules are imported inside the functions that use them: ``rip --help`` loads none of them.

:mod:`~rip_cli.cli.render.tables` holds the pieces (a table that never splits a number,
cells, verdicts); the other modules hold one command's tables each. The names are gathered
here so a command (or a test) reads ``render.verify_tables``.
"""

from __future__ import annotations

from rip_cli.cli.render.design import design_tables, linearize_tables, margins_table, poles_table, swingup_tables
from rip_cli.cli.render.identify import feedback_tables, identify_tables, replay_table
from rip_cli.cli.render.show import controller_tables, rig_tables, show_tables
from rip_cli.cli.render.simulate import simulate_tables
from rip_cli.cli.render.tables import (
    Fitted,
    check_rows,
    checks_table,
    complex_rows,
    fmt,
    json_array,
    matrix_table,
    nan_to_none,
    settings_text,
    table,
    verdict,
)
from rip_cli.cli.render.verify import sweep_tables, swingup_verify_tables, verify_tables
from rip_cli.core.messages import check_value

__all__ = [
    "Fitted", "check_rows", "check_value", "checks_table", "complex_rows", "controller_tables", "design_tables",
    "feedback_tables", "fmt", "identify_tables", "json_array", "linearize_tables", "margins_table", "matrix_table",
    "nan_to_none", "poles_table", "replay_table", "rig_tables", "settings_text", "show_tables", "simulate_tables",
    "sweep_tables", "swingup_tables", "swingup_verify_tables", "table", "verdict", "verify_tables",
]

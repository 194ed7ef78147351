"""docs/contract.md's option tables are the CLI's: every flag, every default, both ways.

Each ``## rip COMMAND`` section's tables (``| option | default | meaning |``) are read
and held to the typer command itself: a row's flags exist on that command, its default
is the CLI's, and every option of the command is in a row (or, for the options every
command has, in the contract's "Every command" section).

How a default cell reads (docs/contract.md, Every command):

* empty: no default (the option is off, or absent: the CLI default is ``None``/``False``);
* ``(required)``: the option must be given;
* a number, a comma list of numbers (``pi`` allowed) or one word: the CLI default, or,
  when the CLI default is ``None`` (the core resolves it), the default its ``--help`` states;
* anything else describes a default the core resolves: the CLI default is ``None``.

A row naming several flags gives one default for all, or one per flag (``a, b, c``). A flag
in several rows of a section (a mode's table, as ``--x0 hanging``'s) is held to its first.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
import typer

from rip_cli.cli.app import app

CONTRACT = Path(__file__).resolve().parents[2] / "docs" / "contract.md"
TABLE_HEAD = "| option | default | meaning |"
NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?|[-+]?pi"


def _sections() -> dict[str, str]:
    """The contract's ``## `` sections by title."""
    text = CONTRACT.read_text()
    parts = re.split(r"^## (.+)$", text, flags=re.M)
    return {title.strip(): body for title, body in zip(parts[1::2], parts[2::2])}


def _cells(line: str) -> list[str]:
    """A table row's cells; ``\\|`` inside a cell is text, not a separator."""
    return [cell.strip() for cell in re.split(r"(?<!\\)\|", line.strip().strip("|"))]


def _rows(body: str) -> list[tuple[list[str], str, str]]:
    """``(flags, default, line)`` of every row of the section's option tables."""
    rows, inside = [], False
    for line in body.splitlines():
        if line.strip() == TABLE_HEAD:
            inside = True
            continue
        if not inside or not line.startswith("|"):
            inside = False
            continue
        option, default = _cells(line)[:2]
        if set(option) <= {"-", " "}:  # the |---| line
            continue
        flags = re.findall(r"(?<![\w-])(--[a-z0-9][a-z0-9-]*|-[a-z])\b", option)
        assert flags, f"a row without a flag: {line}"
        rows.append((flags, default, line))
    return rows


def _defaults(flags: list[str], cell: str, line: str) -> dict[str, str]:
    if len(flags) == 1:
        return {flags[0]: cell}
    values = [value.strip() for value in cell.split(", ")] if cell else [""]
    if len(values) == 1:
        return dict.fromkeys(flags, values[0])
    assert len(values) == len(flags), f"{len(values)} defaults for {len(flags)} flags: {line}"
    return dict(zip(flags, values))


def _number(text: str) -> float:
    return {"pi": math.pi, "-pi": -math.pi, "+pi": math.pi}.get(text, None) or float(text)


def _value(cell: str):
    """The cell as a value (float, tuple of floats, word), or None when it is a description."""
    text = cell.strip("`")
    if re.fullmatch(NUMBER, text):
        return _number(text)
    if re.fullmatch(rf"(?:{NUMBER})(?:,(?:{NUMBER}))+", text):
        return tuple(_number(part) for part in text.split(","))
    if re.fullmatch(r"[a-z_]+", text):
        return text
    return None


def _cli_value(default, like):
    """The CLI's default in the cell's terms (a state or band typed as text, as numbers)."""
    if isinstance(like, tuple) and isinstance(default, str):
        return tuple(_number(part) for part in default.split(","))
    if isinstance(like, float) and isinstance(default, (int, float)) and not isinstance(default, bool):
        return float(default)
    if isinstance(like, float) and isinstance(default, str) and re.fullmatch(NUMBER, default):
        return _number(default)  # an angle typed as text (--beta-offset)
    return default


def _commands() -> dict:
    return typer.main.get_command(app).commands


def _options(command) -> dict:
    """The command's options by every flag they answer to (arguments left out)."""
    return {flag: param for param in command.params if param.param_type_name == "option"
            for flag in [*param.opts, *param.secondary_opts]}


#: Options every command has, described once in docs/contract.md's "Every command".
EVERY_COMMAND = ("--json", "--quiet", "-q", "--strict", "--max-input-mb", "--help", "-h", "-o", "--output")


def _documented(command_name: str) -> dict[str, tuple[str, str]]:
    """Flag -> (default cell, row) of the command's tables, each flag at its first row."""
    body = _sections()[f"rip {command_name}"]
    documented: dict[str, tuple[str, str]] = {}
    for flags, cell, line in _rows(body):
        for flag, default in _defaults(flags, cell, line).items():
            documented.setdefault(flag, (default, line))
    return documented


COMMANDS = sorted(_commands())


def test_every_command_has_a_section_with_a_table():
    sections = _sections()
    for name in COMMANDS:
        assert f"rip {name}" in sections, f"docs/contract.md has no '## rip {name}' section"
        assert _rows(sections[f"rip {name}"]), f"'## rip {name}' has no option table"


@pytest.mark.parametrize("name", COMMANDS)
def test_every_documented_flag_exists(name):
    options = _options(_commands()[name])
    missing = sorted(flag for flag in _documented(name) if flag not in options)
    assert not missing, f"docs/contract.md documents {missing} for rip {name}, which has no such option"


@pytest.mark.parametrize("name", COMMANDS)
def test_every_option_is_documented(name):
    documented = _documented(name)
    every = _sections()["Every command"]
    for flag, param in _options(_commands()[name]).items():
        if flag in documented:
            continue
        others = [f for f in (*param.opts, *param.secondary_opts) if f in documented]
        if others:  # -q beside --quiet
            continue
        assert flag in EVERY_COMMAND, f"rip {name} {flag} is in no option table of docs/contract.md"
        assert f"`{flag}" in every, f"rip {name} {flag}: not described under 'Every command'"


@pytest.mark.parametrize("name", COMMANDS)
def test_every_documented_default_is_the_cli_default(name):
    options = _options(_commands()[name])
    for flag, (cell, line) in _documented(name).items():
        param = options[flag]
        default = param.default
        absent = default is None or default is False or (param.multiple and not default)
        if cell == "(required)":
            assert param.required, f"rip {name} {flag}: documented as required, the CLI does not require it"
            continue
        assert not param.required, f"rip {name} {flag}: required, documented with default {cell!r}"
        if not cell:
            assert absent, f"rip {name} {flag}: no default documented, the CLI's is {default!r} ({line})"
            continue
        value = _value(cell)
        if value is None or absent and param.is_flag:
            assert absent, f"rip {name} {flag}: documented as {cell!r} (resolved by rip), the CLI's is {default!r}"
        elif default is None:
            # The core resolves it; --help says which value.
            assert f"default {cell.strip('`')}" in (param.help or ""), \
                f"rip {name} {flag}: documented {cell!r}, its --help does not say so: {param.help!r}"
        else:
            assert _cli_value(default, value) == value, f"rip {name} {flag}: documented {cell!r}, the CLI's is {default!r}"


def test_the_reader_understands_cells():
    """The rules of the module docstring, on cells of each kind (so the tests above can fail)."""
    assert _value("0") == 0.0 and _value("0,pi,0,0") == (0.0, math.pi, 0.0, 0.0) and _value("savgol") == "savgol"
    assert _value("the rig's `actuator.delay`") is None and _value("steps ≤ 1 ms") is None
    assert _defaults(["--a", "--b"], "1", "") == {"--a": "1", "--b": "1"}
    assert _defaults(["--a", "--b"], "t, v", "") == {"--a": "t", "--b": "v"}
    with pytest.raises(AssertionError, match="2 defaults for 3 flags"):
        _defaults(["--a", "--b", "--c"], "1, 2", "row")
    row = "| `--q1`, `--r` RANGE | `rip design`'s | `V`, `a,b,c` |"
    assert _rows(f"{TABLE_HEAD}\n|---|---|---|\n{row}\n") == [(["--q1", "--r"], "`rip design`'s", row)]
    assert _cells(r"| `--excitation KIND\|FILE.csv` | multisine | x |")[:2] == [r"`--excitation KIND\|FILE.csv`", "multisine"]

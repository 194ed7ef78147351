"""The pieces every command's tables are built of: a table that never splits a number, cells, verdicts.

Rich is imported inside the functions that draw, so ``rip --help`` loads none of it.
"""

from __future__ import annotations

import math
from typing import Any

from rip_cli.core.checks import finite_or_none
from rip_cli.core.messages import value_and_limit


class Fitted:
    """A table that never splits a number: laid out to the screen, else printed vertically.

    ``columns`` are ``(header, justify, number)``. A number column is exactly as wide as
    its widest value (its header wraps at spaces above it); text columns share the rest
    and fold. When the numbers alone leave text no room (at 80 columns when piped), each
    row is printed as lines of ``column: value`` instead: no number is ever broken across
    lines or cut (docs/contract.md, Every command). Cells are markup strings or Text.
    """

    #: Narrowest a text column is squeezed to before the table goes vertical.
    TEXT_MIN = 12
    #: Between two columns: a space, the rule, a space.
    GAP = 3

    def __init__(self, title, columns: list[tuple], rows: list[list]):
        from rich.text import Text

        self.title = title
        self.columns = columns
        self.rows = [[c if isinstance(c, Text) else Text.from_markup(str(c)) for c in row] for row in rows]
        self.headers = [h if isinstance(h, Text) else Text.from_markup(str(h)) for h, _, _ in columns]

    def widths(self, max_width: int) -> list[int] | None:
        """Each column's width for a screen of ``max_width``, or None when the numbers do not fit."""
        def longest_word(text) -> int:
            return max((len(w) for w in text.plain.split()), default=0)

        natural, minimum = [], []
        for i, (_, _, number) in enumerate(self.columns):
            cells = [row[i] for row in self.rows if i < len(row)]
            widest = max((c.cell_len for c in cells), default=0)
            if number:  # its header may wrap at spaces, its values never
                natural.append(max(widest, self.headers[i].cell_len, 1))
                minimum.append(max(widest, longest_word(self.headers[i]), 1))
            else:
                width = max(widest, self.headers[i].cell_len, 1)
                natural.append(width)
                minimum.append(min(width, self.TEXT_MIN))
        gaps = self.GAP * (len(self.columns) - 1)
        if sum(minimum) + gaps > max_width:
            return None
        if sum(natural) + gaps <= max_width:
            return natural
        numbers = [i for i, (_, _, number) in enumerate(self.columns) if number]
        text = [i for i in range(len(self.columns)) if i not in numbers]
        widths = list(natural)
        # Wrap the number columns' headers first, then narrow the widest text; none below its minimum.
        for group in (numbers, text):
            while group and sum(widths) + gaps > max_width:
                i = max(group, key=lambda j: widths[j] - minimum[j])
                if widths[i] <= minimum[i]:
                    break
                widths[i] -= 1
        return widths

    def __rich_console__(self, console, options):
        from rich.table import Table
        from rich.text import Text

        if self.title is not None:
            yield self.title
        widths = self.widths(options.max_width)
        if widths is None:
            heads = [h.plain for h in self.headers]
            for row in self.rows:
                yield Text.assemble(f"{heads[0]}: " if heads[0] else "", row[0], style="bold")
                for head, cell in zip(heads[1:], row[1:]):
                    yield Text.assemble("  ", f"{head}: " if head else "", cell)
            return
        grid = Table(show_edge=False, pad_edge=False)
        for (_, justify, _number), header, width in zip(self.columns, self.headers, widths):
            grid.add_column(header, justify=justify, width=width, overflow="fold", no_wrap=False)
        for row in self.rows:
            grid.add_row(*row)
        yield grid


def table(title, columns: list, rows: list[list[Any]]):
    """A titled table: the title on a line of its own, then the columns (first left-aligned)."""
    from rich.markup import escape
    from rich.text import Text

    def cell(value):
        # Strings are text, not markup: units such as "[V]" print as written. A rich
        # Text (a coloured verdict) passes as it is.
        return value if isinstance(value, Text) else escape(fmt(value))

    specs = []
    for i, column in enumerate(columns):
        # Text (a command line, a path) reads left-aligned and folds onto the next line,
        # never cut; a number is right-aligned and never wrapped (see Fitted).
        text = i == 0 or any(isinstance(row[i], str) and len(row[i]) > 24 for row in rows if i < len(row))
        specs.append((cell(column), "left" if text else "right", not text))
    # The title on a line of its own: as a table title it would wrap to the columns' width.
    title_text = title if isinstance(title, Text) else Text(str(title), style="bold")
    return Fitted(title_text, specs, [[cell(value) for value in row] for row in rows])


def verdict(passed: bool, yes: str = "pass", no: str = "FAIL"):
    from rich.text import Text

    return Text(yes, style="green") if passed else Text(no, style="bold red")


def fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def matrix_table(title: str, matrix, row_names: list[str], col_names: list[str]):
    rows = [[name] + [float(v) for v in matrix[i]] for i, name in enumerate(row_names)]
    return table(title, [""] + col_names, rows)


def settings_text(settings) -> str:
    items = settings if isinstance(settings, list) else [settings]
    return "; ".join(", ".join(f"{k} {v}" if k != "name" else str(v) for k, v in item.items()) for item in items)


def complex_rows(values, discrete: bool = False) -> list[list[Any]]:
    rows = []
    for i, (re, im) in enumerate(values, 1):
        row = [f"{i}", re, im]
        if discrete:
            row.append(math.hypot(re, im))
        rows.append(row)
    return rows


def json_array(value):
    import numpy as np

    if value.dtype.kind == "U":
        return value.tolist()
    if value.dtype.kind == "c":
        return json_array(np.stack([value.real, value.imag], axis=-1))
    if value.dtype.kind == "b":
        return value.tolist()
    as_float = value.astype(float)
    if np.all(np.isfinite(as_float)):
        return value.tolist()
    return nan_to_none(as_float.tolist())  # JSON has no NaN or infinity


def nan_to_none(value):
    if isinstance(value, list):
        return [nan_to_none(v) for v in value]

    return finite_or_none(value)


def checks_table(title: str, rows: list[list[str]]):
    """verify's checks (check, value, limit, result, what; markup strings): numbers never wrapped."""
    from rich.text import Text

    columns = [("check", "left", False), ("value", "right", True), ("limit", "right", True),
               ("result", "center", True), ("what", "left", False)]
    return Fitted(Text.from_markup(title), columns, rows)


def check_rows(checks: list[dict]) -> list[list[str]]:
    """The rows of a checks table (verify's and the swing-up's): name, value and limit with their
    units and the digits that tell them apart, the verdict, what is checked."""
    from rich.markup import escape

    symbols = {"<=": "≤", "<": "<", ">=": "≥"}
    rows = []
    for check in checks:
        value, limit = value_and_limit(check["value"], check["limit"], check["unit"])
        rows.append([escape(check["name"]), value, f"{symbols[check['comparison']]} {limit}",
                     "[green]pass[/]" if check["passed"] else "[red]FAIL[/]", escape(check["description"])])
    return rows

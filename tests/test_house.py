"""The house plan (tools/house.py): no import cycle in rip_cli, module sizes listed."""

from __future__ import annotations

import json
import subprocess
import sys

from .conftest import ROOT

HOUSE = ROOT / "tools" / "house.py"


def test_there_is_no_import_cycle():
    done = subprocess.run([sys.executable, str(HOUSE), "--json"], capture_output=True, text=True, timeout=60)
    plan = json.loads(done.stdout)
    assert plan["cycles"] == [], "\n".join(" ; ".join(c["imports"]) for c in plan["cycles"])
    assert done.returncode == 0
    assert plan["lines"]["cli"] > 0 and "integrate" in plan["lines"]


def test_a_cycle_is_found_top_level_or_in_a_function(tmp_path):
    """The script's own known answer: a two-module cycle through a function-level import."""
    sys.path.insert(0, str(HOUSE.parent))
    try:
        import house
    finally:
        sys.path.pop(0)
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from .b import f\n")
    (package / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .c import g\n"
                                  "def f():\n    from . import a\n")
    (package / "c.py").write_text("from .b import f\n")
    modules = house.scan(package)
    assert house.cycles(modules) == [["a", "b"]]  # b -> c only for annotations: no cycle
    assert house.cycle_edges(modules, ["a", "b"]) == ["a -> b", "b -> a (in a function)"]


def test_the_text_report_lists_sizes():
    done = subprocess.run([sys.executable, str(HOUSE)], capture_output=True, text=True, timeout=60)
    assert "module sizes (lines):" in done.stdout and "cli.py" in done.stdout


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



#: Distribution name -> the module it is imported as, where they differ.
IMPORT_NAMES = {"pyyaml": "yaml", "dask": "distributed", "pyarrow": "pyarrow"}


def _requirements() -> tuple[set[str], dict[str, set[str]]]:
    import re
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]

    def module(requirement: str) -> str:
        name = re.match(r"[A-Za-z0-9_.-]+", requirement).group(0).lower()
        return IMPORT_NAMES.get(name, name)

    base = {module(r) for r in project["dependencies"]}
    extras = {extra: {module(r) for r in reqs} for extra, reqs in project["optional-dependencies"].items()}
    return base, extras


def _imports() -> dict[str, list[tuple[str, bool]]]:
    """Third-party modules rip_cli imports: module -> [(file, guarded by except ImportError)]."""
    import ast

    found: dict[str, list[tuple[str, bool]]] = {}
    for path in sorted((ROOT / "rip_cli").glob("*.py")):
        tree = ast.parse(path.read_text())
        guarded = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Try) and any(
                    isinstance(h.type, ast.Name) and h.type.id in ("ImportError", "ModuleNotFoundError")
                    for h in node.handlers if h.type is not None):
                guarded |= {id(n) for stmt in node.body for n in ast.walk(stmt)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != "__future__":
                    found.setdefault(top, []).append((path.name, id(node) in guarded))
    return found


def test_dependencies_are_honest():
    """Every module rip imports is declared: a base dependency, or an extra whose import is
    guarded (and then says what to install); every base dependency is imported."""
    base, extras = _requirements()
    imported = _imports()
    optional = set().union(*extras.values()) - base
    for top, places in imported.items():
        if top in base:
            continue
        assert top in optional, f"{top} is imported ({places}) but not declared in pyproject.toml"
        # An extra's module is imported under a guard that names what to install, in
        # every file that imports it (later imports there run after the guard's).
        for name in {f for f, _ in places}:
            assert any(guarded for f, guarded in places if f == name), f"{top} imported unguarded in {name}"
    assert base <= set(imported), f"declared but never imported: {sorted(base - set(imported))}"
    assert "control" not in imported  # a test dependency only (README, Dependencies)

#!/usr/bin/env python3
"""The house plan of ``rip_cli``: its module import graph, every import cycle, and module sizes.

Parses each module of the package with :mod:`ast` (nothing is imported), collects its imports
of other ``rip_cli`` modules, at module top and inside functions alike (not those under
``if TYPE_CHECKING:``, which never run), and reports every cycle
of that graph (each strongly connected component of more than one module) and every module's length in lines. Exit status 1 when there is a cycle.

Usage: ``python tools/house.py [--json]`` (``tests/test_house.py`` runs it).
"""

from __future__ import annotations

import ast
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "rip_cli"


@dataclass
class Module:
    """One module of the package: its length and the package modules it imports."""

    name: str
    lines: int
    top: set[str] = field(default_factory=set)  # imported at module top (incl. under if/try)
    inner: set[str] = field(default_factory=set)  # imported inside a function or class body

    @property
    def imports(self) -> set[str]:
        return self.top | self.inner


def _targets(node: ast.AST, modules: set[str]) -> set[str]:
    """The package modules an ``import``/``from … import`` statement names."""
    names: set[str] = set()
    if isinstance(node, ast.ImportFrom):
        if node.level == 0:
            base = node.module or ""
            if not base.startswith("rip_cli"):
                return names
            base = base[len("rip_cli"):].lstrip(".")
        elif node.level == 1:
            base = node.module or ""
        else:  # above the package: nothing of ours
            return names
        if base:
            names.add(base.split(".")[0])
        else:  # ``from . import x``: x is a module
            names.update(alias.name for alias in node.names)
    elif isinstance(node, ast.Import):
        for alias in node.names:
            if alias.name.startswith("rip_cli."):
                names.add(alias.name.split(".")[1])
    return names & modules


def _type_checking_only(node: ast.AST) -> bool:
    """An ``if TYPE_CHECKING:`` block (its imports serve annotations, not the run)."""
    if not isinstance(node, ast.If):
        return False
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def scan(package: Path = PACKAGE) -> dict[str, Module]:
    """Every module of ``package`` with its imports of the others."""
    files = {path.stem: path for path in sorted(package.glob("*.py"))}
    names = set(files) - {"__init__"}
    modules: dict[str, Module] = {}
    for name, path in files.items():
        text = path.read_text(encoding="utf-8")
        tree = ast.parse(text, filename=str(path))
        module = Module(name, len(text.splitlines()))

        def visit(node: ast.AST, inside: bool) -> None:
            for child in ast.iter_child_nodes(node):
                if _type_checking_only(child):
                    continue  # annotations only: never imported at run time
                if isinstance(child, (ast.Import, ast.ImportFrom)):
                    (module.inner if inside else module.top).update(_targets(child, names) - {name})
                nested = inside or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda))
                visit(child, nested)

        visit(tree, False)
        modules[name] = module
    return modules


def cycles(modules: dict[str, Module]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = 0

    def connect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(modules[v].imports):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(modules):
        if v not in index:
            connect(v)
    return sorted(found)


def cycle_edges(modules: dict[str, Module], component: list[str]) -> list[str]:
    """The imports inside one cycle, as ``a -> b`` (``(in a function)`` when not at module top)."""
    members = set(component)
    edges = []
    for a in component:
        for b in sorted(modules[a].imports & members):
            edges.append(f"{a} -> {b}" + ("" if b in modules[a].top else " (in a function)"))
    return edges


def main(argv: list[str]) -> int:
    modules = scan()
    found = cycles(modules)
    if "--json" in argv:
        print(json.dumps({
            "cycles": [{"modules": c, "imports": cycle_edges(modules, c)} for c in found],
            "lines": {name: m.lines for name, m in sorted(modules.items())},
            "function_level_imports": {name: sorted(m.inner - m.top) for name, m in sorted(modules.items()) if m.inner - m.top},
        }, indent=2))
        return 1 if found else 0
    print("module sizes (lines):")
    for name, m in sorted(modules.items(), key=lambda item: -item[1].lines):
        print(f"  {m.lines:6d}  {name}.py")
    print(f"  {sum(m.lines for m in modules.values()):6d}  total")
    if found:
        print(f"{len(found)} import cycle(s):")
        for component in found:
            print("  " + " <-> ".join(component))
            for edge in cycle_edges(modules, component):
                print("      " + edge)
    else:
        print("no import cycle")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

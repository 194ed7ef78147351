"""The contract lives in the repository (docs/contract.md) and is kept current."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import tomllib
import typer

from rip_cli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
CONTRACT = ROOT / "docs" / "contract.md"


def _text_files():
    for folder in ("rip_cli", "tests", "bench", "configs"):
        yield from (p for p in (ROOT / folder).rglob("*") if p.suffix in {".py", ".yaml", ".yml", ".md", ""}
                    and p.is_file() and "__pycache__" not in p.parts)
    yield from (ROOT / name for name in ("Makefile", "README.md", "pyproject.toml"))


def test_nothing_cites_a_file_users_do_not_have():
    spec = "SPEC" + ".md"  # spelled apart so this file does not cite it either
    offenders = [str(p.relative_to(ROOT)) for p in _text_files() if spec in p.read_text(errors="ignore")]
    assert offenders == []
    assert CONTRACT.is_file()


def test_packaged_files_exist():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    for package, patterns in config["tool"]["setuptools"]["package-data"].items():
        for pattern in patterns:
            assert list((ROOT / package).glob(pattern)), f"pyproject ships {package}/{pattern}, which does not exist"


COMMANDS = typer.main.get_command(app).commands


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_and_option_is_in_the_contract(name):
    """Each command has its section, and every option it takes is named in the contract."""
    text = CONTRACT.read_text()
    assert re.search(rf"^## rip {name}\b", text, re.M), f"docs/contract.md has no section '## rip {name}'"
    missing = [opt for param in COMMANDS[name].params for opt in param.opts
               if opt.startswith("--") and opt not in ("--help", "--json", "--quiet") and opt not in text]
    assert missing == [], f"rip {name}: {missing} not in docs/contract.md"


def test_the_json_keys_scripts_rely_on_are_listed():
    text = CONTRACT.read_text()
    for key in ("`rho`", "`std`", "`samples`", "`fit`", "`consistent`", "`warnings`", "`sigma`", "`A`", "`B`",
                "`eigenvalues`", "`controllable`", "`K`", "`closed_loop_poles`", "`method`", "`passed`",
                "`checks`", "`rip.rho/1`", "`rip.linear/1`", "`rip.gains/1`", "`rho_cov`"):
        assert key in text, key

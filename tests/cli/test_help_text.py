"""--help reads as the contract's tables do (docs/contract.md, Every command): values named
by what they are, defaults readable, examples apart."""

from __future__ import annotations

import re

import pytest

from tests.conftest import run_rip

COMMANDS = ["simulate", "identify", "linearize", "design", "verify", "sweep", "show", "report"]


@pytest.fixture(scope="module")
def helps():
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "200"
    try:
        return {c: run_rip(c, "--help").stdout for c in COMMANDS}
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


@pytest.mark.parametrize("command", COMMANDS)
def test_no_value_is_named_by_its_python_type(helps, command):
    assert not re.findall(r"<(?:float|int|text|int range|float range)>", helps[command]), helps[command]


@pytest.mark.parametrize("command", ["verify", "sweep", "report"])
def test_seed_of_a_check_says_what_it_draws(helps, command):
    lines = helps[command].splitlines()
    i = next(i for i, line in enumerate(lines) if line.strip().startswith("--seed"))
    seed = " ".join(" ".join(lines[i:i + 2]).split())  # its help may wrap once
    assert "excitation" not in seed and "Random seed (encoder noise, Monte Carlo" in seed


def test_simulate_x0_default_reads_as_the_hanging_rest(helps):
    assert "3.141592653589793" not in helps["simulate"] and "0,π,0,0" in helps["simulate"]


def test_verify_examples_are_paragraphs_of_their_own(helps):
    lines = helps["verify"].splitlines()
    cluster = next(i for i, line in enumerate(lines) if "On a cluster" in line)
    hanging = next(i for i, line in enumerate(lines) if "Swing-up from hanging" in line)
    assert hanging > cluster and "" in [line.strip() for line in lines[cluster:hanging]]
    assert "--max-beta RAD" in helps["verify"] and "--settle-time S" in helps["verify"]
    assert "--duration S" in helps["simulate"]

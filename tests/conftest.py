"""Shared fixtures: the shipped rigs, a CLI runner, and cached simulated logs."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# CI runs the property tests on a fixed sequence of examples, so a red build is
# reproducible; locally each run explores new ones.
settings.register_profile("ci", derandomize=True)
if os.environ.get("CI"):
    settings.load_profile("ci")

ROOT = Path(__file__).resolve().parents[1]
QUBE = ROOT / "configs" / "qube_servo2.yaml"
SRV02 = ROOT / "configs" / "srv02_rotpen.yaml"


@dataclass
class CliResult:
    exit_code: int
    stdout: str
    stderr: str

    def json(self) -> dict:
        return json.loads(self.stdout)


def run_rip(*args, input: str | bytes | None = None) -> CliResult:
    """Run ``rip ARGS`` in-process; returns exit code, stdout and stderr."""
    from typer.testing import CliRunner

    from rip_cli.cli import app

    result = CliRunner().invoke(app, [str(a) for a in args], input=input)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return CliResult(result.exit_code, result.stdout, result.stderr)


@pytest.fixture
def rip():
    """``rip(*args, input=None) -> CliResult``; re-raises unexpected exceptions (a traceback is a bug)."""
    return run_rip


@pytest.fixture(scope="session")
def qube_rig():
    from rip_cli.rig import load_rig

    return load_rig(QUBE)


@pytest.fixture(scope="session")
def srv02_rig():
    from rip_cli.rig import load_rig

    return load_rig(SRV02)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)

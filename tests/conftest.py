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
# RIP_HYPOTHESIS_FRESH=1 draws new examples even under CI (one CI step runs the
# detectors' properties that way, so a fixed sequence cannot hide a failing case).
settings.register_profile("ci", derandomize=True)
settings.register_profile("fresh", derandomize=False)
if os.environ.get("RIP_HYPOTHESIS_FRESH"):
    settings.load_profile("fresh")
elif os.environ.get("CI"):
    settings.load_profile("ci")


@pytest.hookimpl(tryfirst=True)
def pytest_cmdline_main(config):
    """``-n auto`` when pytest-xdist is installed and no ``-n`` was given: ``python -m pytest``
    runs on every core with xdist and in one process without it (pyproject.toml cannot say
    "if installed" in ``addopts``)."""
    if hasattr(config, "workerinput") or not config.pluginmanager.hasplugin("xdist"):
        return
    if getattr(config.option, "numprocesses", 0) is None:
        config.option.numprocesses = "auto"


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

    from rip_cli.cli.app import app

    result = CliRunner().invoke(app, [str(a) for a in args], input=input)
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return CliResult(result.exit_code, result.stdout, result.stderr)


def numerical_linearization(rho, x, h: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (4, 4), ``B`` (4, 1) of (9-6)/(9-7) at ``x`` by central differences (independent of rip's linearize)."""
    from rip_cli.plant.model import accelerations

    x = np.asarray(x, dtype=float)
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    for j in range(4):
        d = np.zeros(4)
        d[j] = h
        A[2:, j] = (accelerations(rho, x + d, 0.0) - accelerations(rho, x - d, 0.0)) / (2 * h)
    B = np.zeros((4, 1))
    B[2:, 0] = (accelerations(rho, x, h) - accelerations(rho, x, -h)) / (2 * h)
    return A, B


@pytest.fixture
def rip():
    """``rip(*args, input=None) -> CliResult``; re-raises unexpected exceptions (a traceback is a bug)."""
    return run_rip


@pytest.fixture(scope="session")
def qube_rig():
    from rip_cli.plant.rig import load_rig

    return load_rig(QUBE)


@pytest.fixture(scope="session")
def srv02_rig():
    from rip_cli.plant.rig import load_rig

    return load_rig(SRV02)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)

"""Fixtures the command line's tests share."""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, run_rip


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """A folder holding the QUBE's linear model (``linear.npz``) and its LQR gains
    (``gains.npz``), made by the commands themselves, once per test module."""
    base = tmp_path_factory.mktemp("chain")
    assert run_rip("linearize", QUBE, "-o", base / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", base / "linear.npz", "-o", base / "gains.npz", "-q").exit_code == 0
    return base

"""The sampled loop of a law (rip_cli.loop.law.LinearLaw.sampled_loop): the controller's
filter and delay on the linear model (9-18), held to rip's own loop and to the plain
state feedback it reduces to (docs/contract.md, "Closed-loop validation")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.controller_file import load_controller
from rip_cli.loop.law import LawController, LinearLaw
from rip_cli.plant.linearize import discretize, state_matrices
from rip_cli.plant.rig import load_rig
from tests.conftest import QUBE, ROOT

PD = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"


@pytest.fixture(scope="module")
def pd():
    return LinearLaw.from_spec(load_controller(PD)), load_rig(QUBE).plant.rho()


def test_without_rate_gains_it_is_the_angle_feedback_and_the_filter_alone(pd):
    law, rho = pd
    law = dataclasses.replace(law, K=np.array([-2.0, 35.0, 0.0, 0.0]))
    Ad, Bd = discretize(*state_matrices(rho), law.dt)
    C = np.eye(4)[:2]
    expected = np.concatenate([np.linalg.eigvals(Ad - Bd @ law.K[None, :2] @ C), [0, 0, law.pole, law.pole]])
    got = np.linalg.eigvals(law.sampled_loop(rho))
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(expected), atol=1e-9)


def _growth_per_sample(law, rho, delay: float, n: int = 1500, window: int = 250) -> float:
    """How fast rip's own loop (nonlinear model, ideal sensors) grows or decays from a tilt of
    1e-12 rad: the envelope's ratio per sample over the second half of the run."""
    loop = ClosedLoop.ideal(law.dt, LawController(law), substeps=4)
    x = loop.run(rho, np.array([[0.0, 1e-12, 0.0, 0.0]]), n, delay=delay).states()[:, 0, :2]
    peak = np.abs(x).max(axis=1)
    envelope = np.array([peak[i:i + window].max() for i in range(n // 2, n + 1 - window, window)])
    return float(np.exp(np.mean(np.diff(np.log(envelope))) / window))


@pytest.mark.parametrize("scale, delay, tol", [
    ((1, 1, 1, 1), 0.0, 1e-4),     # the lab's PD on the datasheet: stable
    ((1, 1, 1, 1), 2.5, 1e-4),     # a fractional delay of 2.5 samples
    ((1, 0.3, 1, 1), 0.0, 2e-3),   # too little pendulum gain: unstable
])
def test_the_spectral_radius_is_how_rips_loop_grows_or_decays(pd, scale, delay, tol):
    law, rho = pd
    law = dataclasses.replace(law, K=law.K * np.array(scale), delay=delay)
    radius = law.spectral_radius(rho)
    growth = _growth_per_sample(law, rho, delay)
    assert growth == pytest.approx(radius, abs=tol)
    assert (radius < 1) == (growth < 1)


def test_the_delay_defaults_to_the_laws_own(pd):
    law, rho = pd
    late = dataclasses.replace(law, delay=1.5)
    assert late.spectral_radius(rho) == law.spectral_radius(rho, delay=1.5) != law.spectral_radius(rho)

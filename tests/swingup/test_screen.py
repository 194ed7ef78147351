"""The swing-up design's tuning screen (rip_cli/swingup/screen.py): its plants, drawn by blocks."""

from __future__ import annotations

import numpy as np

from rip_cli.swingup.screen import SCREEN_PLANTS, SCREEN_STREAM, AroundDraws, ScreenRuns
from rip_cli.verify.montecarlo import MC_STREAM, MonteCarloSpec
from rip_cli.verify.plants import PlantDraws


def _spec(rig, rho, stream=SCREEN_STREAM):
    draws = AroundDraws(PlantDraws("physical", plant=rig.plant, spread=0.1), np.asarray(rho, dtype=float))
    use = ScreenRuns(loop=None, K=np.zeros((1, 4)), params=(), design_rho=np.asarray(rho), n=2, limits=None,
                     timing=(0.002, 0))
    return MonteCarloSpec(use=use, draws=draws, n_plants=SCREEN_PLANTS, seed=0, stream=stream)


def test_a_screen_plant_is_the_design_model_times_the_rigs_change(qube_rig):
    rho0 = qube_rig.plant.rho()
    on_rig = _spec(qube_rig, rho0).draw_block(0)
    around = _spec(qube_rig, 2 * rho0).draw_block(0)
    np.testing.assert_allclose(around.rho, 2 * on_rig.rho, rtol=1e-15)
    np.testing.assert_array_equal(around.states, on_rig.states)  # the same states near hanging
    assert around.states.shape == (SCREEN_PLANTS, 4) and np.all(np.abs(around.states[:, 1] - np.pi) <= 0.05)


def test_the_screen_draws_its_own_plants_not_verifys(qube_rig):
    rho0 = qube_rig.plant.rho()
    screen, verify = _spec(qube_rig, rho0).draw_block(0), _spec(qube_rig, rho0, MC_STREAM).draw_block(0)
    assert not np.allclose(screen.rho, verify.rho)

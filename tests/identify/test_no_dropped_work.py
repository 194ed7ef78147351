"""Identification computes nothing it drops, and answers as it did when it did.

Held against the computations they replace: every trial refit with its full covariance
(``rip identify --json`` must give the same JSON, bit for bit), and the refinement's windows
under a feedback read from a recorded run (the same angles, bit for bit).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from tests.conftest import QUBE, run_rip


def _identify_json(*args) -> dict:
    res = run_rip("identify", *args, "--json")
    assert res.exit_code == 0, res.stderr
    return json.loads(res.stdout)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    base = tmp_path_factory.mktemp("dropped")
    plain, under = base / "plain.csv", base / "under.csv"
    assert run_rip("simulate", QUBE, "-o", plain, "--duration", "10", "--seed", "1", "-q").exit_code == 0
    # A hidden controller on the motor: the feedback advice and the filter's cut-off search refit.
    assert run_rip("simulate", QUBE, "-o", under, "--duration", "10", "--seed", "2", "--x0", "0,0.05,0,0",
                   "--hidden-gains", "1,-1.2,0.34,-0.11", "-q").exit_code == 0
    return plain, under


@pytest.mark.parametrize("case", ["plain", "estimated feedback"])
def test_identify_answers_as_with_the_dropped_work_done(logs, monkeypatch, case):
    plain, under = logs
    args = (plain,) if case == "plain" else (under, "--estimate-feedback", "--feedback-about", "upright")
    got = _identify_json(*args)
    calls = []
    full_fit = LeastSquaresIdentifier.fit

    def fit_with_covariance(self, segments, instruments=None, cache=None, covariance=True):
        calls.append(covariance)
        return full_fit(self, segments, instruments, cache)  # every trial with its covariance, as before

    with monkeypatch.context() as m:
        m.setattr(LeastSquaresIdentifier, "fit", fit_with_covariance)
        want = _identify_json(*args)
    # The trial refits (delay search, the feedback and filter advice) asked for no covariance.
    assert calls.count(False) >= 4 and calls.count(True) >= 1
    assert got == want  # the same JSON, every float to the bit


def _recorded_windows(rho, x0, win, steps, delay, idx):
    """The windows' angles as they were taken before: from a recorded run's states."""
    from rip_cli.identify.windows import ExcitedFeedback
    from rip_cli.loop.closed_loop import ClosedLoop

    controller = ExcitedFeedback(win.v[:steps][:, idx], win.inside.feedback, reads="state")
    loop = ClosedLoop.ideal(win.dt, controller, v_max=win.v_max, substeps=win.substeps)
    out = loop.run(rho, x0, steps, delay=delay, history=win.history[:, idx]).states()
    return np.transpose(out[1:, :, :2], (1, 0, 2))


@pytest.mark.parametrize("wild", [False, True])
def test_windows_under_a_feedback_keep_only_their_angles(qube_rig, wild):
    """Copies of windows under a feedback, some with their own rho and delay (and, wild,
    some that diverge): the angles kept as the loop runs are the recorded run's, bit for bit."""
    from rip_cli.identify import windows
    from rip_cli.identify.logs import Segment
    from rip_cli.loop import simulate
    from rip_cli.loop.law import LinearLaw
    from rip_cli.loop.registry import feedback_controller

    rig = qube_rig
    dt = rig.sensors.sample_time
    feedback = LinearLaw.from_feedback(np.array([-1.0, 30.0, -1.5, 3.0]), about="upright")
    v = simulate.excitation("multisine", simulate.n_samples(2.0, dt), dt, 1.0)
    sim = simulate.simulate_rig(rig, 2.0, controller=feedback_controller(feedback, v), x0=(0.0, 0.05, 0.0, 0.0),
                                quantized=False)
    win = windows.cut_windows([Segment(dt, sim.alpha, sim.beta, sim.v, "loop")], 0.25, None, "test",
                              controller=feedback, v_max=rig.actuator.v_max)
    rng = np.random.default_rng(3)
    idx = np.tile(np.arange(win.count), 3)
    rho = rig.plant.rho() * rng.uniform(0.9, 1.1, (idx.size, 7))
    x0 = win.x0[idx] + rng.normal(0, 0.01, (idx.size, 4))
    if wild:
        x0[::4, 3] = 1e6  # far past what the integrator keeps finite
    delay = rng.uniform(0, 2, idx.size)
    got = windows.simulate_windows(rho, x0, win, delay=delay, idx=idx)
    want = _recorded_windows(rho, x0, win, win.length, delay, idx)
    assert got.shape == want.shape == (idx.size, win.length, 2)
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got).any() == wild


def test_a_trial_fit_is_the_fit_without_its_covariance(logs):
    """``fit(covariance=False)``: the same estimates and fit, bit for bit, and no covariance."""
    from rip_cli.identify.logs import LogOptions, read_log

    plain, under = logs
    for path, settings_ in ((plain, {}), (under, {"estimate_feedback": True, "feedback_about": "upright"})):
        segments = read_log(path.read_bytes(), path.name, LogOptions())
        full = LeastSquaresIdentifier(**settings_).fit(segments)
        trial = LeastSquaresIdentifier(**settings_).fit(segments, covariance=False)
        np.testing.assert_array_equal(trial.rho_, full.rho_)
        assert trial.r2_ == full.r2_ and trial.rms_ == full.rms_ and trial.cond_ == full.cond_
        assert trial.consistent_ == full.consistent_ and trial.beta_offset_ == full.beta_offset_
        assert trial.rho_cov_ is None and trial.std_ is None and trial.ci95_ is None
        if settings_:
            np.testing.assert_array_equal(trial.feedback_.K, full.feedback_.K)
            assert trial.feedback_.cov is None and full.feedback_.cov is not None

"""The hidden controller as globals of the refinement (rip_cli/identify/hidden.py) and the
windows' input it rebuilds (rip_cli/identify/windows.py, LoggedInputs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.core.errors import InputError
from rip_cli.identify.hidden import HiddenGlobals
from rip_cli.identify.logs import Segment
from rip_cli.identify.refine import OutputErrorRefiner
from rip_cli.identify.windows import cut_windows
from rip_cli.loop.law import LinearLaw

DT = 0.004
FEEDBACK = LinearLaw.from_feedback(np.array([5.0, -1.0, 0.4, -0.2]), about="hanging", v0=0.1)


def _segments():
    rng = np.random.default_rng(7)
    out = []
    for i in range(2):
        n = 600
        t = np.arange(n) * DT
        alpha = 0.3 * np.sin(2 * math.pi * 0.7 * t + i)
        beta = math.pi + 0.2 * np.sin(2 * math.pi * 1.3 * t)
        out.append(Segment(DT, alpha, beta, rng.uniform(-3, 3, n), f"s{i}"))
    return out


def test_rebuilt_input_is_the_windows_own_bit_for_bit():
    """At the controller the windows were cut with, LoggedInputs gives their voltage and history exactly."""
    win = cut_windows(_segments(), 0.2, 2, "test", controller=FEEDBACK, v_max=2.0, logged_feedback=7.0)
    v, history = win.logged.inputs(FEEDBACK.K, FEEDBACK.v0, 7.0)
    assert np.array_equal(v, win.v) and np.array_equal(history, win.history)
    # Another controller gives another input, clamped to v_max.
    other, _ = win.logged.inputs(FEEDBACK.K * 1.1, 0.0, 3.0)
    assert not np.array_equal(other, win.v) and np.all(np.abs(other) <= 2.0)


def test_settling_follows_the_given_cut_off():
    """A lower settle cut-off leaves more of each segment's start unwindowed (the filter's start decays slower)."""
    fast = cut_windows(_segments(), 0.2, 2, "test", controller=FEEDBACK, logged_feedback=7.0)
    slow = cut_windows(_segments(), 0.2, 2, "test", controller=FEEDBACK, logged_feedback=7.0, settle_cutoff=3.5)
    assert slow.starts.min() > fast.starts.min()


def test_result_maps_the_cut_off_to_the_pole_by_the_delta_method():
    """Known answer: var(pole) = (2 pi T f_c p)^2 var(ln f_c); the delay's row carried over."""
    g = HiddenGlobals(FEEDBACK, 7.25, DT, first=8)
    q = np.zeros(15)
    q[8:14] = [5.0, -1.0, 0.4, -0.2, 0.1, math.log(7.25)]
    cov = np.diag(np.arange(1.0, 16.0)) * 1e-6
    found = g.result(q, cov, delay_index=7)
    pole = math.exp(-2 * math.pi * 7.25 * DT)
    assert math.isclose(found["pole"], pole)
    assert math.isclose(found["pole_std"], 2 * math.pi * DT * 7.25 * pole * math.sqrt(14e-6))
    assert math.isclose(found["cutoff_std_hz"], 7.25 * math.sqrt(14e-6))
    record = found["dict"]
    assert record["cov_names"][-1] == "delay" and math.isclose(record["cov"][6][6], 8e-6)
    assert np.allclose(found["feedback"].K, FEEDBACK.K) and found["feedback"].cov.shape == (5, 5)


def test_the_cut_off_stays_in_its_range():
    g = HiddenGlobals(FEEDBACK, 7.25, DT, first=7)
    q = np.zeros(13)
    q[12] = 50.0
    assert math.exp(g.clip(q)[12]) == pytest.approx(0.4 * 0.5 / DT)
    q[12] = -50.0
    assert math.exp(g.clip(q)[12]) == pytest.approx(0.25)


@pytest.mark.parametrize("options", [dict(), dict(feedback=FEEDBACK, velocity_cutoff=math.inf),
                                     dict(feedback=FEEDBACK, solver="scipy")])
def test_estimating_the_controller_needs_its_start_and_the_own_solver(options):
    with pytest.raises(InputError, match="hidden controller"):
        OutputErrorRefiner(window=0.2, fit_feedback=True, **options).fit(_segments(), np.ones(7))


def test_an_estimate_says_why_it_is_none_of_the_controller():
    g = HiddenGlobals(FEEDBACK, 7.25, DT, first=7)
    q = np.zeros(13)
    q[12] = math.log(7.25)
    assert g.problem(q, converged=True, held=False) is None
    assert "converge" in g.problem(q, converged=False, held=False)
    assert "act on nothing" in g.problem(q, converged=True, held=True)
    q[12] = g.high
    assert "bound" in g.problem(q, converged=True, held=False)

"""Which logged controller acts inside the windows (rip_cli/identify/windows.py, ``Windows.inside``).

docs/contract.md, "closed-loop logs" and "Identifying under the lab's controller".
"""

from __future__ import annotations

import math

import numpy as np

from rip_cli.identify import windows
from rip_cli.identify.logs import Segment
from rip_cli.loop.feedback import ExcitedFeedback
from rip_cli.loop.law import LawReplay, LinearLaw

DT = 0.002
N = 400


def segment():
    t = np.arange(N) * DT
    return Segment(DT, 0.1 * np.sin(3 * t), math.pi + 0.05 * np.sin(5 * t), np.sin(7 * t), "log")


def test_a_feedback_on_the_simulated_state_acts_inside_with_the_logged_voltage():
    feedback = LinearLaw.from_feedback([1.0, -20.0, 0.5, -1.0], about="hanging")
    win = windows.cut_windows([segment()], 0.1, 1, "test", controller=feedback)
    assert isinstance(win.inside, windows.FeedbackWindows) and win.inside.feedback is feedback
    idx = np.array([1, 0, 1])
    controller = win.inside.take(idx, 7)
    assert isinstance(controller, ExcitedFeedback) and controller.reads == "state"
    np.testing.assert_array_equal(controller.v, win.v[:7][:, idx])


def test_a_law_acts_inside_and_a_logged_feedback_drives_the_windows_open_loop():
    law = LinearLaw(K=[1.0, -20.0, 0.5, -1.0], pole=0.8, dt=DT, reference=(0.0, math.pi), voltage="excitation")
    win = windows.cut_windows([segment()], 0.1, 1, "test", controller=law)
    assert isinstance(win.inside, LawReplay) and win.inside.law is law
    # A feedback on the controller's estimate: the voltage the motor saw is known from the
    # log, so nothing acts inside and the hidden controller's inputs are kept instead.
    logged = windows.cut_windows([segment()], 0.1, 1, "test", controller=LinearLaw.from_feedback([1.0, -20.0, 0.5, -1.0]),
                                 logged_feedback=50.0)
    assert logged.inside is None and logged.logged is not None
    plain = windows.cut_windows([segment()], 0.1, 1, "test")
    assert plain.inside is None and plain.logged is None

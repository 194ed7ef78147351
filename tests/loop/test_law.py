"""The controller that ran, as one law (rip_cli.loop.law): its filter, its replay, its use in rip's loop.

docs/contract.md, "Controller file" and "Identifying under the lab's controller".
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.core.errors import InputError
from rip_cli.identify.logs import Segment
from rip_cli.loop.closed_loop import ClosedLoop, open_loop
from rip_cli.loop.controllers import StateFeedback
from rip_cli.loop.law import LawController, LinearLaw
from tests.core.test_velocity_filter import recursion

DT = 0.002
PD = dict(K=[-2.0, 35.0, -2.0, 3.0], pole=1.0 / (1.0 + 50.0 * DT), dt=DT)


def test_law_refuses_bad_gains_and_pole():
    with pytest.raises(InputError, match="4 finite numbers"):
        LinearLaw(K=[1.0, 2.0], pole=0.5, dt=DT)
    for pole in (1.5, 1.0, -1.0):
        with pytest.raises(InputError, match="pole must lie strictly between -1 and 1"):
            LinearLaw(K=[1.0, 2.0, 3.0, 4.0], pole=pole, dt=DT)
    # A negative pole rings but decays: the controller file keeps it (docs/contract.md, Controller file).
    assert LinearLaw(K=[1.0, 2.0, 3.0, 4.0], pole=-0.2, dt=DT).settle_samples() == 5
    with pytest.raises(InputError, match="voltage"):
        LinearLaw(K=[1.0, 2.0, 3.0, 4.0], pole=0.5, dt=DT, voltage="both")


def synthetic(n=400, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    columns = {"ra": 0.2 * np.sin(3 * t), "rb": 0.01 * np.sign(np.sin(7 * t)), "ff": 0.5 * np.sin(11 * t)}
    seg = Segment(DT, 0.05 * rng.normal(size=n).cumsum() * 0.1, 0.02 * np.sin(5 * t), np.zeros(n), "synthetic",
                  columns=columns)
    law = LinearLaw(**PD, reference=("ra", "rb"), reference_map=np.array([[1.0, 0.0], [-1.0, 0.0]]),
                    feedforward="ff", v_max=10.0)
    return seg, law


def test_commanded_is_the_law_on_the_readings():
    """u = clip(-K [e, d] + ff), e = y - r in rip's frame, from the log's own columns."""
    seg, law = synthetic()
    r = np.stack([seg.columns["ra"], -seg.columns["rb"]], axis=-1)
    e = seg.angles - r
    d = np.stack([recursion(e[:, j], law.pole, DT) for j in range(2)], axis=-1)
    expected = np.clip(-(e @ law.K[:2] + d @ law.K[2:]) + seg.columns["ff"], -10, 10)
    assert np.allclose(law.commanded(seg), expected, atol=1e-12)
    assert law.columns() == ["ra", "rb", "ff"]


def test_a_missing_column_is_named():
    seg, law = synthetic()
    seg.columns.pop("ff")
    with pytest.raises(InputError, match="'ff'"):
        law.commanded(seg)


def test_replay_inside_the_integration_is_the_law_on_the_simulated_readings(qube_rig):
    """The law replayed in the loop runs exactly the law: its commands, rebuilt from the simulated
    angles as a log of them, drive the same trajectory open loop."""
    seg, law = synthetic()
    rho = qube_rig.plant.rho()
    starts = np.array([0])
    L = 300
    replay = law.replay([(seg, starts)], L)
    x0 = np.array([[seg.alpha[0], seg.beta[0], 0.0, 0.0]])
    closed = ClosedLoop.ideal(DT, replay, substeps=2).run(rho, x0, L).states()
    simulated = Segment(DT, closed[:L, 0, 0], closed[:L, 0, 1], np.zeros(L), "simulated",
                        columns={k: v[:L] for k, v in seg.columns.items()})
    u = law.commanded(simulated)
    opened = open_loop(rho, x0, u[:, None], DT, 2)
    assert np.max(np.abs(opened - closed)) < 1e-9


def test_replay_starts_the_filter_from_the_logged_past():
    seg, law = synthetic()
    replay = law.replay([(seg, np.array([100]))], 50)
    r = np.stack([seg.columns["ra"], -seg.columns["rb"]], axis=-1)
    e = seg.angles - r
    d = np.stack([recursion(e[:, j], law.pole, DT) for j in range(2)], axis=-1)
    assert np.allclose(replay.e_before[0], e[99]) and np.allclose(replay.d_before[0], d[99])


def test_law_controller_is_the_state_feedback_of_its_pole(qube_rig):
    """In rip's loop, the law (references 0) is u = -K x_hat with the loop's filter at the law's pole."""
    law = LinearLaw(**PD)
    fc = law.velocity_filter.cutoff
    x0 = np.array([[0.0, 0.05, 0.0, 0.0], [0.1, -0.1, 0.0, 0.0]])
    runs = [ClosedLoop.from_rig(qube_rig, controller, velocity_cutoff=fc).run(qube_rig.plant.rho(), x0, 1000)
            for controller in (LawController(law), StateFeedback(law.K))]
    # Equal up to rounding (another order of the same sums); another pole differs by volts.
    assert np.max(np.abs(runs[0].v - runs[1].v)) < 1e-6
    assert np.max(np.abs(runs[0].x - runs[1].x)) < 1e-3
    other = ClosedLoop.from_rig(qube_rig, StateFeedback(law.K)).run(qube_rig.plant.rho(), x0, 1000)
    assert np.max(np.abs(other.v - runs[1].v)) > 1e-2


def test_a_feedback_is_written_and_read_as_a_feedback():
    """A feedback is a law without a rates' filter of its own; it is written as every feedback
    is (``K``, ``about``, ``v0``, ``estimated``: the estimators' settings in a model's meta,
    docs/contract.md "closed-loop logs"), and read back to the same law."""
    feedback = LinearLaw.from_feedback([1.0, -20.0, 0.5, -1.0], about="hanging", v0=0.25)
    assert not feedback.own_filter and feedback.about == "hanging" and feedback.v0 == 0.25
    assert feedback.to_dict() == {"K": [1.0, -20.0, 0.5, -1.0], "about": "hanging", "v0": 0.25, "estimated": False}
    back = LinearLaw.from_dict(feedback.to_dict())
    x = np.array([[0.1, math.pi - 0.2, 0.3, -0.4], [0.0, -math.pi + 0.1, 0.0, 0.0]])
    np.testing.assert_array_equal(back.applied([1.0, -1.0], x), feedback.applied([1.0, -1.0], x))
    # v - K (x - x_ref) - v0, beta's error wrapped: the definition of docs/contract.md, term by term.
    e = x - np.array([0.0, math.pi, 0.0, 0.0])
    e[:, 1] = (e[:, 1] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(feedback.applied([1.0, -1.0], x), np.array([1.0, -1.0]) - e @ feedback.K - 0.25,
                               rtol=0, atol=1e-15)
    with pytest.raises(InputError, match="no rates' filter of its own"):
        feedback.settle_samples()


def test_an_identifiers_recorded_feedback_is_read_by_the_laws_reader():
    """The least squares' settings in a model's meta hold its known feedback as a feedback dict;
    rebuilding the identifier reads it through :meth:`LinearLaw.from_dict` (one reader), and a
    malformed one is one clear error naming where it is."""
    from rip_cli.core.params import json_params
    from rip_cli.identify.leastsquares import LeastSquaresIdentifier

    ls = LeastSquaresIdentifier(feedback=LinearLaw.from_feedback([1.0, -2.0, 0.3, -0.1], about="hanging", v0=0.2))
    back = LeastSquaresIdentifier.from_params(json_params(ls))
    assert json_params(back) == json_params(ls) and back.feedback.about == "hanging" and back.feedback.v0 == 0.2
    with pytest.raises(InputError, match=r"identifier\.least_squares\.feedback: the controller it records is malformed"):
        LeastSquaresIdentifier.from_params({"feedback": {"about": "hanging"}})


def test_a_controller_that_ran_is_a_law_or_a_feedback():
    from rip_cli.loop.law import law_or_feedback

    file_law = LinearLaw(**PD)
    feedback = LinearLaw.from_feedback([1.0, -20.0, 0.5, -1.0], about="hanging")
    assert law_or_feedback(file_law) == (file_law, None)
    assert law_or_feedback(feedback) == (None, feedback)
    assert law_or_feedback(None) == (None, None)

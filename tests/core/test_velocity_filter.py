"""The one velocity filter (rip_cli.core.velocity_filter): its poles, recursion, settling and cut-off.

docs/contract.md, "Controller file" (velocity: backward-euler, matched, tustin) and the
closed loop's filtered-difference velocities.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import InputError
from rip_cli.core.velocity_filter import VelocityFilter, tau_pole

DT = 0.002


def recursion(e, pole, dt, d0=0.0, e_before=None):
    """The textbook recursion, one sample at a time."""
    d, last, out = d0, e[0] if e_before is None else e_before, []
    for value in e:
        d = pole * d + (1.0 - pole) * (value - last) / dt
        last = value
        out.append(d)
    return np.array(out)


def test_the_poles_of_each_discretisation():
    # 50 rad/s at 2 ms (the courseware's filter): tau T = 0.1.
    assert VelocityFilter.from_tau(50.0, DT, "backward-euler").pole == pytest.approx(1 / 1.1, rel=1e-15)
    assert VelocityFilter.from_tau(50.0, DT, "tustin").pole == pytest.approx(1.9 / 2.1, rel=1e-15)
    assert VelocityFilter.from_tau(50.0, DT, "matched").pole == pytest.approx(math.exp(-0.1), rel=1e-15)
    # rip's 8 Hz is the matched filter of tau = 2 pi 8 rad/s.
    assert VelocityFilter.from_cutoff(8.0, DT).pole == pytest.approx(math.exp(-2 * math.pi * 8.0 * DT), rel=1e-15)
    assert VelocityFilter.from_cutoff(8.0, DT).pole == pytest.approx(
        VelocityFilter.from_tau(2 * math.pi * 8.0, DT).pole, rel=1e-14)
    assert VelocityFilter.from_pole(0.25, DT) == VelocityFilter(0.25, DT)
    # Out of range as computed (the controller file names it); an unknown name refused.
    assert tau_pole("tustin", 1e20, DT) == -1.0 and tau_pole("backward-euler", 1e-20, DT) == 1.0
    with pytest.raises(InputError, match="discretized"):
        VelocityFilter.from_tau(50.0, DT, "forward-euler")


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.9, 0.99), st.integers(0, 2**31 - 1))
def test_run_is_the_recursion_and_step_is_one_sample_of_it(pole, seed):
    e = np.random.default_rng(seed).normal(size=(50, 2)).cumsum(axis=0)
    f = VelocityFilter(pole, DT)
    for j in range(2):
        assert np.allclose(f.run(e)[:, j], recursion(e[:, j], pole, DT), rtol=1e-12, atol=1e-9)
    d0, before = np.array([0.3, -1.0]), np.array([0.1, 0.2])
    got = f.run(e, d0=d0, e_before=before)
    assert np.allclose(got[:, 1], recursion(e[:, 1], pole, DT, d0[1], before[1]), rtol=1e-12, atol=1e-9)
    stepped, d, last = [], np.zeros(2), e[0]
    for row in e:
        d = f.step(d, row, last)
        last = row
        stepped.append(d)
    assert np.allclose(stepped, f.run(e), rtol=1e-12, atol=1e-9)


def test_run_from_difference_starts_at_the_first_difference():
    e = np.array([[0.0, 1.0], [0.01, 0.98], [0.03, 0.97], [0.02, 0.99]])
    f = VelocityFilter.from_cutoff(8.0, DT)
    d = f.run_from_difference(e)
    first = (e[1] - e[0]) / DT
    np.testing.assert_allclose(d[0], first, rtol=1e-15)
    for j in range(2):
        np.testing.assert_allclose(d[1:, j], recursion(e[1:, j], f.pole, DT, first[j], e[0, j]), rtol=1e-12)
    assert not f.run_from_difference(e[:1]).any()


def test_settling_count_and_equivalent_cutoff():
    # |p| ** k below 1e-3: k = ceil(log 1e-3 / log |p|); a ringing pole decays as |p| too.
    assert VelocityFilter(0.5, DT).settle_samples() == 10
    assert VelocityFilter(-0.2, DT).settle_samples() == 5
    assert VelocityFilter(0.0, DT).settle_samples() == 1
    pole = 1.0 / (1.0 + 50.0 * 0.008)  # backward Euler, 50 rad/s at 125 Hz
    fc = VelocityFilter(pole, 0.008).cutoff
    assert VelocityFilter.from_cutoff(fc, 0.008).pole == pytest.approx(pole, rel=1e-12)
    for bad in (1.0, -1.0, 1.5):
        with pytest.raises(InputError, match="pole"):
            _ = VelocityFilter(bad, DT).cutoff


def test_the_lag_is_the_filters_delay():
    f = VelocityFilter.from_cutoff(8.0, DT)
    # A ramp read through the filter: the estimate equals the slope of the reading
    # lag seconds back, once the start has died out.
    t = np.arange(4000) * DT
    y = 0.5 * 3.0 * t**2  # acceleration 3 rad/s²: the true rate is 3 t
    v = f.run(y)
    assert v[-1] == pytest.approx(3.0 * (t[-1] - f.lag), rel=1e-9)
    assert VelocityFilter.from_cutoff(math.inf, DT).lag == pytest.approx(DT / 2)


def test_the_matched_pole_is_written_once():
    """No module computes rip's filter pole ``exp(-2 pi f_c T)`` by hand: VelocityFilter.from_cutoff does."""
    import re
    from pathlib import Path

    import rip_cli

    inline = re.compile(r"exp\(-2(\.0)? \* (np|math)\.pi \*")
    package = Path(rip_cli.__file__).parent
    copies = [f"{path.relative_to(package)}:{i}" for path in sorted(package.rglob("*.py"))
              if path.name != "velocity_filter.py"
              for i, line in enumerate(path.read_text().splitlines(), 1) if inline.search(line)]
    assert not copies, f"use rip_cli.core.velocity_filter.VelocityFilter: {copies}"

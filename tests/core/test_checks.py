"""The checks written once (rip_cli/core/checks.py), and the call sites that use them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rip_cli.core import checks as V
from rip_cli.core.errors import InputError
from rip_cli.identify.logs import Segment
from tests.conftest import QUBE


def test_finite_or_none():
    assert V.finite_or_none(1) == 1.0 and isinstance(V.finite_or_none(np.float32(2.5)), float)
    assert V.finite_or_none(math.inf) is None and V.finite_or_none(float("nan")) is None
    assert V.finite_or_none(None) is None


@pytest.mark.parametrize("dt", [0.0, -1.0, math.nan, math.inf, 1.5, "x"])
def test_sample_time_names_the_input(dt):
    with pytest.raises(InputError, match=r"^--dt must be between 1e-06 and 1 s"):
        V.check_sample_time(dt, "--dt")


def test_every_sample_time_check_is_the_one():
    from rip_cli.chain.linearize import linearize_source
    from rip_cli.identify.logs import LogOptions
    from rip_cli.plant import linearize
    # linearize's and design's --dt are the one check: the same message as the logs'.
    for call in (lambda: linearize.linearize([2.0, 1.0, 0.3, 3.0, 0.01, 40.0, 300.0], dt=2.0),
                 lambda: linearize_source(str(QUBE), dt=2.0)):
        with pytest.raises(InputError, match=r"^dt must be between 1e-06 and 1 s, got 2"):
            call()
    assert V.check_sample_time(0.002) == 0.002 and V.check_sample_time(1, max_dt=math.inf) == 1.0
    with pytest.raises(InputError, match=r"^dt must be between 1e-06 and 1 s, got 2"):
        LogOptions(dt=2.0).check()


def test_gains_name_their_shape():
    assert V.check_gains([1, 2, 3, 4]).shape == (1, 4)
    assert V.check_gains(np.ones((3, 4)), batch=True).shape == (3, 4)
    with pytest.raises(InputError, match=r"gain matrix K has shape \(3, 4\); expected \(1, 4\) for u = -K x"):
        V.check_gains(np.ones((3, 4)))
    with pytest.raises(InputError, match=r"gains has shape \(4, 1\); expected \(1, 4\) or \(n_plants, 4\)"):
        V.check_gains(np.ones((4, 1)), name="gains", batch=True)
    with pytest.raises(InputError, match=r"expected \(1, 6\)"):
        V.check_gains(np.ones(4), n=6)
    with pytest.raises(InputError, match="NaN or infinite"):
        V.check_gains([1, 2, np.nan, 4])


def test_segments_name_the_experiment_and_column():
    good = Segment(0.002, np.zeros(10), np.zeros(10), np.zeros(10), "log a.csv")
    assert V.check_segments([good], "identify") == [good]
    with pytest.raises(InputError, match="identify needs at least one log segment; no experiments"):
        V.check_segments([], "identify")
    beta = np.zeros(10)
    beta[7] = np.inf
    with pytest.raises(InputError, match=r"log a\.csv: column 'beta', sample 7 is not a finite number"):
        V.check_segments([Segment(0.002, np.zeros(10), beta, np.zeros(10), "log a.csv")], "identify")
    with pytest.raises(InputError, match=r"alpha, beta and v have 10, 10 and 9 samples; expected equal lengths"):
        V.check_segments([Segment(0.002, np.zeros(10), np.zeros(10), np.zeros(9), "x")], "identify")
    with pytest.raises(InputError, match=r"x: the sample time must be a positive number of seconds, got -1"):
        V.check_segments([Segment(-1.0, np.zeros(10), np.zeros(10), np.zeros(10), "x")], "identify")


@pytest.mark.parametrize("window", [0, -0.5, math.nan, math.inf, True, "0.5"])
def test_window_names_the_option(window):
    with pytest.raises(InputError, match="^--refine-window must be a positive number of seconds"):
        V.check_window(window, "--refine-window")


@given(st.integers(2, 5000), st.floats(1e-4, 0.01), st.floats(1e-3, 2.0))
def test_spans_window_is_the_refinement_s_own_count(n, dt, window):
    """Whatever identify keeps, the refinement can cut a window from, and nothing more."""
    length = V.window_steps(window, dt)
    assert V.spans_window(n, window, dt) == (n >= length + 1)


@pytest.mark.slow
def test_an_experiment_exactly_one_window_long_is_skipped_not_an_error(qube_rig):
    """The one-window bug: 0.5 s of samples passed identify's check, then failed the refinement's."""
    from rip_cli.identify.pipeline import IdentifySettings, identify
    from rip_cli.loop.simulate import excitation, n_samples, simulate_rig

    dt = qube_rig.sensors.sample_time
    n = n_samples(8.0, dt)
    sim = simulate_rig(qube_rig, 8.0, v=excitation("multisine", n, dt, 5.0, 1))
    L = V.window_steps(0.5, dt)

    def part(start, count, name):
        cut = slice(start, start + count)
        return Segment(dt, sim.alpha[cut], sim.beta[cut], sim.v[cut], name)

    long_one = part(0, 3000, "long")
    # L samples make 0.5 s at n * dt but only L - 1 steps: one short of a window.
    skipped = identify([long_one, part(3000, L, "one-window")], IdentifySettings(refine=True, refine_window=0.5))
    assert any("one-window" in w and "refined without it" in w for w in skipped.warnings)
    # L + 1 samples hold a window: refined with it, one window more.
    kept = identify([long_one, part(3000, L + 1, "just-enough")], IdentifySettings(refine=True, refine_window=0.5))
    assert not any("just-enough" in w for w in kept.warnings)
    assert kept.refiner.windows_ == skipped.refiner.windows_ + 1


def test_option_text_is_parsed_without_evaluation():
    assert V.parse_floats("1, 2,3", "--q", count=3) == [1.0, 2.0, 3.0]
    assert V.parse_floats("-3+2j,-3-2i", "--poles", complex_ok=True) == [-3 + 2j, -3 - 2j]
    with pytest.raises(InputError, match=r"--q: '__import__\(\"os\"\)' is not a number"):
        V.parse_floats('__import__("os")', "--q")
    assert V.parse_angle("-pi", "--beta-offset") == -math.pi and V.parse_angle("0.5rad", "--x") == 0.5
    np.testing.assert_array_equal(V.parse_state("0,3.5,0,0"), [0, 3.5, 0, 0])
    with pytest.raises(InputError, match="--x0 needs 4 comma-separated numbers"):
        V.parse_state("1,2")

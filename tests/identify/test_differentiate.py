"""Differentiators: exact on polynomials, the window rule from sample time and encoder step,
reading the encoder step from samples, and their error messages."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import savgol_coeffs

from rip_cli.core.errors import InputError
from rip_cli.identify.differentiate import ACCEL_NOISE, DIFFERENTIATORS, ButterworthDifference, SavitzkyGolay, encoder_step


@given(
    coeffs=st.lists(st.floats(-3, 3), min_size=5, max_size=5),
    dt=st.sampled_from([1e-3, 2e-3, 1e-2]),
    window=st.sampled_from([7, 15, 31]),
)
@settings(max_examples=30, deadline=None)
def test_savgol_is_exact_on_quartics_at_every_order(coeffs, dt, window):
    t = np.arange(200) * dt
    p = np.polynomial.Polynomial(coeffs)
    diff = SavitzkyGolay(window=window, polyorder=4)
    x = np.stack([p(t), 2 * p(t)], axis=-1)  # time-first, two features
    for order in (0, 1, 2):
        expect = p.deriv(order)(t) if order else p(t)
        got = diff.d(x, dt, order)
        scale = 1 + np.abs(expect).max()
        assert np.allclose(got[:, 0], expect, atol=1e-7 * scale / dt**order)
        assert np.allclose(got[:, 1], 2 * expect, atol=2e-7 * scale / dt**order)


def test_butterworth_differentiates_a_slow_sine():
    dt = 1e-3
    t = np.arange(4000) * dt
    w = 2 * np.pi * 1.0
    diff = ButterworthDifference(cutoff_hz=15.0)
    e = diff.edge(dt)
    for order, expect in ((0, np.sin(w * t)), (1, w * np.cos(w * t)), (2, -(w**2) * np.sin(w * t))):
        got = diff.d(np.sin(w * t), dt, order)
        assert np.abs(got - expect)[e:-e].max() < 2e-3 * w**order


def _noise(window, dt, step):
    return step / math.sqrt(12) * np.linalg.norm(savgol_coeffs(window, 4, deriv=2, delta=dt))


@given(
    dt=st.sampled_from([1e-4, 5e-4, 1e-3, 2e-3, 5e-3]),
    cpr=st.sampled_from([256, 512, 1024, 2048, 4096, 8192]),
    passband=st.sampled_from([4.0, 6.0, 10.0]),
)
@settings(max_examples=40, deadline=None)
def test_window_rule_is_the_shortest_meeting_the_noise_target_within_the_passband(dt, cpr, passband):
    step = 2 * math.pi / cpr
    diff = SavitzkyGolay.for_encoder(dt, step, passband_hz=passband)
    w = diff.window
    assert w % 2 == 1 and w >= 7
    # Within the passband: the second-derivative gain at `passband` errs by <= 0.5 %.
    c = savgol_coeffs(w, 4, deriv=2, delta=dt, use="dot")
    k = np.arange(-(w // 2), w // 2 + 1)
    omega = 2 * math.pi * passband
    gain = np.sum(c * np.cos(k * omega * dt)) / -(omega**2)
    if w > 7:
        assert abs(gain - 1) <= 0.005
    if _noise(w, dt, step) <= ACCEL_NOISE:
        # Meets the target, and the next shorter window would not.
        assert w == 7 or _noise(w - 2, dt, step) > ACCEL_NOISE
    else:
        # Noise target out of reach: the passband is the binding limit.
        c2 = savgol_coeffs(w + 2, 4, deriv=2, delta=dt, use="dot")
        k2 = np.arange(-(w // 2) - 1, w // 2 + 2)
        gain2 = np.sum(c2 * np.cos(k2 * omega * dt)) / -(omega**2)
        assert abs(gain2 - 1) > 0.005


def test_window_rule_grows_with_coarser_encoders_and_ideal_angles_get_the_shortest():
    windows = [SavitzkyGolay.for_encoder(1e-3, 2 * math.pi / cpr).window for cpr in (8192, 4096, 2048, 1024, 512)]
    assert windows == sorted(windows) and windows[0] < windows[-1]
    assert SavitzkyGolay.for_encoder(1e-3, None).window == 7
    assert SavitzkyGolay.for_encoder(1e-3, 0.0).window == 7
    # The same encoder at a slower clock: a shorter window in samples.
    assert SavitzkyGolay.for_encoder(2e-3, 2 * math.pi / 2048).window < SavitzkyGolay.for_encoder(1e-3, 2 * math.pi / 2048).window


@given(cpr=st.integers(64, 100_000), amplitude=st.floats(0.5, 20.0), rate=st.floats(0.2, 5.0))
@settings(max_examples=40, deadline=None)
def test_encoder_step_of_quantized_angles_is_the_count(cpr, amplitude, rate):
    q = 2 * math.pi / cpr
    t = np.arange(5000) * 1e-3
    x = np.round(amplitude * np.sin(rate * t) / q) * q + 3 * math.pi  # an unwrapped, offset angle
    assert encoder_step(x) == pytest.approx(q, rel=1e-6)


def test_encoder_step_of_noisy_or_ideal_angles():
    t = np.arange(20000) * 1e-3
    x = 2 * np.sin(t)
    sigma = 1e-3
    noisy = x + np.random.default_rng(1).normal(0, sigma, x.size)
    assert encoder_step(noisy) == pytest.approx(math.sqrt(12) * sigma, rel=0.05)
    assert encoder_step(x) < 1e-9
    assert encoder_step(np.full(100, 1.5)) == 0.0
    assert encoder_step(np.array([1.0])) == 0.0


def test_registry_and_settings():
    assert set(DIFFERENTIATORS) == {"savgol", "butterworth"}
    assert SavitzkyGolay(21, 3).to_dict() == {"name": "savgol", "window": 21, "polyorder": 3}
    assert ButterworthDifference(12.0, 2).to_dict() == {"name": "butterworth", "cutoff_hz": 12.0, "order": 2}
    assert SavitzkyGolay(21).edge(1e-3) == 10


@pytest.mark.parametrize(
    "diff, n, dt, message",
    [
        (SavitzkyGolay(window=20), 100, 1e-3, "must be odd"),
        (SavitzkyGolay(window=5, polyorder=5), 100, 1e-3, "longer than the polynomial"),
        (SavitzkyGolay(window=31), 20, 1e-3, "too few"),
        (ButterworthDifference(cutoff_hz=600.0), 5000, 1e-3, "below Nyquist"),
        (ButterworthDifference(cutoff_hz=15.0), 50, 1e-3, "too few"),
    ],
)
def test_bad_settings_or_short_signals_are_input_errors(diff, n, dt, message):
    with pytest.raises(InputError, match=message):
        diff.d(np.zeros(n), dt, 1)


class _Doubling(ButterworthDifference):
    """A strategy that forgets every check: the base class's public ``d`` still makes them."""

    name = "doubling"

    def _check_settings(self, dt):
        pass

    def _d(self, x, dt, order):
        self.seen = (x.dtype, dt, order)
        return 2.0 * x


def test_the_public_method_checks_before_any_strategy_runs():
    diff = _Doubling(cutoff_hz=1e6)  # beyond Nyquist, but this strategy does not look
    for bad_order in (3, -1, 1.5, True):
        with pytest.raises(InputError, match="order 0, 1 or 2"):
            diff.d(np.zeros(100), 1e-3, bad_order)
    for bad_dt in (0.0, -1e-3, math.nan):
        with pytest.raises(InputError, match="sample time must be a positive number"):
            diff.d(np.zeros(100), bad_dt, 1)
    with pytest.raises(InputError, match="too few for the doubling differentiator"):
        diff.d(np.zeros(3), 1e-3, 1)
    out = diff.d([1, 2, 3, 4, 5, 6, 7], 1e-3, 1)
    assert diff.seen == (np.dtype(float), 1e-3, 1) and out.tolist() == [2, 4, 6, 8, 10, 12, 14]


def test_registry_builds_every_strategy_from_its_params():
    from rip_cli.identify.differentiate import differentiator_help, make_differentiator

    for name, cls in DIFFERENTIATORS.items():
        made = make_differentiator(name)
        assert type(made) is cls and type(made)(**made.get_params()).to_dict() == made.to_dict()
        assert cls.summary and f"{name}: {cls.summary}" in differentiator_help()
    assert make_differentiator("savgol", window=11).window == 11
    with pytest.raises(InputError, match=r"--differentiator: unknown 'spline' \(expected savgol or butterworth\)"):
        make_differentiator("spline")


def test_each_strategy_knows_how_identify_uses_it():
    assert SavitzkyGolay.for_identification(3.0) is None  # the identifier picks a window per experiment
    assert SavitzkyGolay.for_identification(3.0, window=21).window == 21
    assert ButterworthDifference.for_identification(3.0).cutoff_hz == 15.0
    assert ButterworthDifference.for_identification(8.0).cutoff_hz == 24.0
    with pytest.raises(InputError, match="--window sets the Savitzky-Golay window"):
        ButterworthDifference.for_identification(3.0, window=21)


def test_the_registry_is_readable_without_numpy():
    import subprocess
    import sys

    code = "import sys, rip_cli.identify.differentiate as d; print(sorted(d.DIFFERENTIATORS), 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['butterworth', 'savgol'] False"

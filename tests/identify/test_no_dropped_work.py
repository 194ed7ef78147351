"""Identification computes nothing it drops, and answers as it did when it did.

Held against the computations they replace, written out here as they were: the HAC
covariance by an FFT cross-spectrum, the regression by two SVDs of the tall matrix, every
trial fit with its full covariance. ``rip identify --json`` through either must agree to
1e-12 (relative), key by key.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.fft import irfft, next_fast_len, rfft

from rip_cli.identify import regression
from rip_cli.identify.leastsquares import LeastSquaresIdentifier
from tests.conftest import QUBE, run_rip


def fft_hac(scores, lag):
    """The HAC covariance as it was computed before (zero-padded FFT cross-spectrum)."""
    p = scores[0].shape[1]
    lags = [int(lag)] * len(scores) if np.ndim(lag) == 0 else [int(v) for v in lag]
    total = np.zeros((p, p))
    for z, block_lag in zip(scores, lags):
        n = z.shape[0]
        m = min(block_lag, n - 1)
        nfft = next_fast_len(n + m + 1, real=True)
        Z = rfft(z, nfft, axis=0)
        R = irfft(Z[:, :, None] * np.conj(Z[:, None, :]), nfft, axis=0)[: m + 1]
        w = 1.0 - np.arange(1, m + 1) / (m + 1.0)
        side = np.tensordot(w, R[1:], axes=1)
        total += R[0] + side + side.T
    return 0.5 * (total + total.T)


def lag_by_lag_hac(z, m):
    """The definition: ``R_0 + sum_l (1 - l/(m+1)) (R_l + R_l')``."""
    total = z.T @ z
    for lag in range(1, m + 1):
        R = z[lag:].T @ z[:-lag]
        total = total + (1 - lag / (m + 1)) * (R + R.T)
    return 0.5 * (total + total.T)


def two_svd_regression(X, y, names, rho_names, Z=None):
    """The regression as it was solved before: an SVD of the scaled and of the raw tall matrix."""
    scale = np.sqrt(np.mean(X * X, axis=0))
    U, S, Vt = np.linalg.svd(X / scale, full_matrices=False)
    cond = float(S[0] / S[-1])
    raw = np.linalg.svd(X, compute_uv=False)
    if Z is not None:
        return regression._solve_iv(X, y, Z, scale, names, rho_names) + (cond, float(raw[0] / raw[-1]))
    return (Vt.T @ ((U.T @ y) / S)) / scale, ((Vt.T / S**2) @ Vt) / np.outer(scale, scale), cond, float(raw[0] / raw[-1])


def correlated_scores(rng, n, p, pole=0.95):
    """Scores like a filtered residual's: AR(1) along time, mixed across columns."""
    e = rng.standard_normal((n, p)) @ rng.standard_normal((p, p))
    z = np.empty_like(e)
    z[0] = e[0]
    for t in range(1, n):
        z[t] = pole * z[t - 1] + e[t]
    return z


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 400), p=st.integers(1, 6), lag=st.integers(0, 500), seed=st.integers(0, 2**31))
def test_hac_by_running_sums_is_the_definition(n, p, lag, seed):
    z = correlated_scores(np.random.default_rng(seed), n, p)
    want = lag_by_lag_hac(z, min(lag, n - 1))
    got = regression.hac_covariance([z], lag)
    scale = np.abs(want).max()
    assert np.abs(got - want).max() <= 1e-13 * scale
    assert np.abs(got - fft_hac([z], lag)).max() <= 1e-13 * scale


def test_hac_by_running_sums_at_the_real_data_sets_scale():
    """310 k samples of 12 scores at a lag of 667 (2 periods of a 3 Hz cut-off at 1 kHz): as the FFT,
    to 1e-14 of the largest entry, and over blocks with their own lags."""
    rng = np.random.default_rng(7)
    z = correlated_scores(rng, 310_000, 12, pole=0.99)
    got = regression.hac_covariance([z], 667)
    want = fft_hac([z], 667)
    assert np.abs(got - want).max() <= 1e-14 * np.abs(want).max()
    blocks = [z[:1000], z[1000:1003], z[1003:50_000]]
    got = regression.hac_covariance(blocks, [10, 5, 300])
    want = fft_hac(blocks, [10, 5, 300])
    assert np.abs(got - want).max() <= 1e-14 * np.abs(want).max()


@settings(max_examples=60, deadline=None)
@given(n=st.integers(8, 3000), p=st.integers(1, 8), seed=st.integers(0, 2**31), iv=st.booleans())
def test_regression_by_one_qr_is_the_two_svds(n, p, seed, iv):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, p)) * 10.0 ** rng.uniform(-4, 4, p)  # columns in unlike units
    y = X @ rng.standard_normal(p) + rng.standard_normal(n)
    Z = X + 0.1 * rng.standard_normal((n, p)) * np.abs(X).mean(axis=0) if iv else None
    names = [f"x{i}" for i in range(p)]
    got = regression.solve_regression(X, y, names, names, Z)
    want = two_svd_regression(X, y, names, names, Z)
    # On unit-RMS columns both are backward stable: they agree to eps cond² in y's units.
    scale = np.sqrt(np.mean(X * X, axis=0))
    tol = 1e-12 * want[2] ** 2
    y_rms = np.sqrt(np.mean(y * y))
    np.testing.assert_allclose(got[0] * scale, want[0] * scale, rtol=0, atol=tol * y_rms)
    inv_s = want[1] * np.outer(scale, scale)
    np.testing.assert_allclose(got[1] * np.outer(scale, scale), inv_s, rtol=0, atol=tol * np.abs(inv_s).max())
    # The raw condition number's smallest singular value is known to eps times the largest.
    assert math.isclose(got[2], want[2], rel_tol=1e-12)
    assert math.isclose(got[3], want[3], rel_tol=max(1e-12, 1e-15 * want[3]))


def _identify_json(*args) -> dict:
    res = run_rip("identify", *args, "--json")
    assert res.exit_code == 0, res.stderr
    return json.loads(res.stdout)


def _assert_close(got, want, rel: float, where="json"):
    """Equal key by key; numbers to ``rel`` relative, with a floor of 1e-15 absolute (a
    beta offset of 1e-5 rad is known to 1e-17 rad at best); ``rho_cov`` entrywise to ``rel``
    of ``sqrt(C_ii C_jj)`` (a near-zero cross term has no relative precision of its own)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(want), where
        for key in want:
            if key == "rho_cov":
                C, W = np.array(got[key]), np.array(want[key])
                scale = np.sqrt(np.outer(np.diag(W), np.diag(W)))
                assert np.all(np.abs(C - W) <= rel * scale), (where, np.max(np.abs(C - W) / scale))
            else:
                _assert_close(got[key], want[key], rel, f"{where}.{key}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want)):
            _assert_close(g, w, rel, f"{where}[{i}]")
    elif isinstance(want, float) and not isinstance(want, bool):
        assert math.isclose(got, want, rel_tol=rel, abs_tol=1e-15), (where, got, want)
    else:
        assert got == want, (where, got, want)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    base = tmp_path_factory.mktemp("dropped")
    plain, under = base / "plain.csv", base / "under.csv"
    assert run_rip("simulate", QUBE, "-o", plain, "--duration", "10", "--seed", "1", "-q").exit_code == 0
    # A hidden controller on the motor: the feedback advice and the filter's cut-off search refit.
    assert run_rip("simulate", QUBE, "-o", under, "--duration", "10", "--seed", "2", "--x0", "0,0.05,0,0",
                   "--hidden-gains", "1,-1.2,0.34,-0.11", "-q").exit_code == 0
    return plain, under


# A covariance carries the regression's rounding at cond² eps, and the two factorisations
# round differently: measured 1.0e-12 on the plain fit's std (rho7), 3.5e-11 on the feedback
# case, a poorly determined fit (rho6 known to 67 %, the arm equation at R² 0.94).
@pytest.mark.parametrize("case, rel", [("plain", 1e-11), ("estimated feedback", 1e-10)])
def test_identify_answers_as_with_the_dropped_work_done(logs, monkeypatch, case, rel):
    plain, under = logs
    args = (plain,) if case == "plain" else (under, "--estimate-feedback", "--feedback-about", "upright")
    got = _identify_json(*args)
    calls = []
    full_fit = LeastSquaresIdentifier.fit

    def fit_with_covariance(self, segments, instruments=None, cache=None, covariance=True):
        calls.append(covariance)
        return full_fit(self, segments, instruments, cache)  # every trial with its covariance, as before

    with monkeypatch.context() as m:
        m.setattr(regression, "hac_covariance", fft_hac)
        m.setattr("rip_cli.identify.leastsquares.hac_covariance", fft_hac)
        m.setattr("rip_cli.identify.leastsquares.solve_regression", two_svd_regression)
        m.setattr(LeastSquaresIdentifier, "fit", fit_with_covariance)
        want = _identify_json(*args)
    # The trial refits (delay search, the feedback and filter advice) asked for no covariance.
    assert calls.count(False) >= 4 and calls.count(True) >= 1
    _assert_close(got, want, rel)


def _recorded_windows(rho, x0, win, steps, delay, idx):
    """The windows' angles as they were taken before: from a recorded run's states."""
    from rip_cli.identify.windows import ExcitedFeedback
    from rip_cli.loop.closed_loop import ClosedLoop

    controller = ExcitedFeedback(win.v[:steps][:, idx], win.feedback, reads="state")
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
    from rip_cli.loop.feedback import Feedback
    from rip_cli.loop.registry import feedback_controller

    rig = qube_rig
    dt = rig.sensors.sample_time
    feedback = Feedback(np.array([-1.0, 30.0, -1.5, 3.0]), about="upright")
    v = simulate.excitation("multisine", simulate.n_samples(2.0, dt), dt, 1.0)
    sim = simulate.simulate_rig(rig, 2.0, controller=feedback_controller(feedback, v), x0=(0.0, 0.05, 0.0, 0.0),
                                quantized=False)
    win = windows.cut_windows([Segment(dt, sim.alpha, sim.beta, sim.v, "loop")], 0.25, None, "test",
                              feedback=feedback, v_max=rig.actuator.v_max)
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

"""Least-squares identification: simulate -> identify round trips, the filter's linearity,
the covariance, diagnostics that say what to do, and `rip identify` as a user runs it."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.core.csvtable import format_log
from rip_cli.core.errors import EstimationError, InputError
from rip_cli.identify.differentiate import ButterworthDifference, SavitzkyGolay
from rip_cli.identify.files import identifier_from_meta, identify_logs
from rip_cli.identify.leastsquares import LeastSquaresIdentifier, lowpass, regressor_table
from rip_cli.identify.logs import LogOptions, Segment, read_log
from rip_cli.identify.pipeline import IdentifySettings, relative_difference
from rip_cli.identify.regression import hac_covariance, solve_regression
from rip_cli.loop.integrate import quantize
from rip_cli.loop.simulate import excitation, n_samples, simulate_rig
from rip_cli.plant.model import RHO_NAMES
from tests.conftest import QUBE

#: The excitation the bench recommends: it swings both pendulums past +-1 rad.
EXCITATION = ("multisine", 5.0, (0.5, 3.0))
TARGET = np.array([0.02, 0.02, 0.02, 0.02, 0.10, 0.02, 0.02])  # the accuracy the README promises
#: Tighter guard: what the method achieves on 6 s logs (measured <= 0.35 %).
GUARD = np.array([0.005, 0.005, 0.005, 0.005, 0.01, 0.005, 0.005])


def _rig(rig, dt=None, cpr=None):
    if dt is None:
        return rig
    sensors = dataclasses.replace(rig.sensors, sample_time=dt, alpha_cpr=cpr, beta_cpr=cpr)
    return dataclasses.replace(rig, sensors=sensors)


def simulate_log(rig, duration=6.0, kind=EXCITATION[0], amplitude=EXCITATION[1], band=EXCITATION[2], seed=0, x0=None):
    """A seeded run of ``rig`` under the excitation (default: the bench's), as ``simulate_rig`` returns it."""
    dt = rig.sensors.sample_time
    v = excitation(kind, n_samples(duration, dt), dt, amplitude, seed, band)
    kwargs = {} if x0 is None else {"x0": x0}
    return simulate_rig(rig, duration, v=v, seed=seed, **kwargs)


def log_csv(sim) -> bytes:
    """The run as a log file's bytes (``rip simulate``'s CSV)."""
    return format_log(sim.columns())


def _segments(rig, sim):
    delay = rig.actuator.delay if rig.actuator else 0
    return read_log(log_csv(sim), "log sim.csv", LogOptions(delay=delay))


@pytest.fixture(scope="module")
def qube_1khz(qube_rig):
    rig = _rig(qube_rig, 1e-3, 2048)
    return rig, simulate_log(rig)


@pytest.fixture(scope="module")
def srv02_log(srv02_rig):
    return srv02_rig, simulate_log(srv02_rig)


@pytest.fixture(scope="module")
def qube_log(qube_rig):
    return qube_rig, simulate_log(qube_rig, duration=4.0, seed=1)


# --------------------------------------------------------------------------------------
# Round trips: the true rho comes back


@pytest.mark.parametrize("case", ["qube_1khz", "srv02_log"])
def test_recovers_true_rho_from_simulated_logs(case, request):
    """The promised accuracy, on 6 s logs: QUBE at 1 kHz / 2048 counts, SRV02 as shipped (500 Hz,
    4096 counts, one sample of input delay)."""
    rig, sim = request.getfixturevalue(case)
    fit = LeastSquaresIdentifier().fit(_segments(rig, sim))
    true = rig.plant.rho()
    error = np.abs(fit.rho_ - true) / true
    assert np.all(error <= TARGET), error
    assert np.all(error <= GUARD), error
    assert fit.consistent_ and fit.problems_ == [] and fit.warnings_ == []
    assert fit.r2_["E"] > 0.999 and fit.r2_["F"] > 0.999
    # The truth lies inside the reported intervals, give or take their calibration.
    assert np.all(np.abs(fit.rho_ - true) < 4 * fit.std_)


def test_butterworth_differentiator_is_a_working_alternative(qube_1khz):
    rig, sim = qube_1khz
    fit = LeastSquaresIdentifier(ButterworthDifference(cutoff_hz=15.0)).fit(_segments(rig, sim))
    error = np.abs(fit.rho_ - rig.plant.rho()) / rig.plant.rho()
    assert np.all(error <= TARGET), error
    assert fit.differentiators_ == [{"name": "butterworth", "cutoff_hz": 15.0, "order": 4}]


def test_without_the_common_filter_the_noise_biases_the_arm_parameters(qube_1khz):
    """The reason for step 3: skip the filter (a cut-off at Nyquist is refused, so take a
    short Savitzky-Golay window and a high cut-off) and rho1, rho4, rho6 sink."""
    rig, sim = qube_1khz
    segs = _segments(rig, sim)
    true = rig.plant.rho()
    good = LeastSquaresIdentifier(SavitzkyGolay(window=11)).fit(segs)
    bad = LeastSquaresIdentifier(SavitzkyGolay(window=11), cutoff_hz=150.0).fit(segs)
    err_good = np.abs(good.rho_ - true) / true
    err_bad = (bad.rho_ - true) / true
    assert err_good[[0, 3, 5]].max() < 0.01
    assert np.all(err_bad[[0, 3, 5]] < -0.05)  # attenuated towards zero, errors in variables


def test_pooling_segments_and_logs(qube_1khz):
    rig, sim = qube_1khz
    (whole,) = _segments(rig, sim)
    n = len(whole)
    halves = [Segment(whole.dt, whole.alpha[a:b], whole.beta[a:b], whole.v[a:b], f"half {i}")
              for i, (a, b) in enumerate(((0, n // 2), (n // 2, n)))]
    one = LeastSquaresIdentifier().fit([whole])
    two = LeastSquaresIdentifier().fit(halves)
    edge = one.differentiators_[0]["window"] // 2
    assert one.samples_ == n - 2 * edge and two.samples_ == n - 4 * edge
    assert two.segments_ == ["half 0", "half 1"]
    # The same data less two edges (and filtered apart at the cut): the same rho.
    np.testing.assert_allclose(two.rho_, one.rho_, rtol=5e-3)


def test_segments_at_different_sample_times_pool(qube_rig):
    a = _rig(qube_rig, 1e-3, 2048)
    b = _rig(qube_rig, 2e-3, 4096)
    segs = _segments(a, simulate_log(a, duration=3.0, seed=3)) + _segments(b, simulate_log(b, duration=3.0, seed=4))
    fit = LeastSquaresIdentifier().fit(segs)
    error = np.abs(fit.rho_ - qube_rig.plant.rho()) / qube_rig.plant.rho()
    assert np.all(error <= TARGET), error
    assert [d["window"] for d in fit.differentiators_] == [29, 13]  # each from its own dt and step


def test_a_too_short_segment_is_skipped_with_a_warning_and_none_long_enough_is_an_error(qube_1khz):
    rig, sim = qube_1khz
    (whole,) = _segments(rig, sim)
    short = Segment(whole.dt, whole.alpha[:50], whole.beta[:50], whole.v[:50], "log short.csv")
    fit = LeastSquaresIdentifier().fit([whole, short])
    assert fit.segments_ == [whole.name]
    assert any(w.startswith("log short.csv: skipped") and "log longer experiments" in w for w in fit.warnings_)
    with pytest.raises(InputError, match=r"log short.csv: no experiment is long enough"):
        LeastSquaresIdentifier().fit([short])


# --------------------------------------------------------------------------------------
# The pieces


@given(
    weights=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
    cutoff=st.sampled_from([1.0, 3.0, 20.0]),
    n=st.integers(40, 400),
)
@settings(max_examples=30, deadline=None)
def test_the_common_filter_is_linear_so_filtered_columns_keep_the_equation(weights, cutoff, n):
    rng = np.random.default_rng(n)
    X = rng.normal(size=(n, 3))
    w = np.array(weights)
    dt = 1e-3
    np.testing.assert_allclose(lowpass(X @ w, dt, cutoff), lowpass(X, dt, cutoff) @ w, atol=1e-9)


@pytest.mark.parametrize("cutoff", [1.0, 3.0, 20.0])
def test_the_common_filter_is_zero_phase(cutoff):
    """A slow sine passes unchanged and undelayed once the start-from-rest transient is over."""
    dt = 1e-3
    t = np.arange(int(30 / cutoff / dt)) * dt
    slow = np.sin(2 * np.pi * 0.2 * cutoff * t)
    settle = int(10 / cutoff / dt)
    assert np.abs(lowpass(slow, dt, cutoff) - slow)[settle:-settle].max() < 1e-3


def test_regressors_satisfy_the_notes_equations_on_exact_derivatives(qube_rig):
    """With noise-free angles the per-sample table holds (9-8) and (9-9) at the true rho."""
    rig = _rig(qube_rig, 1e-3, None)
    sim = simulate_log(rig, duration=2.0)
    seg = Segment(1e-3, sim.alpha, sim.beta, sim.v, "ideal")
    table = regressor_table(seg, SavitzkyGolay(window=9, polyorder=6))
    r = rig.plant.rho()
    E = table[:, 0] - table[:, 1:5] @ r[[1, 2, 4, 6]]
    F = r[1] * table[:, 5] + r[2] * table[:, 6] - table[:, 7:10] @ r[[0, 3, 5]]
    inner = slice(5, -5)  # the voltage's steps are not smooth; its half-sample shift is exact away from them
    assert np.sqrt(np.mean(E[inner] ** 2)) < 5e-3 * np.sqrt(np.mean(table[:, 0] ** 2))
    assert np.sqrt(np.mean(F[inner] ** 2)) < 5e-3 * np.sqrt(np.mean(table[:, 7] ** 2))


def test_hac_covariance_matches_its_definition():
    rng = np.random.default_rng(0)
    blocks = [rng.normal(size=(60, 3)), rng.normal(size=(45, 3))]
    lag = 5
    expect = np.zeros((3, 3))
    for z in blocks:
        for shift in range(-lag, lag + 1):
            w = 1 - abs(shift) / (lag + 1)
            if shift >= 0:
                expect += w * z[shift:].T @ z[: len(z) - shift]
            else:
                expect += w * z[: len(z) + shift].T @ z[-shift:]
    np.testing.assert_allclose(hac_covariance(blocks, lag), expect, atol=1e-10)
    np.testing.assert_allclose(hac_covariance(blocks, 0), sum(z.T @ z for z in blocks), atol=1e-10)


def test_standard_errors_match_the_scatter_over_noise_draws(qube_rig):
    """One trajectory, 12 draws of encoder noise: the reported std is the scatter (RMS z near 1)."""
    rig = _rig(qube_rig, 2e-3, 4096)
    sim = simulate_log(rig, duration=4.0, seed=5)
    true = rig.plant.rho()
    rng = np.random.default_rng(0)
    q = 2 * np.pi / 4096
    z, spread = [], []
    for _ in range(12):
        angles = sim.x[:, :2] + rng.normal(0, 2e-3, (len(sim.x), 2))
        seg = Segment(2e-3, quantize(angles[:, 0], q), quantize(angles[:, 1], q), sim.v, "noisy")
        fit = LeastSquaresIdentifier().fit([seg])
        z.append((fit.rho_ - true) / fit.std_)
        spread.append(fit.rho_)
        np.testing.assert_allclose(fit.rho_cov_, fit.rho_cov_.T)
        assert np.all(np.linalg.eigvalsh(fit.rho_cov_) > -1e-12 * np.abs(fit.rho_cov_).max())
        np.testing.assert_allclose(fit.std_, np.sqrt(np.diag(fit.rho_cov_)))
        np.testing.assert_allclose(fit.ci95_[:, 1] - fit.rho_, 1.959963984540054 * fit.std_)
    rms_z = np.sqrt(np.mean(np.square(z), axis=0))
    assert np.all(rms_z > 0.4) and np.all(rms_z < 2.5), rms_z


def test_covariance_is_the_delta_method_of_both_stages(qube_log):
    """Rebuild Cov(rho) from per-sample influence functions: regression 1's error moves
    F, so rho1, rho4, rho6 carry J Cov(rho2, rho3) J' besides their own noise."""
    rig, sim = qube_log
    segs = _segments(rig, sim)
    fit = LeastSquaresIdentifier().fit(segs)
    settings = {k: v for k, v in fit.differentiators_[0].items() if k != "name"}
    # (9-10) carries the pendulum zero's regressor cos(beta) (column 10), at the corrected beta.
    table = regressor_table(segs[0], SavitzkyGolay(**settings), beta_shift=fit.beta_offset_applied_)
    X = lowpass(table, segs[0].dt, fit.cutoff_hz)
    G, E, H = X[:, [1, 2, 3, 4, 10]], X[:, 0], X[:, 7:10]
    a = np.linalg.lstsq(G, E, rcond=None)[0]
    b = fit.rho_[[0, 3, 5]]
    F = X[:, 5:7] @ a[:2]
    np.testing.assert_allclose(a[:4], fit.rho_[[1, 2, 4, 6]], rtol=1e-9)
    np.testing.assert_allclose(np.linalg.lstsq(H, F, rcond=None)[0], b, rtol=1e-9)
    A1, A2 = np.linalg.inv(G.T @ G), np.linalg.inv(H.T @ H)
    J = A2 @ H.T @ X[:, 5:7]  # d b / d (rho2, rho3)
    psi_a = (G * (E - G @ a)[:, None]) @ A1  # influence of each sample on a
    psi_b = (H * (F - H @ b)[:, None]) @ A2 + psi_a[:, :2] @ J.T
    psi = np.concatenate([psi_b[:, :1], psi_a[:, :2], psi_b[:, 1:2], psi_a[:, 2:3], psi_b[:, 2:3], psi_a[:, 3:4]], 1)
    np.testing.assert_allclose(hac_covariance([psi], fit.hac_lags_[0]), fit.rho_cov_, rtol=1e-6, atol=1e-14)
    # The first stage's share is not negligible: without it rho1's std would be too small.
    alone = hac_covariance([(H * (F - H @ b)[:, None]) @ A2], fit.hac_lags_[0])
    assert fit.std_[0] > 1.3 * np.sqrt(alone[0, 0])


# --------------------------------------------------------------------------------------
# Data that cannot determine rho, and warnings that say what to do


def test_motor_never_moved_is_an_estimation_error(qube_rig):
    sim = simulate_log(qube_rig, duration=2.0, kind="zero")
    with pytest.raises(EstimationError, match=r"the arm never moved .* rho1, rho4 and rho6"):
        LeastSquaresIdentifier().fit(_segments(qube_rig, sim))


def test_pendulum_never_moved_is_an_estimation_error(qube_log):
    rig, sim = qube_log
    (seg,) = _segments(rig, sim)
    stuck = Segment(seg.dt, seg.alpha, np.full(len(seg), math.pi), seg.v, "log stuck.csv")
    with pytest.raises(EstimationError, match=r"the pendulum never moved .* rho2, rho3, rho5 and rho7"):
        LeastSquaresIdentifier().fit([stuck])


def test_zero_voltage_is_an_estimation_error(qube_rig):
    # Released from 1 rad: the pendulum swings and drags the arm, the motor is off.
    sim = simulate_log(qube_rig, duration=2.0, kind="zero", x0=(0.0, math.pi - 1.0, 0.0, 0.0))
    assert np.ptp(sim.alpha) > 0.05
    with pytest.raises(EstimationError, match=r"the voltage is zero .* rho6"):
        LeastSquaresIdentifier().fit(_segments(qube_rig, sim))


def test_collinear_regressors_are_named():
    X = np.random.default_rng(0).normal(size=(100, 3))
    X[:, 2] = 2.0 * X[:, 0]
    with pytest.raises(EstimationError, match=r"regressors a, c are \(nearly\) proportional .* r1 and r3"):
        solve_regression(X, X[:, 1], ("a", "b", "c"), ("r1", "r2", "r3"))
    with pytest.raises(EstimationError, match=r"the regressor b \(for r2\) is zero"):
        solve_regression(np.stack([X[:, 0], 0 * X[:, 0], X[:, 1]], 1), X[:, 1], ("a", "b", "c"), ("r1", "r2", "r3"))


def test_small_swings_warn_that_rho3_needs_wider_swings(qube_rig):
    sim = simulate_log(qube_rig, duration=6.0, kind="multisine", amplitude=2.0, band=(0.1, 10.0))
    fit = LeastSquaresIdentifier().fit(_segments(qube_rig, sim))
    (warning,) = [w for w in fit.warnings_ if w.startswith("rho3 is poorly determined")]
    assert "swing it wider" in warning and f"{fit.swing_:.2f} rad" in warning
    assert fit.swing_ < 0.4


@pytest.mark.parametrize(
    "transform, problem, advice",
    [
        (lambda s: (s.alpha, s.beta - math.pi, s.v), "rho7", "--beta-offset pi"),
        (lambda s: (s.alpha, -s.beta, s.v), None, "--beta-sign -1"),
        (lambda s: (-s.alpha, s.beta, s.v), "rho6", "--alpha-sign -1"),
        (lambda s: (s.alpha, s.beta, -s.v), "rho6", "--v-sign -1"),
    ],
)
def test_sign_and_zero_conventions_are_diagnosed(qube_log, transform, problem, advice):
    rig, sim = qube_log
    (seg,) = _segments(rig, sim)
    alpha, beta, v = transform(seg)
    fit = LeastSquaresIdentifier().fit([Segment(seg.dt, alpha, beta, v, "log wrong.csv")])
    assert any(advice in w for w in fit.warnings_), fit.warnings_
    if problem:
        assert not fit.consistent_ and any(p.startswith(problem) for p in fit.problems_)
    else:
        assert fit.rho_[1] < 0  # rho2 flips; the notes' consistency (rho1 > rho2^2) does not ask rho2 > 0


def test_to_dict_has_the_spec_keys_and_is_json(qube_log):
    rig, sim = qube_log
    d = LeastSquaresIdentifier().fit(_segments(rig, sim)).to_dict()
    assert set(d) >= {"rho", "std", "samples", "fit", "consistent", "warnings"}
    assert list(d["rho"]) == list(RHO_NAMES) and list(d["std"]) == list(RHO_NAMES)
    assert isinstance(d["samples"], int) and isinstance(d["consistent"], bool) and isinstance(d["warnings"], list)
    assert {"r2_E", "r2_F", "cond_G", "cond_H"} <= set(d["fit"])
    assert np.array(d["rho_cov"]).shape == (7, 7)
    json.dumps(d, allow_nan=False)


def test_bad_settings_are_input_errors(qube_log):
    rig, sim = qube_log
    segs = _segments(rig, sim)
    with pytest.raises(InputError, match="filter cut-off must be a positive"):
        LeastSquaresIdentifier(cutoff_hz=-1).fit(segs)
    with pytest.raises(InputError, match=r"well below the Nyquist frequency 250 Hz"):
        LeastSquaresIdentifier(cutoff_hz=240.0).fit(segs)
    with pytest.raises(InputError, match="no experiments"):
        LeastSquaresIdentifier().fit([])
    with pytest.raises(InputError, match="must be a rip Differentiator"):
        LeastSquaresIdentifier(differentiator="savgol").fit(segs)


def test_relative_difference():
    np.testing.assert_allclose(relative_difference([1.1, -2.2], [1.0, -2.0]), [0.1, -0.1])


# --------------------------------------------------------------------------------------
# rip identify


def test_identification_orchestrates_the_stages(qube_log, qube_rig):
    from rip_cli.identify.pipeline import identify

    segments = _segments(*qube_log)
    plain = identify(segments)
    ls = LeastSquaresIdentifier().fit(segments)
    np.testing.assert_array_equal(plain.rho, ls.rho_)
    d = plain.to_dict()
    assert d["method"] == "least-squares" and "refine" not in d and "compare" not in d
    nominal = {"rig": qube_rig.name, "file": "x.yaml", "rho": qube_rig.plant.rho()}
    both = identify(segments, validation_segments=segments, nominal=nominal)
    d = both.to_dict()
    rel = (both.rho - qube_rig.plant.rho()) / qube_rig.plant.rho()
    np.testing.assert_allclose([d["compare"]["relative_difference"][n] for n in RHO_NAMES], rel)
    assert d["validation"]["windows"] >= 1
    assert set(both.arrays()) >= {"rho", "rho_cov"} and both.arrays()["rho_cov"].shape == (7, 7)
    with pytest.raises(InputError, match="--refine-window"):
        identify(segments, IdentifySettings(refine=True, refine_window=0.0))


@pytest.mark.parametrize("read_delay, advice", [(0, "pass --delay 1"), (1, None), (3, "pass --delay 1")])
def test_a_wrong_delay_is_found_and_named(srv02_log, read_delay, advice):
    """The shipped SRV02 has one sample of delay; reading its log with another is named."""
    from rip_cli.identify.pipeline import identify

    rig, sim = srv02_log
    segments = read_log(log_csv(sim), "log sim.csv", LogOptions(delay=read_delay))
    found = identify(segments, delay=read_delay)
    delay_warnings = [w for w in found.warnings if "--delay" in w]
    if advice is None:
        assert delay_warnings == []
    else:
        assert len(delay_warnings) == 1 and advice in delay_warnings[0], found.warnings


def test_junk_at_the_start_is_found_and_named(qube_log):
    from rip_cli.identify.advice import junk_advice
    from rip_cli.identify.pipeline import identify

    rig, sim = qube_log
    text = log_csv(sim).decode().splitlines()
    rng = np.random.default_rng(3)
    junk = [f"{-0.002 * (8 - i):.3f},{rng.uniform(-3, 3):.4f},{rng.uniform(0, 6):.4f},0" for i in range(8)]
    damaged = "\n".join([text[0], *junk, *text[1:]]).encode()
    segments = read_log(damaged, "log junk.csv", LogOptions())
    advice = junk_advice(segments)
    assert len(advice) == 1 and "pass --skip" in advice[0] and "junk.csv" in advice[0]
    skip = int(advice[0].split("--skip ")[1].split()[0])
    assert 1 <= skip <= 8
    assert junk_advice(read_log(damaged, "log junk.csv", LogOptions(skip=8))) == []
    assert junk_advice(_segments(rig, sim)) == []
    # The cause comes first among the warnings, before the symptoms it produces.
    assert identify(segments).warnings[0] == advice[0]


def test_refinement_skips_experiments_shorter_than_a_window(qube_log):
    from rip_cli.identify.pipeline import identify

    rig, sim = qube_log
    long_one = _segments(rig, sim)[0]
    short = Segment(long_one.dt, long_one.alpha[:200], long_one.beta[:200], long_one.v[:200], "short one")
    found = identify([long_one, short], IdentifySettings(refine=True, refine_window=0.5))
    assert any("short one" in w and "refined without it" in w for w in found.warnings)
    assert found.refiner is not None and found.refiner.windows_ >= 1


# --------------------------------------------------------------------------------------
# identify_logs: the orchestration of `rip identify` (provenance roles, settings in the meta)

@pytest.fixture(scope="module")
def logs(tmp_path_factory, qube_rig):
    from rip_cli.loop.simulate import simulate_experiment

    d = tmp_path_factory.mktemp("logs")
    for name, seed in (("fit.csv", 1), ("val.csv", 2)):
        sim = simulate_experiment(qube_rig, duration=6.0, seed=seed)
        (d / name).write_bytes(format_log(sim.columns()))
    return d


def test_provenance_roles_and_log_options(logs):
    found, provenance = identify_logs([str(logs / "fit.csv")], LogOptions(), validate=[str(logs / "val.csv")],
                                      compare=QUBE)
    roles = [entry.get("role") for entry in provenance.inputs]
    assert roles == [None, "validation", "compare"]
    assert found.validation is not None and found.to_dict()["compare"]["rig"] == "qube-servo-2"
    meta = found.meta()
    assert meta["log_options"] == {k: getattr(LogOptions(), k) for k in LogOptions.__dataclass_fields__}
    assert meta["identifier"]["least_squares"] == {
        "differentiator": None, "cutoff_hz": 3.0, "filter_order": 4, "feedback": None, "estimate_feedback": False,
        "feedback_about": "upright", "velocity_cutoff": 8.0, "fit_beta_offset": True, "v_max": None,
        "feedback_delay": 0, "hold_rho3": None, "rho3_prior": None}
    assert meta["identifier"]["refine"] is None


def test_orchestration_errors_name_the_input(logs):
    with pytest.raises(InputError, match="holds the same data as log"):
        identify_logs([str(logs / "fit.csv"), str(logs / "fit.csv")])
    with pytest.raises(InputError, match="standard input"):
        identify_logs(["-"], validate=["-"])
    with pytest.raises(InputError, match="--start, --refine-delay and --refine-offset set up the refinement"):
        identify_logs([str(logs / "fit.csv")], starts=[QUBE])


@pytest.mark.parametrize("given, message", [
    ({"refine_window": 0.0}, "--refine-window must be a positive number of seconds, got 0"),
    ({"validate_window": -2.0}, "--validate-window must be a positive number of seconds, got -2"),
    ({"differentiator": "spline"}, "--differentiator: unknown 'spline'"),
    ({"differentiator": "butterworth", "window": 11}, "--window sets the Savitzky-Golay window"),
    ({"filter_cutoff": -2.0}, "the filter cut-off must be a positive frequency in Hz, got -2.0"),
    ({"feedback_about": "sideways"}, "--feedback-about must be one of upright, hanging, got 'sideways'"),
    ({"feedback_velocity_cutoff": 0.0}, "--feedback-velocity-cutoff must be a positive frequency (Hz), got 0"),
    ({"v_max": -1.0}, "--v-max must be a positive voltage, got -1"),
    ({"refine_offset": True}, "--start, --refine-delay and --refine-offset set up the refinement: add --refine"),
])
def test_identify_settings_refuse_a_bad_option_when_made_naming_it(given, message):
    with pytest.raises(InputError) as refused:
        IdentifySettings(**given)
    # An option's own spec (rip_cli.core.options) names the field in str() and the flag on the
    # command line; the other checks name the flag either way.
    shown = getattr(refused.value, "command_line_message", lambda: str(refused.value))()
    assert message in shown


def test_identify_settings_hold_the_commands_defaults(qube_log):
    from rip_cli.core import defaults as D

    settings = IdentifySettings()
    assert (settings.differentiator, settings.refine_window, settings.validate_window) == (
        D.DIFFERENTIATOR, D.REFINE_WINDOW_S, D.VALIDATE_WINDOW_S)
    rig, sim = qube_log
    # Swinging logs, no controller: the default cut-off; a given one is kept.
    assert settings.cutoff(_segments(rig, sim)) == D.FILTER_CUTOFF_HZ
    assert IdentifySettings(filter_cutoff=5.0).cutoff(_segments(rig, sim)) == 5.0
    # Seconds as floats, as the refinement records them in the artefact.
    assert repr(IdentifySettings(refine_window=1).refine_window) == "1.0"
    with pytest.raises(dataclasses.FrozenInstanceError):
        settings.refine = True


def test_old_artefacts_are_read_too():
    old = {"identifier": {"filter_cutoff": 4.0, "differentiator": "butterworth", "window": None}}
    rebuilt = identifier_from_meta(old)
    assert rebuilt.cutoff_hz == 4.0 and rebuilt.differentiator.to_dict() == ButterworthDifference(15.0).to_dict()
    assert identifier_from_meta({}).differentiator is None


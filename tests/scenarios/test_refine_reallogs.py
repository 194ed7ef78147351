"""The refinement on logs that break its assumptions: a controller on the motor (known or left
unmodelled), Coulomb friction, dropped samples, a pendulum zero offset; against a brute-force
output-error fit of the same model; and no traceback on pathological input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rip_cli.core.errors import EstimationError
from rip_cli.identify import prediction, refine
from rip_cli.identify.logs import Segment
from rip_cli.loop import integrate, simulate
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.rig import Sensors
from tests.conftest import QUBE, run_rip

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow

#: An arm loop about the hanging rest, as in the lab's experiments (u = v - K (x - x_hang)).
K_HANG = [1.5, 0.0, 0.08, 0.0]
STEP = 2 * math.pi / 2048


def rig_125(qube_rig):
    """The QUBE sampled at 125 Hz, as in the lab's data set (tests/reallogs.py)."""
    return dataclasses.replace(qube_rig, sensors=Sensors(0.008, 2048, 2048))


def real_log(rig, duration, seed, K=None, coulomb=0.0, offset=0.0, name="log.csv"):
    """A log the model of (9-6)/(9-7) does not fully explain, simulated here on purpose
    (independently of rip's own simulator of these effects).

    A random-binary excitation ``v`` (the logged column), a start mid-swing, and
    optionally: a controller ``v - K (x_hat - x_hang)`` acting on the motor from the
    quantized readings and first-difference velocities (only ``v`` is logged); Coulomb
    friction on the arm worth ``coulomb`` volts; a pendulum encoder zeroed ``offset``
    rad off (true beta = logged beta + offset). 10 RK4 substeps per sample.
    """
    dt = rig.sensors.sample_time
    substeps = 10
    h = dt / substeps
    n = simulate.n_samples(duration, dt)
    v = simulate.excitation("prbs", n, dt, 3.0, seed=seed, band=(0.5, 4.0))
    r = tuple(rig.plant.rho())
    rng = np.random.default_rng(seed)
    x = (0.0, math.pi + rng.uniform(-1, 1), 0.0, rng.uniform(-3, 3))
    fb = None if K is None else LinearLaw.from_feedback(K=K, about="hanging")
    states = np.empty((n, 4))
    last, rate = None, np.zeros(2)
    for k in range(n):
        states[k] = x
        reading = np.round(np.array(x[:2]) / STEP) * STEP
        if last is not None:
            rate = (reading - last) / dt
        last = reading
        u = v[k] if fb is None else float(fb.applied(v[k], np.concatenate([reading, rate])))
        for _ in range(substeps):
            x = integrate.rk4_step(r, *x, u - coulomb * math.tanh(x[2] / 0.05), h, math.sin, math.cos)
    angles = np.round(states[:, :2] / STEP) * STEP
    return Segment(dt, angles[:, 0], angles[:, 1] - offset, v, name)


def start_of(true):
    return true * (1 + 0.05 * np.array([1, -1, 1, -1, 1, -1, 1]))


def test_known_feedback_recovers_rho_within_half_a_percent(qube_rig):
    rig = rig_125(qube_rig)
    true = rig.plant.rho()
    logs = [real_log(rig, 4.0, seed, K=K_HANG, name=f"run{seed}.csv") for seed in range(3)]
    # The controller differenced its readings without a filter (an infinite cut-off).
    fit = refine.OutputErrorRefiner(feedback=LinearLaw.from_feedback(K=K_HANG, about="hanging"),
                                    velocity_cutoff=math.inf).fit(logs, start_of(true))
    assert fit.converged_, fit.verdict_
    error = fit.rho_ / true - 1
    # The voltage the motor saw is known from the logged readings. Measured: rho5 0.36 %
    # (2.7 standard errors), the others within 0.07 % (rho1 0.03 %, 0.33 % when the
    # feedback acted on the simulated state instead).
    assert np.all(np.abs(error) < 0.005), error
    assert fit.to_dict()["feedback"]["about"] == "hanging"
    # Told nothing of the controller, the same fit is far off.
    blind = refine.OutputErrorRefiner().fit(logs, start_of(true))
    assert np.max(np.abs(blind.rho_ / true - 1)) > 0.2


@pytest.fixture(scope="module")
def unmodelled(qube_rig):
    """Coulomb friction (0.3 V) and a hidden arm controller: training and held-out logs."""
    rig = rig_125(qube_rig)
    train = [real_log(rig, 2.0, seed, K=K_HANG, coulomb=0.3, name=f"train{seed}.csv") for seed in range(2)]
    held = [real_log(rig, 4.0, seed, K=K_HANG, coulomb=0.3, name=f"held{seed}.csv") for seed in (10, 11)]
    return rig.plant.rho(), train, held


def test_refinement_reaches_the_output_error_optimum_of_an_inexact_model(unmodelled):
    """Held-out prediction within 5 % of a brute-force output-error fit of the same seven rho."""
    true, train, held = unmodelled
    fit = refine.OutputErrorRefiner().fit(train, start_of(true))
    assert fit.converged_, fit.verdict_
    ours = prediction.validate(fit.rho_, held, 0.256).pooled_rmse[1]
    # Brute force: SciPy's trust-region least squares with its own finite differences
    # (plain squared error), from the same start and from the rig's nominal rho; the best kept.
    brute = refine.OutputErrorRefiner(solver="scipy", jacobian="2-point-sparse", loss="linear", max_nfev=150)
    brute.fit(train, start_of(true), starts=[("nominal", true)])
    reference = prediction.validate(brute.rho_, held, 0.256).pooled_rmse[1]
    assert ours <= 1.05 * reference, (ours, reference)
    # Our optimum is no worse on the training windows either: the same (plain) cost as the best
    # brute-force start's, to a part in a million (measured: 2e-10 above it).
    assert brute.converged_, brute.verdict_
    assert fit.starts_[0]["cost"] <= (1 + 1e-6) * min(s["cost"] for s in brute.starts_)
    # The model is not exact: neither fit predicts as well as the truth simulated without
    # the controller would suggest; the point is that ours is no worse than brute force.
    assert reference > 0.01


def test_several_starts_keep_the_best(unmodelled):
    true, train, _ = unmodelled
    bad = true * np.array([3.0, 0.5, 0.2, 4.0, 5.0, 0.4, 0.6])
    fit = refine.OutputErrorRefiner(max_nfev=8).fit(train, bad, starts=[("nominal", true)])
    assert [s["name"] for s in fit.starts_] == ["start", "nominal"]
    costs = {s["name"]: s["cost"] for s in fit.starts_}
    assert fit.start_ == min(costs, key=costs.get)
    np.testing.assert_array_equal(fit.rho0_, true if fit.start_ == "nominal" else bad)
    assert not fit.converged_ or fit.start_ == "nominal"


def test_verdict_says_when_the_evaluations_ran_out(unmodelled):
    true, train, _ = unmodelled
    fit = refine.OutputErrorRefiner(max_nfev=2).fit(train, start_of(true))
    assert not fit.converged_
    assert fit.verdict_.startswith("stopped at max evaluations (2)")
    assert any("stopped at max evaluations" in w for w in fit.warnings_)
    assert fit.to_dict()["converged"] is False


def dropped(seg: Segment, at: int, missing: int, name: str) -> Segment:
    """The log with ``missing`` samples gone at ``at``: the time column stays regular, the angles jump."""
    keep = np.r_[0:at, at + missing:len(seg)]
    return Segment(seg.dt, seg.alpha[keep], seg.beta[keep], seg.v[keep], name)


def test_trimming_makes_the_fit_robust_to_windows_a_dropped_sample_ruins(qube_rig):
    rig = rig_125(qube_rig)
    true = rig.plant.rho()
    clean = [real_log(rig, 4.0, seed, name=f"run{seed}.csv") for seed in range(3)]
    ruined = [dropped(seg, 150 + 40 * i, 10, seg.name) for i, seg in enumerate(clean)]
    robust = refine.OutputErrorRefiner().fit(ruined, start_of(true))
    plain = refine.OutputErrorRefiner(trim=False).fit(ruined, start_of(true))
    # Measured: 0.05 % against 20 % (soft-L1 alone: 8 %).
    assert np.max(np.abs(robust.rho_ / true - 1)) < 0.005, robust.rho_ / true - 1
    assert np.max(np.abs(plain.rho_ / true - 1)) > 0.05
    assert len(robust.trimmed_) == 3
    assert sorted(t["segment"] for t in robust.trimmed_) == ["run0.csv", "run1.csv", "run2.csv"]
    assert any("windows fit far worse" in w for w in robust.warnings_)
    assert robust.to_dict()["trimmed_windows"] == robust.trimmed_
    soft = refine.OutputErrorRefiner(loss="soft_l1").fit(ruined, start_of(true))
    assert soft.f_scale_ is not None and robust.f_scale_ is None
    assert np.max(np.abs(soft.rho_ / true - 1)) < 0.005


def test_pendulum_offset_is_recovered_within_a_milliradian(qube_rig):
    rig = rig_125(qube_rig)
    true = rig.plant.rho()
    logs = [real_log(rig, 4.0, seed, offset=0.012, name=f"run{seed}.csv") for seed in range(2)]
    fit = refine.OutputErrorRefiner(fit_beta_offset=True).fit(logs, start_of(true))
    assert abs(fit.beta_offset_ - 0.012) < 1e-3, fit.beta_offset_
    assert 0 < fit.beta_offset_std_ < 1e-3
    assert np.all(np.abs(fit.rho_ / true - 1) < 0.01), fit.rho_ / true - 1
    data = fit.to_dict()
    assert data["beta_offset"] == pytest.approx(fit.beta_offset_)


# --------------------------------------------------------------------------------------
# No traceback


def _log_file(path, seg: Segment):
    t = np.arange(len(seg)) * seg.dt
    np.savetxt(path, np.column_stack([t, seg.alpha, seg.beta, seg.v]), delimiter=",", header="t,alpha,beta,v",
               comments="")
    return str(path)


#: What each pathological input ends in: refused (exit 1: one error line, nothing written) or a
#: model written with the warnings that say what went wrong (exit 0).
PATHOLOGICAL = [("noise", 1), ("huge-jumps", 1), ("filter-cutoff-15", 0), ("absurd-start", 0)]


@pytest.mark.parametrize("case, exit_code", PATHOLOGICAL)
def test_pathological_refinements_end_in_one_error_line_or_warnings(tmp_path, qube_rig, case, exit_code):
    rig = rig_125(qube_rig)
    seg = real_log(rig, 2.0, 1, K=K_HANG, coulomb=0.3)
    rng = np.random.default_rng(0)
    extra = []
    if case == "noise":
        seg = Segment(seg.dt, rng.normal(0, 1, len(seg)), math.pi + rng.normal(0, 1, len(seg)), seg.v, "noise")
    elif case == "huge-jumps":
        alpha = seg.alpha.copy()
        alpha[::37] += 50.0
        seg = Segment(seg.dt, alpha, seg.beta, seg.v * 1e2 / 3, "jumps")
    elif case == "filter-cutoff-15":
        extra = ["--filter-cutoff", "15"]
    else:
        bad_rig = tmp_path / "bad.yaml"
        text = QUBE.read_text().replace("J_M: 4.0e-6", "J_M: 4.0e+2").replace("C0: 1.0e-3", "C0: 1.0e+3")
        bad_rig.write_text(text)
        extra = ["--start", str(bad_rig)]
    log = _log_file(tmp_path / "log.csv", seg)
    out = tmp_path / "rho.npz"
    result = run_rip("identify", log, "--refine", "--refine-delay", "--refine-max-nfev", "12", "-o", str(out), *extra)
    assert "Traceback" not in result.stderr + result.stdout
    assert result.exit_code == exit_code, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("rip: error:")]
    if exit_code == 1:
        assert len(errors) == 1, result.stderr
        assert not out.exists()
    else:
        assert errors == [] and out.exists()
        assert "warning:" in result.stderr


def test_refiner_numeric_failures_are_rip_errors(qube_rig):
    """Straight to the core: a start that overflows every window is an error, not a LinAlgError."""
    rig = rig_125(qube_rig)
    seg = real_log(rig, 2.0, 2)
    absurd = np.array([1e150, 1e-150, 1e150, 1e150, 1e-150, 1e150, 1e-150])
    # An EstimationError (exit 1, one message) naming what the logs fail to determine; a
    # LinAlgError, overflow or a "refined" model out of that start would fail here.
    with pytest.raises(EstimationError, match="rank deficient|not finite|diverge"):
        refine.OutputErrorRefiner(max_nfev=5).fit([seg], absurd)


def test_refine_options_on_the_command_line(tmp_path, qube_rig):
    log = tmp_path / "late.csv"
    assert run_rip("simulate", str(QUBE), "-o", str(log), "--duration", "4", "--input-delay", "1.5",
                   "--quiet").exit_code == 0
    out = tmp_path / "rho.npz"
    result = run_rip("identify", str(log), "--refine", "--refine-delay", "--start", str(QUBE), "-o", str(out), "--json")
    assert result.exit_code == 0, result.stderr
    data = result.json()
    assert abs(data["delay"]["samples"] - 1.5) < 0.1
    assert data["refine"]["converged"] is True and data["refine"]["verdict"].startswith("converged")
    assert [s["name"] for s in data["refine"]["starts"]][0] == "start"
    arrays = np.load(out, allow_pickle=False)
    assert abs(float(arrays["delay"]) - 1.5) < 0.1 and 0 < float(arrays["delay_std"]) < 0.1
    # Refinement settings without --refine are a usage mistake, said so.
    result = run_rip("identify", str(log), "--refine-delay")
    assert result.exit_code == 1 and "--refine" in result.stderr


def test_known_lqr_through_the_controllers_velocity_filter_and_a_fractional_delay(qube_rig):
    """The lab's controller (a hanging LQR with velocity gains, velocities filtered at
    8 Hz by rip's own loop) and 1.5 samples of delay: the refinement drives the model with
    the voltage the controller computed from the logged readings, and recovers rho within
    0.5 % and the delay within 0.1 sample. (With the feedback on the simulated state, the
    filter's lag went missing: rho5 came out 20 % low and the delay 1.81.)"""
    from rip_cli.identify.logs import read_log
    from rip_cli.identify.pipeline import IdentifySettings, identify
    from tests.reallogs import at_rate, experiments, hanging_lqr, log_bytes

    rig = at_rate(qube_rig)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    segments = read_log(log_bytes(experiments(rig, 6, hidden=hidden, input_delay=1.5, seed0=90)), "log lqr.csv")
    found = identify(segments, IdentifySettings(v_max=10.0, refine=True, refine_delay=True), controller=hidden)
    assert found.refiner.converged_, found.refiner.verdict_
    error = found.rho / rig.plant.rho() - 1
    assert np.all(np.abs(error) < 0.005), error
    assert abs(found.refiner.delay_ - 1.5) < 0.1, found.refiner.delay_

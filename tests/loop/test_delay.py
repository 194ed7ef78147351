"""Fractional input delay: the integrators, `rip simulate --input-delay`, and its estimate by the refinement."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from rip_cli.identify import prediction, refine
from rip_cli.identify.logs import Segment
from rip_cli.loop import integrate, simulate
from rip_cli.loop.closed_loop import ClosedLoop, open_loop
from rip_cli.loop.feedback import ExcitedFeedback
from rip_cli.loop.law import LinearLaw
from tests.conftest import QUBE, run_rip


def _rho(qube_rig):
    return qube_rig.plant.rho()


def test_substep_weights_known_answers():
    np.testing.assert_allclose(integrate.substep_weights(0.5, 4), [1, 1, 0, 0])
    np.testing.assert_allclose(integrate.substep_weights(0.3, 4), [1, 0.2, 0, 0])
    np.testing.assert_allclose(integrate.substep_weights(0.0, 3), [0, 0, 0])
    w = integrate.substep_weights(np.array([0.0, 0.75]), 2)
    assert w.shape == (2, 2)
    np.testing.assert_allclose(w, [[0, 1], [0, 0.5]])
    assert integrate.split_delay(1.5)[0] == 1 and integrate.split_delay(1.5)[1] == pytest.approx(0.5)
    assert integrate.split_delay(2.0)[0] == 2 and integrate.split_delay(2.0)[1] == 0


def test_half_sample_delay_equals_the_command_sequence_at_twice_the_rate(qube_rig):
    """Delay 0.5 with 2 substeps is exactly the log at dt/2 with every command held one half-step late."""
    rho = _rho(qube_rig)
    dt, n = 0.002, 400
    v = simulate.excitation("multisine", n, dt, 4.0, seed=2)
    x0 = [0.0, math.pi - 0.4, 0.0, 0.0]
    ours = open_loop(rho, x0, v, dt, 2, delay=0.5, history=[0.7])
    fine = np.concatenate([[0.7], np.repeat(v, 2)[:-1]])
    ref = open_loop(rho, x0, fine, dt / 2, 1)[::2]
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
    # ... and differs from no delay by far more than that.
    assert np.max(np.abs(open_loop(rho, x0, v, dt, 2) - ours)) > 1e-3


def test_batch_delay_and_history_match_the_single_plant_integrator(qube_rig):
    rho = _rho(qube_rig)
    dt, n = 0.002, 300
    v = simulate.excitation("prbs", n, dt, 3.0, seed=1)
    x0 = np.array([[0.0, math.pi - 0.2, 0.0, 0.0], [0.1, math.pi + 0.3, 1.0, -2.0], [0.0, 3.0, 0.0, 0.5]])
    delays = np.array([0.0, 1.25, 2.5])
    history = np.array([0.4, -0.3, 0.9])  # c[-3], c[-2], c[-1]
    batch = open_loop(rho, x0, v, dt, 4, delay=delays, history=history)
    for i, d in enumerate(delays):
        whole, frac = integrate.split_delay(d)
        seen = np.concatenate([history, v])[3 - whole:3 - whole + n]
        before = np.concatenate([history, v])[2 - whole]
        ref = open_loop(rho, x0[i], seen, dt, 4, delay=frac, history=[before])
        np.testing.assert_allclose(batch[:, i], ref, rtol=0, atol=1e-10)
    # A scalar delay shared by the batch takes the same path as the array.
    shared = open_loop(rho, x0, v, dt, 4, delay=1.25, history=history)
    np.testing.assert_allclose(shared[:, 1], batch[:, 1], rtol=0, atol=1e-13)


def test_feedback_acts_on_the_simulated_state(qube_rig):
    rho = _rho(qube_rig)
    dt, n = 0.002, 250
    v = simulate.excitation("multisine", n, dt, 2.0, seed=3)
    fb = LinearLaw.from_feedback(K=[-2.0, 1.0, -0.3, 0.1], about="hanging", v0=0.2)
    x0 = np.array([0.05, math.pi + 0.4, 0.0, 0.0])
    batch = ClosedLoop.ideal(dt, ExcitedFeedback(v, fb, reads="state"), substeps=2).run(rho, x0[None], n).states()[:, 0]
    x = x0.copy()
    ref = [x.copy()]
    for k in range(n):
        u = fb.applied(v[k], x)
        x = open_loop(rho, x, [u], dt, 2)[-1]
        ref.append(x.copy())
    np.testing.assert_allclose(batch, np.array(ref), rtol=0, atol=1e-10)


def test_simulate_input_delay_option_writes_a_delayed_log(tmp_path):
    plain, late = tmp_path / "plain.csv", tmp_path / "late.csv"
    base = ["simulate", str(QUBE), "--duration", "1", "--json"]
    assert run_rip(*base, "-o", str(plain)).exit_code == 0
    result = run_rip(*base, "-o", str(late), "--input-delay", "1.5")
    assert result.exit_code == 0, result.stderr
    a = np.loadtxt(plain, delimiter=",", skiprows=1)
    b = np.loadtxt(late, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(a[:, 3], b[:, 3])  # the logged command is the same
    assert np.max(np.abs(a[:, 1] - b[:, 1])) > 1e-3  # the arm moves later
    for bad in ("-1", "nan", "1e9"):
        result = run_rip(*base, "-o", str(tmp_path / "x.csv"), "--input-delay", bad)
        assert result.exit_code == 1 and "--input-delay" in result.stderr and "Traceback" not in result.stderr
        assert not (tmp_path / "x.csv").exists()


@pytest.fixture(scope="module")
def delayed_log(qube_rig):
    """4 s of the QUBE with 1.3 samples of input delay, simulated with 10 substeps (the switch exact)."""
    dt = qube_rig.sensors.sample_time
    n = simulate.n_samples(4.0, dt)
    v = simulate.excitation("chirp", n, dt, 3.0, band=(0.3, 3.0))
    sim = simulate.simulate_rig(qube_rig, 4.0, v=v, substeps=10, input_delay=1.3)
    return [Segment(dt, sim.alpha, sim.beta, sim.v, "delayed.csv")]


@pytest.mark.slow
def test_refinement_recovers_a_fractional_delay(qube_rig, delayed_log):
    true = _rho(qube_rig)
    start = true * (1 + 0.05 * np.array([1, -1, 1, -1, 1, -1, 1]))
    fit = refine.OutputErrorRefiner(fit_delay=True).fit(delayed_log, start)
    assert fit.converged_, fit.verdict_
    assert abs(fit.delay_ - 1.3) < 0.1, fit.delay_
    assert 0 < fit.delay_std_ < 0.05
    assert abs(fit.delay_ - 1.3) < 6 * fit.delay_std_
    assert np.all(np.abs(fit.rho_ / true - 1) < 0.01), fit.rho_ / true - 1
    data = fit.to_dict()
    assert data["delay"] == pytest.approx(fit.delay_) and data["delay_fitted"] is True
    # Without the delay the same log fits worse (measured 2.4 times the arm error) and
    # rho absorbs the delay.
    blind = refine.OutputErrorRefiner().fit(delayed_log, start)
    assert blind.fit_after_["alpha_rmse"] > 2 * fit.fit_after_["alpha_rmse"]
    assert np.max(np.abs(blind.rho_ / true - 1)) > 3 * np.max(np.abs(fit.rho_ / true - 1))


def test_validation_with_the_delay_scores_the_delayed_log_better(qube_rig, delayed_log):
    true = _rho(qube_rig)
    with_delay = prediction.validate(true, delayed_log, 0.5, delay=1.3)
    without = prediction.validate(true, delayed_log, 0.5)
    assert with_delay.pooled_rmse[0] < 0.5 * without.pooled_rmse[0]


# --------------------------------------------------------------------------------------
# The sampled linear model with a fractional delay


def test_split_hold_sums_to_the_zero_order_hold_and_reduces_to_whole_delays(qube_rig):
    from rip_cli.plant import linearize

    A, B = linearize.state_matrices(_rho(qube_rig))
    dt = 0.008
    Ad, Bd = linearize.zoh(A, B, dt)
    B_new, B_old = linearize.split_hold(A, B, dt, 0.3)
    np.testing.assert_allclose(B_new + B_old, Bd, rtol=1e-10, atol=1e-14)
    for whole in (0, 2):
        np.testing.assert_array_equal(linearize.fractional_delay(A, B, dt, whole)[0],
                                      linearize.augment_delay(Ad, Bd, whole)[0])
    Ad_aug, Bd_aug = linearize.discretize(A, B, dt, delay=1.5)
    assert Ad_aug.shape == (6, 6) and Bd_aug.shape == (6, 1)
    assert linearize.discretize(A, B, dt, delay=2)[0].shape == (6, 6)  # ceil(delay) extra states, 1.5 or 2
    model = linearize.linearize(_rho(qube_rig), dt=dt, delay=1.5)
    assert model.delay == 1.5 and model.augmented[0].shape == (6, 6)
    assert model.arrays()["delay"] == 1.5
    with pytest.raises(Exception, match="input delay"):
        linearize.linearize(_rho(qube_rig), dt=dt, delay=-0.5)


@pytest.mark.parametrize("delay", [0.4, 1.5, 2.75])
def test_fractional_delay_model_matches_the_simulated_plant_near_the_upright(qube_rig, delay):
    """Small inputs about the upright: the sampled model with delay states tracks the nonlinear
    simulation with the same delay (20 substeps: the switch on a substep boundary)."""
    from rip_cli.plant import linearize

    rho = _rho(qube_rig)
    dt, n = 0.002, 60
    A, B = linearize.state_matrices(rho)
    Ad_aug, Bd_aug = linearize.discretize(A, B, dt, delay=delay)
    u = 1e-4 * np.sin(np.arange(n) * 0.7)
    depth = Ad_aug.shape[0] - 4
    z = np.zeros(Ad_aug.shape[0])
    zs = [z]
    for k in range(n):
        z = Ad_aug @ z + Bd_aug[:, 0] * u[k]
        zs.append(z)
    linear = np.array(zs)[:, :4]
    sim = open_loop(rho, np.zeros((1, 4)), u, dt, 20, delay=delay, history=np.zeros(depth + 1))[:, 0]
    scale = np.max(np.abs(sim), axis=0)
    assert np.all(scale > 0)
    # Linearization error at these amplitudes is ~1e-8 of the motion; RK4 at 20 substeps less.
    np.testing.assert_allclose(linear / scale, sim / scale, rtol=0, atol=1e-6)
    # A model that ignores the fraction misses by far more.
    whole = linearize.discretize(A, B, dt, delay=int(round(delay)))
    zz = np.zeros(whole[0].shape[0])
    errs = []
    for k in range(n):
        zz = whole[0] @ zz + whole[1][:, 0] * u[k]
        errs.append(np.max(np.abs(zz[:4] - sim[k + 1]) / scale))
    assert max(errs) > 1e-3


# --------------------------------------------------------------------------------------
# The closed loop (loop.py), verify and simulate with a fractional delay


def test_closed_loop_fractional_delay_is_continuous_and_between_the_whole_ones(qube_rig):
    from rip_cli.loop.closed_loop import ClosedLoop

    K = np.array([[-2.0, 30.0, -1.5, 2.5]])
    x0 = np.array([[0.0, 0.1, 0.0, 0.0]])

    def run(delay):
        loop = ClosedLoop.from_rig(qube_rig, K, quantized=False, substeps=10, input_delay=delay)
        return loop, loop.run(qube_rig.plant.rho(), x0, 300).x[:, 0]

    whole_loop, whole = run(1)
    assert whole_loop.delay_fraction == 0 and whole_loop.input_delay == 1
    # The same loop as the rig's own whole delay, bit for bit.
    rig1 = dataclasses.replace(qube_rig, actuator=dataclasses.replace(qube_rig.actuator, delay=1))
    same = ClosedLoop.from_rig(rig1, K, quantized=False, substeps=10).run(qube_rig.plant.rho(), x0, 300).x[:, 0]
    np.testing.assert_array_equal(whole, same)
    almost_loop, almost = run(0.9999)
    assert almost_loop.delay == 0 and almost_loop.settings()["delay"] == pytest.approx(0.9999)
    assert np.max(np.abs(almost - whole)) < 1e-3 * np.max(np.abs(whole))
    _, none = run(0)
    _, half = run(0.5)
    assert np.max(np.abs(half - none)) > 1e-4 and np.max(np.abs(half - whole)) > 1e-4


def test_simulate_and_verify_take_a_fractional_delay(tmp_path, qube_rig):
    from rip_cli.artefacts.store import save_artefact

    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": np.array([[-2.0, 30.0, -1.5, 2.5]]), "dt": np.array(0.002)}, {})
    log = tmp_path / "loop.csv"
    result = run_rip("simulate", str(QUBE), "-o", str(log), "--gains", str(gains), "--duration", "1",
                     "--x0", "0,0.1,0,0", "--input-delay", "1.5", "--json")
    assert result.exit_code == 0, result.stderr
    rho = tmp_path / "rho.npz"
    save_artefact(rho, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-12,
                                     "delay": np.array(1.5), "delay_std": np.array(0.01)}, {})
    result = run_rip("verify", str(gains), "--rig", str(QUBE), "--model", str(rho), "--json", "--duration", "4")
    assert result.exit_code in (0, 3), result.stderr
    data = result.json()
    assert any("input delay identified" in w for w in data["warnings"])
    stability = next(c for c in data["checks"] if c["name"] == "discrete_stability")
    assert "delay 1.5" in json.dumps(stability)
    # linearize takes the identified delay into its sampled model.
    result = run_rip("linearize", str(rho), "--dt", "0.002", "-o", str(tmp_path / "lin.npz"), "--json")
    assert result.exit_code == 0, result.stderr
    assert result.json()["discrete"]["delay"] == 1.5
    assert np.load(tmp_path / "lin.npz")["Ad_aug"].shape == (6, 6)


def test_the_amplifier_clamps_what_the_inner_loop_adds(qube_rig):
    rho = _rho(qube_rig)
    dt, n = 0.002, 200
    v = np.full(n, 6.0)
    fb = LinearLaw.from_feedback(K=[-20.0, 0.0, 0.0, 0.0], about="hanging")  # pushes the command far beyond 10 V
    x0 = np.array([[0.5, math.pi, 0.0, 0.0]])
    clamped = ClosedLoop.ideal(dt, ExcitedFeedback(v, fb, reads="state"), v_max=10.0, substeps=2).run(
        rho, x0, n).states()[:, 0]
    ref = [x0[0].copy()]
    x = x0[0].copy()
    for k in range(n):
        x = open_loop(rho, x, [float(np.clip(fb.applied(v[k], x), -10, 10))], dt, 2)[-1]
        ref.append(x.copy())
    np.testing.assert_allclose(clamped, np.array(ref), rtol=0, atol=1e-10)
    free = ClosedLoop.ideal(dt, ExcitedFeedback(v, fb, reads="state"), substeps=2).run(rho, x0, n).states()[:, 0]
    assert np.max(np.abs(free - clamped)) > 1e-2


def _half_step_loop_poles(A, B, K, dt):
    """Poles of ``u = -K x`` sampled at ``dt`` with 1.5 samples of input delay, built
    independently of rip's split hold: SciPy's ZOH at ``dt / 2``, where 1.5 samples are 3
    whole half-steps. State ``[x, u[k-2], u[k-1]]``: over sample k the motor sees
    ``u[k-2]`` for the first half, ``u[k-1]`` for the second."""
    from scipy.signal import cont2discrete

    Ah, Bh, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), dt / 2, method="zoh")
    M = np.zeros((6, 6))
    M[:4, :4] = Ah @ Ah
    M[:4, 4] = (Ah @ Bh)[:, 0]
    M[:4, 5] = Bh[:, 0]
    M[4, 5] = 1.0
    M[5, :4] = -np.asarray(K).reshape(4)
    return np.linalg.eigvals(M)


@pytest.mark.parametrize("discrete", [True, False])
def test_design_on_a_fractional_delay_checks_the_loop_that_runs(tmp_path, qube_rig, discrete):
    """linearize → design → verify with the identified 1.5 samples: the design's poles
    (4 + 2 delay states) are those of an independent half-rate model of the delayed loop,
    the gains record 1.5, and verify on a rig without that delay says so."""
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.plant.linearize import discretize
    from tests.conftest import numerical_linearization

    rho = tmp_path / "rho.npz"

    save_artefact(rho, "rip.rho/1", {"rho": qube_rig.plant.rho(), "rho_cov": np.eye(7) * 1e-12,
                                     "delay": np.array(1.5), "delay_std": np.array(0.01)}, {})
    lin, gains = tmp_path / "lin.npz", tmp_path / "gains.npz"
    assert run_rip("linearize", rho, "--dt", "0.008", "-o", lin, "-q").exit_code == 0
    result = run_rip("design", lin, "-o", gains, "--json", *(["--discrete"] if discrete else []))
    assert result.exit_code == 0, result.stderr
    data = result.json()
    loop = data if discrete else data["sampled"]
    assert loop["delay"] == 1.5 and len(loop["poles"] if not discrete else data["closed_loop_poles"]) == 6
    ours = np.array([complex(*p) for p in (data["closed_loop_poles"] if discrete else loop["poles"])])
    A, B = numerical_linearization(qube_rig.plant.rho(), np.zeros(4))
    theirs = _half_step_loop_poles(A, B, data["K"], 0.008)
    np.testing.assert_allclose(np.sort_complex(ours), np.sort_complex(theirs), atol=1e-6)
    assert float(np.load(gains)["delay"]) == 1.5
    # The whole-sample loops differ: the fraction is not rounded away.
    for whole in (1, 2):
        Ad, Bd = discretize(A, B, 0.008, whole)
        K = np.concatenate([data["K"], np.zeros(whole)])
        other = np.linalg.eigvals(Ad - Bd @ K[None, :])
        assert abs(np.max(np.abs(other)) - np.max(np.abs(theirs))) > 1e-4
    rig = tmp_path / "rig125.yaml"
    rig.write_text(open(QUBE).read().replace("sample_time: 0.002", "sample_time: 0.008"))
    result = run_rip("verify", gains, "--rig", rig, "--json", "--duration", "5")
    assert result.exit_code in (0, 3), result.stderr
    # (A continuous design names no sample time or delay to compare.)
    assert any("designed for an input delay of 1.5 sample(s)" in w for w in result.json()["warnings"]) == discrete
    result = run_rip("verify", gains, "--rig", rig, "--model", rho, "--json", "--duration", "5")
    assert result.exit_code == 0, result.stderr
    assert not any("designed for an input delay" in w for w in result.json()["warnings"])

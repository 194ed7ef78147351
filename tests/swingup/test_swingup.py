"""Swing-up and catch: the controller, its design, verification from hanging, CLI.

Runs are nominal-plant runs of 12-15 s; the Monte Carlo figures of the README's "done
when" are measured by bench/bench_swingup.py and the README walk-through, not here.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.control.design import design_for
from rip_cli.core.errors import InputError
from rip_cli.loop.closed_loop import ClosedLoop
from rip_cli.loop.swingup_law import (
    BALANCE,
    SWING,
    SwingUpController,
    SwingUpParams,
    energy,
    load_swingup,
)
from rip_cli.plant.linearize import linearize
from rip_cli.plant.model import accelerations
from rip_cli.plant.rig import rig_from_dict
from rip_cli.swingup.checks import (
    HANGING,
    SwingUpLimits,
    catch_region_states,
    hanging_states,
    hold_region,
)
from rip_cli.swingup.design import (
    swingup_for,
)
from rip_cli.swingup.verify import (
    verify_swingup,
)
from tests.conftest import QUBE, SRV02

#: Long (swing-ups, Monte Carlo, clusters, real-log refinements): left out of the fast subset.
pytestmark = pytest.mark.slow


def balance_gain(rig):
    model = linearize(rig.plant.rho(), dt=rig.sensors.sample_time, delay=rig.actuator.delay, notes=[])
    return design_for(model).K


def design(rig, **overrides):
    """The balance gain and the swing-up for ``rig``, designed once per rig and overrides."""
    return _design(rig, tuple(sorted(overrides.items())))


@functools.lru_cache(maxsize=None)
def _design(rig, overrides):
    K = balance_gain(rig)
    return K, swingup_for(K, rig.plant.rho(), rig, **dict(overrides))


def rig_variant(path, scale=None, **actuator):
    """The rig at ``path`` with plant parameters multiplied by ``scale`` and actuator keys replaced."""
    doc = yaml.safe_load(open(path))
    for key, factor in (scale or {}).items():
        doc["plant"][key] *= factor
    doc["actuator"].update(actuator)
    return rig_from_dict(doc, source=f"{path} (variant)")


# --------------------------------------------------------------------------------------
# The physics the controller rests on


def test_energy_is_zero_upright_and_minus_two_rho7_hanging(qube_rig):
    rho = qube_rig.plant.rho()
    assert energy(rho, 0.0, 0.0) == 0.0
    assert energy(rho, math.pi, 0.0) == pytest.approx(-2 * rho[6])
    # Conserved by the frictionless pendulum on an arm that cannot move (rho1 -> infinity
    # locks the arm in (9-6); rho5 = 0 removes the friction of (9-7)).
    from rip_cli.loop.closed_loop import open_loop

    r = rho.copy()
    r[0], r[4] = 1e9, 0.0
    traj = open_loop(r, np.array([[0.0, 2.0, 0.0, 1.0]]), np.zeros(2000), 1e-3, 2)
    e = energy(r, traj[:, 0, 1], traj[:, 0, 3])
    assert np.ptp(e) < 1e-6 * np.abs(e).max()


def voltage_for_acceleration(r, beta, alpha_dot, beta_dot, accel):
    """Voltage that gives the arm the acceleration ``accel`` by (9-6) with (9-7) substituted.

    The oracle of the swing-up's pump, which writes the same voltage as ``v0 + gain a``.

    Parameters
    ----------
    r : sequence of 7 floats or arrays, rho1…rho7
    beta, alpha_dot, beta_dot, accel : arrays (n_plants,) [rad, rad/s, rad/s, rad/s²]

    Returns
    -------
    ndarray (n_plants,) [V], before any clamp.
    """
    r1, r2, r3, r4, r5, r6, r7 = r
    s, c = np.sin(beta), np.cos(beta)
    sc = s * c
    # beta_ddot from (9-7) with alpha_ddot = accel; then (9-6) solved for v.
    beta_ddot = r7 * s + r2 * c * accel + r3 * alpha_dot * alpha_dot * sc - r5 * beta_dot
    return ((r1 + r3 * s * s) * accel - r2 * c * beta_ddot + r4 * alpha_dot
            + 2.0 * r3 * alpha_dot * beta_dot * sc + r2 * beta_dot * beta_dot * s) / r6


@settings(max_examples=60, deadline=None)
@given(
    beta=st.floats(-math.pi, math.pi), alpha_dot=st.floats(-10, 10), beta_dot=st.floats(-25, 25),
    accel=st.floats(-100, 100),
)
def test_voltage_for_acceleration_inverts_the_arm_equation(beta, alpha_dot, beta_dot, accel):
    """(9-6) with (9-7) substituted: the model driven by that voltage has exactly that arm acceleration."""
    from rip_cli.plant.rig import load_rig

    rho = load_rig(SRV02).plant.rho()
    v = voltage_for_acceleration(tuple(rho), np.array([beta]), np.array([alpha_dot]), np.array([beta_dot]),
                                 np.array([accel]))
    got = accelerations(rho, np.array([0.0, beta, alpha_dot, beta_dot]), v[0])
    assert got[0] == pytest.approx(accel, rel=1e-9, abs=1e-9)


# --------------------------------------------------------------------------------------
# The controller protocol, vectorised


def test_the_pump_compensates_friction_only_while_adding_energy(qube_rig):
    from rip_cli.loop.swingup_law import TRIM_COS

    K, d = design(qube_rig)
    p = dataclasses.replace(d.params, arm_kp=0.0, arm_kd=0.0, max_accel=1e3, v_max=math.inf)
    rho = d.rho
    c = SwingUpController(K, p, rho, dt=d.dt, delay=d.delay)
    r1, r2, r3, r4, r5, r6, r7 = rho
    # Near the top (inside the trim region, where the energy is trusted), the arm still
    # and centred, the pendulum moving: once short of the target energy, once over it.
    beta = 0.3
    assert math.cos(beta) > TRIM_COS
    for beta_dot, adding in ((2.0, True), (25.0, False)):
        x = np.array([[0.0, beta, 0.0, beta_dot]])
        e = float(energy(rho, beta, beta_dot))
        error = p.energy_target - e
        assert (error > 0) == adding
        lever = beta_dot * math.cos(beta)
        accel = p.energy_gain * error * math.copysign(1.0, lever) + ((r5 / r2) * lever if adding else 0.0)
        expected = voltage_for_acceleration(rho, beta, 0.0, beta_dot, accel)
        assert c.swing_voltage(x)[0] == pytest.approx(expected, rel=1e-12)


def test_kick_from_exact_rest_and_modes_per_plant(qube_rig):
    K, d = design(qube_rig)
    c = SwingUpController(K, d.params, d.rho, dt=d.dt, delay=d.delay)
    p = d.params
    assert 0.1 < p.catch_angle
    x_hat = np.array([
        [0.0, -math.pi, 0.0, 0.0],                     # hanging at rest: kick
        [0.0, 0.1, 0.0, 0.0],                          # near upright at rest: catch
        [0.0, 0.5 * (p.catch_angle + p.fall_angle), 0.0, 0.0],  # between: hysteresis
        [0.0, 1.2 * p.fall_angle, 0.0, 0.0],           # fallen
    ])
    first = c.initial_mode(x_hat)
    assert first.dtype == np.int8 and first.tolist() == [SWING, BALANCE, SWING, SWING]
    u, mode = c.command(0, x_hat, np.array([SWING, SWING, BALANCE, BALANCE], dtype=np.int8))
    assert mode.tolist() == [SWING, BALANCE, BALANCE, SWING]
    assert u[0] > 0  # sign(0) = +1: the kick
    assert u[1] == pytest.approx(-(K @ x_hat[1])[0])
    # Vectorised = one plant at a time.
    for i in range(4):
        ui, mi = c.command(0, x_hat[i:i + 1], np.array([[SWING, SWING, BALANCE, BALANCE][i]], dtype=np.int8))
        assert ui[0] == u[i] and mi[0] == mode[i]


def test_batch_equals_single_runs(qube_rig):
    """Mode switching per plant inside the batch: each plant runs as it would alone."""
    K, d = design(qube_rig)
    loop = ClosedLoop.from_rig(qube_rig, SwingUpController(K, d.params, d.rho, dt=d.dt, delay=d.delay))
    rho = np.array([qube_rig.plant.rho() * f for f in (1.0, 0.97, 1.03)])
    x0 = hanging_states(3, np.random.default_rng(3))
    batch = loop.run(rho, x0, 3000)
    assert batch.mode.shape == (3000, 3) and batch.mode.dtype == np.int8
    for i in range(3):
        single = loop.run(rho[i], x0[i], 3000)
        np.testing.assert_array_equal(single.mode[:, 0], batch.mode[:, i])
        np.testing.assert_array_equal(single.x[:, 0], batch.x[:, i])


# --------------------------------------------------------------------------------------
# Succeeds: shipped rigs, perturbed rigs, from rest and near it


@pytest.mark.parametrize("path", [QUBE, SRV02], ids=["qube", "srv02"])
def test_swing_up_on_the_shipped_rigs(path):
    from rip_cli.plant.rig import load_rig

    rig = load_rig(path)
    K, d = design(rig)
    x0 = np.vstack([HANGING, hanging_states(3, np.random.default_rng(7))])
    result = verify_swingup(K, d.params, d.rho, rig, x0=x0)
    assert result.passed, result.failed
    for run in result.to_dict()["nominal"]:
        assert run["catch_time"] < 10.0 and run["attempts"] == 1
        assert run["max_abs_alpha"] < d.params.arm_limit
    # The trace ends balanced, in mode 1, with beta wrapped near 0.
    assert np.all(result.mode[-1] == BALANCE)
    beta = np.remainder(result.x[-1, :, 1] + np.pi, 2 * np.pi) - np.pi
    assert np.all(np.abs(beta) < 0.05)


PERTURBED = [
    {"m1": 1.2, "l1": 1.2, "J0": 0.8, "C1": 1.2},
    {"m1": 0.8, "l1": 0.8, "L0": 1.2, "k": 0.8, "R": 1.2},
    {"J0": 1.2, "J1": 1.2, "C0": 1.2, "k": 1.2, "J_M": 0.8},
]


@pytest.mark.parametrize("scale", PERTURBED, ids=["heavy-long", "light-short", "stiff-motor"])
@pytest.mark.parametrize("path", [QUBE, SRV02], ids=["qube", "srv02"])
def test_swing_up_on_rigs_perturbed_by_20_percent(path, scale):
    rig = rig_variant(path, scale)
    K, d = design(rig)
    x0 = np.vstack([HANGING, hanging_states(2, np.random.default_rng(11))])
    result = verify_swingup(K, d.params, d.rho, rig, x0=x0)
    assert result.passed, (result.failed, result.to_dict()["nominal"])


# --------------------------------------------------------------------------------------
# Fails, and says why


def test_too_low_a_voltage_limit_is_not_caught_and_says_why():
    rig = rig_variant(QUBE, v_max=5.0)
    K, d = design(rig)
    result = verify_swingup(K, d.params, d.rho, rig)
    caught = next(c for c in result.checks if c.name == "caught")
    assert not caught.passed and "energy of the upright" in caught.detail["why"]
    assert "v_max" in caught.detail["why"]


def test_too_tight_an_arm_limit_fails():
    from rip_cli.plant.rig import load_rig

    rig = load_rig(QUBE)
    K, d = design(rig, arm_limit=0.12)
    result = verify_swingup(K, d.params, d.rho, rig)
    assert not result.passed
    assert {"caught", "arm_travel", "catch_region"} & set(result.failed)


def test_the_rig_files_arm_limit_is_the_default_and_the_option_overrides_it():
    rig = rig_variant(QUBE, arm_limit=1.2)
    assert rig.actuator.arm_limit == 1.2 and rig.to_dict()["actuator"]["arm_limit"] == 1.2
    K, d = design(rig)
    assert d.params.arm_limit == 1.2
    assert any("actuator.arm_limit" in note for note in d.notes)
    assert design(rig, arm_limit=0.9)[1].params.arm_limit == 0.9


def sampled_loop_arm(rho, K, dt, delay, x0, n):
    """Known answer of the catch prediction: ``alpha`` at ``k = 0 … n - 1`` of the sampled linear
    loop simulated directly, ``x[k+1] = Ad x[k] + Bd u[k - delay]``, ``u = -K x`` (docs/contract.md,
    "Swing-up and catch"), the commands on their way at ``k = 0`` being ``-K x0``.

    A fractional delay ``d = w + f`` acts through the split hold: over a sample the plant sees
    ``u[k - w - 1]`` for ``f dt`` and ``u[k - w]`` for the rest (the modified z-transform).
    Built from the zero-order hold alone, never from the augmented model under test.
    """
    from rip_cli.plant.linearize import split_hold, state_matrices, zoh

    A, B = state_matrices(rho)
    Ad, Bd = zoh(A, B, dt)
    whole = int(math.floor(delay))
    fraction = delay - whole
    B_new, B_old = split_hold(A, B, dt, fraction) if fraction else (Bd, np.zeros_like(Bd))
    x = np.array(x0, dtype=float)
    history = {k: float(-(K @ x)[0]) for k in range(-whole - 1, 0)}  # u[k] for k < 0: -K x0
    alpha = []
    for k in range(n):
        alpha.append(x[0])
        history[k] = float(-(K @ x)[0])
        x = Ad @ x + B_new[:, 0] * history[k - whole] + B_old[:, 0] * history[k - whole - 1]
    return np.array(alpha)


@pytest.mark.parametrize("delay", [0, 1, 1.5, 2.25])
def test_the_arm_prediction_is_the_sampled_balance_loop(srv02_rig, delay):
    """docs/contract.md, "Swing-up and catch": alpha(t_k) = M[k] @ x at the sample instants of
    the sampled loop with its (whole or fractional) input delay, to 1e-12 rad."""
    from rip_cli.loop.swingup_law import arm_prediction, predicted_arm_peak

    rho = srv02_rig.plant.rho()
    dt = srv02_rig.sensors.sample_time
    K = design_for(linearize(rho, dt=dt, delay=delay, notes=[])).K
    x0 = np.array([0.3, 0.2, -1.0, -2.0])
    # Few instants: every sample over the horizon (0 … 40 dt: 41 rows).
    M = arm_prediction(rho, K, 40 * dt, dt, delay)
    truth = sampled_loop_arm(rho, K, dt, delay, x0, 41)
    assert M.shape == (41, 4)
    np.testing.assert_allclose(M @ x0, truth, rtol=0, atol=1e-12)
    # Many: 31 of the 1501 samples over 3 s, evenly spread by index, the first and last kept.
    M = arm_prediction(rho, K, 1500 * dt, dt, delay, points=31)
    truth = sampled_loop_arm(rho, K, dt, delay, x0, 1501)
    assert M.shape == (31, 4)
    np.testing.assert_allclose(M @ x0, truth[::50], rtol=0, atol=1e-12)
    assert predicted_arm_peak(M, x0[None])[0] == pytest.approx(np.abs(truth[::50]).max(), abs=1e-12)
    # No horizon: the arm's position alone.
    assert predicted_arm_peak(arm_prediction(rho, K, 0.0, dt, delay), x0[None])[0] == 0.3


def test_the_arm_prediction_of_a_delayed_rig_is_not_the_continuous_loops(srv02_rig):
    """With srv02's one sample of delay, the sampled prediction differs from the continuous
    loop's ``c expm((A - B K) t)`` (the catch test before docs/contract.md said "sampled")."""
    from scipy.linalg import expm

    from rip_cli.loop.swingup_law import arm_prediction
    from rip_cli.plant.linearize import state_matrices

    rho = srv02_rig.plant.rho()
    dt, delay = srv02_rig.sensors.sample_time, srv02_rig.actuator.delay
    assert delay == 1
    K = balance_gain(srv02_rig)
    A, B = state_matrices(rho)
    x0 = np.array([0.3, 0.2, -1.0, -2.0])
    n = 400
    continuous = np.array([(expm((A - B @ K) * (k * dt)) @ x0)[0] for k in range(n + 1)])
    sampled = arm_prediction(rho, K, n * dt, dt, delay, points=n + 1) @ x0
    np.testing.assert_allclose(sampled, sampled_loop_arm(rho, K, dt, delay, x0, n + 1), rtol=0, atol=1e-12)
    assert np.abs(sampled - continuous).max() > 5e-4  # 1.04e-3 rad at 0.47 s: 1e11 times the agreement above


def test_the_catch_waits_until_the_balance_loop_keeps_the_arm_inside(qube_rig):
    K, d = design(qube_rig)
    from rip_cli.loop.swingup_law import predicted_arm_peak

    # Near the top and approaching, energy in the band, the arm slow: only where the arm
    # sits (and so where the balance loop will swing it) decides.
    beta = 0.5 * d.params.catch_angle
    speed = math.sqrt(2.0 * (0.5 * d.params.catch_energy - d.rho[6] * (math.cos(beta) - 1.0)))
    states = np.array([[a, beta, 0.0, -speed] for a in np.linspace(-1.5, 1.5, 61)])
    unbounded = SwingUpController(K, dataclasses.replace(d.params, catch_arm=math.inf), d.rho, dt=d.dt, delay=d.delay)
    assert unbounded.catchable(states).all()
    c = SwingUpController(K, d.params, d.rho, dt=d.dt, delay=d.delay)
    # The prediction starts from the state the (lagging) velocities belong to.
    lagged = states - d.params.velocity_lag * np.column_stack([states[:, 2:], np.zeros((61, 2))])
    assert d.params.velocity_lag > 0 and not np.allclose(lagged, states)
    peak = predicted_arm_peak(c.prediction, lagged)
    assert (c.catchable(states) == (peak < d.params.catch_arm)).all()
    assert c.catchable(states).any() and not c.catchable(states).all()


def test_a_catch_region_larger_than_the_balance_loop_holds_fails():
    """A catch region reaching far below the upright's energy: the arm cannot sweep under in time."""
    from rip_cli.plant.rig import load_rig

    rig = load_rig(QUBE)
    K, d = design(rig, catch_angle=0.5)
    too_big = dataclasses.replace(d.params, catch_energy_below=0.3 * d.rho[6])
    result = verify_swingup(K, too_big, d.rho, rig, duration=12.5, limits=SwingUpLimits(catch_time=10.0))
    region = next(c for c in result.checks if c.name == "catch_region")
    assert not region.passed and "does not hold the catch region" in region.detail["why"]
    assert "arm swings" in region.detail["why"] or "falls" in region.detail["why"]


def test_the_fitted_catch_region_is_held(qube_rig, srv02_rig):
    for rig in (qube_rig, srv02_rig):
        K, d = design(rig)
        loop = ClosedLoop.from_rig(rig, K)
        assert hold_region(K, [d.params], d.rho, d.rho, loop, timing=d.timing)[0].held.all()
        # Every edge state is inside the region the controller tests (it catches at once),
        # read as the state its lagging velocity estimates belong to.
        c = SwingUpController(K, d.params, d.rho, dt=d.dt, delay=d.delay)
        states = catch_region_states(d.params, d.rho, K, d.dt, d.delay)
        x_hat = states + d.params.velocity_lag * np.column_stack([states[:, 2:], np.zeros((len(states), 2))])
        assert c.catchable(x_hat).all()


def test_success_interval_is_verifys_exact_one():
    from scipy.stats import binomtest

    from rip_cli.verify.montecarlo import clopper_pearson

    ci = binomtest(199, 200).proportion_ci(confidence_level=0.95, method="exact")
    assert clopper_pearson(199, 200) == pytest.approx((ci.low, ci.high), rel=1e-9)


def test_parameters_validate():
    good = dict(energy_gain=1.0, max_accel=10.0, arm_kp=1.0, arm_kd=1.0, arm_limit=1.5, catch_angle=0.3,
                catch_energy=5.0, catch_rate=2.0, fall_angle=0.6)
    SwingUpParams(**good).check()
    with pytest.raises(InputError, match="catch-angle"):
        SwingUpParams(**{**good, "catch_angle": 0.7}).check()
    with pytest.raises(InputError, match="max-accel"):
        SwingUpParams(**{**good, "max_accel": -1.0}).check()


# --------------------------------------------------------------------------------------
# Command line and artefact


@pytest.fixture(scope="module")
def swing_gains(tmp_path_factory):
    from tests.conftest import run_rip

    d = tmp_path_factory.mktemp("swingup")
    assert run_rip("linearize", QUBE, "-o", d / "linear.npz", "--quiet").exit_code == 0
    res = run_rip("design", d / "linear.npz", "-o", d / "gains.npz", "--swing-up", "--rig", QUBE, "--json")
    assert res.exit_code == 0, res.stderr
    # Progress while the tunings are screened (docs/contract.md, Every command): a line per tenth.
    lines = [line for line in res.stderr.splitlines() if line.startswith("progress: designing the swing-up ")]
    assert len(lines) >= 9 and lines[-1].startswith("progress: designing the swing-up 100% "), res.stderr
    return d, res.json()


def test_design_swing_up_writes_the_parameters(swing_gains):
    from rip_cli.artefacts.gains import load_gains

    d, summary = swing_gains
    assert set(summary["swingup"]["params"]) >= {"energy_gain", "catch_angle", "arm_limit", "max_accel"}
    params, rho = load_swingup(load_gains(d / "gains.npz"))
    assert params.to_dict() == pytest.approx(summary["swingup"]["params"])
    assert rho == pytest.approx(summary["swingup"]["rho"])


def test_verify_hanging_cli_passes_and_old_gains_say_what_is_missing(rip, swing_gains, tmp_path):
    d, _ = swing_gains
    res = rip("verify", d / "gains.npz", "--rig", QUBE, "--x0", "hanging", "--json")
    assert res.exit_code == 0, res.stdout[-2000:]
    out = res.json()
    assert out["passed"] and out["mode"] == "swing-up"
    names = {c["name"] for c in out["checks"]}
    assert {"caught", "balanced", "arm_travel", "voltage", "catch_attempts", "catch_region"} <= names
    assert rip("design", d / "linear.npz", "-o", tmp_path / "plain.npz").exit_code == 0
    res = rip("verify", tmp_path / "plain.npz", "--rig", QUBE, "--x0", "hanging")
    assert res.exit_code == 1 and "no swing-up" in res.stderr and "--swing-up" in res.stderr
    # The plain balance verification of the same swing-up gains still works (older readers too).
    assert rip("verify", d / "gains.npz", "--rig", QUBE, "--duration", "3", "--settle-time", "1").exit_code == 0


def test_verify_hanging_exits_3_and_says_why(rip, swing_gains, tmp_path):
    d, _ = swing_gains
    doc = yaml.safe_load(open(QUBE))
    doc["actuator"]["v_max"] = 5.0
    weak = tmp_path / "weak.yaml"
    weak.write_text(yaml.safe_dump(doc))
    assert rip("design", d / "linear.npz", "-o", tmp_path / "g.npz", "--swing-up", "--rig", weak).exit_code == 0
    # 13 s: the catch limit (10 s) and the settle time (2 s) must fit inside the run.
    res = rip("verify", tmp_path / "g.npz", "--rig", weak, "--x0", "hanging", "--duration", "13")
    assert res.exit_code == 3
    assert "why caught failed" in res.stdout and "v_max" in res.stdout


def test_simulate_logs_the_swing_up_with_a_mode_column(rip, swing_gains, tmp_path):
    import pandas as pd

    d, _ = swing_gains
    res = rip("simulate", QUBE, "--gains", d / "gains.npz", "-o", tmp_path / "log.csv", "--duration", "8", "--json")
    assert res.exit_code == 0, res.stderr
    log = pd.read_csv(tmp_path / "log.csv")
    assert list(log.columns) == ["t", "alpha", "beta", "v", "mode"]
    assert log["mode"].iloc[0] == SWING and log["mode"].iloc[-1] == BALANCE
    summary = res.json()
    assert summary["final_mode"] == BALANCE and 0 < summary["final_mode_since"] < 8
    # The log is one rip identify reads (the mode column is extra and ignored).
    assert rip("identify", tmp_path / "log.csv", "-o", tmp_path / "rho.npz", "--quiet").exit_code in (0, 1)


def test_cli_errors(rip, swing_gains, tmp_path):
    d, _ = swing_gains
    res = rip("design", d / "linear.npz", "-o", tmp_path / "g.npz", "--catch-angle", "0.3")
    assert res.exit_code == 1 and "--catch-angle" in res.stderr and "--swing-up" in res.stderr
    res = rip("design", d / "linear.npz", "-o", tmp_path / "g.npz", "--swing-up")
    assert res.exit_code == 1 and "--rig" in res.stderr
    res = rip("design", d / "linear.npz", "-o", tmp_path / "g.npz", "--swing-up", "--rig", QUBE, "--arm-limit", "-1")
    assert res.exit_code == 1 and "--arm-limit" in res.stderr and not (tmp_path / "g.npz").exists()
    res = rip("verify", d / "gains.npz", "--rig", QUBE, "--x0", "hanging", "--x0", "0,0.1,0,0")
    assert res.exit_code == 1 and "cannot be mixed" in res.stderr
    # A damaged swing-up record: names and values disagree.
    from rip_cli.artefacts.store import load_artefact, save_artefact

    art = load_artefact(d / "gains.npz", "rip.gains/1")
    arrays = dict(art.arrays)
    arrays["swingup_names"] = arrays["swingup_names"][:-1]
    save_artefact(tmp_path / "bad.npz", "rip.gains/1", arrays, art.meta)
    res = rip("verify", tmp_path / "bad.npz", "--rig", QUBE, "--x0", "hanging")
    assert res.exit_code == 1 and "swingup_names" in res.stderr


def test_verify_plot_shows_the_swing_up(rip, swing_gains, tmp_path):
    d, _ = swing_gains
    res = rip("verify", d / "gains.npz", "--rig", QUBE, "--x0", "hanging", "--monte-carlo", "4",
              "--plot", tmp_path / "swing.png", "--quiet")
    assert res.exit_code in (0, 3)
    assert (tmp_path / "swing.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_monte_carlo_is_seeded_and_reports_the_distribution(qube_rig):
    K, d = design(qube_rig)
    a = verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=6, seed=5, duration=12.5).to_dict()
    b = verify_swingup(K, d.params, d.rho, qube_rig, monte_carlo=6, seed=5, duration=12.5).to_dict()
    assert a["monte_carlo"] == b["monte_carlo"]
    mc = a["monte_carlo"]
    assert mc["plants"] == 6 and len(mc["success_interval"]) == 2 and mc["worst"]
    assert sum(mc["attempts"]) == 6
    assert mc["catch_time"]["caught"] <= 6
    c = next(c for c in a["checks"] if c["name"] == "monte_carlo_success")
    assert c["ci95"][0] <= c["value"] <= c["ci95"][1]


def test_limits_validate(qube_rig):
    K, d = design(qube_rig)
    with pytest.raises(InputError, match="--duration"):
        verify_swingup(K, d.params, d.rho, qube_rig, duration=8.0)
    with pytest.raises(InputError, match="max-attempts"):
        verify_swingup(K, d.params, d.rho, qube_rig, limits=SwingUpLimits(max_attempts=0))
    assert dataclasses.asdict(SwingUpLimits())["catch_time"] == 10.0


def test_report_shows_the_swing_up(rip, swing_gains, tmp_path):
    d, _ = swing_gains
    res = rip("report", "--gains", d / "gains.npz", "--rig", QUBE, "-o", tmp_path / "r.html", "--json",
              "--monte-carlo", "7")
    assert res.exit_code == 0, res.stderr
    assert "swingup" in res.json()["sections"]
    html = (tmp_path / "r.html").read_text()
    assert "Swing-up from hanging" in html and "catch_region" in html
    # The swing-up's Monte Carlo is --monte-carlo's (docs/contract.md, rip report), not a fixed 20.
    assert "of 7 plants swung up and balanced" in html
    # Gains without a swing-up: no such section.
    assert rip("design", d / "linear.npz", "-o", tmp_path / "plain.npz").exit_code == 0
    res = rip("report", "--gains", tmp_path / "plain.npz", "--rig", QUBE, "-o", tmp_path / "p.html", "--json")
    assert res.exit_code == 0 and "swingup" not in res.json()["sections"]

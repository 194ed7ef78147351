"""Dropped samples (docs/contract.md, "dropped samples"): found anywhere in an experiment,
the experiment split there, and the user told how many and where — for fitted and
validation logs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rip_cli.identify.logs import Segment, find_dropouts, read_log, split_at_dropouts
from rip_cli.identify.pipeline import identify
from rip_cli.loop.law import LinearLaw
from rip_cli.loop.simulate import plan_dropouts
from tests.reallogs import at_rate, experiments, hanging_lqr, log_bytes

STEP = 2 * math.pi / 2048


def _segment(sim, name="e"):
    return Segment(sim.t[1] - sim.t[0], sim.alpha, sim.beta, sim.v, name, alpha_step=STEP, beta_step=STEP,
                   first_row=2)


def _visible(sim, at) -> float:
    """How far the lost samples moved the angles: the jump they leave [rad]."""
    return float(np.max(np.abs(sim.x[at, :2] - sim.x[at - 1, :2] - (sim.x[at - 1, :2] - sim.x[at - 2, :2]))))


@pytest.mark.parametrize("dt", [0.008, 0.002])
def test_every_visible_dropout_is_found_where_it_is(qube_rig, dt):
    """Closed and open loop, starts mid-swing, PRBS of ±7 V: every gap whose jump exceeds
    0.05 rad is found at its sample, and nothing else is."""
    rig = at_rate(qube_rig, dt)
    hidden = LinearLaw.from_feedback(hanging_lqr(rig.plant.rho()), about="hanging")
    sims = experiments(rig, 8, hidden=hidden, dropouts=3) + experiments(rig, 8, dropouts=3, seed0=100)
    found_total = 0
    for i, sim in enumerate(sims):
        found = {d.index for d in find_dropouts(_segment(sim))}
        true = set(int(a) for a in sim.dropouts.at)
        assert found <= true, (i, found - true)  # no false alarm
        for at in true - found:
            assert _visible(sim, at) < 0.05, (i, at)
        found_total += len(found)
    assert found_total >= 0.9 * 3 * len(sims)  # measured: 48 of 48 at 125 Hz, 46 of 48 at 500 Hz


@pytest.mark.slow
def test_no_false_alarm_on_logs_without_dropouts(qube_rig, srv02_rig):
    """Fast swings over the top, voltage steps, both rigs: no jump is reported."""
    for rig in (at_rate(qube_rig), at_rate(qube_rig, 0.001), srv02_rig):
        for kind in ("prbs", "multisine", "square"):
            for sim in experiments(rig, 3, kind=kind, seed0=7):
                step = rig.sensors.alpha_step
                seg = Segment(sim.t[1] - sim.t[0], sim.alpha, sim.beta, sim.v, "e", alpha_step=step, beta_step=step)
                assert find_dropouts(seg) == [], (rig.name, kind)


def test_split_at_dropouts_names_the_pieces_and_their_rows():
    n = 300
    t = np.arange(n) * 0.01
    alpha = np.sin(2 * t)
    beta = math.pi + 0.5 * np.sin(5 * t)
    keep = np.ones(n, bool)
    keep[100:110] = keep[200:208] = False
    seg = Segment(0.01, alpha[keep], beta[keep], np.zeros(keep.sum()), "log a.csv", first_row=2)
    pieces, found = split_at_dropouts([seg])
    assert [d.index for d in found] == [100, 190]
    assert [d.row for d in found] == [102, 192]
    assert [p.name for p in pieces] == ["log a.csv part 1", "log a.csv part 2", "log a.csv part 3"]
    assert [len(p) for p in pieces] == [100, 90, keep.sum() - 190]
    assert [p.first_row for p in pieces] == [2, 102, 192]
    np.testing.assert_array_equal(np.concatenate([p.alpha for p in pieces]), seg.alpha)
    assert split_at_dropouts([pieces[0]]) == ([pieces[0]], [])


def test_plan_dropouts_keeps_the_time_column_regular(qube_rig):
    plan = plan_dropouts(500, 4, seed=3)
    assert np.all(np.diff(plan.at) > 2 * 12) and plan.at.min() >= 25 and plan.at.max() <= 475
    assert np.all((plan.lengths >= 5) & (plan.lengths <= 12))
    keep = plan.keep(500 + plan.total)
    assert keep.sum() == 500
    sim = experiments(at_rate(qube_rig), 1, dropouts=4, seed0=3)[0]
    assert np.allclose(np.diff(sim.t), 0.008)
    with pytest.raises(Exception, match="--dropouts"):
        plan_dropouts(100, 10)


def test_identify_splits_warns_with_count_and_places_and_validation_too(qube_rig):
    rig = at_rate(qube_rig)
    fit_logs = log_bytes(experiments(rig, 3, dropouts=2, seed0=30))
    val_logs = log_bytes(experiments(rig, 2, dropouts=1, seed0=50))
    found = identify(read_log(fit_logs, "log fit.csv"), validation_segments=read_log(val_logs, "log val.csv"))
    fitted = [w for w in found.warnings if w.startswith("dropped samples") and "fitted" in w]
    validated = [w for w in found.warnings if w.startswith("dropped samples") and "validation" in w]
    assert fitted and "6 jumps" in fitted[0] and "in 3 experiments" in fitted[0] and "row" in fitted[0]
    assert validated and "2 jumps" in validated[0]
    assert any("part 2" in name for name in found.least_squares.segments_)
    true = rig.plant.rho()
    assert np.all(np.abs(found.rho - true) / true < 0.01)
    assert found.validation is not None


def test_cli_warns_about_dropouts(rip, qube_rig, tmp_path):
    log = tmp_path / "drop.csv"
    log.write_bytes(log_bytes(experiments(at_rate(qube_rig), 2, dropouts=2, seed0=70)))
    result = rip("identify", log, "--json")
    assert result.exit_code == 0, result.stderr
    warnings = result.json()["warnings"]
    assert any(w.startswith("dropped samples: 4 jumps") for w in warnings), warnings




@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    at=st.integers(60, 420),
    lost=st.integers(3, 15),
    dt=st.sampled_from([0.001, 0.002, 0.008]),
)
# The arm reverses during the gap (a kink, as large one step late) while the pendulum's
# spike marks the gap's own step: found one sample late when only the larger score counted.
@example(seed=256, at=109, lost=13, dt=0.008)
# A 10-count jump at 1 kHz, where the MAD of quantized excesses reads 1.5 counts (8 of
# them hide it) though their spread is 0.9.
@example(seed=3843, at=401, lost=7, dt=0.001)
def test_a_gap_in_smooth_quantized_motion_is_found_exactly_where_it_is(seed, at, lost, dt):
    """Random smooth motion (three sines of 0.2-1.5 Hz and up to 1 rad each: accelerations up
    to ~250 rad/s², as a swinging QUBE pendulum), 2048 counts: a gap whose jump beats 10
    counts is found at its sample, and no gap means no report."""
    rng = np.random.default_rng(seed)
    n = 500
    t = np.arange(n + lost) * dt
    freqs = rng.uniform(0.2, 1.5, (2, 3))
    amps = rng.uniform(0.1, 1.0, (2, 3))
    phase = rng.uniform(0, 2 * np.pi, (2, 3))
    y = (amps[:, None, :] * np.sin(2 * np.pi * freqs[:, None, :] * t[None, :, None] + phase[:, None, :])).sum(-1)
    y = np.round(y / STEP) * STEP
    clean = Segment(dt, y[0, :n], math.pi + y[1, :n], np.zeros(n), "clean", alpha_step=STEP, beta_step=STEP)
    assert find_dropouts(clean) == []
    keep = np.ones(n + lost, bool)
    keep[at:at + lost] = False
    gapped = Segment(dt, y[0, keep], math.pi + y[1, keep], np.zeros(n), "gap", alpha_step=STEP, beta_step=STEP)
    jump = np.abs((y[:, at + lost] - y[:, at - 1]) - (y[:, at - 1] - y[:, at - 2])).max()
    found = [d.index for d in find_dropouts(gapped)]
    assert set(found) <= {at}
    if jump > 10 * STEP:
        assert found == [at], (jump / STEP, found)

"""Reading encoder logs as real loggers write them, and every bad log, with file, column and row."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rip_cli.core.csvtable import format_log
from rip_cli.core.errors import InputError
from rip_cli.identify.logs import LogOptions, Segment, read_log


def _csv(frame: pd.DataFrame) -> bytes:
    return frame.to_csv(index=False).encode()


def _log(n=50, dt=0.002, **extra) -> bytes:
    t = np.arange(n) * dt
    columns = {"t": t, "alpha": 0.1 * np.sin(t), "beta": np.pi + 0.2 * np.cos(t), "v": np.sin(3 * t)}
    columns.update(extra)
    return format_log(columns)


def test_rips_own_layout_round_trips():
    n, dt = 200, 0.002
    t = np.arange(n) * dt
    alpha, beta, v = 0.3 * np.sin(5 * t), np.pi - 0.5 * np.cos(2 * t), 2 * np.sign(np.sin(7 * t))
    (seg,) = read_log(format_log({"t": t, "alpha": alpha, "beta": beta, "v": v, "extra": t * 0}), "log a.csv")
    assert isinstance(seg, Segment) and seg.name == "log a.csv" and len(seg) == n
    assert seg.dt == pytest.approx(dt)
    np.testing.assert_allclose(seg.alpha, alpha, atol=1e-9)
    np.testing.assert_allclose(seg.beta, beta, atol=1e-9)
    np.testing.assert_allclose(seg.v, v)
    assert seg.alpha_step is None and seg.beta_step is None and seg.first_row == 2
    assert seg.angles.shape == (n, 2)


# --------------------------------------------------------------------------------------
# The options, as a logger would have written the file: encode, read back, compare.


@st.composite
def experiments(draw):
    count = draw(st.integers(1, 3))
    out = []
    for _ in range(count):
        n = draw(st.integers(12, 60))
        seed = draw(st.integers(0, 2**31 - 1))
        rng = np.random.default_rng(seed)
        # Smooth enough to unwrap (steps well under pi), wide enough to wrap (beta swings
        # over the top, the arm turns several times).
        alpha = np.cumsum(rng.uniform(-0.4, 0.4, n)) + draw(st.floats(-10, 10))
        beta = np.pi + np.cumsum(rng.uniform(-0.5, 0.9, n))
        v = rng.uniform(-10, 10, n)
        out.append((alpha, beta, v))
    return out


@st.composite
def logger_options(draw):
    return dict(
        alpha_cpr=draw(st.sampled_from([None, 512, 4096])),
        beta_cpr=draw(st.sampled_from([None, 1000, 2048])),
        alpha_sign=draw(st.sampled_from([1, -1])),
        beta_sign=draw(st.sampled_from([1, -1])),
        beta_offset=draw(st.sampled_from([0.0, math.pi, -math.pi, 1.25])),
        v_sign=draw(st.sampled_from([1, -1])),
        delay=draw(st.integers(0, 3)),
        skip=draw(st.integers(0, 4)),
        wrapped=draw(st.booleans()),
        with_time=draw(st.booleans()),
        names=draw(st.sampled_from([("t", "alpha", "beta", "v"), ("time_s", "arm", "pend", "u")])),
        segment_col=draw(st.sampled_from(["segment", "run"])),
        dt=draw(st.sampled_from([0.001, 0.002, 0.01])),
    )


def _encode(experiment, o, key, t0):
    """What a logger with options ``o`` writes for one experiment (alpha, beta, v applied)."""
    alpha, beta, v = experiment
    scale_a = 2 * math.pi / o["alpha_cpr"] if o["alpha_cpr"] else 1.0
    scale_b = 2 * math.pi / o["beta_cpr"] if o["beta_cpr"] else 1.0
    a = o["alpha_sign"] * alpha / scale_a
    b = o["beta_sign"] * (beta - o["beta_offset"]) / scale_b
    if o["wrapped"]:
        # A counter that wraps at one turn, or an angle reported in (-pi, pi].
        a = np.remainder(a, o["alpha_cpr"]) if o["alpha_cpr"] else np.remainder(a + math.pi, 2 * math.pi) - math.pi
        b = np.remainder(b, o["beta_cpr"]) if o["beta_cpr"] else np.remainder(b + math.pi, 2 * math.pi) - math.pi
    d, skip = o["delay"], o["skip"]
    # The motor sees the command of row k at row k + delay: the angles lag the voltage.
    a = np.concatenate([np.full(d, a[0]), a])
    b = np.concatenate([np.full(d, b[0]), b])
    v_log = o["v_sign"] * np.concatenate([v, np.zeros(d)])
    n = len(a)
    rows = {
        o["names"][1]: np.concatenate([np.full(skip, 12345.0), a]),
        o["names"][2]: np.concatenate([np.full(skip, -999.0), b]),
        o["names"][3]: np.concatenate([np.full(skip, 0.0), v_log]),
        o["segment_col"]: [key] * (n + skip),
    }
    if o["with_time"]:
        rows = {o["names"][0]: np.concatenate([np.zeros(skip), t0 + np.arange(n) * o["dt"]]), **rows}
    return pd.DataFrame(rows)


@given(experiments(), logger_options())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_every_logger_option_round_trips(experiment_list, o):
    # Angles on the encoder grid when logged in counts, so the counts are whole.
    quantized = []
    for alpha, beta, v in experiment_list:
        if o["alpha_cpr"]:
            q = 2 * math.pi / o["alpha_cpr"]
            alpha = np.round(alpha / q) * q
        if o["beta_cpr"]:
            q = 2 * math.pi / o["beta_cpr"]
            beta = o["beta_offset"] + np.round((beta - o["beta_offset"]) / q) * q
        quantized.append((alpha, beta, v))
    keys = ["run-a", "7", "b"][: len(quantized)]
    frame = pd.concat(
        [_encode(exp, o, key, t0=5.0 * i) for i, (exp, key) in enumerate(zip(quantized, keys))], ignore_index=True
    )
    names = o["names"]
    options = LogOptions(
        time_col=names[0], alpha_col=names[1], beta_col=names[2], v_col=names[3], segment_col=o["segment_col"]
        if o["segment_col"] != "segment" else None,
        dt=None if o["with_time"] else o["dt"], alpha_cpr=o["alpha_cpr"], beta_cpr=o["beta_cpr"],
        alpha_sign=o["alpha_sign"], beta_sign=o["beta_sign"], beta_offset=o["beta_offset"], v_sign=o["v_sign"],
        delay=o["delay"], skip=o["skip"],
    )
    segments = read_log(_csv(frame), "log x.csv", options)
    assert [s.name for s in segments] == [f"log x.csv segment {k}" for k in keys]
    for seg, (alpha, beta, v) in zip(segments, quantized):
        assert len(seg) == len(alpha) and seg.dt == pytest.approx(o["dt"], rel=1e-9)
        for got, want in ((seg.alpha, alpha), (seg.beta, beta)):
            # Unwrapping restores the motion; the turn it starts on is the logger's.
            turns = (got[0] - want[0]) / (2 * math.pi)
            assert abs(turns - round(turns)) < 1e-9
            np.testing.assert_allclose(got - 2 * math.pi * round(turns), want, atol=1e-9)
        np.testing.assert_allclose(seg.v, v, atol=1e-12)
        if o["alpha_cpr"]:
            assert seg.alpha_step == pytest.approx(2 * math.pi / o["alpha_cpr"])


def test_junk_rows_may_hold_anything_and_rows_are_named_as_in_the_file():
    data = b"t,alpha,beta,v\nboot,??,,x\n0,0,3,0\n0.01,0.1,3,1\n0.02,0.2,3,2\n0.03,0.3,3,nan\n"
    (seg,) = read_log(data[: data.rindex(b"0.03")], "log j.csv", LogOptions(skip=1))
    assert len(seg) == 3 and seg.first_row == 3
    with pytest.raises(InputError, match=r"log j.csv: column 'v', row 6 holds 'nan'|row 6 is empty"):
        read_log(data, "log j.csv", LogOptions(skip=1))


def test_delay_drops_the_samples_whose_voltage_is_unknown():
    n = 10
    data = format_log({"t": np.arange(n) * 0.1, "alpha": np.arange(n) * 1.0, "beta": np.zeros(n),
                       "v": np.arange(n) * 10.0})
    (seg,) = read_log(data, "log d.csv", LogOptions(delay=2))
    np.testing.assert_array_equal(seg.alpha, np.arange(2, n))
    np.testing.assert_array_equal(seg.v, np.arange(n - 2) * 10.0)  # v[j] acts while alpha[j] is measured
    assert seg.first_row == 4


def test_time_restarts_per_experiment_and_sample_times_may_differ():
    a = pd.DataFrame({"t": np.arange(20) * 0.001, "alpha": 0.0, "beta": 3.0, "v": 0.0, "segment": 1})
    b = pd.DataFrame({"t": np.arange(30) * 0.002, "alpha": 0.0, "beta": 3.0, "v": 0.0, "segment": 2})
    s1, s2 = read_log(_csv(pd.concat([a, b])), "log s.csv")
    assert (s1.dt, len(s1), s2.dt, len(s2)) == (pytest.approx(0.001), 20, pytest.approx(0.002), 30)
    assert s2.name == "log s.csv segment 2" and s2.first_row == 22


# --------------------------------------------------------------------------------------
# Bad logs: one message naming the file, the column and the row.


@pytest.mark.parametrize(
    "data, options, message",
    [
        (b"", {}, r"log b.csv: is empty"),
        (b"t,alpha,beta,v\n", {}, r"log b.csv: has a header but no data rows"),
        (b"t,alpha,beta,v\n0,0,3,0\n", {}, r"log b.csv: has 1 sample \(row 2\); an experiment needs at least 2"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,nan,0\n", {}, r"log b.csv: column 'beta', row 3 (holds|is empty)"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,inf,0\n", {}, r"log b.csv: column 'beta', row 3 holds"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,abc,3,0\n", {}, r"log b.csv: column 'alpha', row 3 holds 'abc'; expected a finite number"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,3,0\n0.5,0,3,0\n", {}, r"column 't', row 4: time goes backwards \(1 then 0.5\)"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,3,0\n1,0,3,0\n", {}, r"column 't', row 4: time repeats"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,3,0\n2,0,3,0\n3.5,0,3,0\n4.5,0,3,0\n", {},
         r"column 't', row 5: sample time 1.5 s differs from the median 1 s by more than 5%"),
        (b"t,alpha,beta\n0,0,3\n1,0,3\n", {},
         r"log b.csv: missing column 'v' \(columns present: t, alpha, beta\); name yours with --v-col"),
        (b"t,arm,beta,v\n0,0,3,0\n1,0,3,0\n", {"alpha_col": "pos"}, r"missing column 'pos' .* \(named by --alpha-col\)"),
        (b"alpha,beta,v\n0,3,0\n0,3,0\n", {}, r"missing time column 't' .*--time-col.*--dt"),
        (b"t,alpha,beta,v,run\n0,0,3,0,1\n1,0,3,0,2\n2,0,3,0,1\n", {"segment_col": "run"},
         r"column 'run', row 4: experiment '1' continues after other experiments \(it began at row 2\)"),
        (b"t,alpha,beta,v,segment\n0,0,3,0,1\n1,0,3,0,\n", {}, r"column 'segment', row 3 is empty"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,3,0\n", {"segment_col": "run"}, r"missing segment column 'run'"),
        (b"t,alpha,beta,v\n0,0,3,0\n1,0,3,0\n2,0,3,0\n", {"skip": 1, "delay": 1},
         r"has 3 samples \(rows 2-4\), less 1 junk samples \(--skip\) and less 1 for the input delay"),
    ],
)
def test_bad_logs_name_file_column_and_row(data, options, message):
    with pytest.raises(InputError, match=message):
        read_log(data, "log b.csv", LogOptions(**options))


@pytest.mark.parametrize(
    "options, message",
    [
        ({"dt": 0.0}, r"^dt must be between 1e-06 and 1 s, got 0"),
        ({"dt": float("nan")}, r"^dt must be between 1e-06 and 1 s, got nan"),
        ({"alpha_cpr": -5.0}, r"--alpha-cpr must be a positive number of counts"),
        ({"beta_sign": 2}, r"--beta-sign must be 1 or -1"),
        ({"v_sign": 0}, r"--v-sign must be 1 or -1"),
        ({"beta_offset": float("inf")}, r"--beta-offset must be a finite angle"),
        ({"delay": -1}, r"--delay must be a whole number of samples >= 0"),
        ({"skip": 1.5}, r"--skip must be a whole number"),
        ({"time_tolerance": 0.0}, r"--time-tolerance must be positive"),
        ({"alpha_col": "beta"}, r"--alpha-col and --beta-col both name column 'beta'"),
        ({"v_col": ""}, r"--v-col must name a column"),
    ],
)
def test_bad_options_name_the_option(options, message):
    with pytest.raises(InputError, match=message):
        read_log(_log(), "log o.csv", LogOptions(**options))


def test_time_tolerance_is_an_option():
    t = np.arange(10) * 0.01
    t[5] += 0.002  # 20 % jitter on two steps
    data = format_log({"t": t, "alpha": np.zeros(10), "beta": np.zeros(10), "v": np.zeros(10)})
    with pytest.raises(InputError, match="by more than 5%"):
        read_log(data, "log t.csv")
    (seg,) = read_log(data, "log t.csv", LogOptions(time_tolerance=0.25))
    assert seg.dt == pytest.approx(0.01)

"""Logger files as they come: separators, metadata, units rows, time units, swapped files."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rip_cli.core.errors import InputError
from rip_cli.identify.logs import LogOptions, read_log
from rip_cli.loop.simulate import excitation, simulate_rig
from rip_cli.plant.rig import load_rig
from tests.conftest import QUBE


@pytest.fixture(scope="module")
def frame():
    rig = load_rig(QUBE)
    n = 1500
    sim = simulate_rig(rig, n * 0.002, v=excitation("multisine", n, 0.002, 5.0, band=(0.5, 3.0)),
                       excitation_name="multisine")
    return pd.DataFrame(sim.columns())


def _same(segments, frame):
    (seg,) = segments
    np.testing.assert_allclose(seg.alpha, frame["alpha"], atol=1e-9)
    np.testing.assert_allclose(seg.v, frame["v"], atol=1e-9)
    assert seg.dt == pytest.approx(0.002)
    return seg


@pytest.mark.parametrize("sep, decimal", [(",", "."), (";", "."), (";", ","), ("\t", ".")])
def test_separators_are_detected(frame, sep, decimal):
    data = frame.to_csv(sep=sep, decimal=decimal, index=False, float_format="%.12g").encode()
    _same(read_log(data, "log x.csv"), frame)


def test_metadata_lines_before_the_header_are_skipped_and_rows_keep_file_numbers(frame):
    text = "Quanser QUARC logger 2.8\nDate: 2026-12-15\n# a comment\n\n" + frame.to_csv(index=False)
    seg = _same(read_log(text.encode(), "log m.csv"), frame)
    assert seg.first_row == 6  # header at line 5
    bad = text.splitlines()
    bad[9] = bad[9].replace(bad[9].split(",")[2], "oops", 1)
    with pytest.raises(InputError, match=r"log m.csv: column 'beta', row 10 holds 'oops'"):
        read_log(("\n".join(bad) + "\n").encode(), "log m.csv")


@pytest.mark.parametrize("units", ["s,rad,rad,V", "[s],[rad],[rad],[V]", "(s);(rad);(rad);(V)"])
def test_a_units_row_is_read(frame, units):
    sep = ";" if ";" in units else ","
    lines = frame.to_csv(sep=sep, index=False).splitlines()
    text = "\n".join([lines[0], units, *lines[1:]]) + "\n"
    seg = _same(read_log(text.encode(), "log u.csv"), frame)
    assert seg.first_row == 3


def test_a_units_row_in_ms_scales_time_and_contradictions_are_named(frame):
    ms = frame.assign(t=frame["t"] * 1000)
    lines = ms.to_csv(index=False).splitlines()
    text = ("\n".join([lines[0], "ms,rad,rad,V", *lines[1:]]) + "\n").encode()
    _same(read_log(text, "log u.csv"), frame)
    with pytest.raises(InputError, match="units row gives column 't' in 'ms' but --time-unit says s"):
        read_log(text, "log u.csv", LogOptions(time_unit="s"))
    degrees = ("\n".join([lines[0], "ms,deg,rad,V", *lines[1:]]) + "\n").encode()
    with pytest.raises(InputError, match="column 'alpha' in degrees"):
        read_log(degrees, "log u.csv")
    counts = ("\n".join([lines[0], "ms,counts,counts,V", *lines[1:]]) + "\n").encode()
    with pytest.raises(InputError, match="in encoder counts; pass --counts"):
        read_log(counts, "log u.csv")


@pytest.mark.parametrize("unit, factor", [("ms", 1e3), ("us", 1e6)])
def test_time_unit_option_and_a_wrong_unit_detected_from_the_sample_rate(frame, unit, factor):
    data = frame.assign(t=frame["t"] * factor).to_csv(index=False, float_format="%.12g").encode()
    _same(read_log(data, "log t.csv", LogOptions(time_unit=unit)), frame)
    with pytest.raises(InputError, match=rf"column 't' steps by .* looks like {unit}: pass --time-unit {unit}"):
        read_log(data, "log t.csv")
    seconds = frame.to_csv(index=False).encode()
    with pytest.raises(InputError, match="looks like s: pass --time-unit s"):
        read_log(seconds, "log t.csv", LogOptions(time_unit=unit))


def test_time_unit_cli_and_bad_value(rip, frame, tmp_path):
    path = tmp_path / "ms.csv"
    path.write_text(frame.assign(t=frame["t"] * 1000).to_csv(index=False))
    res = rip("identify", path)
    assert res.exit_code == 1 and "--time-unit ms" in res.stderr and "filter" not in res.stderr
    assert rip("identify", path, "--time-unit", "ms", "-q").exit_code == 0
    res = rip("identify", path, "--time-unit", "min")
    assert res.exit_code == 1 and "--time-unit must be s, ms or us" in res.stderr


def test_a_semicolon_file_read_as_one_column_is_impossible_and_messages_say_how_it_was_read(tmp_path):
    data = b"time;theta;alpha_p;vm\n0;0;0;0\n0.002;0;0;0\n0.004;0;0;0\n"
    with pytest.raises(InputError, match=r"missing 4 columns: column 'alpha' .*\(columns present: time, theta, "
                                         r"alpha_p, vm; read as semicolon-separated\)"):
        read_log(data, "log s.csv")


@pytest.mark.parametrize("make, kind", [
    (lambda: (QUBE.read_bytes()), "YAML rig file"),
    (lambda: b"PK\x03\x04" + b"\0" * 40, ".npz"),
])
def test_swapped_files_are_named(make, kind):
    with pytest.raises(InputError, match=f"is a {kind}.*not a CSV table"):
        read_log(make(), "log x.csv")


@settings(max_examples=int(os.environ.get("RIP_FUZZ_EXAMPLES", "25")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    sep=st.sampled_from([",", ";", "\t"]),
    decimal_comma=st.booleans(),
    metadata=st.lists(st.sampled_from(["Logger: QUARC 2.8", "Date: 2026-12-15", "# comment", "", "operator X",
                                     "Logger, QUARC 2.8; build 7",
                                       "sample rate 500 Hz"]), max_size=4),
    units=st.sampled_from([None, "s,rad,rad,V", "[s],[rad],[rad],[V]", "ms,rad,rad,V"]),
)
def test_any_logger_layout_reads_the_same(frame, sep, decimal_comma, metadata, units):
    """Property: separator, decimal comma, metadata lines and a units row never change what is read."""
    data = frame.iloc[:300]
    if units == "ms,rad,rad,V":
        data = data.assign(t=data["t"] * 1000)
    decimal = "," if (decimal_comma and sep == ";") else "."
    lines = data.to_csv(sep=sep, decimal=decimal, index=False, float_format="%.12g").splitlines()
    if units is not None:
        lines.insert(1, units.replace(",", sep))
    text = "\n".join([*metadata, *lines]) + "\n"
    (seg,) = read_log(text.encode(), "log p.csv")
    np.testing.assert_allclose(seg.alpha, frame["alpha"].iloc[:300], atol=1e-9)
    np.testing.assert_allclose(seg.v, frame["v"].iloc[:300], atol=1e-9)
    assert seg.dt == pytest.approx(0.002)

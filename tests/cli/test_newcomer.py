"""What a newcomer meets first: progress, readable tables and help, exit codes, messages.

docs/contract.md, Every command and Exit codes.
"""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, run_rip


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    base = tmp_path_factory.mktemp("newcomer")
    assert run_rip("linearize", QUBE, "-o", base / "linear.npz", "-q").exit_code == 0
    assert run_rip("design", base / "linear.npz", "-o", base / "gains.npz", "-q").exit_code == 0
    return base


def _percents(stderr: str, what: str) -> list[int]:
    return [int(line.split()[-4].rstrip("%")) for line in stderr.splitlines() if line.startswith(f"progress: {what} ")]


def test_a_monte_carlo_of_one_chunk_reports_progress_as_it_runs(chain):
    """Fewer plants than --chunk-size (make demo's case) is one chunk: it still reports its tenths."""
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "250", "--chunk-size", "500",
                  "--duration", "2", "--settle-time", "1", "--x0", "0,0.05,0,0", "--json")
    assert res.exit_code == 0, res.stderr
    percents = _percents(res.stderr, "verifying")
    # The nominal run is 1 of 251 runs: the lines between come from inside the chunk (its
    # samples, every 250 of the run's 1000).
    assert percents == sorted(set(percents)) and percents[-1] == 100, res.stderr
    assert len([p for p in percents if 10 <= p < 95]) >= 3, res.stderr


# --------------------------------------------------------------------------------------
# The report's numbers say what they mean (docs/contract.md, rip report)


@pytest.mark.parametrize("check, expected", [
    # Both directions read the same: > 0 passes, the larger the further from failing.
    ({"name": "monte_carlo_success", "value": 1.0, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, 1.0),
    ({"name": "monte_carlo_success", "value": 0.96, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, 0.2),
    ({"name": "monte_carlo_success", "value": 0.9, "limit": 0.95, "comparison": ">=", "unit": "fraction"}, -1.0),
    ({"name": "upright", "value": 0.05, "limit": 0.2, "comparison": "<=", "unit": "rad"}, 0.75),
    ({"name": "settled", "value": 0.3, "limit": 0.2, "comparison": "<=", "unit": "rad"}, -0.5),
    ({"name": "region", "value": 0.3, "limit": 0.2, "comparison": ">=", "unit": "rad"}, 0.5),
])
def test_a_checks_margin_is_positive_when_it_passes_in_either_direction(check, expected):
    from rip_cli.report import margin

    assert margin(check) == pytest.approx(expected)


def test_the_spectral_radius_has_no_margin_of_its_own():
    from rip_cli.report import margin

    assert margin({"name": "discrete_stability", "value": 0.992, "limit": 1.0, "comparison": "<", "unit": ""}) is None


@pytest.mark.parametrize("passed, plants, low_text", [(10000, 10000, "99.96%"), (9999, 10000, "99.9%"), (95, 100, "88.7%")])
def test_a_success_interval_has_the_digits_that_tell_it_from_100(passed, plants, low_text):
    from rip_cli.montecarlo import clopper_pearson
    from rip_cli.render import interval, percent

    low, high = clopper_pearson(passed, plants)
    text = interval(low, high)
    assert text.startswith(low_text + " … "), text
    # Lower bound rounded down, upper up: the printed interval holds the exact one.
    shown_low = float(text.split()[0].rstrip("%")) / 100
    assert shown_low <= low and low - shown_low < 0.001
    assert percent(passed / plants) != "100.0%" or passed == plants


# --------------------------------------------------------------------------------------
# Logs: quoted text, every missing column at once (docs/contract.md, Encoder log)


def _log_with_text(notes: list[str], sep: str = ",") -> bytes:
    import csv
    import io

    out = io.StringIO()
    writer = csv.writer(out, delimiter=sep, lineterminator="\n")
    writer.writerow(["t", "alpha", "beta", "v", "note"])
    for i, note in enumerate(notes):
        writer.writerow([f"{0.002 * i:.3f}", f"{0.01 * i:g}", "3.1", f"{0.5 * (-1) ** i:g}", note])
    return out.getvalue().encode()


def test_a_quoted_text_column_with_the_separator_in_it_is_read():
    from rip_cli.logs import read_log

    segments = read_log(_log_with_text(["ok, fine"] * 12), "log notes.csv")
    assert len(segments) == 1 and len(segments[0].alpha) == 12 and segments[0].dt == pytest.approx(0.002)
    assert segments[0].alpha[3] == pytest.approx(0.03) and segments[0].first_row == 2


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None)
@given(notes=st.lists(st.text(alphabet=st.sampled_from(list('ab ,;"\t.1-')), max_size=12), min_size=4, max_size=12),
       sep=st.sampled_from([",", ";", "\t"]))
def test_any_quoted_text_column_leaves_the_header_where_it_is(notes, sep):
    from rip_cli.logs import read_log

    segments = read_log(_log_with_text(notes, sep), "log notes.csv")
    assert len(segments[0].alpha) == len(notes)
    assert list(segments[0].v) == [0.5 * (-1) ** i for i in range(len(notes))]


def test_every_missing_column_is_named_in_one_message():
    from rip_cli.errors import InputError
    from rip_cli.logs import LogOptions, read_log

    with pytest.raises(InputError) as caught:
        read_log(b"time,theta\n0,1\n0.002,2\n", "log lab.csv", LogOptions(segment_col="run"))
    message = str(caught.value)
    for column, option in (("alpha", "--alpha-col"), ("beta", "--beta-col"), ("v", "--v-col"), ("t", "--time-col"),
                           ("run", "--segment-col")):
        assert f"'{column}' (" in message and option in message, message
    assert message.startswith("log lab.csv: missing 5 columns") and "(columns present: time, theta)" in message

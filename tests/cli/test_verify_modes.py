"""`rip verify`: every option acts in every mode, or is refused with one message and exit 1.

The modes (docs/contract.md, rip verify): gains balancing from small tilts, gains from
the hanging rest (``--x0 hanging``) and a lab's controller file. An option that has no
meaning in a mode is refused before anything runs, never silently ignored; nothing is
written.
"""

from __future__ import annotations

import pytest

from tests.conftest import QUBE, ROOT

from .test_verify import qube_K, write_gains  # noqa: F401  (a fixture)

CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
GAINS = [[-1.0, 30.0, -1.5, 2.5]]


@pytest.mark.parametrize("mode, extra, message", [
    ("balance", ("--catch-time", "3"), "--catch-time does not apply without --x0 hanging"),
    ("balance", ("--max-attempts", "3"), "--max-attempts does not apply without --x0 hanging"),
    ("balance", ("--catch-time", "3", "--max-attempts", "3"), "--catch-time, --max-attempts do not apply"),
    ("hanging", ("--region",), "--region does not apply to --x0 hanging"),
    ("hanging", ("--region-max", "0.5"), "--region-max does not apply to --x0 hanging"),
    ("hanging", ("--min-region", "0.2"), "--min-region does not apply to --x0 hanging"),
    ("hanging", ("--inner-loop",), "--inner-loop does not apply to --x0 hanging"),
    ("controller", ("--x0", "hanging"), "--x0 hanging with a controller file"),
    ("controller", ("--inner-loop",), "--inner-loop with a controller file"),
    ("controller", ("--velocity-cutoff", "20"), "--velocity-cutoff with a controller file"),
    ("controller", ("--catch-time", "3"), "--catch-time with a controller file"),
    ("controller", ("--max-attempts", "1"), "--max-attempts with a controller file"),
])
def test_an_option_without_meaning_in_the_mode_is_refused(rip, tmp_path, mode, extra, message):
    if mode == "controller":
        subject = CONTROLLER
    else:
        subject = write_gains(tmp_path / "gains.npz", GAINS)
    hanging = ("--x0", "hanging") if mode == "hanging" else ()
    report = tmp_path / "v.json"
    res = rip("verify", subject, "--rig", QUBE, *hanging, *extra, "--report", report)
    assert res.exit_code == 1, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rip: error: ") and message in lines[0], res.stderr
    assert not report.exists()


def test_the_swing_up_options_act_from_hanging_only(rip, tmp_path):
    """The same options are taken from hanging: refused for their mode, not for their value."""
    gains = write_gains(tmp_path / "gains.npz", GAINS)
    res = rip("verify", gains, "--rig", QUBE, "--x0", "hanging", "--catch-time", "3", "--max-attempts", "3")
    # Gains without a swing-up: refused for that, after the options were accepted.
    assert res.exit_code == 1 and "have no swing-up" in res.stderr and "does not apply" not in res.stderr


@pytest.mark.parametrize("extra, message", [
    (("--dask", "local:1"), "--dask runs the Monte Carlo plants; without --monte-carlo N it is ignored"),
    (("--chunk-size", "500"), "--chunk-size cuts the Monte Carlo plants into chunks; without --monte-carlo N"),
    (("--min-success", "0.5"), "--min-success checks the Monte Carlo; without --monte-carlo N it is ignored"),
    (("--region-max", "0.5"), "--region-max bounds the region search; without --region or --min-region"),
])
def test_an_option_shaping_a_part_not_run_says_so(rip, tmp_path, qube_K, extra, message):
    gains = write_gains(tmp_path / "gains.npz", qube_K)
    res = rip("verify", gains, "--rig", QUBE, "--duration", "1", "--settle-time", "0.5", "--json", *extra)
    assert res.exit_code in (0, 3), res.stderr
    assert f"warning: {message}" in res.stderr
    assert res.json()["monte_carlo"] is None and res.json()["region"] is None


def test_the_options_act_when_their_part_runs(rip, tmp_path, qube_K):
    gains = write_gains(tmp_path / "gains.npz", qube_K)
    res = rip("verify", gains, "--rig", QUBE, "--duration", "1", "--settle-time", "0.5", "--json",
              "--monte-carlo", "3", "--chunk-size", "500", "--min-success", "0.5", "--region", "--region-max", "0.3")
    assert res.exit_code in (0, 3), res.stderr
    assert "ignored" not in res.stderr
    out = res.json()
    assert out["monte_carlo"]["chunk_size"] == 500 and out["region"]["grid_max"] == 0.3
    assert out["checks"][-1]["name"] == "monte_carlo_success" and out["checks"][-1]["limit"] == 0.5

"""`rip verify`: every option acts in every mode, or is refused with one message and exit 1.

The modes (docs/contract.md, rip verify): gains balancing from small tilts, gains from
the hanging rest (``--x0 hanging``) and a lab's controller file. An option that has no
meaning in a mode is refused before anything runs, never silently ignored; nothing is
written.
"""

from __future__ import annotations

import pytest

from ..conftest import QUBE, ROOT
from .test_verify import write_gains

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

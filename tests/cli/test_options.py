"""Each option's check, as the command line reports it: exit 1, one line naming the flag.

The checks live once, in ``rip_cli.core.options``; the core runs them and the command line
prints the refusal with the option's flag (docs/contract.md, Exit codes). The core's side,
naming the field, is tests/core/test_options.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from tests.conftest import QUBE

#: Balancing gains for the QUBE (LQR with rip design's weights); only their options are refused here.
K_QUBE = [[-2.23606798, 49.12081648, -1.85403551, 4.29413132]]


@pytest.fixture
def files(tmp_path):
    gains = tmp_path / "gains.npz"
    save_artefact(gains, "rip.gains/1", {"K": np.asarray(K_QUBE), "dt": np.array(0.0)}, {"tool": "test"})
    log = tmp_path / "log.csv"
    log.write_text("alpha,beta,v\n" + "".join(f"{0.01 * i},{0.02 * i},{(-1) ** i}\n" for i in range(200)))
    return {"gains": str(gains), "log": str(log), "out": str(tmp_path / "out")}


CASES = {
    "simulate --duration": (["simulate", QUBE, "-o", "{out}.csv", "--duration", "-1"],
                            "--duration must be a positive number of seconds, got -1"),
    "simulate --substeps": (["simulate", QUBE, "-o", "{out}.csv", "--substeps", "0"],
                            "--substeps must be at least 1 and at most 1000, got 0"),
    "simulate --velocity-cutoff": (["simulate", QUBE, "-o", "{out}.csv", "--velocity-cutoff", "0"],
                                   "--velocity-cutoff must be a positive frequency (Hz), got 0"),
    "simulate --noise-std": (["simulate", QUBE, "-o", "{out}.csv", "--noise-std", "-0.1"],
                             "--noise-std must be zero or positive (rad), got -0.1"),
    "simulate --input-delay": (["simulate", QUBE, "-o", "{out}.csv", "--input-delay", "101"],
                               "--input-delay must be a number of samples from 0 to 100, got 101"),
    "simulate --amplitude": (["simulate", QUBE, "-o", "{out}.csv", "--amplitude", "1e4"],
                             "--amplitude must be a voltage from 0 to 1000 V, got 10000"),
    "simulate --frequency": (["simulate", QUBE, "-o", "{out}.csv", "--excitation", "square", "--frequency", "0"],
                             "--frequency must be a positive frequency (Hz), got 0"),
    "simulate --coulomb": (["simulate", QUBE, "-o", "{out}.csv", "--coulomb", "-0.01"],
                           "--coulomb must be a torque >= 0 (N m), got -0.01"),
    "simulate --dropouts": (["simulate", QUBE, "-o", "{out}.csv", "--dropouts", "-2"],
                            "--dropouts must be a whole number of runs >= 0, got -2"),
    "verify --region-max": (["verify", "{gains}", "--rig", QUBE, "--region", "--region-max", "1.6"],
                            "--region-max must be a tilt between 0 and pi/2 rad, got 1.6"),
    "verify --monte-carlo": (["verify", "{gains}", "--rig", QUBE, "--monte-carlo", "-5"],
                             "--monte-carlo must be a whole number of plants >= 0, got -5"),
    "verify --x0 hanging --monte-carlo": (["verify", "{gains}", "--rig", QUBE, "--x0", "hanging", "--monte-carlo", "-5"],
                                          "--monte-carlo must be a whole number of plants >= 0, got -5"),
    "verify --spread": (["verify", "{gains}", "--rig", QUBE, "--monte-carlo", "2", "--spread", "1.5"],
                        "--spread must be a fraction in [0, 1), got 1.5"),
    "verify --duration": (["verify", "{gains}", "--rig", QUBE, "--duration", "0"],
                          "--duration must be a positive number of seconds, got 0"),
    "verify --substeps": (["verify", "{gains}", "--rig", QUBE, "--substeps", "1001"],
                          "--substeps must be at least 1 and at most 1000, got 1001"),
    "sweep --monte-carlo": (["sweep", "--rig", QUBE, "-o", "{out}.csv", "--monte-carlo", "0"],
                            "--monte-carlo must be a whole number of plants >= 1, got 0"),
    "sweep --spread": (["sweep", "--rig", QUBE, "-o", "{out}.csv", "--monte-carlo", "2", "--spread", "-0.1"],
                       "--spread must be a fraction in [0, 1), got -0.1"),
    "report --monte-carlo": (["report", "--gains", "{gains}", "--rig", QUBE, "-o", "{out}.html", "--monte-carlo", "-1"],
                             "--monte-carlo must be a whole number of plants >= 0, got -1"),
    "linearize --dt": (["linearize", QUBE, "-o", "{out}.npz", "--dt", "2"], "--dt must be between 1e-06 and 1 s, got 2"),
    "identify --dt": (["identify", "{log}", "--time-col", "none", "--dt", "0"], "--dt must be between 1e-06 and 1 s, got 0"),
    "identify --feedback-velocity-cutoff": (
        ["identify", "{log}", "--dt", "0.002", "--estimate-feedback", "--feedback-velocity-cutoff", "-8"],
        "--feedback-velocity-cutoff must be a positive frequency (Hz), got -8"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_refused_value_is_one_line_naming_the_flag(rip, files, case):
    args, message = CASES[case]
    res = rip(*(arg.format(**files) if isinstance(arg, str) else arg for arg in args))
    assert res.exit_code == 1, (res.exit_code, res.stderr)
    assert res.stderr == f"rip: error: {message}\n"
    assert res.stdout == ""


def test_a_negative_seed_is_refused_while_parsing(rip, files):
    """Click checks --seed's minimum (the spec's); still exit 1, one line (docs/contract.md, Exit codes)."""
    res = rip("simulate", QUBE, "-o", files["out"] + ".csv", "--seed", "-1")
    assert res.exit_code == 1 and res.stderr.startswith("rip: error: --seed") and res.stderr.count("\n") == 1

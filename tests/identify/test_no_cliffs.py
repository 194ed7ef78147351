"""No cliffs (docs/contract.md, "rip identify", "Identifying under the lab's controller"): under a
controller file, the filter cut-off and rho3 are continuous in the logs. The same balancing logs
with one sample moved by one encoder count across the 0.3 rad that once decided "the pendulum
never leaves the top" (10 Hz and rho3 held, else 3 Hz and rho3 free) change no rho by more than
its standard error and no held-out fit by more than 1 point."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest

from rip_cli.identify.files import identify_logs
from rip_cli.identify.logs import UPRIGHT_TILT, LogOptions
from rip_cli.identify.pipeline import IdentifySettings
from tests.conftest import QUBE, ROOT

DATA = ROOT / "data" / "qube2_decar_upright"
LOGS = sorted(str(p) for p in DATA.glob("*.csv.gz"))
CONTROLLER = ROOT / "configs" / "controllers" / "qube_decar_pd.yaml"
OPTIONS = LogOptions(alpha_col="theta", beta_col="alpha", v_col="plant_input")
COUNT = 2 * math.pi / 2048  # the pendulum encoder's step
WIDTH = 8.0  # samples: a smooth bump, far below what the dropout detector calls a jump


def _tilted(source: str, peak: float, extra_counts: int) -> str:
    """The log's text with its pendulum's largest tilt raised smoothly to ``peak`` rad, and
    ``extra_counts`` encoder counts more at that one sample."""
    lines = gzip.open(source, "rt").read().splitlines()
    header = [name.strip() for name in lines[0].split(",")]
    rows = [[float(x) for x in line.split(",")] for line in lines[1:] if line.strip()]
    data = np.array(rows)
    col = header.index("alpha")  # the pendulum, 0 upright (rip's beta = -alpha)
    k = int(np.argmax(np.abs(data[:, col])))
    sign = math.copysign(1.0, data[k, col])
    bump = (peak - abs(data[k, col])) * np.exp(-0.5 * ((np.arange(len(data)) - k) / WIDTH) ** 2)
    data[:, col] += sign * bump
    data[k, col] += sign * extra_counts * COUNT
    return ",".join(header) + "\n" + "\n".join(",".join(repr(float(x)) for x in row) for row in data) + "\n"


@pytest.fixture(scope="module")
def across(tmp_path_factory):
    """The README's four fitted runs, the first with its largest tilt half a count below 0.3 rad
    (``below``) or half a count above it (``above``): one sample, one encoder count apart."""
    base = tmp_path_factory.mktemp("cliff")
    out = {}
    for name, counts in (("below", 0), ("above", 1)):
        path = base / name / "run0.csv"
        path.parent.mkdir()
        path.write_text(_tilted(LOGS[0], UPRIGHT_TILT - 0.5 * COUNT, counts))
        out[name] = [str(path), *LOGS[1:4]]
    return out


def _identify(logs, refine: bool):
    result, _ = identify_logs(logs, OPTIONS, IdentifySettings(refine=refine, validate_window=2.0),
                              controller=CONTROLLER, compare=QUBE, validate=LOGS[4:])
    return result.to_dict()


def _no_cliff(below: dict, above: dict):
    for name in below["rho"]:
        change = abs(above["rho"][name] - below["rho"][name])
        assert change <= max(below["std"][name], above["std"][name]), (name, below["rho"][name], above["rho"][name])
    for angle in ("alpha", "beta"):
        assert abs(above["validation"][f"{angle}_fit"] - below["validation"][f"{angle}_fit"]) <= 1.0, angle
    assert abs(above["fit"]["filter"]["cutoff_hz"] - below["fit"]["filter"]["cutoff_hz"]) < 0.01


def test_the_tilt_reaches_across_the_old_boundary_by_one_count(across):
    from rip_cli.identify.logs import max_tilt, read_log

    tilts = {name: max_tilt(read_log(open(logs[0], "rb").read(), "log", OPTIONS.__class__(
        alpha_col="theta", beta_col="alpha", v_col="plant_input", beta_sign=-1))) for name, logs in across.items()}
    assert tilts["below"] < UPRIGHT_TILT < tilts["above"]
    assert tilts["above"] - tilts["below"] == pytest.approx(COUNT, rel=1e-6)


def test_the_least_squares_has_no_cliff_at_the_top(across):
    _no_cliff(_identify(across["below"], False), _identify(across["above"], False))


@pytest.mark.slow
def test_the_refined_model_has_no_cliff_at_the_top(across):
    below, above = _identify(across["below"], True), _identify(across["above"], True)
    assert below["refine"]["converged"] and above["refine"]["converged"]
    _no_cliff(below, above)

"""identify_logs (the orchestration of `rip identify`) and the settings that travel with the artefact."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts import load_artefact
from rip_cli.differentiate import ButterworthDifference, SavitzkyGolay
from rip_cli.errors import InputError
from rip_cli.identify import LeastSquaresIdentifier, identifier_from_meta, identify_logs, read_identified_logs
from rip_cli.logs import LogOptions, format_log

from .conftest import QUBE


@pytest.fixture(scope="module")
def logs(tmp_path_factory, qube_rig):
    from rip_cli.simulate import simulate_experiment

    d = tmp_path_factory.mktemp("logs")
    for name, seed in (("fit.csv", 1), ("val.csv", 2)):
        sim = simulate_experiment(qube_rig, duration=6.0, seed=seed)
        (d / name).write_bytes(format_log(sim.columns()))
    return d


def test_provenance_roles_and_log_options(logs):
    found, provenance = identify_logs([str(logs / "fit.csv")], LogOptions(), validate=[str(logs / "val.csv")],
                                      compare=QUBE)
    roles = [entry.get("role") for entry in provenance.inputs]
    assert roles == [None, "validation", "compare"]
    assert found.validation is not None and found.to_dict()["compare"]["rig"] == "qube-servo-2"
    meta = found.meta()
    assert meta["log_options"] == {k: getattr(LogOptions(), k) for k in LogOptions.__dataclass_fields__}
    assert meta["identifier"]["least_squares"] == {
        "differentiator": None, "cutoff_hz": 3.0, "filter_order": 4, "feedback": None, "estimate_feedback": False,
        "feedback_about": "upright", "velocity_cutoff": 8.0, "fit_beta_offset": True, "v_max": None,
        "feedback_delay": 0}
    assert meta["identifier"]["refine"] is None


def test_orchestration_errors_name_the_input(logs):
    with pytest.raises(InputError, match="holds the same data as log"):
        identify_logs([str(logs / "fit.csv"), str(logs / "fit.csv")])
    with pytest.raises(InputError, match="standard input"):
        identify_logs(["-"], validate=["-"])
    with pytest.raises(InputError, match="unknown 'spline'"):
        identify_logs([str(logs / "fit.csv")], differentiator="spline")


@pytest.mark.parametrize("args, expect", [
    ((), LeastSquaresIdentifier(None, 3.0)),
    (("--differentiator", "butterworth", "--filter-cutoff", "4"), LeastSquaresIdentifier(ButterworthDifference(15.0), 4.0)),
    (("--window", "21", "--refine"), LeastSquaresIdentifier(SavitzkyGolay(21), 3.0)),
])
def test_the_artefact_records_the_identifier_and_report_rebuilds_it(rip, logs, tmp_path, args, expect):
    rho = tmp_path / "rho.npz"
    res = rip("identify", logs / "fit.csv", "-o", rho, "--json", *args)
    assert res.exit_code == 0, res.stderr
    meta = load_artefact(rho, "rip.rho/1").meta
    rebuilt = identifier_from_meta(meta)
    assert rebuilt.cutoff_hz == expect.cutoff_hz and rebuilt.filter_order == expect.filter_order
    want = None if expect.differentiator is None else expect.differentiator.to_dict()
    assert (None if rebuilt.differentiator is None else rebuilt.differentiator.to_dict()) == want
    assert (meta["identifier"]["refine"] is not None) == ("--refine" in args)
    if "--refine" in args:
        assert meta["identifier"]["refine"]["window"] == 0.5
    # Read back the way identify read it: the same fit, to the last digit.
    segments, identifier, warnings = read_identified_logs(rho, [str(logs / "fit.csv")])
    assert warnings == []
    refit = identifier.fit(segments)
    ls = res.json().get("least_squares", res.json())
    np.testing.assert_array_equal(np.array(list(ls["rho"].values())), refit.rho_)


def test_old_artefacts_are_read_too():
    old = {"identifier": {"filter_cutoff": 4.0, "differentiator": "butterworth", "window": None}}
    rebuilt = identifier_from_meta(old)
    assert rebuilt.cutoff_hz == 4.0 and rebuilt.differentiator.to_dict() == ButterworthDifference(15.0).to_dict()
    assert identifier_from_meta({}).differentiator is None


def test_report_warns_on_a_log_the_model_did_not_come_from(rip, logs, tmp_path):
    rho = tmp_path / "rho.npz"
    assert rip("identify", logs / "fit.csv", "-o", rho, "--quiet").exit_code == 0
    _, _, warnings = read_identified_logs(rho, [str(logs / "val.csv")])
    assert len(warnings) == 1 and "is not one" in warnings[0] and "val.csv" in warnings[0]

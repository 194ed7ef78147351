"""The one loader of ``rip.rho/1`` (docs/contract.md, Artefacts): what it returns and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.rho import RhoArtefact, load_rho_artefact, loop_input_delay
from rip_cli.artefacts.store import save_artefact
from rip_cli.core.errors import InputError

RHO = np.array([3.0, 1.0, 0.75, 0.1, 0.3, 60.0, 90.0])


def _write(tmp_path, **arrays) -> str:
    path = tmp_path / "rho.npz"
    save_artefact(path, "rip.rho/1", {"rho": RHO, "rho_cov": np.eye(7) * 1e-6, **arrays},
                  {"tool": "rip", "lineage": [{"tool": "rip", "note": "parent"}]})
    return str(path)


def test_everything_a_consumer_needs_in_one_type(tmp_path):
    path = _write(tmp_path, delay=np.array(1.5), feedback_K=np.array([1.0, 2.0, 3.0, 4.0]),
                  feedback_about=np.array("hanging"), feedback_v0=np.array(0.25),
                  feedback_estimated=np.array(True), feedback_cov=np.eye(5))
    model = load_rho_artefact(path)
    assert isinstance(model, RhoArtefact)
    np.testing.assert_array_equal(model.rho, RHO)
    np.testing.assert_array_equal(model.rho_cov, np.eye(7) * 1e-6)
    assert model.delay == 1.5 and model.source == path and len(model.sha256) == 64
    assert model.lineage == [{"tool": "rip", "note": "parent"}]
    inner = model.inner_loop
    np.testing.assert_array_equal(inner.K, [1.0, 2.0, 3.0, 4.0])
    assert inner.about == "hanging" and inner.v0 == 0.25
    np.testing.assert_array_equal(inner.cov, np.eye(5))


def test_a_model_without_delay_or_inner_loop(tmp_path):
    model = load_rho_artefact(_write(tmp_path))
    assert model.delay is None and model.inner_loop is None


def test_the_delay_a_loop_runs_with(tmp_path):
    model = load_rho_artefact(_write(tmp_path, delay=np.array(1.5)))
    delay, note = loop_input_delay(model, None)
    assert delay == 1.5 and "input delay identified" in note and model.source in note
    assert loop_input_delay(model, 0.0) == (0.0, None)  # a delay given wins
    assert loop_input_delay(load_rho_artefact(_write(tmp_path)), None) == (None, None)  # the rig's
    assert loop_input_delay(None, 2) == (2, None)


@pytest.mark.parametrize("arrays, message", [
    ({"delay": np.array(-1.0)}, "'delay' must be a number of samples from 0 to 100, got -1"),
    ({"delay": np.array([1.0, 2.0])}, "array 'delay' has shape (2,)"),
    ({"feedback_K": np.ones(3)}, "array 'feedback_K' has shape (3,)"),
    ({"rho_cov": np.triu(np.ones((7, 7)))}, "'rho_cov' is not symmetric"),
    ({"rho_cov": -np.eye(7)}, "'rho_cov' has a negative eigenvalue"),
])
def test_refused_with_the_array_named(tmp_path, arrays, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load_rho_artefact(_write(tmp_path, **arrays))


def test_the_cli_names_a_bad_delay(rip, tmp_path):
    from tests.conftest import QUBE

    path = _write(tmp_path, delay=np.array(-1.0))
    result = rip("simulate", QUBE, "--model", path, "--duration", "0.1", "-o", tmp_path / "log.csv")
    assert result.exit_code == 1
    assert "'delay' must be a number of samples from 0 to 100, got -1" in result.stderr
    assert "Traceback" not in result.stderr
    assert not (tmp_path / "log.csv").exists()

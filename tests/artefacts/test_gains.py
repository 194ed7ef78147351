"""The one loader of ``rip.gains/1`` (docs/contract.md, Artefacts), and the one reader of
``GAINS.npz|k1,k2,k3,k4``: what they return and what they refuse."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.gains import GainsArtefact, gains_argument, load_gains
from rip_cli.artefacts.store import save_artefact
from rip_cli.core.errors import InputError

K = np.array([[-2.236, 49.121, -1.854, 4.294]])
RHO = np.array([3.0, 1.0, 0.75, 0.1, 0.3, 60.0, 90.0])
LINEAR_META = {"tool": "rip", "inputs": [{"path": "rho.npz", "sha256": "a" * 64, "schema": "rip.rho/1"}],
               "lineage": [{"tool": "rip", "fit": {"r2_E": 0.99, "r2_F": 0.98, "rmse": 1.0}}]}


def _write(tmp_path, meta=None, **arrays) -> str:
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": K, "dt": np.array(0.002), **arrays},
                  {"tool": "rip", "method": "dlqr", "lineage": [LINEAR_META]} if meta is None else meta)
    return str(path)


def test_everything_a_consumer_needs_in_one_type(tmp_path):
    path = _write(tmp_path, delay=np.array(1))
    gains = load_gains(path)
    assert isinstance(gains, GainsArtefact)
    np.testing.assert_array_equal(gains.K, K)
    assert gains.dt == 0.002 and gains.delay == 1 and isinstance(gains.delay, int)
    assert gains.method == "dlqr" and gains.swingup is None
    assert gains.source == gains.path == path and len(gains.sha256) == 64 and gains.schema == "rip.gains/1"
    assert gains.lineage == [LINEAR_META]
    assert gains.designed_from() == LINEAR_META["inputs"][0]
    assert gains.lineage_fit() == {"r2_E": 0.99, "r2_F": 0.98}


def test_the_delay_designed_for_is_whole_fractional_or_unknown(tmp_path):
    assert load_gains(_write(tmp_path, delay=np.array(1.5))).delay == 1.5
    continuous = load_gains(_write(tmp_path, meta={}, dt=np.array(0.0)))
    assert continuous.dt == 0.0 and continuous.delay is None and continuous.method is None
    assert load_gains(_write(tmp_path, meta={}, method=np.array("lqr"))).method == "lqr"


def test_a_mismatch_names_both_models(tmp_path):
    gains = load_gains(_write(tmp_path))
    assert gains.mismatch("a" * 64, "rho.npz") is None
    said = gains.mismatch("b" * 64, "other.npz")
    assert said is not None and "designed from rho.npz" in said and "other.npz" in said
    assert load_gains(_write(tmp_path, meta={})).mismatch("b" * 64, "x") is None  # no lineage: nothing to compare


def test_the_swing_up_is_checked_when_loaded(tmp_path):
    names = np.array(["energy_gain", "catch_angle"])
    gains = load_gains(_write(tmp_path, swingup_params=np.array([1.0, 0.3]), swingup_names=names, swingup_rho=RHO))
    assert gains.swingup is not None and gains.swingup.names == ("energy_gain", "catch_angle")
    np.testing.assert_array_equal(gains.swingup.rho, RHO)
    with pytest.raises(InputError, match=r"gains\.npz: has 'swingup_params' but no 'swingup_names'"):
        load_gains(_write(tmp_path, swingup_params=np.array([1.0])))
    with pytest.raises(InputError, match="'swingup_params' must be a 1-D array"):
        load_gains(_write(tmp_path, swingup_params=np.ones((2, 2)), swingup_names=names, swingup_rho=RHO))
    with pytest.raises(InputError, match="'swingup_rho'"):
        load_gains(_write(tmp_path, swingup_params=np.array([1.0, 0.3]), swingup_names=names))


def test_malformed_gains_are_named(tmp_path):
    path = tmp_path / "g.npz"
    save_artefact(path, "rip.gains/1", {"K": np.ones((1, 3)), "dt": np.array(0.002)}, {})
    with pytest.raises(InputError, match=r"g\.npz: array 'K' has shape \(1, 3\)"):
        load_gains(path)


def test_the_bytes_read_already_are_not_read_again(tmp_path, monkeypatch):
    path = _write(tmp_path)
    data = open(path, "rb").read()

    def refuse(path, what="input"):
        raise AssertionError("read again")

    monkeypatch.setattr("rip_cli.artefacts.store.read_input_bytes", refuse)
    np.testing.assert_array_equal(load_gains(path, data=data).K, K)


def test_gains_written_out_or_an_artefact(tmp_path):
    K4, artefact = gains_argument("1, -2, 0.5, 3e-1", "--feedback")
    np.testing.assert_allclose(K4, [1, -2, 0.5, 0.3])
    assert artefact is None
    path = _write(tmp_path)
    K4, artefact = gains_argument(path, "--hidden-gains")
    np.testing.assert_array_equal(K4, K.reshape(4))
    assert artefact is not None and artefact.path == path


@pytest.mark.parametrize("bad", ["1,2,3", "1,2,3,x", "1,2,3,nan", "__import__('os')"])
@pytest.mark.parametrize("option", ["--feedback", "--hidden-gains"])
def test_gains_written_out_parse_strictly_naming_the_option(bad, option):
    with pytest.raises(InputError, match=f"^{option}"):
        gains_argument(bad, option)

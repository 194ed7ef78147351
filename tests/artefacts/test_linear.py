"""The one loader of ``rip.linear/1`` (docs/contract.md, Artefacts): what it returns and what it refuses."""

from __future__ import annotations

import numpy as np
import pytest

from rip_cli.artefacts.linear import LinearArtefact, load_linear
from rip_cli.artefacts.store import save_artefact
from rip_cli.core.errors import InputError

RHO = np.array([3.0, 1.0, 0.75, 0.1, 0.3, 60.0, 90.0])
A = np.arange(16.0).reshape(4, 4)
B = np.array([[0.0], [0.0], [1.0], [2.0]])
OPTIONS = {"alpha_sign": -1, "beta_offset": 3.14}
RHO_META = {"tool": "rip", "command": ["/opt/bin/rip", "identify", "log.csv"], "log_options": OPTIONS}


def _write(tmp_path, meta=None, **arrays) -> str:
    path = tmp_path / "linear.npz"
    save_artefact(path, "rip.linear/1", {"A": A, "B": B, **arrays},
                  {"tool": "rip", "lineage": [RHO_META]} if meta is None else meta)
    return str(path)


def test_a_continuous_model(tmp_path):
    linear = load_linear(_write(tmp_path, rho=RHO))
    assert isinstance(linear, LinearArtefact)
    np.testing.assert_array_equal(linear.A, A)
    np.testing.assert_array_equal(linear.B, B)
    np.testing.assert_array_equal(linear.rho, RHO)
    assert linear.dt is None and linear.delay == 0 and linear.Ad is None and linear.Bd is None
    assert linear.lineage == [RHO_META] and len(linear.sha256) == 64
    assert linear.log_options() == (OPTIONS, "rip identify log.csv")


def test_a_sampled_model_with_its_delay(tmp_path):
    sampled = {"Ad": np.eye(4), "Bd": B * 0.002, "dt": np.array(0.002)}
    linear = load_linear(_write(tmp_path, meta={}, delay=np.array(1), **sampled))
    assert linear.dt == 0.002 and linear.delay == 1 and isinstance(linear.delay, int) and linear.rho is None
    np.testing.assert_array_equal(linear.Ad, np.eye(4))
    assert load_linear(_write(tmp_path, meta={}, delay=np.array(1.5), **sampled)).delay == 1.5
    assert load_linear(_write(tmp_path, meta={}, **sampled)).delay == 0
    assert load_linear(_write(tmp_path, meta={})).log_options() == (None, None)


def test_malformed_models_are_named(tmp_path):
    with pytest.raises(InputError, match=r"linear\.npz: array 'rho' has shape \(6,\)"):
        load_linear(_write(tmp_path, rho=np.ones(6)))
    with pytest.raises(InputError, match=r"linear\.npz: has no array 'Ad'"):
        load_linear(_write(tmp_path, dt=np.array(0.002)))
    with pytest.raises(InputError, match=r"linear\.npz: 'dt' must be"):
        load_linear(_write(tmp_path, dt=np.array(0.0), Ad=np.eye(4), Bd=B))

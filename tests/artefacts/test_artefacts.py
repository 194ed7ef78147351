"""Artefacts (rip_cli/artefacts/store.py; docs/contract.md, Files): npz round trips, schema checks, atomic writes."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rip_cli.artefacts.store import Provenance, load_artefact, save_artefact
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import check_memory, read_input_bytes, sha256_bytes
from rip_cli.core.transaction import Transaction, atomic_write

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=25, deadline=None)
@given(K=st.lists(finite, min_size=4, max_size=4), dt=st.floats(1e-4, 1.0))
def test_round_trip_keeps_every_bit(tmp_path_factory, K, dt):
    path = tmp_path_factory.mktemp("rt") / "gains.npz"
    arrays = {"K": np.array([K]), "dt": np.array(dt), "swingup_names": np.array(["a", "b"])}
    save_artefact(path, "rip.gains/1", arrays, {"tool": "test", "note": "ünïcode"})
    art = load_artefact(path, "rip.gains/1")
    assert art.schema == "rip.gains/1"
    assert art.array("K", (1, 4)).tobytes() == np.array([K]).tobytes()
    assert float(art.arrays["dt"]) == dt and art.arrays["swingup_names"].tolist() == ["a", "b"]
    assert art.meta["note"] == "ünïcode"


def test_the_wrong_schema_is_named(tmp_path):
    path = tmp_path / "rho.npz"
    save_artefact(path, "rip.rho/1", {"rho": np.ones(7)}, {"tool": "test"})
    with pytest.raises(InputError, match=r"rip\.gains/1") as exc:
        load_artefact(path, "rip.gains/1")
    assert "rip.rho/1" in str(exc.value)


def test_a_wrong_shape_is_named(tmp_path):
    path = tmp_path / "gains.npz"
    save_artefact(path, "rip.gains/1", {"K": np.ones((2, 4))}, {"tool": "test"})
    with pytest.raises(InputError, match=r"'K'.*\(2, 4\).*\(1, 4\)|'K'.*\(1, 4\).*\(2, 4\)"):
        load_artefact(path, "rip.gains/1").array("K", (1, 4))


def test_object_arrays_are_refused_not_unpickled(tmp_path):
    """npz only with allow_pickle=False: an object member is an input error, never code run."""
    path = tmp_path / "evil.npz"
    save_artefact(path, "rip.gains/1", {"K": np.ones((1, 4))}, {"tool": "test"})
    with zipfile.ZipFile(path, "a") as z:
        with z.open("evil.npy", "w") as handle:
            np.lib.format.write_array(handle, np.array([object()], dtype=object), allow_pickle=True)
    with pytest.raises(InputError):
        load_artefact(path, "rip.gains/1")


def test_not_an_artefact(tmp_path):
    path = tmp_path / "x.npz"
    path.write_bytes(b"this is not a zip")
    with pytest.raises(InputError, match="x.npz"):
        load_artefact(path, "rip.gains/1")


def test_provenance_records_inputs_by_hash(tmp_path):
    data = b"t,alpha\n0,0\n"
    prov = Provenance()
    prov.add_file(tmp_path / "log.csv", data, role="log")
    meta = prov.meta(tool="test")
    assert json.dumps(meta)  # plain JSON
    assert sha256_bytes(data) in json.dumps(meta)


def test_a_file_read_already_is_recorded_by_its_digest(tmp_path):
    """The same entry as from its bytes: a loaded rig's sha256 records it without a second read."""
    data = b"name: rig\n"
    by_bytes, by_digest = Provenance(), Provenance()
    by_bytes.add_file(tmp_path / "rig.yaml", data, role="compare")
    by_digest.add_digest(tmp_path / "rig.yaml", sha256_bytes(data), role="compare")
    assert by_bytes.inputs == by_digest.inputs == [{"path": str(tmp_path / "rig.yaml"), "sha256": sha256_bytes(data),
                                                    "role": "compare"}]


def test_atomic_write_outside_a_run_replaces_whole(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old")
    atomic_write(path, "new text")
    assert path.read_text() == "new text"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]  # no temporary left


def test_a_transaction_writes_only_on_commit(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    with Transaction() as run:
        atomic_write(a, "A")
        atomic_write(b, b"B")
        assert not a.exists() and not b.exists()  # staged
        run.commit()
    assert a.read_text() == "A" and b.read_bytes() == b"B"
    with Transaction() as run:
        atomic_write(a, "changed")
        run.abort()
    assert a.read_text() == "A" and sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_input_size_limit(tmp_path, monkeypatch):
    path = tmp_path / "big.csv"
    path.write_bytes(b"x" * (2 * 1024 * 1024))
    monkeypatch.setenv("RIP_MAX_INPUT_MB", "1")
    with pytest.raises(InputError, match="big.csv"):
        read_input_bytes(path, "log")
    monkeypatch.setenv("RIP_MAX_INPUT_MB", "3")
    assert len(read_input_bytes(path, "log")) == 2 * 1024 * 1024


def test_memory_guard_gives_both_figures(monkeypatch):
    monkeypatch.setenv("RIP_MAX_MEMORY_MB", "10")
    check_memory(1e6, "a small run", "none needed")
    with pytest.raises(InputError) as exc:
        check_memory(50e6, "--monte-carlo 9", "use fewer plants")
    message = str(exc.value)
    assert "--monte-carlo 9" in message and "use fewer plants" in message and "10" in message


def test_only_the_arrays_a_schema_names_are_written(tmp_path):
    """docs/contract.md, Artefacts: a reader loads only those, so no other is written."""
    with pytest.raises(ValueError, match="z are not named by rip.gains/1"):
        save_artefact(tmp_path / "g.npz", "rip.gains/1", {"K": np.zeros((1, 4)), "dt": np.array(0.0), "z": np.ones(2)},
                      {})
    assert not (tmp_path / "g.npz").exists()

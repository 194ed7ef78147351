"""The fuzz suite, extended: artefact meta of every shape, npz members, devices,
FIFOs and symlinks as inputs, and hostile option values. Each ends in exit 1 or 2 with one
message, never a traceback (``run_rip`` re-raises anything that escapes a command)."""

from __future__ import annotations

import io
import json
import os
import threading
import zipfile

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from tests.conftest import QUBE, run_rip

from .test_hardening import FUZZ, SHORT_VERIFY, inputs, run_all  # noqa: F401 - the fixture is used by name

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")


def npz_with_meta(valid: bytes, meta_text: str) -> bytes:
    with np.load(io.BytesIO(valid), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["meta"] = np.array(meta_text)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    return buffer.getvalue()


JSON_LEAVES = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False, allow_infinity=False),
                        st.text(max_size=10))
JSON_VALUES = st.recursive(JSON_LEAVES, lambda children: st.one_of(
    st.lists(children, max_size=4), st.dictionaries(st.sampled_from(
        ["inputs", "lineage", "command", "path", "sha256", "schema", "role", "tool", "created_utc", "x"]),
        children, max_size=4)), max_leaves=20)


@pytest.mark.parametrize("kind", ["rho", "gains"])
@FUZZ
@given(meta=st.dictionaries(st.sampled_from(["inputs", "lineage", "command", "tool", "version", "created_utc",
                                             "log_options", "identifier", "x"]), JSON_VALUES, max_size=5))
def test_meta_of_every_shape(tmp_path, inputs, kind, meta):
    run_all(tmp_path, kind, npz_with_meta(inputs[kind], json.dumps(meta)), inputs, must_fail=False)


@pytest.mark.parametrize("meta, message", [
    ("[" * 10_000 + "]" * 10_000, "meta"),
    ('{"x": NaN}', "NaN is not a JSON number"),
    ('{"x": Infinity}', "not valid JSON"),
    ('{"inputs": 3}', "'meta.inputs' must be a list of objects"),
    ('{"inputs": [{"path": 1, "sha256": "a"}]}', "must be text"),
    ('{"lineage": [1]}', "'meta.lineage' must be a list of objects"),
    ('{"lineage": [{"lineage": [{"command": "rip x"}]}]}', "command' must be a list of strings"),
    ('{"command": [1, 2]}', "must be a list of strings"),
    ('{"x": ' + "[" * 100 + "]" * 100 + "}", "nested more than 64 levels"),
    ('"just text"', "not a JSON object"),
])
def test_malformed_meta_is_named(tmp_path, inputs, meta, message):
    path = tmp_path / "gains.npz"
    path.write_bytes(npz_with_meta(inputs["gains"], meta))
    for args in (["show", path], ["verify", path, "--rig", QUBE, *SHORT_VERIFY]):
        res = run_rip(*args)
        assert res.exit_code == 1 and message in res.stderr, (args, res.stderr)


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _npy_header(shape, dtype="<f8") -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def _members(valid: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(valid)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


@pytest.mark.parametrize("edit, message", [
    (lambda m: {**m, "notes.txt": b"hello"}, "member notes.txt is not a .npy array"),
    (lambda m: {**m, "K.npy": _npy_header((10**9,))}, "declares an array of 7.45 GB"),
    (lambda m: {**m, "K.npy": _npy_header((1, 4)) + b"\0" * 8}, "declares shape (1, 4)"),
    (lambda m: {**m, "K.npy": _npy_header((2, 2), "|O") + b"\0" * 32}, "pickled"),
    (lambda m: {**m, "K.npy": b"\x93NUMPY\x09\x00garbage"}, "is not a readable .npy array"),
    (lambda m: {**m, **{f"x{i}.npy": m["dt.npy"] for i in range(300)}}, "members; a rip artefact has at most 256"),
])
def test_npz_members_are_checked_before_loading(tmp_path, inputs, edit, message):
    path = tmp_path / "gains.npz"
    path.write_bytes(_zip(edit(_members(inputs["gains"]))))
    res = run_rip("show", path)
    assert res.exit_code == 1 and message in res.stderr, res.stderr


def test_a_zip_bomb_member_is_refused_unread(tmp_path, inputs):
    members = _members(inputs["gains"])
    members["K.npy"] = _npy_header((10**8,)) + b"\0" * (8 * 10**8 // 100)  # 8 MB of zeros compresses to KB
    path = tmp_path / "gains.npz"
    data = _zip(members)
    assert len(data) < 200_000
    path.write_bytes(data)
    res = run_rip("show", path)
    assert res.exit_code == 1 and "above the 64 MB a rip array may hold" in res.stderr


@pytest.mark.parametrize("kind", ["rig", "log", "gains"])
def test_devices_as_inputs(tmp_path, inputs, kind):
    args = {"rig": ["linearize", "/dev/null", "-o", tmp_path / "x.npz"],
            "log": ["identify", "/dev/null"],
            "gains": ["show", "/dev/null"]}[kind]
    res = run_rip(*args)
    assert res.exit_code == 1 and ("empty" in res.stderr or "not a" in res.stderr), res.stderr
    res = run_rip(*args[:1], "/dev/zero", *args[2:], "--max-input-mb", "1")
    assert res.exit_code == 1 and "input limit" in res.stderr


def test_a_fifo_as_input_is_read(tmp_path, inputs):
    fifo = tmp_path / "log.csv"
    os.mkfifo(fifo)

    def writer():
        with open(fifo, "wb") as handle:
            handle.write(inputs["log"])

    thread = threading.Thread(target=writer)
    thread.start()
    res = run_rip("identify", fifo, "--json")
    thread.join(10)
    assert res.exit_code == 0, res.stderr
    assert res.json()["samples"] > 1000


def test_symlinks_as_inputs(tmp_path):
    (tmp_path / "folder").mkdir()
    (tmp_path / "to_folder.yaml").symlink_to(tmp_path / "folder")
    (tmp_path / "dangling.yaml").symlink_to(tmp_path / "missing.yaml")
    (tmp_path / "loop.yaml").symlink_to(tmp_path / "loop.yaml")
    (tmp_path / "good.yaml").symlink_to(QUBE)
    for name, message in (("to_folder.yaml", "is a directory"), ("dangling.yaml", "no such file"),
                          ("loop.yaml", "cannot be read")):
        res = run_rip("linearize", tmp_path / name, "-o", tmp_path / "x.npz")
        assert res.exit_code == 1 and message in res.stderr, (name, res.stderr)
    assert run_rip("linearize", tmp_path / "good.yaml", "-o", tmp_path / "x.npz", "-q").exit_code == 0
    res = run_rip("linearize", QUBE, "-o", tmp_path / "loop.yaml")
    assert res.exit_code == 1 and "symbolic links" in res.stderr


@pytest.mark.parametrize("args, code, message", [
    (["simulate", QUBE, "-o", "{out}", "--seed", "-1"], 1, "rip: error: --seed"),
    (["verify", "{gains}", "--rig", QUBE, "--seed", "-1"], 1, "rip: error: --seed"),
    (["design", "{linear}", "-o", "{out}", "--poles", "-1e300,-2,-3,-4"], 1, "rip: error:"),
    (["design", "{linear}", "-o", "{out}", "--poles", "-1e300,-1e300,-1e300,-1e300"], 1, "rip: error:"),
    (["design", "{linear}", "-o", "{out}", "--poles", "-1e400,-2,-3,-4"], 1, "is not finite"),
    (["design", "{linear}", "-o", "{out}", "--q", "1e308,1e308,1e308,1e308"], 1, "rip: error:"),
    (["simulate", QUBE, "-o", "{out}", "--duration", "nan"], 1, "--duration"),
    (["simulate", QUBE, "-o", "{out}", "--duration", "1e308"], 1, "--duration"),
    (["verify", "{gains}", "--rig", QUBE, "--monte-carlo", "-1"], 1, "--monte-carlo"),
    (["verify", "{gains}", "--rig", QUBE, "--monte-carlo", "1e9"], 1, "rip: error: --monte-carlo"),
    (["simulate", QUBE, "-o", "{out}", "--x0", "0,0,1e300,0", "--duration", "0.1"], (0, 1), ""),
])
def test_hostile_option_values(tmp_path, inputs, args, code, message):
    linear = tmp_path / "linear.npz"
    linear.write_bytes(inputs["linear"])
    values = {"out": tmp_path / "out.file", "gains": inputs["gains_path"], "linear": linear}
    res = run_rip(*[str(a).format(**values) if isinstance(a, str) else a for a in args])
    assert res.exit_code in (code if isinstance(code, tuple) else (code,)) and message in res.stderr, res.stderr
    assert "Traceback" not in res.stderr and len(res.stderr) < 2000

"""Hardening across every command: fuzzed CSV, YAML and npz inputs.

For every input a command reads, random bytes, truncated files, corrupted archives,
pickled arrays, NaN, huge and tiny values and wrong types must end in exit 1 or 2 with
one line on stderr, no traceback (the ``rip`` fixture re-raises any exception that
escapes a command), and the previous output file intact.
"""

from __future__ import annotations

import io
import os

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rip_cli.artefacts.store import save_artefact
from rip_cli.core.csvtable import format_log
from rip_cli.loop.simulate import excitation, simulate_rig
from rip_cli.plant.rig import load_rig
from tests.conftest import QUBE, run_rip

# A numpy RuntimeWarning would reach the user's terminal as a second, unformatted line.
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

PREVIOUS = b"previous output\n"
# RIP_FUZZ_EXAMPLES=500 python -m pytest tests/cli/test_hardening.py  for a deeper search.
FUZZ = settings(max_examples=int(os.environ.get("RIP_FUZZ_EXAMPLES", "25")), deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
SHORT_VERIFY = ["--duration", "0.4", "--x0", "0,0.05,0,0", "--settle-time", "0.2"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """Valid inputs of every kind, made once: a log, and rho, linear and gains artefacts."""
    base = tmp_path_factory.mktemp("valid")
    rig = load_rig(QUBE)
    n = 2000
    sim = simulate_rig(rig, n * 0.002, v=excitation("chirp", n, 0.002, 3.0, band=(0.2, 3.0)), excitation_name="chirp")
    (base / "log.csv").write_bytes(format_log(sim.columns()))
    (base / "replay.csv").write_text("t,v\n0,0\n0.1,1\n0.2,-1\n")
    save_artefact(base / "rho.npz", "rip.rho/1", {"rho": rig.plant.rho(), "rho_cov": np.diag((0.01 * rig.plant.rho()) ** 2)}, {})
    assert run_rip("linearize", QUBE, "-o", base / "linear.npz", "--quiet").exit_code == 0
    assert run_rip("design", base / "linear.npz", "-o", base / "gains.npz", "--quiet").exit_code == 0
    return Inputs({
        "rig": QUBE.read_bytes(),
        "log": (base / "log.csv").read_bytes(),
        "replay": (base / "replay.csv").read_bytes(),
        "rho": (base / "rho.npz").read_bytes(),
        "linear": (base / "linear.npz").read_bytes(),
        "gains": (base / "gains.npz").read_bytes(),
        "gains_path": base / "gains.npz",
    })


class Inputs(dict):
    """The valid inputs; a short repr keeps hypothesis' failure reports readable."""

    def __repr__(self) -> str:
        return f"<valid inputs: {', '.join(self)}>"


def commands(kind: str, path, out, inputs) -> list[list]:
    """Every command line that reads a file of ``kind`` from ``path``."""
    gains = inputs["gains_path"]
    return {
        "rig": [
            ["simulate", path, "-o", out, "--duration", "0.2"],
            ["linearize", path, "-o", out],
            ["verify", gains, "--rig", path, "--report", out, *SHORT_VERIFY],
        ],
        "log": [["identify", path, "-o", out]],
        "replay": [["simulate", QUBE, "-o", out, "--excitation", path, "--duration", "0.2"]],
        "rho": [["linearize", path, "-o", out],
                ["verify", gains, "--rig", QUBE, "--model", path, "--report", out, *SHORT_VERIFY]],
        "linear": [["design", path, "-o", out]],
        "gains": [
            ["verify", path, "--rig", QUBE, "--report", out, *SHORT_VERIFY],
            ["simulate", QUBE, "-o", out, "--gains", path, "--duration", "0.2"],
            ["show", path],
        ],
    }[kind]


SUFFIX = {"rig": ".yaml", "log": ".csv", "replay": ".csv", "rho": ".npz", "linear": ".npz", "gains": ".npz"}


def run_all(tmp_path, kind: str, data: bytes, inputs, must_fail: bool) -> None:
    path = tmp_path / f"input{SUFFIX[kind]}"
    path.write_bytes(data)
    for args in commands(kind, path, tmp_path / "out.file", inputs):
        out = tmp_path / "out.file"
        out.write_bytes(PREVIOUS)
        res = run_rip(*args)
        assert res.exit_code in ((1, 2) if must_fail else (0, 1, 2, 3)), (args, res.exit_code, res.stderr)
        assert "Traceback" not in res.stderr
        if res.exit_code in (1, 2):
            assert out.read_bytes() == PREVIOUS, args  # the previous output is intact
            assert res.stderr.strip(), args
        if res.exit_code == 1:
            # One error line, last; before it only warnings and progress lines (one line each).
            lines = res.stderr.strip().splitlines()
            assert lines[-1].startswith("rip: error: "), res.stderr
            assert all(line.startswith(("warning: ", "progress: ")) for line in lines[:-1]), res.stderr
        leftovers = [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers, leftovers


ALL_KINDS = ["rig", "log", "replay", "rho", "linear", "gains"]


@pytest.mark.parametrize("kind", ALL_KINDS)
@FUZZ
@given(data=st.binary(max_size=600))
def test_random_bytes(tmp_path, inputs, kind, data):
    run_all(tmp_path, kind, data, inputs, must_fail=True)


@pytest.mark.parametrize("kind", ALL_KINDS)
@FUZZ
@given(fraction=st.floats(0.0, 0.98))
def test_truncated_files(tmp_path, inputs, kind, fraction):
    valid = inputs[kind]
    cut = int(len(valid) * fraction)
    # A truncated text file may still be a valid (shorter) one; an archive never.
    run_all(tmp_path, kind, valid[:cut], inputs, must_fail=kind in ("rho", "linear", "gains"))


@pytest.mark.parametrize("kind", ["rho", "linear", "gains"])
@FUZZ
@given(flips=st.lists(st.tuples(st.integers(0, 10**6), st.integers(1, 255)), min_size=1, max_size=8))
def test_corrupted_archives(tmp_path, inputs, kind, flips):
    data = bytearray(inputs[kind])
    for position, xor in flips:
        data[position % len(data)] ^= xor
    run_all(tmp_path, kind, bytes(data), inputs, must_fail=False)


ARRAY_VALUES = st.sampled_from(
    [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e-308, 0.0, "text", "shape", "empty", "object", "bool", "complex"]
)


def mutated_npz(valid: bytes, key: str, how) -> bytes:
    with np.load(io.BytesIO(valid), allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    value = arrays.get(key, np.zeros(3))
    if how == "text":
        value = np.full(value.shape, "x")
    elif how == "shape":
        value = np.zeros(value.shape + (2,))
    elif how == "empty":
        value = np.zeros(0)
    elif how == "object":
        value = np.array([{"a": 1}, None], dtype=object)
    elif how == "bool":
        value = np.ones(value.shape, dtype=bool)
    elif how == "complex":
        value = np.full(value.shape, 1 + 1j)
    elif how == "drop":
        arrays.pop(key, None)
        value = None
    else:
        value = np.full(value.shape, how, dtype=float)
    if value is not None:
        arrays[key] = value
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # allow_pickle is on when saving: the object array is pickled
    return buffer.getvalue()


NPZ_KEYS = {"rho": ["rho", "rho_cov", "schema", "meta"], "linear": ["A", "B", "Ad", "Bd", "dt", "schema"],
            "gains": ["K", "dt", "schema", "meta"]}


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["rho", "linear", "gains"])
@FUZZ
@given(data=st.data(), how=st.one_of(ARRAY_VALUES, st.just("drop")))
def test_mutated_arrays(tmp_path, inputs, kind, data, how):
    key = data.draw(st.sampled_from(NPZ_KEYS[kind]))
    # Dropping dt leaves a valid continuous-time linear model.
    optional = how == "drop" and (kind, key) == ("linear", "dt")
    must_fail = how in (np.nan, np.inf, -np.inf, "text", "object", "drop", "empty", "shape") and not optional
    run_all(tmp_path, kind, mutated_npz(inputs[kind], key, how), inputs, must_fail=must_fail)


def test_pickled_array_is_refused_by_name(tmp_path, inputs):
    path = tmp_path / "gains.npz"
    path.write_bytes(mutated_npz(inputs["gains"], "K", "object"))
    res = run_rip("show", path)
    assert res.exit_code == 1 and "pickled" in res.stderr


YAML_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e308, -1e308, 1e-308, 10**400, 0, -1, True, None, "", "1e-3x", [1, 2], {"a": 1}]),
    st.text(max_size=8),
    st.integers(),
)


@FUZZ
@given(data=st.data(), value=YAML_VALUES)
def test_mutated_rig_values(tmp_path, inputs, data, value):
    doc = yaml.safe_load(inputs["rig"])
    section = data.draw(st.sampled_from(["plant", "sensors", "actuator", "name", "extra"]))
    if section in ("name", "extra"):
        doc[section] = value
    else:
        doc[section][data.draw(st.sampled_from(sorted(doc[section]) + ["bogus"]))] = value
    text = yaml.safe_dump(doc).encode()
    run_all(tmp_path, "rig", text, inputs, must_fail=False)


CELL_VALUES = st.sampled_from(["nan", "inf", "-inf", "1e308", "-1e308", "1e-308", "", "abc", "0x10", "1,2", '"'])


@FUZZ
@given(data=st.data(), value=CELL_VALUES)
def test_mutated_log_cells(tmp_path, inputs, data, value):
    lines = inputs["log"].decode().splitlines()
    row = data.draw(st.integers(1, len(lines) - 1))
    col = data.draw(st.integers(0, 3))
    cells = lines[row].split(",")
    cells[col] = value
    lines[row] = ",".join(cells)
    # A tiny value is a legitimate reading (though in the time column it usually breaks the order).
    run_all(tmp_path, "log", ("\n".join(lines) + "\n").encode(), inputs, must_fail=value != "1e-308")


@pytest.mark.parametrize(
    "edit",
    ["drop_column", "repeat_time", "reverse_time", "header_only", "one_row", "uneven_time", "binary_junk"],
)
def test_structural_log_damage(tmp_path, inputs, edit):
    lines = inputs["log"].decode().splitlines()
    if edit == "drop_column":
        lines = [",".join(line.split(",")[:3]) for line in lines]
    elif edit == "repeat_time":
        lines.insert(50, lines[50])
    elif edit == "reverse_time":
        lines = [lines[0]] + lines[1:][::-1]
    elif edit == "header_only":
        lines = lines[:1]
    elif edit == "one_row":
        lines = lines[:2]
    elif edit == "uneven_time":
        cells = lines[100].split(",")
        cells[0] = str(float(cells[0]) + 0.0013)
        lines[100] = ",".join(cells)
    text = ("\n".join(lines) + "\n").encode()
    if edit == "binary_junk":
        text = text[:500] + b"\x00\xff\xfe" + text[500:]
    run_all(tmp_path, "log", text, inputs, must_fail=True)


def test_numeric_warnings_do_not_reach_the_user(inputs, tmp_path):
    """Absurd weights make SciPy warn (an error under this module's filter) before rip refuses them."""
    path = tmp_path / "linear.npz"
    path.write_bytes(inputs["linear"])
    res = run_rip("design", path, "-o", tmp_path / "g.npz", "--q", "1e300,1,1,1")
    assert res.exit_code == 1
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("rip: error: LQR")

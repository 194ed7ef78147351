"""Compressed logs (docs/contract.md, Encoder log): .csv.gz, .csv.bz2 and .csv.xz read like CSV,
recognised by their magic bytes, the size limit applied to the decompressed bytes."""

from __future__ import annotations

import bz2
import gzip
import hashlib
import lzma
import resource
import subprocess
import sys

import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rip_cli.core.compressed import decompressed
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import compression_of
from tests.conftest import QUBE, run_rip

PACKERS = {"gz": gzip.compress, "bz2": bz2.compress, "xz": lzma.compress}
FORMATS = {"gz": "gzip", "bz2": "bzip2", "xz": "xz"}


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """A 4 s simulated log and the rho rip identifies from it."""
    folder = tmp_path_factory.mktemp("plain")
    log = folder / "log.csv"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "4", "-q").exit_code == 0
    res = run_rip("identify", log, "--json")
    assert res.exit_code == 0, res.stderr
    return log, res.json()["rho"]


@pytest.mark.parametrize("suffix", sorted(PACKERS))
def test_a_compressed_log_identifies_as_the_plain_one(rip, plain, tmp_path, suffix):
    log, rho = plain
    packed = tmp_path / f"log.csv.{suffix}"
    packed.write_bytes(PACKERS[suffix](log.read_bytes()))
    out = tmp_path / "rho.npz"
    res = rip("identify", packed, "-o", out, "--json")
    assert res.exit_code == 0, res.stderr
    assert res.json()["rho"] == rho
    # Provenance records the file as stored, not its decompressed bytes.
    stored = hashlib.sha256(packed.read_bytes()).hexdigest()
    assert rip("show", out, "--get", "meta.inputs.0.sha256").stdout.strip() == stored


def test_by_magic_bytes_not_by_name(rip, plain, tmp_path):
    log, rho = plain
    disguised = tmp_path / "looks_plain.csv"
    disguised.write_bytes(gzip.compress(log.read_bytes()))
    assert rip("identify", disguised, "--json").json()["rho"] == rho
    misnamed = tmp_path / "not_packed.csv.gz"
    misnamed.write_bytes(log.read_bytes())
    assert rip("identify", misnamed, "--json").json()["rho"] == rho


def test_standard_input_may_be_compressed(rip, plain):
    log, rho = plain
    res = rip("identify", "-", "--json", input=bz2.compress(log.read_bytes()))
    assert res.exit_code == 0, res.stderr
    assert res.json()["rho"] == rho


def test_a_folder_reads_its_compressed_logs_too(rip, plain, tmp_path):
    from rip_cli.core.csvtable import expand_log_paths

    log, _ = plain
    text = log.read_text()
    lines = text.splitlines(keepends=True)
    half = len(lines) // 2
    folder = tmp_path / "runs"
    folder.mkdir()
    (folder / "a.csv").write_text("".join(lines[:half]))
    (folder / "b.csv.gz").write_bytes(gzip.compress("".join(lines[:1] + lines[half:]).encode()))
    (folder / "c.csv.xz").write_bytes(lzma.compress("".join(lines[:1] + lines[half // 2:]).encode()))
    (folder / "notes.txt").write_text("not a log")
    assert [p.rsplit("/", 1)[1] for p in expand_log_paths([folder])] == ["a.csv", "b.csv.gz", "c.csv.xz"]
    held = tmp_path / "held"
    held.mkdir()
    (held / "d.csv.bz2").write_bytes(bz2.compress(text.encode()))
    res = rip("identify", folder, "--validate", held, "--json")
    assert res.exit_code == 0, res.stderr
    assert [entry["path"].rsplit("/", 1)[1] for entry in res.json()["logs"]] == ["a.csv", "b.csv.gz", "c.csv.xz"]
    assert [entry["samples"] for entry in res.json()["logs"]] == [half - 1, len(lines) - half, len(lines) - half // 2]


def test_replay_excitation_may_be_compressed(rip, tmp_path):
    replay = tmp_path / "v.csv.gz"
    replay.write_bytes(gzip.compress(b"t,v\n0,0\n0.5,1\n1,-1\n"))
    out = tmp_path / "log.csv"
    res = rip("simulate", QUBE, "-o", out, "--duration", "1", "--excitation", replay, "-q")
    assert res.exit_code == 0, res.stderr
    assert "\n" in out.read_text()


@pytest.mark.parametrize("suffix", sorted(PACKERS))
def test_a_truncated_archive_is_one_error_naming_the_file(rip, plain, tmp_path, suffix):
    log, _ = plain
    packed = PACKERS[suffix](log.read_bytes())
    cut = tmp_path / f"cut.csv.{suffix}"
    cut.write_bytes(packed[: len(packed) // 2])
    out = tmp_path / "rho.npz"
    res = rip("identify", cut, "-o", out)
    assert res.exit_code == 1 and not out.exists()
    assert res.stderr.count("rip: error:") == 1 and "Traceback" not in res.stderr
    assert f"log {cut}: the {FORMATS[suffix]} file is truncated" in res.stderr


@pytest.mark.parametrize("suffix", sorted(PACKERS))
def test_a_damaged_archive_is_one_error_naming_the_file(rip, plain, tmp_path, suffix):
    log, _ = plain
    packed = bytearray(PACKERS[suffix](log.read_bytes()))
    middle = len(packed) // 2
    packed[middle:middle + 64] = bytes(64)
    bad = tmp_path / f"bad.csv.{suffix}"
    bad.write_bytes(bytes(packed))
    res = rip("identify", bad, "--validate", bad)
    assert res.exit_code == 1 and res.stderr.count("rip: error:") == 1
    assert f"log {bad}: " in res.stderr and FORMATS[suffix] in res.stderr
    assert "damaged" in res.stderr or "truncated" in res.stderr


def test_the_limit_applies_to_the_decompressed_bytes(rip, plain, tmp_path):
    log, _ = plain
    packed = tmp_path / "log.csv.gz"
    packed.write_bytes(gzip.compress(log.read_bytes()))
    limit_mb = 1.5 * len(packed.read_bytes()) / 2**20  # the file fits, its decompressed text does not
    assert len(log.read_bytes()) > 1.5 * len(packed.read_bytes())
    res = rip("identify", packed, "--max-input-mb", f"{limit_mb:.6f}")
    assert res.exit_code == 1
    assert f"log {packed} (decompressed from gzip): is larger than the" in res.stderr and "--max-input-mb" in res.stderr


def test_twice_compressed_is_named(rip, plain, tmp_path):
    log, _ = plain
    twice = tmp_path / "log.csv.gz.gz"
    twice.write_bytes(gzip.compress(gzip.compress(log.read_bytes())))
    res = rip("identify", twice)
    assert res.exit_code == 1 and "decompressed, it holds another gzip file" in res.stderr


def test_a_compressed_log_given_for_another_file_is_named(rip, plain, tmp_path):
    log, _ = plain
    packed = tmp_path / "log.csv.gz"
    packed.write_bytes(gzip.compress(log.read_bytes()))
    res = rip("simulate", packed, "-o", tmp_path / "out.csv")
    assert res.exit_code == 1 and "is a gzip-compressed file, not a YAML rig file" in res.stderr
    res = rip("show", packed)
    assert res.exit_code == 1 and "not a .npz artefact; it is a gzip-compressed file" in res.stderr


def test_a_decompression_bomb_is_refused_early_with_bounded_memory(tmp_path):
    """2 GB of CSV in a 2 MB gzip, read by a process that may map only 1 GB: refused at the
    4 MB limit. Were the whole archive decompressed, the process would run out of memory."""
    member = gzip.compress(b"t,alpha,beta,v\n" + b"0,0,0,0\n" * (2**24 // 8), compresslevel=9)
    bomb = tmp_path / "bomb.csv.gz"
    with open(bomb, "wb") as handle:
        for _ in range(128):  # gzip members concatenate: 128 x 16 MB decompressed
            handle.write(member)
    assert bomb.stat().st_size < 4 * 2**20
    limit = 2**30

    def cap():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    code = "import sys; from rip_cli.cli.app import app; sys.argv[0] = 'rip'; app()"
    res = subprocess.run([sys.executable, "-c", code, "identify", str(bomb), "-o", str(tmp_path / "rho.npz"),
                          "--max-input-mb", "4"], capture_output=True, text=True, preexec_fn=cap, timeout=300,
                         env={"OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert res.returncode == 1, res.stderr[-2000:]
    assert "(decompressed from gzip): is larger than the 4 MB input limit" in res.stderr
    assert "MemoryError" not in res.stderr and "Traceback" not in res.stderr


@settings(max_examples=60, deadline=None)
@given(text=st.binary(min_size=0, max_size=3000), suffix=st.sampled_from(sorted(PACKERS)), cut=st.floats(0, 1))
def test_any_archive_decompresses_to_its_bytes_and_any_truncation_is_an_input_error(text, suffix, cut):
    assume(compression_of(text) is None)
    packed = PACKERS[suffix](text)
    assert decompressed(packed, "log x") == text
    shortened = packed[: int(cut * (len(packed) - 1))]
    if compression_of(shortened) is None:  # too short to be recognised: read as it is
        assert decompressed(shortened, "log x") == shortened
    else:
        with pytest.raises(InputError, match=f"^log x: the {FORMATS[suffix]} file is truncated|^log x: is not a readable"):
            decompressed(shortened, "log x")

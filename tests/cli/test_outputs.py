"""Outputs are never destroyed: special files written in place, one commit per run, no leftovers.

See docs (README "Outputs"): ``-``, character devices, FIFOs and ``/dev/stdout`` are
written in place; a symlink is written through (its target replaced, the link kept);
every other output is a temporary file renamed over it once the whole run succeeded.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rip_cli.core import transaction
from rip_cli.core.transaction import Transaction, atomic_write
from tests.conftest import QUBE, run_rip

PREVIOUS = b"previous\n"


def rip_process(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "rip_cli", *map(str, args)], **kwargs)


def no_temporaries(directory: Path) -> bool:
    return not [p for p in directory.iterdir() if p.name.endswith(".tmp")]


def test_dev_null_is_written_in_place_not_replaced(tmp_path):
    res = run_rip("linearize", QUBE, "-o", "/dev/null", "-q")
    assert res.exit_code == 0, res.stderr
    assert Path("/dev/null").is_char_device()


def test_a_fifo_is_written_in_place(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    received = {}

    def reader():
        with open(fifo, "rb") as handle:
            received["data"] = handle.read()

    thread = threading.Thread(target=reader)
    thread.start()
    res = run_rip("linearize", QUBE, "-o", fifo, "-q")
    thread.join(10)
    assert res.exit_code == 0, res.stderr
    assert received["data"].startswith(b"PK") and fifo.is_fifo()


def test_dev_stdout_is_written_in_place(tmp_path):
    target = tmp_path / "captured.npz"
    target.write_bytes(b"")
    inode = target.stat().st_ino
    with open(target, "wb") as handle:
        proc = rip_process("linearize", QUBE, "-o", "/dev/stdout", "-q", stdout=handle, stderr=subprocess.PIPE)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert target.stat().st_ino == inode and target.read_bytes().startswith(b"PK")


def test_dev_stdout_as_a_pipe_is_written_in_place():
    proc = rip_process("linearize", QUBE, "-o", "/dev/stdout", "-q", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert out.startswith(b"PK")


def test_a_symlink_is_written_through(tmp_path):
    real = tmp_path / "real.npz"
    real.write_bytes(PREVIOUS)
    link = tmp_path / "link.npz"
    link.symlink_to(real.name)
    assert run_rip("linearize", QUBE, "-o", link, "-q").exit_code == 0
    assert link.is_symlink() and real.read_bytes().startswith(b"PK")
    dangling = tmp_path / "dangling.npz"
    dangling.symlink_to("made.npz")
    assert run_rip("linearize", QUBE, "-o", dangling, "-q").exit_code == 0
    assert (tmp_path / "made.npz").read_bytes().startswith(b"PK") and dangling.is_symlink()


def test_outputs_are_checked_before_any_computation(tmp_path, chain):
    gains = tmp_path / "g.npz"
    gains.write_bytes(PREVIOUS)
    (tmp_path / "adir").mkdir()
    res = run_rip("design", chain / "linear.npz", "-o", gains, "--export-c", tmp_path / "adir", "--rig", QUBE)
    assert res.exit_code == 1 and "--export-c" in res.stderr and "is a directory" in res.stderr
    assert gains.read_bytes() == PREVIOUS
    plot = tmp_path / "v.png"
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--plot", plot, "--report", tmp_path / "nodir" / "v.json",
                  "--monte-carlo", "100000")
    assert res.exit_code == 1 and "--report" in res.stderr and "does not exist" in res.stderr
    assert not plot.exists() and "progress" not in res.stderr  # refused before the Monte Carlo started
    res = run_rip("linearize", QUBE, "-o", tmp_path)
    assert res.exit_code == 1 and "is a directory" in res.stderr


def test_a_late_failure_replaces_nothing(tmp_path, chain, monkeypatch):
    """Disk full while the second output is written: the first is not renamed into place either."""
    gains, header = tmp_path / "g.npz", tmp_path / "g.h"
    gains.write_bytes(PREVIOUS)
    header.write_bytes(PREVIOUS)
    real_fsync = os.fsync
    calls = []

    def fsync(fd):
        calls.append(fd)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(transaction.os, "fsync", fsync)
    res = run_rip("design", chain / "linear.npz", "-o", gains, "--export-c", header, "--rig", QUBE)
    assert res.exit_code == 1 and "No space left on device" in res.stderr and "no output was replaced" in res.stderr
    assert gains.read_bytes() == PREVIOUS and header.read_bytes() == PREVIOUS
    assert no_temporaries(tmp_path)


def test_an_output_that_is_an_input_is_refused(tmp_path, chain):
    log = tmp_path / "log.csv"
    assert run_rip("simulate", QUBE, "-o", log, "--duration", "1", "-q").exit_code == 0
    before = log.read_bytes()
    res = run_rip("identify", log, "-o", log)
    assert res.exit_code == 1 and "is also an input" in res.stderr and log.read_bytes() == before
    rig = tmp_path / "rig.yaml"
    rig.write_bytes(QUBE.read_bytes())
    res = run_rip("simulate", rig, "-o", rig)
    assert res.exit_code == 1 and "is also an input" in res.stderr
    alias = tmp_path / "alias.yaml"
    alias.symlink_to(rig)
    res = run_rip("linearize", rig, "-o", alias)
    assert res.exit_code == 1 and "is also an input" in res.stderr and rig.read_bytes() == QUBE.read_bytes()
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--report", tmp_path / "v.png", "--plot", tmp_path / "v.png")
    assert res.exit_code == 1 and "is also the command's --report" in res.stderr
    res = run_rip("simulate", QUBE, "-o", log, "--excitation", log)
    assert res.exit_code == 1 and "is also an input" in res.stderr


def test_long_names_within_name_max_work_and_beyond_are_named(tmp_path):
    name = "g" * 236 + ".npz"  # 240 characters: legal, but '.NAME.XXXXXXXX.tmp' would not be
    assert run_rip("linearize", QUBE, "-o", tmp_path / name, "-q").exit_code == 0
    assert (tmp_path / name).is_file() and no_temporaries(tmp_path)
    res = run_rip("linearize", QUBE, "-o", tmp_path / ("g" * 300))
    assert res.exit_code == 1 and "beyond the file system's limit of 255" in res.stderr
    deep = "/".join(["d" * 200] * 25)
    res = run_rip("linearize", QUBE, "-o", tmp_path / deep)
    assert res.exit_code == 1 and "beyond the system's limit" in res.stderr and len(res.stderr) < 400


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_a_signal_while_writing_removes_temporaries_and_exits_130(tmp_path, chain, signum):
    """The header goes to a FIFO nobody reads: the run blocks after staging the gains' temporary file.
    SIGHUP is handled as SIGTERM (docs/contract.md, Exit codes)."""
    fifo = tmp_path / "gains.h"
    os.mkfifo(fifo)
    gains = tmp_path / "g.npz"
    proc = rip_process("design", chain / "linear.npz", "-o", gains, "--export-c", fifo, "--rig", QUBE, "-q",
                       stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while no_temporaries(tmp_path) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert not no_temporaries(tmp_path), "the run never reached its commit"
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert b"interrupted; no output written" in err and b"Traceback" not in err
    assert not gains.exists() and no_temporaries(tmp_path)


def test_interrupt_during_a_run_writes_nothing(tmp_path, monkeypatch):
    from rip_cli.chain import linearize

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(linearize, "linearize", interrupted)
    out = tmp_path / "l.npz"
    out.write_bytes(PREVIOUS)
    res = run_rip("linearize", QUBE, "-o", out)
    assert res.exit_code == 130 and out.read_bytes() == PREVIOUS


def test_closed_stdout_is_one_message(tmp_path, chain):
    for args in (["show", chain / "gains.npz", "--json"], ["linearize", QUBE, "-o", "-", "-q"]):
        proc = subprocess.run([sys.executable, "-m", "rip_cli", *map(str, args)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, timeout=60,
                              preexec_fn=lambda: os.close(1))
        assert proc.returncode == 1, proc.stderr
        assert b"standard output is closed" in proc.stderr and b"Traceback" not in proc.stderr


def test_library_writes_outside_a_transaction_are_atomic(tmp_path):
    target = tmp_path / "x.txt"
    atomic_write(target, "one")
    assert target.read_text() == "one"
    with Transaction() as run:
        atomic_write(target, "two")
        assert target.read_text() == "one"  # staged, not written
        run.commit()
    assert target.read_text() == "two"
    with Transaction():
        atomic_write(target, "three")  # never committed: dropped
    assert target.read_text() == "two"


# --------------------------------------------------------------------------------------
# All or nothing across several outputs; standard output checked (docs/contract.md, Outputs)


def _failing_second_replace(monkeypatch, exc: BaseException):
    """``os.replace`` in the commit: the first rename happens, the second raises ``exc``."""
    real = os.replace
    calls = []

    def replace(src, dst):
        if str(src).endswith(".tmp") and not os.path.basename(str(src)).startswith(".rip-previous."):
            calls.append(dst)
            if len(calls) == 2:
                raise exc
        real(src, dst)

    monkeypatch.setattr(transaction.os, "replace", replace)
    return calls


def test_a_failed_second_rename_puts_the_first_back(tmp_path, chain, monkeypatch):
    gains, header = tmp_path / "g.npz", tmp_path / "g.h"
    gains.write_bytes(PREVIOUS)
    header.write_bytes(PREVIOUS)
    _failing_second_replace(monkeypatch, OSError(errno.EIO, os.strerror(errno.EIO)))
    res = run_rip("design", chain / "linear.npz", "-o", gains, "--export-c", header, "--rig", QUBE)
    assert res.exit_code == 1
    assert "Input/output error" in res.stderr and "no output was replaced (1 already renamed were put back)" in res.stderr
    assert gains.read_bytes() == PREVIOUS and header.read_bytes() == PREVIOUS
    assert no_temporaries(tmp_path)


def test_a_new_output_is_removed_again_when_a_later_rename_fails(tmp_path, chain, monkeypatch):
    gains, header = tmp_path / "g.npz", tmp_path / "g.h"
    _failing_second_replace(monkeypatch, OSError(errno.EPERM, os.strerror(errno.EPERM)))
    res = run_rip("design", chain / "linear.npz", "-o", gains, "--export-c", header, "--rig", QUBE)
    assert res.exit_code == 1 and "put back" in res.stderr
    assert not gains.exists() and not header.exists() and no_temporaries(tmp_path)


def test_a_signal_between_the_renames_replaces_nothing(tmp_path, chain, monkeypatch):
    gains, header = tmp_path / "g.npz", tmp_path / "g.h"
    gains.write_bytes(PREVIOUS)
    header.write_bytes(PREVIOUS)
    _failing_second_replace(monkeypatch, KeyboardInterrupt())  # what SIGTERM and SIGHUP raise
    res = run_rip("design", chain / "linear.npz", "-o", gains, "--export-c", header, "--rig", QUBE)
    assert res.exit_code == 130 and "interrupted; no output written" in res.stderr
    assert gains.read_bytes() == PREVIOUS and header.read_bytes() == PREVIOUS and no_temporaries(tmp_path)


def test_a_short_write_to_stdout_is_an_error(tmp_path, chain):
    """``ulimit -f 4``: the npz does not fit; the run says so instead of exiting 0."""
    import resource

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))

    target = tmp_path / "lin.npz"
    with open(target, "wb") as out:
        proc = subprocess.run([sys.executable, "-m", "rip_cli", "linearize", str(QUBE), "-o", "-", "-q"],
                              stdout=out, stderr=subprocess.PIPE, timeout=60, preexec_fn=small_files)
    assert proc.returncode == 1, proc.stderr
    assert b"output - (standard output): cannot be written (File too large)" in proc.stderr
    assert b"may hold the start of its output" in proc.stderr and b"Traceback" not in proc.stderr


def test_a_closed_pipe_is_an_error(tmp_path):
    """``rip simulate ... -o - | head -c 10``: the log did not all arrive."""
    proc = rip_process("simulate", QUBE, "-o", "-", "-q", stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert len(proc.stdout.read(10)) == 10
    proc.stdout.close()
    err = proc.stderr.read()
    assert proc.wait(timeout=60) == 1, err
    assert b"Broken pipe" in err and b"Traceback" not in err and b"Exception ignored" not in err


@pytest.mark.parametrize("json_flag", [[], ["--json"]], ids=["tables", "json"])
def test_a_full_stdout_is_one_message(chain, json_flag):
    with open("/dev/full", "w") as full:
        proc = subprocess.run([sys.executable, "-m", "rip_cli", "show", str(chain / "gains.npz"), *json_flag],
                              stdout=full, stderr=subprocess.PIPE, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0] and lines[0].startswith("rip: error:")


def test_a_closed_stderr_does_not_fail_a_run(tmp_path):
    """Progress and warnings have nowhere to go; the run itself still succeeds."""
    out = tmp_path / "log.csv"
    proc = subprocess.run([sys.executable, "-m", "rip_cli", "simulate", str(QUBE), "-o", str(out), "--duration", "1"],
                          stdout=subprocess.DEVNULL, timeout=60, preexec_fn=lambda: os.close(2))
    assert proc.returncode == 0 and out.stat().st_size > 0


def test_an_output_folder_that_does_not_exist_is_refused(tmp_path):
    res = run_rip("linearize", QUBE, "-o", f"{tmp_path}/newname/")
    assert res.exit_code == 1 and "names a folder (it ends in /) that does not exist" in res.stderr
    assert not (tmp_path / "newname").exists()

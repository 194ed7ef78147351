"""Every input has a bound checked before the memory is taken, each with its override.

docs/contract.md, Every command (bounds) and Artefacts. The runs that would take the
memory run in a subprocess under an address-space limit (RLIMIT_AS), so a regression
fails with a MemoryError or a refusal instead of swapping the machine.
"""

from __future__ import annotations

import io
import os
import resource
import socket
import struct
import subprocess
import sys
import threading
import zipfile

import numpy as np
import pytest

from rip_cli.artefacts.store import save_artefact
from tests.conftest import QUBE, run_rip

#: Address space of a bounded run: several times what a normal run needs (~300 MB), far
#: below what the unbounded inputs below would take.
LIMIT_MB = 1000


def rip_limited(*args, env: dict | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``rip ARGS`` in a subprocess whose address space is at most :data:`LIMIT_MB`."""
    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (LIMIT_MB * 2**20, LIMIT_MB * 2**20))

    full = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", **(env or {}))
    return subprocess.run([sys.executable, "-m", "rip_cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, preexec_fn=limit, env=full)


def one_error(proc) -> str:
    """The run's stderr, checked to be one error line and no traceback."""
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "MemoryError" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("rip: error: "), proc.stderr
    return lines[-1]


def test_a_normal_run_fits_the_limit(chain):
    """The limit is meaningful: a small run passes under it."""
    proc = rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--duration", "1", "--settle-time", "0.5",
                       "--monte-carlo", "250", "-q")
    assert proc.returncode == 0, proc.stderr


# --------------------------------------------------------------------------------------
# npz: the total unpacked size, and only the members the schema names


def _zeros_member(archive: zipfile.ZipFile, name: str, megabytes: int) -> None:
    """A ``.npy`` member of ``megabytes`` MB of zeros, streamed (the test never holds it)."""
    header = io.BytesIO()
    count = megabytes * 2**20 // 8
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (count,)})
    with archive.open(name, "w", force_zip64=True) as handle:
        handle.write(header.getvalue())
        block = bytes(2**20)
        for _ in range(megabytes):
            handle.write(block)


@pytest.fixture(scope="module")
def bomb(chain, tmp_path_factory):
    """A valid gains artefact plus 20 members of 60 MB of zeros nobody reads: 1.2 GB unpacked, ~1 MB packed."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.npz"
    small_path = path.with_suffix(".small.npz")
    save_artefact(small_path, "rip.gains/1", {"K": np.array([[-1.0, 30.0, -1.0, 3.0]]), "dt": np.array(0.0)},
                  {"tool": "rip"})
    with zipfile.ZipFile(small_path) as small, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
        for info in small.infolist():
            out.writestr(info.filename, small.read(info))
        for i in range(20):
            _zeros_member(out, f"junk{i}.npy", 60)
    assert path.stat().st_size < 10 * 2**20
    return path


@pytest.mark.slow
def test_an_npz_is_bounded_by_its_total_unpacked_size(bomb):
    message = one_error(rip_limited("show", bomb))
    assert "unpack to 1.17 GB in all" in message and "RIP_MAX_UNPACKED_MB" in message


def test_members_the_schema_does_not_name_are_not_loaded(bomb):
    """With the total raised, the 1.2 GB of junk still never reaches memory (the limit is 1 GB)."""
    proc = rip_limited("show", bomb, "--json", env={"RIP_MAX_UNPACKED_MB": "2000"})
    assert proc.returncode == 0, proc.stderr
    import json

    document = json.loads(proc.stdout)
    assert set(document["arrays"]) == {"K", "dt"}


def test_a_bad_override_is_named(chain):
    proc = rip_limited("show", chain / "gains.npz", env={"RIP_MAX_UNPACKED_MB": "lots"})
    assert "RIP_MAX_UNPACKED_MB must be a positive number" in one_error(proc)


# --------------------------------------------------------------------------------------
# Monte Carlo plants and sweep designs


@pytest.mark.parametrize("command", ["verify", "report", "sweep"])
def test_monte_carlo_plants_are_capped_before_anything_is_drawn(chain, tmp_path, command):
    n = str(10**18)
    args = {
        "verify": ["verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", n],
        "report": ["report", "--gains", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", n, "-o", tmp_path / "r.html"],
        "sweep": ["sweep", "--rig", QUBE, "--monte-carlo", n, "-o", tmp_path / "s.csv"],
    }[command]
    message = one_error(rip_limited(*args))
    assert "1000000000000000000 plants" in message and "at most 10000000" in message
    assert "RIP_MAX_PLANTS" in message
    assert not list(tmp_path.iterdir())


def test_the_plant_cap_counts_every_design_of_a_sweep(tmp_path):
    message = one_error(rip_limited("sweep", "--rig", QUBE, "--q1", "1:10:100", "--q2", "1:10:100",
                                    "--monte-carlo", "100000", "-o", tmp_path / "s.csv"))
    assert "for each of 10000 designs is 1000000000 plants" in message and "RIP_MAX_PLANTS" in message


def test_the_plant_cap_has_its_override(chain):
    """Raised, the cap lets the run through to the next bound (the chunk's memory)."""
    proc = rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", str(10**9),
                       "--chunk-size", str(10**9), env={"RIP_MAX_PLANTS": str(10**10)})
    assert "of memory" in one_error(proc)


def test_chunks_are_made_lazily():
    """10^18 plants: the chunk ranges are a generator, never a list (under the limit, in a subprocess)."""
    code = (
        "import itertools\n"
        "from rip_cli.verify.montecarlo import MonteCarloSpec\n"
        "spec = MonteCarloSpec(use=None, draws=None, n_plants=10**18, seed=0)\n"
        "print(spec.n_chunks(2000), list(itertools.islice(spec.chunks(2000), 2)))\n"
    )

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (LIMIT_MB * 2**20, LIMIT_MB * 2**20))

    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, preexec_fn=limit,
                          env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("[")[0].strip() == str(10**18 // 2000)
    assert "(0, 2000), (2000, 4000)" in proc.stdout


def test_the_core_refuses_too_many_plants_too(monkeypatch):
    from rip_cli.core.errors import InputError
    from rip_cli.verify.montecarlo import MonteCarloSpec, run

    monkeypatch.setenv("RIP_MAX_PLANTS", "1000")
    spec = MonteCarloSpec(use=None, draws=None, n_plants=1001, seed=0)
    with pytest.raises(InputError, match="1001 plants.*RIP_MAX_PLANTS"):
        run([spec], 250)


@pytest.mark.slow
def test_a_sweep_grid_is_counted_before_any_value_is_made(tmp_path):
    message = one_error(rip_limited("sweep", "--rig", QUBE, "--q1", "1:10:1000000000", "--q2", "1:10:1000000000",
                                    "-o", tmp_path / "s.csv"))
    assert "--q1 1:10:1000000000 has 1000000000 designs" in message and "RIP_MAX_DESIGNS" in message
    message = one_error(rip_limited("sweep", "--rig", QUBE, "--q1", "1:10:1000", "--q2", "1:10:1000",
                                    "-o", tmp_path / "s.csv"))
    assert "the grid has 1000000 designs" in message and "at most 10000" in message


def test_the_design_cap_has_its_override(monkeypatch):
    from rip_cli.verify.sweep import grid, parse_range

    monkeypatch.setenv("RIP_MAX_DESIGNS", "20000")
    assert len(grid({"q1": parse_range("1:10:150", "--q1"), "q2": parse_range("1:10:100", "--q2")})) == 15000


# --------------------------------------------------------------------------------------
# YAML: nodes counted while parsing


def test_a_long_yaml_list_is_refused_while_parsing(tmp_path):
    rig = tmp_path / "big.yaml"
    rig.write_text("name: big\nplant: [" + ",".join(["1"] * 2_000_000) + "]\n")
    assert rig.stat().st_size > 3_900_000
    message = one_error(rip_limited("show", rig, timeout=60))
    assert "line 2" in message and "more than 10000 values" in message
    block = tmp_path / "block.yaml"
    block.write_text("plant:\n" + "  - 1\n" * 500_000)
    assert "more than 10000 values" in one_error(rip_limited("show", block, timeout=60))
    assert "RIP_MAX_YAML_NODES" in one_error(rip_limited("show", block, timeout=60))


def test_the_yaml_node_limit_has_its_override(tmp_path, monkeypatch):
    from rip_cli.core.yamlio import load_yaml

    text = "a: [" + ",".join(["1"] * 20_000) + "]\n"
    monkeypatch.setenv("RIP_MAX_YAML_NODES", "30000")
    assert len(load_yaml(text, "t")["a"]) == 20_000
    monkeypatch.setenv("RIP_MAX_YAML_NODES", "100")
    with pytest.raises(ValueError, match="more than 100 values"):
        load_yaml(text, "t")


# --------------------------------------------------------------------------------------
# Dask: workers, addresses, peers that are no scheduler

distributed = pytest.importorskip("distributed")


def test_local_workers_are_checked_against_the_cores_first(chain):
    message = one_error(rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10",
                                    "--dask", "local:1000"))
    assert "1000 worker processes on" in message and "RIP_MAX_WORKERS" in message


def test_local_workers_are_checked_against_the_memory(chain):
    proc = rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10", "--dask", "local:4",
                       env={"RIP_MAX_WORKERS": "4", "RIP_MAX_MEMORY_MB": "100"})
    message = one_error(proc)
    assert "--dask local:4 (4 worker processes) needs about 1.17 GB" in message and "RIP_MAX_MEMORY_MB" in message


def test_a_tcp_address_needs_a_port(chain):
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10", "--dask", "tcp://127.0.0.1")
    assert res.exit_code == 1
    assert res.stderr.strip().splitlines() == ["rip: error: --dask tcp://127.0.0.1: no port; give the scheduler's, "
                                               "e.g. tcp://127.0.0.1:8786"]


class _Peer:
    """A TCP service on 127.0.0.1 that accepts and then says ``reply`` (or nothing); stops by itself."""

    def __init__(self, reply: bytes | None, lifetime: float = 60.0, then_zeros: bool = False):
        self.then_zeros = then_zeros
        self.server = socket.create_server(("127.0.0.1", 0))
        self.server.settimeout(0.2)
        self.port = self.server.getsockname()[1]
        self.reply = reply
        self.lifetime = lifetime
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        import time

        conns = []
        end = time.monotonic() + self.lifetime
        try:
            while not self.stop.is_set() and time.monotonic() < end:
                try:
                    conn, _ = self.server.accept()
                except socket.timeout:
                    continue
                conns.append(conn)
                if self.reply is not None:
                    with __import__("contextlib").suppress(OSError):
                        conn.sendall(self.reply)
                if self.then_zeros:
                    threading.Thread(target=self._zeros, args=(conn,), daemon=True).start()
        finally:
            for conn in conns:
                conn.close()
            self.server.close()

    def _zeros(self, conn) -> None:
        """Zeros for as long as the reader takes them (the body of a message it announced)."""
        block = bytes(2**20)
        with __import__("contextlib").suppress(OSError):
            while not self.stop.is_set():
                conn.sendall(block)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5)


@pytest.mark.slow
@pytest.mark.parametrize("reply", [None, b"\xff" * 64 + b"not dask at all\n" * 8], ids=["silent", "garbage"])
def test_a_peer_that_is_no_scheduler_is_one_error_in_bounded_time(chain, reply):
    with _Peer(reply) as peer:
        proc = rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10", "--dask",
                           f"tcp://127.0.0.1:{peer.port}", env={"RIP_DASK_TIMEOUT": "3"}, timeout=50)
    message = one_error(proc)
    assert f"--dask tcp://127.0.0.1:{peer.port}:" in message
    assert (("no Dask answer within 3 s" in message and "RIP_DASK_TIMEOUT" in message)
            or "no Dask scheduler answered" in message or "the peer announced a" in message)


@pytest.mark.slow
def test_a_peer_announcing_a_huge_message_is_refused_before_it_is_allocated(chain):
    """An 8-byte frame length of 3e9, then zeros: one line of rip's, no library log, bounded memory."""
    with _Peer(struct.pack("<Q", 3_000_000_000), then_zeros=True) as peer:
        proc = rip_limited("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10", "--dask",
                           f"tcp://127.0.0.1:{peer.port}", env={"RIP_DASK_TIMEOUT": "20"}, timeout=60)
    message = one_error(proc)
    assert proc.stderr.strip().splitlines() == [message], proc.stderr  # no CRITICAL log, no traceback
    assert f"--dask tcp://127.0.0.1:{peer.port}: the peer announced a 2.79 GB message, more than the 64 MB rip reads" in message


@pytest.mark.parametrize("address, message", [
    ("tcp://127.0.0.1:99999", "--dask tcp://127.0.0.1:99999: bad port 99999; a port is 1 to 65535"),
    ("tcp://127.0.0.1:0", "--dask tcp://127.0.0.1:0: bad port 0; a port is 1 to 65535"),
    ("tcp://:0", "--dask tcp://:0: no host; give the scheduler's, e.g. tcp://127.0.0.1:8786"),
    ("tls://:8786", "--dask tls://:8786: no host; give the scheduler's, e.g. tls://127.0.0.1:8786"),
    ("tcp://[::1]", "--dask tcp://[::1]: no port; give the scheduler's, e.g. tcp://[::1]:8786"),
])
def test_a_bad_host_or_port_is_refused_before_any_connection(chain, address, message):
    res = run_rip("verify", chain / "gains.npz", "--rig", QUBE, "--monte-carlo", "10", "--dask", address)
    assert res.exit_code == 1
    assert res.stderr.strip().splitlines() == [f"rip: error: {message}"]


# --------------------------------------------------------------------------------------
# Log folders and patterns


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    path = tmp_path_factory.mktemp("log") / "log.csv"
    assert run_rip("simulate", QUBE, "-o", path, "--duration", "4", "-q").exit_code == 0
    return path


@pytest.mark.slow
def test_a_fifo_in_a_log_folder_is_skipped(tmp_path, log):
    folder = tmp_path / "logs"
    folder.mkdir()
    (folder / "a.csv").write_bytes(log.read_bytes())
    os.mkfifo(folder / "b.csv")
    for given in (folder, folder / "*.csv"):
        proc = rip_limited("identify", given, "--json", timeout=120)  # a FIFO opened would block forever
        assert proc.returncode == 0, proc.stderr
        assert str(folder / "b.csv") not in proc.stdout


@pytest.mark.slow
def test_log_folders_are_bounded_in_files_and_bytes(tmp_path, log):
    folder = tmp_path / "many"
    folder.mkdir()
    for i in range(6):
        (folder / f"{i}.csv").write_bytes(log.read_bytes())
    message = one_error(rip_limited("identify", folder, env={"RIP_MAX_LOG_FILES": "5"}))
    assert f"log {folder}: more than 5 log files" in message and "RIP_MAX_LOG_FILES" in message
    limit_mb = 3 * log.stat().st_size / 2**20  # room for three of the six
    message = one_error(rip_limited("identify", f"{folder}/*.csv", env={"RIP_MAX_LOGS_MB": f"{limit_mb:.6f}"}))
    assert "limit for one command" in message and "RIP_MAX_LOGS_MB" in message
    # Raised, the bound lets the files through to be read (the copies are then named as such).
    proc = rip_limited("identify", folder, env={"RIP_MAX_LOG_FILES": "6"})
    assert "holds the same data as" in one_error(proc)


def test_the_default_file_bound_stops_a_huge_pattern(tmp_path):
    folder = tmp_path / "huge"
    folder.mkdir()
    for i in range(1001):
        (folder / f"{i}.csv").touch()
    message = one_error(rip_limited("identify", f"{folder}/*.csv"))
    assert "more than 1000 log files" in message

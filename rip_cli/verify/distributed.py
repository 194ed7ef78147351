"""Monte Carlo chunks on a Dask cluster (``--dask local|local:W|tcp://HOST:PORT``).

:class:`DaskExecutor` runs :func:`rip_cli.verify.montecarlo.run_chunk` as Dask futures and
yields their summaries as they complete; :func:`connect` opens the cluster an address
names. Dask does the scheduling and the fault handling: a task that raises is retried
(``retries``), and the tasks of a worker that dies are rerun elsewhere, up to the
scheduler's ``distributed.scheduler.allowed-failures``. A chunk that still fails ends
the command (every other future cancelled) and :func:`rip_cli.verify.montecarlo.run` reports how
many plants ran. Ctrl-C cancels the futures too.

``dask.distributed`` is an optional extra (``pip install 'rip-cli[dask]'``): it is
imported only here, inside the functions that use it, so that this module (and
``rip verify`` without ``--dask``) works on a base install without it.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import re
import signal
import threading
from typing import Callable, Iterator, Sequence

from rip_cli.core.errors import InputError
from rip_cli.core.inputs import check_memory, env_limit
from rip_cli.core.messages import size_text
from rip_cli.verify.montecarlo import ChunkFailed

#: Times a chunk that raised is resubmitted before the command gives up.
RETRIES = 3
#: Seconds to wait for a remote scheduler to accept the connection.
CONNECT_TIMEOUT = 10
#: Seconds the whole connection may take, the Dask handshake included (a service that
#: accepts but never speaks Dask); RIP_DASK_TIMEOUT changes it.
HANDSHAKE_TIMEOUT = 30
#: Memory a local worker process takes at least [bytes] (the interpreter, NumPy, SciPy and
#: distributed imported: ~250 MB measured), for the check before a LocalCluster starts.
WORKER_BYTES = 300 * 2**20
WORKERS_HINT = "raise the limit with RIP_MAX_WORKERS=N"
INSTALL_HINT = "--dask needs dask.distributed, which is not installed: pip install 'rip-cli[dask]'"
ADDRESS_HELP = "expected local, local:W (W worker processes) or a scheduler address such as tcp://host:8786"


#: Largest message [bytes] rip reads from a Dask peer: a chunk's summary is kilobytes, a
#: scheduler's handshake less; a peer announcing more is refused before it is allocated.
MAX_MESSAGE_BYTES = 64 * 2**20
_REMOTE = re.compile(r"(tcp|tls|ws|wss)://(\[[0-9A-Fa-f:.]*\]|[^\s/:\[\]]*)(?::(\d*))?/?")


def parse_address(address: str) -> tuple[str, int | None]:
    """``("local", W or None)`` or ``("remote", None)`` for an address; an InputError otherwise.

    A tcp/tls/ws/wss address needs a host and a port of 1 to 65535, checked here, before
    any connection is tried.
    """
    text = address.strip()
    match = re.fullmatch(r"local(?::(\d+))?", text)
    if match:
        workers = None if match.group(1) is None else int(match.group(1))
        if workers is not None and not 1 <= workers <= 1024:
            raise InputError(f"--dask {address}: the number of local workers must be 1 to 1024")
        return "local", workers
    match = _REMOTE.fullmatch(text)
    if match:
        scheme, host, port = match.groups()
        if host in ("", "[]"):
            example = port if port and 1 <= int(port) <= 65535 else 8786
            raise InputError(f"--dask {text}: no host; give the scheduler's, e.g. {scheme}://127.0.0.1:{example}")
        if not port:
            raise InputError(f"--dask {text}: no port; give the scheduler's, e.g. {scheme}://{host}:8786")
        if not 1 <= int(port) <= 65535:
            raise InputError(f"--dask {text}: bad port {port[:12]}; a port is 1 to 65535")
        return "remote", None
    if re.fullmatch(r"(inproc|ucx)://[^\s/]+/?", text):
        return "remote", None
    raise InputError(f"--dask {address!r}: {ADDRESS_HELP}")


def usable_cores() -> int:
    """Cores this process may run on (its affinity, else the machine's)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_local_workers(workers: int) -> None:
    """Refuse ``local:W`` beyond the cores or the memory of this machine, before any process starts.

    More worker processes than cores only compete for them; each takes
    :data:`WORKER_BYTES`. RIP_MAX_WORKERS raises the core bound, RIP_MAX_MEMORY_MB the
    memory figure.
    """
    cores = usable_cores()
    cap = int(env_limit("RIP_MAX_WORKERS", cores, "worker processes"))
    if workers > cap:
        raise InputError(f"--dask local:{workers}: {workers} worker processes on {cores} cores "
                         f"(at most {cap}); {WORKERS_HINT}")
    check_memory(workers * WORKER_BYTES, f"--dask local:{workers} ({workers} worker processes)",
                 "give fewer workers")


@contextlib.contextmanager
def _deadline(seconds: float, what: str):
    """Raise an InputError if the block takes longer than ``seconds`` (main thread only; else no bound)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def expired(signum, frame):
        raise InputError(f"{what}: no Dask answer within {seconds:g} s (is it a Dask scheduler?); "
                         "RIP_DASK_TIMEOUT=S waits longer")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(INSTALL_HINT) from None
    return distributed


class _Oversized(Exception):
    """A Dask peer announced a message larger than :data:`MAX_MESSAGE_BYTES`."""


@contextlib.contextmanager
def _bounded_messages() -> Iterator[list[int]]:
    """Refuse, before allocating it, any message over :data:`MAX_MESSAGE_BYTES` from a peer.

    distributed has no setting for this: its TCP comm allocates whatever length the peer's
    8-byte prelude says (3e9 -> 3 GB filled with the peer's zeros). Its module-level
    ``read_bytes_rw`` (the prelude's frame) and ``unpack_frames`` (the buffers the frame
    announces) are wrapped for the life of the connection; the sizes refused are yielded.
    """
    from distributed.comm import tcp

    refused: list[int] = []
    read, unpack = tcp.read_bytes_rw, tcp.unpack_frames

    def check(n: int) -> None:
        if n > MAX_MESSAGE_BYTES:
            refused.append(n)
            raise _Oversized(f"the peer announced a {size_text(n)} message")

    async def bounded_read(stream, n):
        check(n)
        return await read(stream, n)

    def bounded_unpack(b, **kwargs):
        out = unpack(b, **kwargs)
        if kwargs.get("partial"):
            check(sum(out[1]))
        return out

    tcp.read_bytes_rw, tcp.unpack_frames = bounded_read, bounded_unpack
    try:
        yield refused
    finally:
        tcp.read_bytes_rw, tcp.unpack_frames = read, unpack


@contextlib.contextmanager
def _quiet_libraries() -> Iterator[None]:
    """No log record of distributed, tornado or asyncio reaches stderr; rip says what failed, once."""
    import logging

    names = ["distributed", "tornado", "asyncio"]
    names += [n for n in logging.root.manager.loggerDict if n.startswith(("distributed.", "tornado."))]
    loggers = [logging.getLogger(n) for n in names]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


@contextlib.contextmanager
def connect(address: str) -> Iterator["DaskExecutor"]:
    """A :class:`DaskExecutor` on the cluster ``address`` names, closed on exit.

    ``local`` starts a LocalCluster of one single-threaded worker process per core
    (``local:W``: W of them) on 127.0.0.1; anything else is a running scheduler.
    """
    kind, workers = parse_address(address)
    if kind == "local":
        workers = workers or usable_cores()
        check_local_workers(workers)
    distributed = _import_distributed()
    with contextlib.ExitStack() as stack:
        if kind == "local":
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True,
                host="127.0.0.1", dashboard_address=":0", silence_logs=50,
            ))
            client = stack.enter_context(distributed.Client(cluster))
            local = True
        else:
            local = False
            where = f"--dask {address.strip()}"
            stack.enter_context(_quiet_libraries())
            refused = stack.enter_context(_bounded_messages())
            try:
                with _deadline(env_limit("RIP_DASK_TIMEOUT", HANDSHAKE_TIMEOUT, "seconds"), where):
                    client = distributed.Client(address.strip(), timeout=CONNECT_TIMEOUT)
            except InputError:
                raise
            except Exception as exc:  # noqa: BLE001 - a peer that is no Dask scheduler fails anywhere in the protocol
                if refused:
                    raise InputError(f"{where}: the peer announced a {size_text(refused[0])} message, more than "
                                     f"the {size_text(MAX_MESSAGE_BYTES)} rip reads (is it a Dask scheduler?)"
                                     ) from None
                raise InputError(f"{where}: no Dask scheduler answered ({type(exc).__name__}: "
                                 f"{str(exc)[:120]})") from None
            stack.enter_context(client)
        yield DaskExecutor(client, address=address.strip(), local=local)


class DaskExecutor:
    """Runs tasks as Dask futures; ``imap`` yields ``(task index, result)`` as they complete.

    Parameters
    ----------
    client : distributed.Client
    retries : resubmissions of a task that raised (:data:`RETRIES`).
    """

    def __init__(self, client, retries: int = RETRIES, address: str = "", local: bool = False):
        self.client = client
        self.retries = retries
        self.address = address
        self.local = local

    @property
    def description(self) -> str:
        return f"dask {self.address or self.client.scheduler.address} ({self.workers} workers)"

    @property
    def workers(self) -> int:
        """Workers the scheduler knows now."""
        return len(self.client.scheduler_info().get("workers", {}))

    @property
    def dashboard_link(self) -> str | None:
        """The cluster's dashboard, when it serves one.

        The dashboard needs bokeh where the scheduler runs: in this process for a local
        cluster (without it the page only says to install bokeh, so no link is given).
        """
        services = self.client.scheduler_info().get("services", {})
        if "dashboard" not in services or (self.local and importlib.util.find_spec("bokeh") is None):
            return None
        return self.client.dashboard_link

    def imap(self, fn: Callable, tasks: Sequence[tuple]) -> Iterator[tuple[int, object]]:
        from distributed import as_completed

        futures = [self.client.submit(fn, *args, retries=self.retries, pure=False) for args in tasks]
        index = {future.key: i for i, future in enumerate(futures)}
        try:
            for future in as_completed(futures, raise_errors=False):
                i = index[future.key]
                if future.status != "finished":
                    cause = future.exception() if future.status == "error" else RuntimeError(future.status)
                    raise ChunkFailed(i, cause)
                result = future.result()
                futures[i] = None  # the cluster may forget it
                future.release()
                yield i, result
        finally:
            # A failed chunk, Ctrl-C or a consumer that stopped early: nothing keeps running.
            pending = [f for f in futures if f is not None]
            if pending:
                self.client.cancel(pending)

"""What the commands that run the closed loop on many plants share: the Monte Carlo executor, the ``written:`` line.

The executor is in-process, or a Dask cluster (``--dask``), imported only when asked for.
"""

from __future__ import annotations

from typing import Optional

from rip_cli.cli.output import Output


def written_line(*paths) -> list[str]:
    """The ``written:`` line of the files a verification writes (none: no line; '-' is stdout's own)."""
    named = [str(p) for p in paths if p is not None and str(p) != "-"]
    return [f"written: {', '.join(named)}"] if named else []


def monte_carlo_executor(address: Optional[str], out: Output, plants: int = 0, chunk_size: int = 0):
    """A context giving the Monte Carlo executor: in-process (``None``) or the Dask cluster named.

    ``plants`` in chunks of ``chunk_size``: fewer chunks than workers leave workers idle,
    said on stderr with the chunk size that would use them (docs/contract.md, Monte Carlo
    in chunks, on Dask).
    """
    import contextlib

    if address is None:
        return contextlib.nullcontext(None)

    @contextlib.contextmanager
    def cluster():
        from rip_cli.verify.distributed import connect

        with connect(address) as executor:
            if not out.quiet:
                link = executor.dashboard_link
                out.err.print(f"running on {executor.description}" + (f"; dashboard: {link}" if link else ""),
                              markup=False, highlight=False)
                idle = idle_workers_note(plants, chunk_size, executor.workers)
                if idle:
                    out.err.print(f"note: {idle}", markup=False, highlight=False)
            yield executor

    return cluster()


def idle_workers_note(plants: int, chunk_size: int, workers: int) -> str | None:
    """Why some workers will idle (fewer chunks than workers), or None."""
    from rip_cli.verify.montecarlo import BLOCK

    if not plants or not chunk_size or workers < 2:
        return None
    chunks = -(-plants // chunk_size)
    if chunks >= workers:
        return None
    spread = max(BLOCK, -(-plants // workers // BLOCK) * BLOCK)
    if spread >= chunk_size:  # already whole blocks of 250 plants: nothing smaller to give
        return None
    return (f"{plants} Monte Carlo plants are {chunks} chunk{'s' if chunks > 1 else ''} of --chunk-size {chunk_size}: "
            f"{workers - chunks} of the {workers} workers will idle; --chunk-size {spread} spreads them over "
            f"{min(workers, -(-plants // spread))}")

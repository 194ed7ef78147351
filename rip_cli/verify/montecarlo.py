"""Monte Carlo in chunks, generic over its use: block seeds, a pure chunk function, an ordered reduction.

A Monte Carlo of ``N`` plants is cut into chunks of whole *blocks* of :data:`BLOCK`
plants. Block ``b`` draws its plants, the seed of its encoder noise and, for a use that wants
them, each plant's own initial state from three children of its own
``numpy.random.SeedSequence(seed, spawn_key=(MC_STREAM, b))``, so plant ``i``, its
initial state and its noise do not depend on how the plants are chunked, nor on where
or in what order the chunks run: in this process (:class:`InProcess`) or on a Dask
cluster (:mod:`rip_cli.verify.distributed`), any chunk size gives the same answer.

What a Monte Carlo is *for* is its use (:class:`MonteCarloUse`): how its plants run (a
batch of the balance loop, the swing-up, a tuning screen), what a chunk is reduced to
and how the reductions fold into its result. The balance checks' use is
:class:`rip_cli.verify.robustness.BalanceRuns`; the swing-up's
:class:`rip_cli.swingup.montecarlo.SwingUpRuns`; the design's tuning screen
:class:`rip_cli.swingup.screen.ScreenRuns`. This module knows none of them.

:func:`run_chunk` is pure: ``(spec, start, stop) -> summary``. :class:`Reduction` folds
the summaries in block order, whatever order they arrive in, so even floating-point sums
are the same for every chunking.

The core never prints; executors report progress by completed chunks.
"""

from __future__ import annotations

import bisect
import itertools
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence, cast

import numpy as np

from rip_cli.core import defaults as D
from rip_cli.core.errors import EstimationError, InputError, RipError
from rip_cli.core.inputs import env_limit

#: Plants per seed block. Part of what a seed means: changing it changes every draw.
BLOCK = 250
#: Plants per chunk by default (a multiple of BLOCK): a few seconds to minutes of work
#: per task, and a few MB of state whatever the run length.
DEFAULT_CHUNK = D.CHUNK_PLANTS
#: Spawn key of the Monte Carlo blocks under the verification's seed (verify's own
#: nominal and region streams use keys 0, 1, 2).
MC_STREAM = 3
#: Confidence of the reported interval on the success rate (Clopper-Pearson, exact).
CONFIDENCE = 0.95


#: Most plants one command simulates by default (all its Monte Carlos together: a sweep's
#: designs times its plants); RIP_MAX_PLANTS raises it.
DEFAULT_MAX_PLANTS = 10_000_000
PLANTS_HINT = "raise the limit with RIP_MAX_PLANTS=N"


def max_plants() -> int:
    """The plant cap of this command: RIP_MAX_PLANTS, else :data:`DEFAULT_MAX_PLANTS`."""
    return int(min(env_limit("RIP_MAX_PLANTS", DEFAULT_MAX_PLANTS, "plants"), 2**62))


def check_plants(plants: int, what: str) -> int:
    """Refuse a command of more than :func:`max_plants` plants, before anything is allocated.

    ``what`` names the options the figure comes from (``--monte-carlo 100000 × 20 designs``).
    """
    cap = max_plants()
    if plants > cap:
        raise InputError(f"{what} is {plants} plants to simulate; a command simulates at most {cap}; {PLANTS_HINT}")
    return plants


def check_chunk_size(chunk_size) -> int:
    """``chunk_size`` as a positive multiple of :data:`BLOCK`, or an InputError."""
    if isinstance(chunk_size, bool) or int(chunk_size) != chunk_size or chunk_size < BLOCK or chunk_size % BLOCK:
        raise InputError(f"--chunk-size must be a multiple of {BLOCK} plants, got {chunk_size!r}")
    return int(chunk_size)


# --------------------------------------------------------------------------------------
# What a Monte Carlo draws, and what its use does with the draws


class Draws(Protocol):
    """Where the plants come from (:class:`rip_cli.verify.plants.PlantDraws`, or a use's own)."""

    @property
    def source(self) -> str:
        """What the plants are drawn from (the JSON's ``source``)."""
        ...

    @property
    def spread(self) -> float | None:
        """The physical spread, or None."""
        ...

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The names of the drawn parameters (the columns of ``parameters``)."""
        ...

    def draw(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """``n`` plants: ``rho (n, 7)``, ``parameters``, ``deviations`` (n, n_params), rejected draws."""
        ...


@dataclass
class Drawn:
    """The plants of consecutive blocks, from ``start`` on, as their blocks drew them.

    Attributes
    ----------
    start : index of the first plant.
    rho : (p, 7); parameters, deviations : (p, n_params), as :meth:`Draws.draw` returns them.
    rejected : draws thrown away as unphysical.
    states : (p, 4) each plant's own initial state, for a use that draws them
        (:meth:`MonteCarloUse.states`); None for a use that runs every plant from the same states.
    sizes : plants of each block; noise_seeds : the seed of each block's encoder noise.
    """

    start: int
    rho: np.ndarray
    parameters: np.ndarray
    deviations: np.ndarray
    rejected: int
    states: np.ndarray | None
    sizes: tuple[int, ...]
    noise_seeds: tuple[int, ...]

    @property
    def plants(self) -> int:
        return self.rho.shape[0]

    @classmethod
    def concat(cls, parts: Sequence["Drawn"]) -> "Drawn":
        """The blocks of ``parts`` (consecutive, in order) as one."""
        states = None if parts[0].states is None else np.concatenate([cast(np.ndarray, p.states) for p in parts])
        return cls(start=parts[0].start, rho=np.concatenate([p.rho for p in parts]),
                   parameters=np.concatenate([p.parameters for p in parts]),
                   deviations=np.concatenate([p.deviations for p in parts]),
                   rejected=sum(p.rejected for p in parts), states=states,
                   sizes=tuple(s for p in parts for s in p.sizes),
                   noise_seeds=tuple(s for p in parts for s in p.noise_seeds))


@dataclass
class Summary:
    """What a chunk sends back (a use's summary subclasses it): the plants ``start … stop - 1``."""

    start: int
    stop: int

    @property
    def plants(self) -> int:
        return self.stop - self.start


class MonteCarloUse(Protocol):
    """What a Monte Carlo is for: its runs, what a chunk is reduced to, how the reductions fold.

    Small and picklable (it travels to the workers with each chunk); every method is pure.
    """

    @property
    def noisy(self) -> bool:
        """Runs with encoder noise: each block is then a batch of its own, with its own noise."""
        ...

    def states(self, n: int, rng: np.random.Generator) -> np.ndarray | None:
        """``n`` plants' own initial states (n, 4), drawn from their block's own generator of
        states (so plant ``i``'s state depends on neither the chunking nor the run size);
        None when every plant runs from the use's states."""
        ...

    def run(self, drawn: Drawn, seed: int, progress=None) -> Any:
        """The runs of the plants ``drawn``: their per-run metrics (they have ``concat``)."""
        ...

    def summarise(self, spec: "MonteCarloSpec", drawn: Drawn, metrics: Any) -> Any:
        """A chunk's metrics reduced to its summary (a :class:`Summary`)."""
        ...

    def fold(self, total: Any, summary: Any) -> Any:
        """``summary`` folded into ``total`` (None before the first), in block order."""
        ...

    def result(self, spec: "MonteCarloSpec", total: Any, chunks: int, chunk_size: int) -> Any:
        """The Monte Carlo's result from the fold of every chunk."""
        ...


# --------------------------------------------------------------------------------------
# The spec: everything a chunk needs, small and picklable


@dataclass(frozen=True)
class MonteCarloSpec:
    """One Monte Carlo: its use, where its plants come from, how many, and the seed.

    Attributes
    ----------
    use : MonteCarloUse
    draws : Draws
    n_plants : int
    seed : int
    keep : bool
        Chunks also return their per-plant arrays, for tests and small studies (a use
        that reads it); memory then grows with ``n_plants``.
    stream : int
        The spawn key under ``seed`` of the blocks' streams (:data:`MC_STREAM`; a use that
        must not share verify's plants, the design's screen, has its own).
    """

    use: MonteCarloUse
    draws: Draws
    n_plants: int
    seed: int
    keep: bool = False
    stream: int = MC_STREAM

    def chunks(self, chunk_size: int = DEFAULT_CHUNK) -> Iterator[tuple[int, int]]:
        """``(start, stop)`` plant ranges of whole blocks, ``chunk_size`` plants or fewer, lazily.

        A generator: however large ``n_plants``, nothing is built here.
        """
        size = check_chunk_size(chunk_size)
        return ((start, min(start + size, self.n_plants)) for start in range(0, self.n_plants, size))

    def n_chunks(self, chunk_size: int = DEFAULT_CHUNK) -> int:
        """How many ranges :meth:`chunks` gives."""
        return -(-self.n_plants // check_chunk_size(chunk_size))

    def block_rngs(self, b: int) -> tuple[np.random.Generator, int, np.random.Generator]:
        """Block ``b``'s generator of plant draws, the seed of its encoder noise and the
        generator of its plants' own initial states (three children of the block's stream)."""
        draws, noise, states = np.random.SeedSequence(self.seed, spawn_key=(self.stream, b)).spawn(3)
        return np.random.default_rng(draws), int(noise.generate_state(1)[0]), np.random.default_rng(states)

    def draw_block(self, b: int) -> Drawn:
        """Block ``b``'s plants and (for a use that wants them) their initial states."""
        size = min(BLOCK, self.n_plants - b * BLOCK)
        rng, noise_seed, states = self.block_rngs(b)
        rho, parameters, deviations, rejected = self.draws.draw(size, rng)
        return Drawn(start=b * BLOCK, rho=rho, parameters=parameters, deviations=deviations, rejected=rejected,
                     states=self.use.states(size, states), sizes=(size,), noise_seeds=(noise_seed,))

    def check_draws(self) -> None:
        """Draw block 0 here, so a covariance too wide to sample fails before any work is sent."""
        rng, _, _ = self.block_rngs(0)
        self.draws.draw(min(BLOCK, self.n_plants), rng)


# --------------------------------------------------------------------------------------
# One chunk


def run_chunk(spec: MonteCarloSpec, start: int, stop: int, progress=None) -> Summary:
    """Run plants ``start … stop - 1`` of the Monte Carlo and reduce them (:meth:`MonteCarloUse.summarise`).

    ``start`` is a multiple of :data:`BLOCK`, ``stop`` too unless it is ``n_plants``.
    Without encoder noise the chunk is one vectorised batch; with noise each block is
    a batch of its own, so each block's noise comes from its own stream. ``progress(done,
    total)``, optional, follows the chunk's samples.
    """
    if start % BLOCK or not (start < stop <= spec.n_plants) or (stop % BLOCK and stop != spec.n_plants):
        raise InputError(f"Monte Carlo chunk {start}:{stop} is not made of whole blocks of {BLOCK} plants")
    blocks = [spec.draw_block(b) for b in range(start // BLOCK, -(-stop // BLOCK))]
    use = spec.use
    if use.noisy:
        parts = [use.run(block, block.noise_seeds[0], progress=_share(progress, j, len(blocks)))
                 for j, block in enumerate(blocks)]
        metrics = parts[0].concat(parts)
    else:
        metrics = use.run(Drawn.concat(blocks), 0, progress=progress)
    return use.summarise(spec, Drawn.concat(blocks), metrics)


def _share(progress, part: int, parts: int):
    """``progress`` for batch ``part`` of ``parts`` equal batches (``None`` stays ``None``)."""
    if progress is None:
        return None
    return lambda done, total: progress(part * total + done, parts * total)


# --------------------------------------------------------------------------------------
# The reduction


class Reduction:
    """Folds a Monte Carlo's chunk summaries into its result (:meth:`MonteCarloUse.fold`), in block order.

    Summaries may arrive in any order; one that is ahead of the next expected start
    waits, so memory holds only the chunks that arrived early.
    """

    def __init__(self, spec: MonteCarloSpec, chunk_size: int):
        self.spec = spec
        self.chunk_size = chunk_size
        self.next = 0
        self.pending: dict[int, Summary] = {}
        self.received = 0
        self.chunks = 0
        self.total: Any = None

    @property
    def plants_run(self) -> int:
        """Plants whose chunk has come back, folded or waiting."""
        return self.received

    def add(self, summary: Summary) -> None:
        self.pending[summary.start] = summary
        self.received += summary.plants
        self.chunks += 1
        while self.next in self.pending:
            s = self.pending.pop(self.next)
            self.next = s.stop
            self.total = self.spec.use.fold(self.total, s)

    def result(self) -> Any:
        """The Monte Carlo over every plant; an :class:`IncompleteMonteCarlo` if any is missing."""
        if self.next != self.spec.n_plants:
            raise IncompleteMonteCarlo(self.spec.n_plants, self.plants_run, "not every chunk came back")
        return self.spec.use.result(self.spec, self.total, self.chunks, self.chunk_size)


class IncompleteMonteCarlo(EstimationError):
    """Some chunks never came back: no success rate over a silently smaller sample."""

    def __init__(self, wanted: int, ran: int, why: str):
        super().__init__(
            f"Monte Carlo incomplete: {ran} of {wanted} plants ran ({why}); no success rate is reported "
            f"over a smaller sample"
        )
        self.wanted = wanted
        self.ran = ran


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided interval on a success probability from ``k`` successes in ``n`` trials."""
    # The beta quantiles as the inverse regularised incomplete beta function: the same
    # boost routine scipy.stats.beta.ppf calls, without importing scipy.stats (0.8 s
    # of every verify's start-up; README, "Import policy").
    from scipy.special import betaincinv

    if n == 0:
        return 0.0, 1.0
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1 - a / 2))
    return lo, hi


# --------------------------------------------------------------------------------------
# Running the chunks


class ChunkFailed(RipError):
    """A chunk could not be computed (its worker died too often, or it raised)."""

    def __init__(self, task: int, cause: BaseException):
        super().__init__(f"{type(cause).__name__}: {cause}")
        self.task = task
        self.cause = cause


class InProcess:
    """Runs the chunks one after another in this process."""

    description = "in-process"

    def imap(self, fn: Callable, tasks: Iterable[tuple]) -> Iterator[tuple[int, object]]:
        for i, args in enumerate(tasks):
            yield i, fn(*args)


def run(specs: Sequence[MonteCarloSpec], chunk_size: int = DEFAULT_CHUNK, executor=None,
        progress: Callable[[int, int], None] | None = None) -> list:
    """Run every spec's chunks on ``executor`` (default :class:`InProcess`) and reduce them.

    Parameters
    ----------
    specs : the Monte Carlos (several for a sweep; their chunks share the executor).
    chunk_size : plants per chunk, a multiple of :data:`BLOCK`.
    executor : object with ``imap(fn, tasks) -> iterator of (task index, result)``
        in completion order (:class:`InProcess`, :class:`rip_cli.verify.distributed.DaskExecutor`).
    progress : ``progress(done_plants, total_plants)`` after each chunk; in this process
        (:class:`InProcess`) also while a chunk runs.

    Raises
    ------
    IncompleteMonteCarlo
        A chunk failed for good: the message says how many plants ran.
    """
    chunk_size = check_chunk_size(chunk_size)
    check_plants(sum(spec.n_plants for spec in specs), "the Monte Carlo")
    reductions = [Reduction(spec, chunk_size) for spec in specs]
    # Tasks are made as the executor takes them; task i belongs to the spec whose chunks
    # (counted cumulatively in ``firsts``) contain it.
    tasks = ((spec, start, stop) for spec in specs for start, stop in spec.chunks(chunk_size))
    firsts = list(itertools.accumulate((spec.n_chunks(chunk_size) for spec in specs), initial=0))
    total = sum(spec.n_plants for spec in specs)

    def owner(i: int) -> int:
        return bisect.bisect_right(firsts, i) - 1

    def plants_of(i: int) -> tuple[int, int]:
        """The plants ``start, stop`` of task ``i`` in its spec."""
        start = (i - firsts[owner(i)]) * chunk_size
        return start, min(start + chunk_size, specs[owner(i)].n_plants)

    def failed(task: int, exc: ChunkFailed) -> IncompleteMonteCarlo:
        start, stop = plants_of(task)
        ran = sum(r.plants_run for r in reductions)
        return IncompleteMonteCarlo(total, ran, f"plants {start}…{stop - 1} of a {specs[owner(task)].n_plants}-plant "
                                    f"run failed: {exc}")

    def work(task: int) -> int:
        start, stop = plants_of(task)
        return stop - start

    for i, summary in run_tasks(run_chunk, tasks, work, total, executor, progress, failed):
        reductions[owner(i)].add(summary)
    return [r.result() for r in reductions]


def run_tasks(fn: Callable, tasks: Iterable[tuple], work: Callable[[int], int], total: int, executor=None,
              progress: Callable[[int, int], None] | None = None,
              failed: Callable[[int, "ChunkFailed"], Exception] | None = None) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*task)`` for every task on ``executor`` (default :class:`InProcess`); yield ``(i, result)``
    as they complete: the one driver of every Monte Carlo's chunks, here or on Dask.

    Parameters
    ----------
    fn : a pure function of a task (picklable, for Dask), taking ``progress=`` too in this process.
    tasks : argument tuples, made as the executor takes them.
    work : ``work(i)``, the size of task ``i`` (plants, or runs) for the progress.
    total : the work of every task.
    progress : ``progress(done, total)`` after each task; in this process also while a task runs.
    failed : ``failed(i, ChunkFailed) -> exception`` to raise when task ``i`` failed for good
        with anything but a :class:`~rip_cli.core.errors.RipError` (which is raised as it is).
    """
    executor = executor or InProcess()
    done = 0
    count = itertools.count()

    def reporting(*args):
        # A Monte Carlo of one chunk (fewer plants than --chunk-size) would say nothing
        # until it ends: in this process each chunk reports its samples as it runs.
        size = work(next(count))
        assert progress is not None  # reporting runs only with a progress
        return fn(*args, progress=lambda d, t: progress(done + min(size - 1, size * d // max(1, t)), total))

    call = reporting if progress is not None and isinstance(executor, InProcess) else fn
    try:
        for i, result in executor.imap(call, tasks):
            done += work(i)
            if progress is not None:
                progress(done, total)
            yield i, result
    except ChunkFailed as exc:
        if isinstance(exc.cause, RipError) or failed is None:
            raise exc.cause from None
        raise failed(exc.task, exc) from None

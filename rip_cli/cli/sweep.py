"""``rip sweep``: LQR designs over a grid of weights, each verified under the same Monte Carlo, ranked.

The command reaches the core as one bundle (:class:`rip_cli.chain.sweep.SweepOptions`), checked once.
The core is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.executor import monte_carlo_executor
from rip_cli.cli.options import (
    CHECK_SEED_OPTION,
    CHUNK_SIZE_OPTION,
    DASK_OPTION,
    JSON_OPTION,
    QUIET_OPTION,
    VERIFY_DURATION_OPTION,
    Flags,
    command,
    flag,
    spec_option,
)
from rip_cli.cli.output import Output, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import parse_state
from rip_cli.core.errors import InputError


@dataclass(frozen=True, kw_only=True)
class SweepFlags(Flags):
    """``rip sweep``'s options, as ``--help`` lists them."""

    rig_file: Path = flag(typer.Option(..., "--rig", metavar="RIG.yaml", help="Rig file: physical parameters, sensors and actuator."))
    output: str = flag(typer.Option(..., "-o", "--output", metavar="TABLE.csv", help="Table to write: .csv, or .parquet (needs pyarrow); '-' = stdout (CSV)."))
    model: Optional[Path] = flag(typer.Option(None, "--model", metavar="rho.npz", help="Design and verify on an identified model (rip.rho/1); Monte Carlo from its rho_cov."))
    q1: Optional[str] = flag(typer.Option(None, "--q1", metavar="RANGE", help="Q weight on alpha: V, a,b,c, START:STOP:N or START:STOP:Nlog (default: rip design's)."))
    q2: Optional[str] = flag(typer.Option(None, "--q2", metavar="RANGE", help="Q weight on beta (as --q1)."))
    q3: Optional[str] = flag(typer.Option(None, "--q3", metavar="RANGE", help="Q weight on alpha_dot (as --q1)."))
    q4: Optional[str] = flag(typer.Option(None, "--q4", metavar="RANGE", help="Q weight on beta_dot (as --q1)."))
    r: Optional[str] = flag(typer.Option(None, "--r", metavar="RANGE", help="R weight on the voltage (as --q1)."))
    designs: Optional[Path] = flag(typer.Option(None, "--designs", metavar="DESIGNS.csv", help="Designs from a CSV: columns q1,q2,q3,q4,r or k1,k2,k3,k4 (instead of ranges)."))
    discrete: bool = flag(typer.Option(False, "--discrete", help="DLQR on the sampled model instead of a continuous LQR."))
    monte_carlo: int = flag(spec_option(options.SWEEP_MONTE_CARLO, "Plants per design (the same plants for every design).",
                                   metavar="N"))
    spread: Optional[float] = flag(spec_option(options.SPREAD, metavar="F", help=f"Physical parameters scaled within ±F (default {D.SPREAD:g}); ignored with --model."))
    seed: int = flag(CHECK_SEED_OPTION)
    duration: float = flag(VERIFY_DURATION_OPTION)
    settle_time: float = flag(typer.Option(D.LIMITS["settle_time"], metavar="S", help="Check 'settled': when the band starts to apply (s)."))
    min_success: float = flag(typer.Option(D.LIMITS["min_success"], metavar="SHARE", help="Smallest share of plants passing (marks designs in the table)."))
    x0: Optional[List[str]] = flag(typer.Option(None, "--x0", metavar="A,B,AD,BD", help="Initial state(s), as for rip verify."))
    plot: Optional[Path] = flag(typer.Option(None, metavar="PARETO.png", help="Plot success rate against response time, the Pareto front marked."))
    dask: Optional[str] = flag(DASK_OPTION)
    chunk_size: int = flag(CHUNK_SIZE_OPTION)
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)


    def points(self) -> list:
        """The designs: a grid of the weight ranges, or the rows of ``--designs``."""
        from rip_cli.verify.sweep import grid, parse_range, read_designs

        ranges = {name: parse_range(text, f"--{name}") for name, text in
                  (("q1", self.q1), ("q2", self.q2), ("q3", self.q3), ("q4", self.q4), ("r", self.r))
                  if text is not None}
        if self.designs is None:
            return grid(ranges)
        from rip_cli.core.inputs import read_input_bytes

        if ranges:
            raise InputError("give either --designs FILE.csv or weight ranges (--q1 … --r), not both")
        return read_designs(read_input_bytes(self.designs, "designs file"), str(self.designs))

    def sweep_options(self, states, limits):
        """How each design is made and verified (:class:`rip_cli.chain.sweep.SweepOptions`), checked once."""
        from rip_cli.chain.sweep import SweepOptions

        return SweepOptions(discrete=self.discrete, monte_carlo=self.monte_carlo, spread=self.spread, seed=self.seed,
                        duration=self.duration, limits=limits, x0=states, chunk_size=self.chunk_size)


@run
@command(SweepFlags)
def sweep(flags: SweepFlags) -> None:
    """Design over a grid of LQR weights and verify each under the same Monte Carlo; rank them.

    The table (one row per design) holds the weights, K, closed-loop poles, margins,
    the nominal settling time (response time), the Monte Carlo success rate with its
    95 % interval, worst-case values, the rank (most robust, then fastest) and the
    Pareto front of robustness against response time.

    Example:  rip sweep --rig configs/qube_servo2.yaml --q1 0.5:50:5log --q2 10:500:10log --monte-carlo 1000 -o sweep.csv --plot pareto.png
    """
    from rip_cli.chain.sweep import sweep_run
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.batches import Limits
    from rip_cli.verify.montecarlo import check_chunk_size
    from rip_cli.verify.plants import IdentifiedModel
    from rip_cli.verify.plot import plot_format
    from rip_cli.verify.sweep import plot_pareto, table_format, write_table

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    table_format(f.output)
    if f.plot is not None:
        plot_format(f.plot)
    check_chunk_size(f.chunk_size)
    points = f.points()
    rig = load_rig(f.rig_file)
    identified = IdentifiedModel.from_artefact(f.model) if f.model is not None else None
    states = [parse_state(part) for item in f.x0 for part in item.split(";") if part.strip()] if f.x0 else None
    limits = Limits(settle_time=f.settle_time, min_success=f.min_success)
    swept = f.sweep_options(states, limits)
    with monte_carlo_executor(f.dask, out) as executor:
        result = sweep_run(points, rig, identified, swept, executor, out.progress("sweeping"))
    write_table(result, f.output)
    if f.plot is not None:
        plot_pareto(result, f.plot)
    summary = result.to_dict()
    summary["output"] = f.output
    out.emit(summary)
    out.show(*render.sweep_tables(summary, f.min_success))

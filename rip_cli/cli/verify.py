"""The commands that run the closed loop on many plants: ``rip verify``, ``rip sweep``, ``rip report``.

Each parses its options, makes one core call (:mod:`rip_cli.verify.balance`,
:mod:`rip_cli.swingup.verify`, :mod:`rip_cli.verify.sweep`, :mod:`rip_cli.report.build`), writes what it
produced and renders the result; :mod:`rip_cli.cli.app` registers them on the ``rip`` app. What
they share beyond the shared options: the memory guard run before any plant is drawn and the
Monte Carlo executor (in-process or Dask). ``rip verify`` exits 3 when a check fails
(docs/contract.md, Exit codes).

The core is imported inside the commands, as in :mod:`rip_cli.cli.app`, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import (
    CHECK_SEED_OPTION,
    CHUNK_SIZE_OPTION,
    DASK_OPTION,
    JSON_OPTION,
    NO_QUANTIZE_OPTION,
    NOISE_STD_OPTION,
    QUIET_OPTION,
    SUBSTEPS_OPTION,
    VELOCITY_CUTOFF_OPTION,
    VERIFY_DURATION_OPTION,
    given,
    spec_option,
)
from rip_cli.cli.output import EXIT_CHECK_FAILED, Output, claim_outputs, json_default, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.errors import InputError
from rip_cli.core.validation import parse_state

# --------------------------------------------------------------------------------------
# verify


@run
def verify(
    ctx: typer.Context,
    gains: Path = typer.Argument(..., metavar="gains.npz|CTRL.yaml",
                                 help="Gains artefact (rip.gains/1) for u = -K x, or a controller file (the lab's own "
                                 "controller, run with its own filter, clamp and delay)."),
    rig_file: Path = typer.Option(
        ..., "--rig", metavar="RIG.yaml",
        help="Rig file: the plant, and the sensors and actuator the loop runs through.",
    ),
    model: Optional[Path] = typer.Option(
        None, "--model", metavar="rho.npz",
        help="Test against an identified model (rip.rho/1) instead of the rig's plant.",
    ),
    inner_loop: bool = typer.Option(
        False, "--inner-loop", help="With --model: its identified inner loop runs under the gains (designed on A - B K_inner)."
    ),
    x0: Optional[List[str]] = typer.Option(
        None, "--x0", metavar="A,B,AD,BD|hanging",
        help="Initial state; repeat it or separate states with ';'. Default: beta = ±0.05, ±0.1 rad at rest. "
        "'hanging': swing up from the hanging rest (gains from design --swing-up).",
    ),
    duration: float = spec_option(options.VERIFY_DURATION, help="Length of each closed-loop run (s); from hanging, default --catch-time + 5."),
    catch_time: float = typer.Option(D.SWINGUP_CATCH_TIME_S, "--catch-time", metavar="S", help="From hanging, check 'caught': caught for good within this time (s)."),
    max_attempts: int = typer.Option(D.SWINGUP_MAX_ATTEMPTS, "--max-attempts", metavar="N", help="From hanging, check 'catch_attempts': catches allowed."),
    velocity_cutoff: float = VELOCITY_CUTOFF_OPTION,
    max_beta: float = typer.Option(D.LIMITS["max_beta"], metavar="RAD", help="Check 'upright': bound on |beta| (rad)."),
    settle_band: float = typer.Option(D.LIMITS["settle_band"], metavar="RAD", help="Check 'settled': band for |beta| after --settle-time (rad)."),
    settle_time: float = typer.Option(D.LIMITS["settle_time"], metavar="S", help="Check 'settled': when the band starts to apply (s)."),
    max_alpha: float = typer.Option(D.LIMITS["max_alpha"], metavar="RAD", help="Check 'arm_excursion': bound on |alpha| (rad)."),
    max_saturation: float = typer.Option(D.LIMITS["max_saturation"], metavar="SHARE", help="Check 'saturation': largest share of samples at ±v_max."),
    monte_carlo: int = spec_option(options.MONTE_CARLO, "Plants drawn around the nominal.", metavar="N"),
    spread: Optional[float] = spec_option(
        options.SPREAD, metavar="F",
        help=f"Monte Carlo on a rig: each physical parameter scaled within ±F (default {D.SPREAD:g}). "
        "With --model, plants are drawn from the identification's rho_cov instead.",
    ),
    min_success: float = typer.Option(D.LIMITS["min_success"], metavar="SHARE", help="Check 'monte_carlo_success': smallest share of plants passing."),
    seed: int = CHECK_SEED_OPTION,
    region: bool = typer.Option(False, "--region", help="Estimate the largest initial tilt the gains catch."),
    region_max: float = spec_option(options.REGION_MAX, "Largest tilt the region search tries (rad)."),
    min_region: Optional[float] = typer.Option(
        D.LIMITS["min_region"], metavar="RAD", help="Check 'region': smallest acceptable largest tilt caught (rad; implies --region).",
    ),
    plot: Optional[Path] = typer.Option(None, metavar="OUT.png", help="Plot beta, alpha and v of the nominal runs."),
    report: Optional[str] = typer.Option(None, metavar="FILE.json", help="Write the JSON report to a file."),
    substeps: Optional[int] = SUBSTEPS_OPTION,
    no_quantize: bool = NO_QUANTIZE_OPTION,
    noise_std: float = NOISE_STD_OPTION,
    dask: Optional[str] = DASK_OPTION,
    chunk_size: int = CHUNK_SIZE_OPTION,
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Check gains on the closed loop as it runs on the rig; exit 3 when a check fails.

    The nonlinear model runs under u = -K x with quantized encoders, filtered-difference
    velocities, sample-and-hold, saturation and the input delay.

    Example:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 500 --spread 0.1 --region

    On a cluster:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 100000 --dask local:2

    Swing-up from hanging:  rip verify gains.npz --rig configs/qube_servo2.yaml --x0 hanging --monte-carlo 200

    The lab's own controller on an identified model:  rip verify configs/controllers/qube_decar_pd.yaml --rig configs/qube_servo2.yaml --model rho.npz --monte-carlo 200
    """
    from rip_cli.cli.verify_flags import refuse_options, unused_options
    from rip_cli.core.transaction import atomic_write
    from rip_cli.loop.registry import file_kind
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.balance import verify_files
    from rip_cli.verify.batches import Limits
    from rip_cli.verify.engine import guard_memory
    from rip_cli.verify.plot import plot_format, plot_nominal

    out = Output(json_out, quiet, data_on_stdout=(report == "-"), option="--report")
    if plot is not None:
        plot_format(plot)
    claim_outputs(("--report", report), ("--plot", plot), inputs=(gains, rig_file, model))
    from rip_cli.verify.montecarlo import check_plants

    check_plants(monte_carlo, f"--monte-carlo {monte_carlo}")  # before any plant is drawn
    parts = [part.strip() for item in x0 for part in item.split(";") if part.strip()] if x0 else []
    kind = file_kind(gains)
    hanging = any(part.lower() == "hanging" for part in parts)
    # Every option acts in the mode, or is refused here (docs/contract.md, rip verify).
    given_options = {name for name in ctx.params if given(ctx, name)} | ({"x0_hanging"} if hanging else set())
    refuse_options(kind if kind == "controller file" else "hanging" if hanging else "balance", given_options,
                   str(gains))
    if hanging:
        return _verify_hanging(ctx, out, parts, locals())
    states = [parse_state(part) for part in parts] if parts else None
    limits = Limits(
        max_beta=max_beta, settle_band=settle_band, settle_time=settle_time, max_alpha=max_alpha,
        max_saturation=max_saturation, min_success=min_success, min_region=min_region,
    )
    from rip_cli.verify.montecarlo import check_chunk_size

    check_chunk_size(chunk_size)  # before a cluster starts
    guard_memory(load_rig(rig_file), duration, monte_carlo, len(states) if states else 4, chunk_size)
    for message in unused_options(given_options, monte_carlo, region or min_region is not None):
        out.warn(message)
    if not monte_carlo:
        dask = None
    with _executor(dask, out, monte_carlo, chunk_size) as executor:
        common = dict(x0=states, duration=duration, limits=limits, monte_carlo=monte_carlo, spread=spread, seed=seed,
                      region=region, region_max=region_max, substeps=substeps, quantized=not no_quantize,
                      noise_std=noise_std, progress=out.progress("verifying"), chunk_size=chunk_size,
                      executor=executor)
        result = verify_files(gains, rig_file, model, velocity_cutoff=velocity_cutoff, inner_loop=inner_loop, **common)
    summary = result.to_dict()
    for message in result.warnings:
        out.warn(message)
    if plot is not None:
        plot_nominal(result, plot)
    if report is not None:
        atomic_write(report, json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    out.emit(summary)
    out.show(*render.verify_tables(summary), *_written(report, plot))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)


def _written(*paths) -> list[str]:
    """The ``written:`` line of the files a verify run writes (none: no line; '-' is stdout's own)."""
    named = [str(p) for p in paths if p is not None and str(p) != "-"]
    return [f"written: {', '.join(named)}"] if named else []


def _executor(address: Optional[str], out: Output, plants: int = 0, chunk_size: int = 0):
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
                idle = _idle_workers_note(plants, chunk_size, executor.workers)
                if idle:
                    out.err.print(f"note: {idle}", markup=False, highlight=False)
            yield executor

    return cluster()


def _idle_workers_note(plants: int, chunk_size: int, workers: int) -> str | None:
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


# --------------------------------------------------------------------------------------
# sweep


@run
def sweep(
    rig_file: Path = typer.Option(..., "--rig", metavar="RIG.yaml", help="Rig file: the plant, sensors and actuator."),
    output: str = typer.Option(..., "-o", "--output", metavar="TABLE.csv", help="Table to write: .csv, or .parquet (needs pyarrow); '-' = stdout (CSV)."),
    model: Optional[Path] = typer.Option(None, "--model", metavar="rho.npz", help="Design and verify on an identified model (rip.rho/1); Monte Carlo from its rho_cov."),
    q1: Optional[str] = typer.Option(None, "--q1", metavar="RANGE", help="Q weight on alpha: V, a,b,c, START:STOP:N or START:STOP:Nlog (default: rip design's)."),
    q2: Optional[str] = typer.Option(None, "--q2", metavar="RANGE", help="Q weight on beta (as --q1)."),
    q3: Optional[str] = typer.Option(None, "--q3", metavar="RANGE", help="Q weight on alpha_dot (as --q1)."),
    q4: Optional[str] = typer.Option(None, "--q4", metavar="RANGE", help="Q weight on beta_dot (as --q1)."),
    r: Optional[str] = typer.Option(None, "--r", metavar="RANGE", help="R weight on the voltage (as --q1)."),
    designs: Optional[Path] = typer.Option(None, "--designs", metavar="DESIGNS.csv", help="Designs from a CSV: columns q1,q2,q3,q4,r or k1,k2,k3,k4 (instead of ranges)."),
    discrete: bool = typer.Option(False, "--discrete", help="DLQR on the sampled model instead of a continuous LQR."),
    monte_carlo: int = spec_option(options.SWEEP_MONTE_CARLO, "Plants per design (the same plants for every design).",
                                   metavar="N"),
    spread: Optional[float] = spec_option(options.SPREAD, metavar="F", help=f"Physical parameters scaled within ±F (default {D.SPREAD:g}); ignored with --model."),
    seed: int = CHECK_SEED_OPTION,
    duration: float = VERIFY_DURATION_OPTION,
    settle_time: float = typer.Option(D.LIMITS["settle_time"], metavar="S", help="Check 'settled': when the band starts to apply (s)."),
    min_success: float = typer.Option(D.LIMITS["min_success"], metavar="SHARE", help="Smallest share of plants passing (marks designs in the table)."),
    x0: Optional[List[str]] = typer.Option(None, "--x0", metavar="A,B,AD,BD", help="Initial state(s), as for rip verify."),
    plot: Optional[Path] = typer.Option(None, metavar="PARETO.png", help="Plot success rate against response time, the Pareto front marked."),
    dask: Optional[str] = DASK_OPTION,
    chunk_size: int = CHUNK_SIZE_OPTION,
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Design over a grid of LQR weights and verify each under the same Monte Carlo; rank them.

    The table (one row per design) holds the weights, K, closed-loop poles, margins,
    the nominal settling time (response time), the Monte Carlo success rate with its
    95 % interval, worst-case values, the rank (most robust, then fastest) and the
    Pareto front of robustness against response time.

    Example:  rip sweep --rig configs/qube_servo2.yaml --q1 0.5:50:5log --q2 10:500:10log --monte-carlo 1000 -o sweep.csv --plot pareto.png
    """
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.batches import Limits
    from rip_cli.verify.montecarlo import check_chunk_size
    from rip_cli.verify.plants import IdentifiedModel
    from rip_cli.verify.plot import plot_format
    from rip_cli.verify.sweep import grid, parse_range, plot_pareto, read_designs, table_format, write_table
    from rip_cli.verify.sweep import sweep as run_sweep

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    table_format(output)
    if plot is not None:
        plot_format(plot)
    check_chunk_size(chunk_size)
    ranges = {name: parse_range(text, f"--{name}") for name, text in
              (("q1", q1), ("q2", q2), ("q3", q3), ("q4", q4), ("r", r)) if text is not None}
    if designs is not None:
        from rip_cli.core.inputs import read_input_bytes

        if ranges:
            raise InputError("give either --designs FILE.csv or weight ranges (--q1 … --r), not both")
        points = read_designs(read_input_bytes(designs, "designs file"), str(designs))
    else:
        points = grid(ranges)
    rig = load_rig(rig_file)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    states = [parse_state(part) for item in x0 for part in item.split(";") if part.strip()] if x0 else None
    limits = Limits(settle_time=settle_time, min_success=min_success)
    with _executor(dask, out) as executor:
        result = run_sweep(
            points, rig, identified, discrete=discrete, monte_carlo=monte_carlo, spread=spread, seed=seed,
            duration=duration, limits=limits, x0=states, chunk_size=chunk_size, executor=executor,
            progress=out.progress("sweeping"),
        )
    write_table(result, output)
    if plot is not None:
        plot_pareto(result, plot)
    summary = result.to_dict()
    summary["output"] = output
    out.emit(summary)
    out.show(*render.sweep_tables(summary, min_success))


def _verify_hanging(ctx, out, parts, options: dict) -> None:
    """``rip verify --x0 hanging``: the swing-up and catch from the hanging rest.

    Every option of verify acts here or is refused (docs/contract.md, rip verify).
    """
    from rip_cli.cli.verify_flags import unused_options
    from rip_cli.core.transaction import atomic_write
    from rip_cli.plant.rig import load_rig
    from rip_cli.swingup.checks import BALANCE_TIME, SwingUpLimits
    from rip_cli.swingup.verify import plot_swingup, verify_hanging_files
    from rip_cli.verify.engine import guard_memory
    from rip_cli.verify.montecarlo import check_chunk_size

    o = options
    if any(part.lower() != "hanging" for part in parts):
        raise InputError("--x0 hanging swings up from the hanging rest; it cannot be mixed with other states")
    check_chunk_size(o["chunk_size"])  # before a cluster starts
    duration = o["duration"] if given(ctx, "duration") else o["catch_time"] + BALANCE_TIME
    guard_memory(load_rig(o["rig_file"]), duration, o["monte_carlo"], 1, o["chunk_size"])
    # The swing-up's own defaults (defaults.SWINGUP_LIMITS) unless given on the command line.
    shared = {"max_beta": "max_beta", "settle_band": "settle_band", "settle_time": "settle_time",
              "arm_limit": "max_alpha", "max_saturation": "max_saturation"}
    limits = SwingUpLimits(catch_time=o["catch_time"], max_attempts=o["max_attempts"], min_success=o["min_success"],
                           **{key: o[option] for key, option in shared.items() if given(ctx, option)})
    for message in unused_options(o["given_options"], o["monte_carlo"], False):
        out.warn(message)
    dask = o["dask"] if o["monte_carlo"] else None
    with _executor(dask, out, o["monte_carlo"], o["chunk_size"]) as executor:
        result = verify_hanging_files(
            o["gains"], o["rig_file"], o["model"], duration=o["duration"] if given(ctx, "duration") else None,
            velocity_cutoff=o["velocity_cutoff"], limits=limits, monte_carlo=o["monte_carlo"], spread=o["spread"],
            seed=o["seed"], substeps=o["substeps"], quantized=not o["no_quantize"], noise_std=o["noise_std"],
            progress=out.progress("swinging up"), chunk_size=o["chunk_size"], executor=executor,
        )
    summary = result.to_dict()
    for message in result.warnings:
        out.warn(message)
    if o["plot"] is not None:
        plot_swingup(result, o["plot"])
    if o["report"] is not None:
        atomic_write(o["report"], json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    out.emit(summary)
    out.show(*render.swingup_verify_tables(summary), *_written(o["report"], o["plot"]))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)


# --------------------------------------------------------------------------------------
# report


@run
def report(
    ctx: typer.Context,
    gains: Path = typer.Option(..., "--gains", metavar="gains.npz", help="Gains artefact (rip.gains/1)."),
    rig_file: Path = typer.Option(..., "--rig", metavar="RIG.yaml", help="Rig file: sensors and actuator for the closed loop."),
    model: Optional[Path] = typer.Option(None, "--model", metavar="rho.npz", help="Identified model (rip.rho/1) to report and verify against."),
    logs: Optional[List[str]] = typer.Option(
        None, "--log", metavar="LOG.csv",
        help="Identification log for the fit plot, read as rip identify read it; repeatable "
        "(default: the model's own logs, when found unchanged at their recorded paths).",
    ),
    validate: Optional[List[str]] = typer.Option(
        None, "--validate", metavar="LOG.csv",
        help="Held-out log (not fitted) for measured vs simulated angles and their fit %; repeatable "
        "(default: the model's --validate logs, when found unchanged).",
    ),
    verify_file: Optional[Path] = typer.Option(
        None, "--verify", metavar="verify.json",
        help="rip verify --report JSON to report (its Monte Carlo included); without it verify runs here.",
    ),
    output: str = typer.Option(..., "-o", "--output", metavar="report.html", help="HTML page to write ('-' = stdout)."),
    duration: float = VERIFY_DURATION_OPTION,
    velocity_cutoff: float = VELOCITY_CUTOFF_OPTION,
    monte_carlo: int = spec_option(
        options.REPORT_MONTE_CARLO, "Without --verify: Monte Carlo plants of the verify run.", metavar="N",
    ),
    spread: Optional[float] = spec_option(options.SPREAD, metavar="F",
                                          help=f"Without --verify: as rip verify --spread (default {D.SPREAD:g})."),
    seed: int = CHECK_SEED_OPTION,
    compare: Optional[Path] = typer.Option(
        None, "--compare", metavar="CTRL.yaml", help="Show a controller file's law (the lab's own) beside the design."
    ),
    validate_controller: Optional[Path] = typer.Option(
        None, "--validate-controller", metavar="CTRL.yaml",
        help="The controller of the --validate logs when another one ran them (default: the model's).",
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Write one self-contained HTML page: summary, fit, held-out prediction, margins, responses, poles, verify, provenance.

    Without --verify, verify runs here with --duration, --velocity-cutoff, --monte-carlo, --spread and --seed.

    Example:  rip report --gains gains.npz --rig configs/qube_servo2.yaml --model rho.npz --verify verify.json -o report.html
    """
    from rip_cli.core.transaction import atomic_write
    from rip_cli.report.build import report_files

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    claim_outputs(("-o", output), inputs=(gains, rig_file, model, verify_file, compare, validate_controller,
                                          *(logs or ()), *(validate or ())))
    named = [f"--{name.replace('_', '-')}" for name in ("duration", "velocity_cutoff", "monte_carlo", "spread", "seed")
             if given(ctx, name)]
    if verify_file is not None and named:
        raise InputError(f"--verify reports that run with its own settings; {', '.join(named)} would not apply "
                         "(leave them out, or drop --verify to run verify here)")
    if verify_file is None:
        from rip_cli.verify.montecarlo import check_plants

        check_plants(monte_carlo, f"--monte-carlo {monte_carlo}")
    result = report_files(gains, rig_file, model, logs or (), validate=validate or (), verify_file=verify_file,
                          duration=duration, velocity_cutoff=velocity_cutoff, monte_carlo=monte_carlo, spread=spread,
                          seed=seed, progress=out.progress("reporting"), compare=compare,
                          validate_controller=validate_controller)
    atomic_write(output, result.html)
    summary = result.to_dict()
    summary["output"] = output
    for message in result.warnings:
        out.warn(message)
    out.emit(summary)
    words = {"passed": "passed", "failed": "FAILED", "mismatch": "NOT VERIFIED (mismatched artefacts)"}
    out.show(f"report: {', '.join(result.sections)}; {result.plots} plots; verify {words[result.verdict]}; "
             f"written: {output}")

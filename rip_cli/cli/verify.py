"""``rip verify``: gains or a controller file on the closed loop as it runs on the rig; exit 3 when a check fails.

From the upright (the balance checks, the region search) or, with ``--x0 hanging``, the
swing-up and catch. The run reaches the core as one bundle
(:class:`rip_cli.verify.runs.BalanceOptions` or :class:`rip_cli.swingup.verify.HangingOptions`),
checked once; every option acts in the mode, or is refused (docs/contract.md, rip verify).
The core is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.executor import monte_carlo_executor, written_line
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
    Flags,
    command,
    flag,
    spec_option,
)
from rip_cli.cli.output import EXIT_CHECK_FAILED, Output, claim_outputs, json_default, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import parse_state
from rip_cli.core.errors import InputError

#: The swing-up's limits a balance flag sets when given (else the swing-up's own,
#: :data:`rip_cli.core.defaults.SWINGUP_LIMITS`): limit name, flag's field.
SWINGUP_SHARED = {"max_beta": "max_beta", "settle_band": "settle_band", "settle_time": "settle_time",
                  "arm_limit": "max_alpha", "max_saturation": "max_saturation"}


@dataclass(frozen=True, kw_only=True)
class VerifyFlags(Flags):
    """``rip verify``'s options, as ``--help`` lists them."""

    gains: Path = flag(typer.Argument(..., metavar="gains.npz|CTRL.yaml",
                                 help="Gains artefact (rip.gains/1) for u = -K x, or a controller file (the lab's own "
                                 "controller, run with its own filter, clamp and delay)."))
    rig_file: Path = flag(typer.Option(
        ..., "--rig", metavar="RIG.yaml",
        help="Rig file: the physical parameters, and the sensors and actuator the loop runs through.",
    ))
    model: Optional[Path] = flag(typer.Option(
        None, "--model", metavar="rho.npz",
        help="Test against an identified model (rip.rho/1) instead of the rig's nominal model.",
    ))
    inner_loop: bool = flag(typer.Option(
        False, "--inner-loop", help="With --model: its identified inner loop runs under the gains (designed on A - B K_inner)."
    ))
    x0: Optional[List[str]] = flag(typer.Option(
        None, "--x0", metavar="A,B,AD,BD|hanging",
        help="Initial state; repeat it or separate states with ';'. Default: beta = ±0.05, ±0.1 rad at rest. "
        "'hanging': swing up from the hanging rest (gains from design --swing-up).",
    ))
    duration: float = flag(spec_option(options.VERIFY_DURATION, help="Length of each closed-loop run (s); from hanging, default --catch-time + 5."))
    catch_time: float = flag(typer.Option(D.SWINGUP_CATCH_TIME_S, "--catch-time", metavar="S", help="From hanging, check 'caught': caught for good within this time (s)."))
    max_attempts: int = flag(typer.Option(D.SWINGUP_MAX_ATTEMPTS, "--max-attempts", metavar="N", help="From hanging, check 'catch_attempts': catches allowed."))
    velocity_cutoff: float = flag(VELOCITY_CUTOFF_OPTION)
    max_beta: float = flag(typer.Option(D.LIMITS["max_beta"], metavar="RAD", help="Check 'upright': bound on |beta| (rad)."))
    settle_band: float = flag(typer.Option(D.LIMITS["settle_band"], metavar="RAD", help="Check 'settled': band for |beta| after --settle-time (rad)."))
    settle_time: float = flag(typer.Option(D.LIMITS["settle_time"], metavar="S", help="Check 'settled': when the band starts to apply (s)."))
    max_alpha: float = flag(typer.Option(D.LIMITS["max_alpha"], metavar="RAD", help="Check 'arm_excursion': bound on |alpha| (rad)."))
    max_saturation: float = flag(typer.Option(D.LIMITS["max_saturation"], metavar="SHARE", help="Check 'saturation': largest share of samples at ±v_max."))
    monte_carlo: int = flag(spec_option(options.MONTE_CARLO, "Plants drawn around the nominal.", metavar="N"))
    spread: Optional[float] = flag(spec_option(
        options.SPREAD, metavar="F",
        help=f"Monte Carlo on a rig: each physical parameter scaled within ±F (default {D.SPREAD:g}). "
        "With --model, plants are drawn from the identification's rho_cov instead.",
    ))
    min_success: float = flag(typer.Option(D.LIMITS["min_success"], metavar="SHARE", help="Check 'monte_carlo_success': smallest share of plants passing."))
    seed: int = flag(CHECK_SEED_OPTION)
    region: bool = flag(typer.Option(False, "--region", help="Estimate the largest initial tilt the gains catch."))
    region_max: float = flag(spec_option(options.REGION_MAX, "Largest tilt the region search tries (rad)."))
    min_region: Optional[float] = flag(typer.Option(
        D.LIMITS["min_region"], metavar="RAD", help="Check 'region': smallest acceptable largest tilt caught (rad; implies --region).",
    ))
    plot: Optional[Path] = flag(typer.Option(None, metavar="OUT.png", help="Plot beta, alpha and v of the nominal runs."))
    report: Optional[str] = flag(typer.Option(None, metavar="FILE.json", help="Write the JSON report to a file."))
    substeps: Optional[int] = flag(SUBSTEPS_OPTION)
    no_quantize: bool = flag(NO_QUANTIZE_OPTION)
    noise_std: float = flag(NOISE_STD_OPTION)
    dask: Optional[str] = flag(DASK_OPTION)
    chunk_size: int = flag(CHUNK_SIZE_OPTION)
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)


    def x0_parts(self) -> list[str]:
        """The ``--x0`` states as typed: repeated, or separated by ';'."""
        return [part.strip() for item in self.x0 for part in item.split(";") if part.strip()] if self.x0 else []

    def loop_options(self):
        """The loop and its Monte Carlo, as both modes run them (:class:`rip_cli.verify.runs.LoopOptions`)."""
        from rip_cli.verify.runs import LoopOptions

        return LoopOptions(velocity_cutoff=self.velocity_cutoff, monte_carlo=self.monte_carlo, spread=self.spread,
                       seed=self.seed, substeps=self.substeps, quantized=not self.no_quantize,
                       noise_std=self.noise_std, chunk_size=self.chunk_size)

    def limits(self):
        """The balance checks' limits (:class:`rip_cli.verify.batches.Limits`), checked when made."""
        from rip_cli.verify.batches import Limits

        return Limits(
            max_beta=self.max_beta, settle_band=self.settle_band, settle_time=self.settle_time,
            max_alpha=self.max_alpha, max_saturation=self.max_saturation, min_success=self.min_success,
            min_region=self.min_region,
        )

    def swingup_limits(self):
        """The swing-up checks' limits (:class:`rip_cli.swingup.checks.SwingUpLimits`): its own unless a flag is given."""
        from rip_cli.swingup.checks import SwingUpLimits

        return SwingUpLimits(catch_time=self.catch_time, max_attempts=self.max_attempts, min_success=self.min_success,
                             **{key: getattr(self, name) for key, name in SWINGUP_SHARED.items() if name in self.given})

    def balance_options(self, states, limits):
        """The run from the upright (:class:`rip_cli.verify.runs.BalanceOptions`), checked once."""
        from rip_cli.verify.runs import BalanceOptions

        return BalanceOptions(x0=states, duration=self.duration, inner_loop=self.inner_loop, limits=limits,
                          region=self.region, region_max=self.region_max, loop=self.loop_options())

    def hanging_options(self, limits):
        """The run from hanging (:class:`rip_cli.swingup.verify.HangingOptions`), checked once.

        The swing-up keeps its own duration unless ``--duration`` is given.
        """
        from rip_cli.swingup.verify import HangingOptions

        return HangingOptions(duration=self.duration if "duration" in self.given else None, limits=limits,
                          loop=self.loop_options())


@run
@command(VerifyFlags)
def verify(flags: VerifyFlags) -> None:
    """Check gains on the closed loop as it runs on the rig; exit 3 when a check fails.

    The nonlinear model runs under u = -K x with quantized encoders, filtered-difference
    velocities, sample-and-hold, saturation and the input delay.

    Example:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 500 --spread 0.1 --region

    On a cluster:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 100000 --dask local:2

    Swing-up from hanging:  rip verify gains.npz --rig configs/qube_servo2.yaml --x0 hanging --monte-carlo 200

    The lab's own controller on an identified model:  rip verify configs/controllers/qube_decar_pd.yaml --rig configs/qube_servo2.yaml --model rho.npz --monte-carlo 200
    """
    from rip_cli.cli.verify_flags import refuse_options, unused_options
    from rip_cli.loop.registry import read_controller_input
    from rip_cli.plant.rig import load_rig
    from rip_cli.verify.balance import verify_files
    from rip_cli.verify.engine import guard_memory
    from rip_cli.verify.montecarlo import check_chunk_size, check_plants
    from rip_cli.verify.plot import plot_format, plot_nominal

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.report == "-"), option="--report")
    if f.plot is not None:
        plot_format(f.plot)
    claim_outputs(("--report", f.report), ("--plot", f.plot), inputs=(f.gains, f.rig_file, f.model))
    check_plants(f.monte_carlo, f"--monte-carlo {f.monte_carlo}")  # before any plant is drawn
    parts = f.x0_parts()
    source = read_controller_input(f.gains)  # the controller's file, read once: its kind picks the mode
    kind = source.kind
    hanging = any(part.lower() == "hanging" for part in parts)
    # Every option acts in the mode, or is refused here (docs/contract.md, rip verify).
    given_options = set(f.given) | ({"x0_hanging"} if hanging else set())
    refuse_options(kind if kind == "controller file" else "hanging" if hanging else "balance", given_options,
                   str(f.gains))
    if hanging:
        return _verify_hanging(f, source, out, parts, given_options)
    states = [parse_state(part) for part in parts] if parts else None
    limits = f.limits()
    check_chunk_size(f.chunk_size)  # before a cluster starts
    rig = load_rig(f.rig_file)  # read once: the memory guard and the command
    guard_memory(rig, f.duration, f.monte_carlo, len(states) if states else 4, f.chunk_size)
    for message in unused_options(given_options, f.monte_carlo, f.region or f.min_region is not None):
        out.warn(message)
    balance = f.balance_options(states, limits)
    with monte_carlo_executor(f.dask if f.monte_carlo else None, out, f.monte_carlo, f.chunk_size) as executor:
        result = verify_files(source, rig, f.model, balance, out.progress("verifying"), executor)
    _conclude(f, out, result, render.verify_tables, plot_nominal)


def _verify_hanging(f: VerifyFlags, source, out: Output, parts: list[str], given_options: set[str]) -> None:
    """``rip verify --x0 hanging``: the swing-up and catch from the hanging rest.

    Every option of verify acts here or is refused (docs/contract.md, rip verify).
    """
    from rip_cli.cli.verify_flags import unused_options
    from rip_cli.plant.rig import load_rig
    from rip_cli.swingup.verify import plot_swingup, verify_hanging_files
    from rip_cli.verify.engine import guard_memory
    from rip_cli.verify.montecarlo import check_chunk_size

    if any(part.lower() != "hanging" for part in parts):
        raise InputError("--x0 hanging swings up from the hanging rest; it cannot be mixed with other states")
    check_chunk_size(f.chunk_size)  # before a cluster starts
    duration = f.duration if "duration" in f.given else f.catch_time + D.SWINGUP_BALANCE_S
    rig = load_rig(f.rig_file)  # read once: the memory guard and the command
    guard_memory(rig, duration, f.monte_carlo, 1, f.chunk_size)
    limits = f.swingup_limits()
    for message in unused_options(given_options, f.monte_carlo, False):
        out.warn(message)
    hanging = f.hanging_options(limits)
    with monte_carlo_executor(f.dask if f.monte_carlo else None, out, f.monte_carlo, f.chunk_size) as executor:
        result = verify_hanging_files(source, rig, f.model, hanging, out.progress("swinging up"), executor)
    _conclude(f, out, result, render.swingup_verify_tables, plot_swingup)


def _conclude(f: VerifyFlags, out: Output, result, tables, plot) -> None:
    """What every verification ends with: its warnings, the figure and the report, the tables, exit 3 on a failure."""
    from rip_cli.core.transaction import atomic_write

    summary = result.to_dict()
    for message in result.warnings:
        out.warn(message)
    if f.plot is not None:
        plot(result, f.plot)
    if f.report is not None:
        atomic_write(f.report, json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    out.emit(summary)
    out.show(*tables(summary), *written_line(f.report, f.plot))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)

"""``rip report``: one self-contained HTML page of the chain's artefacts, verified here unless given.

What the page is made from reaches the core as one bundle (:class:`rip_cli.chain.report.ReportFiles`),
the verification it makes as another (:class:`rip_cli.chain.report.ReportVerifyOptions`), checked once. The
core is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import typer

from rip_cli.cli.options import (
    CHECK_SEED_OPTION,
    JSON_OPTION,
    QUIET_OPTION,
    VELOCITY_CUTOFF_OPTION,
    VERIFY_DURATION_OPTION,
    Flags,
    command,
    flag,
    spec_option,
)
from rip_cli.cli.output import Output, claim_outputs, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.errors import InputError

#: The options of the verification made here: refused with ``--verify``, which reports its file's own.
VERIFY_OPTIONS = ("duration", "velocity_cutoff", "monte_carlo", "spread", "seed")


@dataclass(frozen=True, kw_only=True)
class ReportFlags(Flags):
    """``rip report``'s options, as ``--help`` lists them."""

    gains: Path = flag(typer.Option(..., "--gains", metavar="gains.npz", help="Gains artefact (rip.gains/1)."))
    rig_file: Path = flag(typer.Option(..., "--rig", metavar="RIG.yaml", help="Rig file: sensors and actuator for the closed loop."))
    model: Optional[Path] = flag(typer.Option(None, "--model", metavar="rho.npz", help="Identified model (rip.rho/1) to report and verify against."))
    logs: Optional[List[str]] = flag(typer.Option(
        None, "--log", metavar="LOG.csv",
        help="Identification log for the fit plot, read as rip identify read it; repeatable "
        "(default: the model's own logs, when found unchanged at their recorded paths).",
    ))
    validate: Optional[List[str]] = flag(typer.Option(
        None, "--validate", metavar="LOG.csv",
        help="Held-out log (not fitted) for measured vs simulated angles and their fit %; repeatable "
        "(default: the model's --validate logs, when found unchanged).",
    ))
    verify_file: Optional[Path] = flag(typer.Option(
        None, "--verify", metavar="verify.json",
        help="rip verify --report JSON to report (its Monte Carlo included); without it verify runs here.",
    ))
    output: str = flag(typer.Option(..., "-o", "--output", metavar="report.html", help="HTML page to write ('-' = stdout)."))
    duration: float = flag(VERIFY_DURATION_OPTION)
    velocity_cutoff: float = flag(VELOCITY_CUTOFF_OPTION)
    monte_carlo: int = flag(spec_option(
        options.REPORT_MONTE_CARLO, "Without --verify: Monte Carlo plants of the verification.", metavar="N",
    ))
    spread: Optional[float] = flag(spec_option(options.SPREAD, metavar="F",
                                          help=f"Without --verify: as rip verify --spread (default {D.SPREAD:g})."))
    seed: int = flag(CHECK_SEED_OPTION)
    compare: Optional[Path] = flag(typer.Option(
        None, "--compare", metavar="CTRL.yaml", help="Show a controller file's law (the lab's own) beside the design."
    ))
    validate_controller: Optional[Path] = flag(typer.Option(
        None, "--validate-controller", metavar="CTRL.yaml",
        help="The controller of the --validate logs when another one ran them (default: the model's).",
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)


    def files(self):
        """What the page is made from (:class:`rip_cli.chain.report.ReportFiles`)."""
        from rip_cli.chain.report import ReportFiles

        return ReportFiles(gains=self.gains, rig_file=self.rig_file, model=self.model, logs=self.logs or (),
                           validate=self.validate or (), verify_file=self.verify_file, compare=self.compare,
                           validate_controller=self.validate_controller)

    def verify_options(self):
        """The verification made here (:class:`rip_cli.chain.report.ReportVerifyOptions`), checked once."""
        from rip_cli.chain.report import ReportVerifyOptions

        return ReportVerifyOptions(duration=self.duration, velocity_cutoff=self.velocity_cutoff, monte_carlo=self.monte_carlo,
                         spread=self.spread, seed=self.seed)


@run
@command(ReportFlags)
def report(flags: ReportFlags) -> None:
    """Write one self-contained HTML page: summary, fit, held-out prediction, margins, responses, poles, verify, provenance.

    Without --verify, verify runs here with --duration, --velocity-cutoff, --monte-carlo, --spread and --seed.

    Example:  rip report --gains gains.npz --rig configs/qube_servo2.yaml --model rho.npz --verify verify.json -o report.html
    """
    from rip_cli.chain.report import report_run
    from rip_cli.core.transaction import atomic_write

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    claim_outputs(("-o", f.output), inputs=(f.gains, f.rig_file, f.model, f.verify_file, f.compare,
                                            f.validate_controller, *(f.logs or ()), *(f.validate or ())))
    named = [f"--{name.replace('_', '-')}" for name in VERIFY_OPTIONS if name in f.given]
    if f.verify_file is not None and named:
        raise InputError(f"--verify reports that verification with its own settings; {', '.join(named)} would not apply "
                         "(leave them out, or drop --verify to run verify here)")
    if f.verify_file is None:
        from rip_cli.verify.montecarlo import check_plants

        check_plants(f.monte_carlo, f"--monte-carlo {f.monte_carlo}")
    progress = out.progress("reporting")  # before the options' checks, as it always was
    result = report_run(f.files(), f.verify_options(), progress)
    atomic_write(f.output, result.html)
    summary = result.to_dict()
    summary["output"] = f.output
    for message in result.warnings:
        out.warn(message)
    out.emit(summary)
    words = {"passed": "passed", "failed": "FAILED", "mismatch": "NOT VERIFIED (mismatched artefacts)"}
    out.show(f"report: {', '.join(result.sections)}; {result.plots} plots; verify {words[result.verdict]}; "
             f"written: {f.output}")

"""``rip report``'s one core call: the page from the chain's files, verified here unless given."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.report.build import Report, report_files


@dataclass(frozen=True, kw_only=True)
class ReportFiles:
    """What a report is made from: the chain's artefacts, its logs, controller files.

    Attributes
    ----------
    gains, rig_file : path
        The ``rip.gains/1`` artefact and the rig file.
    model : path, optional
        The ``rip.rho/1`` artefact reported and verified against.
    logs, validate : sequence of path
        Identification and held-out logs (empty: the model's own, when found unchanged).
    verify_file : path, optional
        A ``rip verify --report`` JSON to report instead of running verify.
    compare, validate_controller : path, optional
        A controller file shown beside the design; the controller of the held-out logs.
    """

    gains: Path
    rig_file: Path
    model: Path | None = None
    logs: Sequence[str] = ()
    validate: Sequence[str] = ()
    verify_file: Path | None = None
    compare: Path | None = None
    validate_controller: Path | None = None


@dataclass(frozen=True, kw_only=True)
class ReportVerifyOptions(Checked):
    """The verification a report makes without ``--verify``: as ``rip verify``'s, its Monte Carlo by default."""

    duration: float = checked(options.VERIFY_DURATION)
    velocity_cutoff: float = checked(options.VELOCITY_CUTOFF)
    monte_carlo: int = checked(options.REPORT_MONTE_CARLO)
    spread: float | None = checked(options.SPREAD)
    seed: int = checked(options.SEED)


def report_run(files: ReportFiles, opts: ReportVerifyOptions, progress: Callable[[int, int], None] | None = None) -> Report:
    """The report of ``files`` (:func:`rip_cli.report.build.report_files`)."""
    return report_files(files.gains, files.rig_file, files.model, files.logs, validate=files.validate,
                        verify_file=files.verify_file, duration=opts.duration, velocity_cutoff=opts.velocity_cutoff,
                        monte_carlo=opts.monte_carlo, spread=opts.spread, seed=opts.seed, progress=progress,
                        compare=files.compare, validate_controller=files.validate_controller)

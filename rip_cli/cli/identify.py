"""``rip identify``: rho from encoder logs, written as a ``rip.rho/1`` artefact.

The options reach the core as its two bundles: how a log is read
(:class:`rip_cli.identify.logs.LogOptions`) and how it is fitted
(:class:`rip_cli.identify.pipeline.IdentifySettings`), each checked once when made. The core is
imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import JSON_OPTION, QUIET_OPTION, Flags, command, flag, spec_option
from rip_cli.cli.output import Output, claim_outputs, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import parse_angle
from rip_cli.core.errors import EstimationError
from rip_cli.identify.differentiate import DIFFERENTIATORS, differentiator_help

# How identify reads a log; report reads it again the same way, from the model's meta.
LOG = D.LOG_OPTIONS


@dataclass(frozen=True, kw_only=True)
class IdentifyFlags(Flags):
    """``rip identify``'s options, as ``--help`` lists them."""

    logs: List[str] = flag(typer.Argument(..., metavar="LOG.csv...",
                                     help="Encoder logs to fit ('-' = standard input; a folder or quoted pattern: its *.csv)."))
    output: Optional[str] = flag(typer.Option(
        None, "-o", "--output", metavar="rho.npz", help="rip.rho/1 artefact to write ('-' = stdout); omit to only print."
    ))
    dt: Optional[float] = flag(spec_option(options.SAMPLE_TIME, "Sample time (s) of logs without a time column.", metavar="S"))
    time_col: str = flag(typer.Option(LOG["time_col"], "--time-col", metavar="NAME", help="Time column (in s)."))
    alpha_col: str = flag(typer.Option(LOG["alpha_col"], "--alpha-col", metavar="NAME", help="Arm angle column."))
    beta_col: str = flag(typer.Option(LOG["beta_col"], "--beta-col", metavar="NAME", help="Pendulum angle column."))
    v_col: str = flag(typer.Option(LOG["v_col"], "--v-col", metavar="NAME", help="Motor voltage column (in V)."))
    segment_col: Optional[str] = flag(typer.Option(
        LOG["segment_col"], "--segment-col", metavar="NAME",
        help="Column keying experiments in one file (default: 'segment' if present).",
    ))
    counts: Optional[float] = flag(typer.Option(
        None, "--counts", metavar="CPR", help="Both angles are raw encoder counts, CPR counts per revolution."
    ))
    alpha_cpr: Optional[float] = flag(typer.Option(LOG["alpha_cpr"], "--alpha-cpr", metavar="CPR",
                                              help="The arm angle is in counts (overrides --counts)."))
    beta_cpr: Optional[float] = flag(typer.Option(LOG["beta_cpr"], "--beta-cpr", metavar="CPR",
                                             help="The pendulum angle is in counts (overrides --counts)."))
    alpha_sign: int = flag(typer.Option(LOG["alpha_sign"], "--alpha-sign", metavar="±1", help="-1: the arm encoder counts the other way."))
    beta_sign: int = flag(typer.Option(LOG["beta_sign"], "--beta-sign", metavar="±1", help="-1: the pendulum encoder counts the other way."))
    beta_offset: str = flag(typer.Option(
        f"{LOG['beta_offset']:g}", "--beta-offset", metavar="RAD|pi",
        help="Added to the pendulum angle: 'pi' for an encoder reading 0 hanging.",
    ))
    v_sign: int = flag(typer.Option(LOG["v_sign"], "--v-sign", metavar="±1", help="-1: the voltage is logged with the opposite sign."))
    delay: int = flag(typer.Option(LOG["delay"], "--delay", metavar="N", help="Input delay known beforehand: samples from a logged command to the motor seeing it."))
    skip: int = flag(typer.Option(LOG["skip"], "--skip", metavar="N", help="Junk samples to drop at the start of each experiment."))
    time_tolerance: float = flag(typer.Option(LOG["time_tolerance"], "--time-tolerance", metavar="F",
                                         help="Allowed relative jitter of the time step."))
    time_unit: Optional[str] = flag(typer.Option(
        LOG["time_unit"], "--time-unit", metavar="s|ms|us",
        help="Unit of the time column (default: the file's units row, else s).",
    ))
    differentiator: str = flag(typer.Option(
        D.DIFFERENTIATOR, "--differentiator", metavar="|".join(DIFFERENTIATORS), help=differentiator_help() + ".",
    ))
    window: Optional[int] = flag(typer.Option(
        None, "--window", metavar="N", help="Savitzky-Golay window (odd number of samples); default: from sample time and encoder step."
    ))
    filter_cutoff: Optional[float] = flag(typer.Option(
        None, "--filter-cutoff", metavar="HZ",
        help=f"Cut-off (Hz) of the low-pass applied to every regressor and target (default {D.FILTER_CUTOFF_HZ:g}; "
             f"{D.CLOSED_LOOP_CUTOFF_HZ:g} with --controller).",
    ))
    refine: bool = flag(typer.Option(False, "--refine", help="Refine by an output-error fit (multiple shooting)."))
    refine_window: float = flag(typer.Option(D.REFINE_WINDOW_S, "--refine-window", metavar="S", help="Window of the refinement (s)."))
    refine_delay: bool = flag(typer.Option(
        False, "--refine-delay", help="Refinement: estimate a fractional input delay beyond --delay (0-4 samples)."
    ))
    refine_offset: bool = flag(typer.Option(
        False, "--refine-offset", help="Refinement: estimate the pendulum's zero offset with rho."
    ))
    refine_loss: str = flag(typer.Option(
        D.REFINE_LOSS, "--refine-loss", metavar="linear|soft_l1",
        help="Refinement loss: linear (squared errors; windows far off the rest are trimmed) or soft_l1.",
    ))
    refine_max_nfev: int = flag(typer.Option(D.REFINE_MAX_NFEV, "--refine-max-nfev", metavar="N", help="Refinement: most cost evaluations per start."))
    start: Optional[List[Path]] = flag(typer.Option(
        None, "--start", metavar="RIG.yaml",
        help="Refinement: also start from this rig's nominal rho (repeatable); the best fit is kept.",
    ))
    validate: Optional[List[str]] = flag(typer.Option(
        None, "--validate", metavar="LOG.csv|FOLDER",
        help="Score the model on this log (read with the same options, not fitted); repeatable; a folder or quoted pattern: its *.csv."
    ))
    hold_out: Optional[str] = flag(typer.Option(
        None, "--hold-out", metavar="every:K|NAME,...",
        help="Hold out every K-th experiment of the logs (or those named: a log, its file name, a --segment-col key), "
             "fit the rest and score those as --validate does.",
    ))
    validate_window: float = flag(typer.Option(D.VALIDATE_WINDOW_S, "--validate-window", metavar="S",
                                          help="Prediction window of --validate (s)."))
    compare: Optional[Path] = flag(typer.Option(None, "--compare", metavar="RIG.yaml", help="Show the difference from this rig's nominal rho."))
    allow_inconsistent: bool = flag(typer.Option(
        False, "--allow-inconsistent", help="Write the artefact (and exit 0) even if rho is not a physical pendulum."
    ))
    feedback: Optional[str] = flag(typer.Option(
        None, "--feedback", metavar="GAINS.npz|k1,k2,k3,k4",
        help="A known controller acted on the motor: it saw v - K (x - x_ref) (only v logged).",
    ))
    feedback_about: Optional[str] = flag(typer.Option(
        None, "--feedback-about", metavar="upright|hanging",
        help="Reference state x_ref of the feedback (default: the side the logs sit on).",
    ))
    estimate_feedback: bool = flag(typer.Option(
        False, "--estimate-feedback", help="Estimate a hidden linear feedback (and a voltage offset) with rho."
    ))
    feedback_velocity_cutoff: Optional[float] = flag(spec_option(
        options.FEEDBACK_VELOCITY_CUTOFF, metavar="HZ",
        help=f"Cut-off of the logging controller's velocity filter (filtered differences, as rip's loop; default "
             f"{D.VELOCITY_CUTOFF_HZ:g}; estimated with --estimate-feedback).",
    ))
    v_max: Optional[float] = flag(typer.Option(
        None, "--v-max", metavar="V", help="The amplifier's clamp: the motor saw the feedback's voltage clamped to ±V."
    ))
    controller: Optional[Path] = flag(typer.Option(
        None, "--controller", metavar="CTRL.yaml",
        help="The controller that ran while the logs were taken (a controller file): instrumental-variable least "
             "squares, a refinement and --validate that replay the closed loop.",
    ))
    validate_controller: Optional[Path] = flag(typer.Option(
        None, "--validate-controller", metavar="CTRL.yaml",
        help="The controller of the --validate logs when another one ran them (default: --controller's).",
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)


    def log_options(self):
        """How each log is read (:class:`rip_cli.identify.logs.LogOptions`): ``--counts`` for both angles."""
        from rip_cli.identify.logs import LogOptions

        return LogOptions(
            time_col=self.time_col, alpha_col=self.alpha_col, beta_col=self.beta_col, v_col=self.v_col,
            segment_col=self.segment_col, dt=self.dt,
            alpha_cpr=self.alpha_cpr if self.alpha_cpr is not None else self.counts,
            beta_cpr=self.beta_cpr if self.beta_cpr is not None else self.counts,
            alpha_sign=self.alpha_sign, beta_sign=self.beta_sign,
            beta_offset=parse_angle(self.beta_offset, "--beta-offset"), v_sign=self.v_sign, delay=self.delay,
            skip=self.skip, time_tolerance=self.time_tolerance, time_unit=self.time_unit,
        )

    def settings(self):
        """How the logs are fitted (:class:`rip_cli.identify.pipeline.IdentifySettings`)."""
        from rip_cli.identify.pipeline import IdentifySettings

        return IdentifySettings(
            differentiator=self.differentiator, window=self.window, filter_cutoff=self.filter_cutoff,
            refine=self.refine, refine_window=self.refine_window, refine_delay=self.refine_delay,
            refine_offset=self.refine_offset, refine_loss=self.refine_loss, refine_max_nfev=self.refine_max_nfev,
            validate_window=self.validate_window, feedback_about=self.feedback_about,
            estimate_feedback=self.estimate_feedback, feedback_velocity_cutoff=self.feedback_velocity_cutoff,
            v_max=self.v_max,
        )

    def inputs(self) -> tuple:
        """Every file the command reads, for :func:`rip_cli.cli.output.claim_outputs`."""
        return (*self.logs, *(self.validate or ()), self.compare, self.controller, self.validate_controller)


@run
@command(IdentifyFlags)
def identify(flags: IdentifyFlags) -> None:
    """Identify rho1…rho7 from encoder logs by the notes' least squares (9-8)…(9-13).

    Derivatives by a Savitzky-Golay filter, one low-pass on every regressor and target.

    Regression (9-10) gives rho2, rho3, rho5, rho7; then (9-11) gives rho1, rho4, rho6.

    Several logs and experiments are pooled. An estimate that is not a physical pendulum exits 1 and writes nothing, unless --allow-inconsistent.

    Example:  rip identify log.csv -o rho.npz --refine --validate other.csv --compare configs/qube_servo2.yaml

    A logger's own layout:  rip identify raw.csv -o rho.npz --dt 0.002 --counts 2048 --beta-offset pi --delay 1 --skip 5

    Logs taken under a controller (only the excitation logged):  rip identify hanging.csv -o rho.npz --estimate-feedback --feedback-about hanging --v-max 10

    Balancing logs under the lab's own controller (its datasheet is the refinement's prior):  rip identify data/qube2_decar_upright/ --alpha-col theta --beta-col alpha --v-col plant_input --controller configs/controllers/qube_decar_pd.yaml --refine --compare configs/qube_servo2.yaml -o rho.npz
    """
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.identify.files import identify_logs

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    log_options = f.log_options()
    claim_outputs(("-o", f.output), inputs=f.inputs())
    found, provenance = identify_logs(
        f.logs, log_options, f.settings(), validate=f.validate or (), compare=f.compare, starts=f.start or (),
        feedback=f.feedback, controller=f.controller, validate_controller=f.validate_controller,
        progress=out.progress("refining"), hold_out=f.hold_out,
    )
    result = found.to_dict()
    written = f.output is not None and (found.consistent or f.allow_inconsistent)
    if written and f.output is not None:
        save_artefact(f.output, "rip.rho/1", found.arrays(), provenance.meta(**found.meta()))
    result["output"] = f.output if written else None
    out.emit(result)
    out.show(*render.identify_tables(result))
    for message in result["warnings"]:
        out.warn(message)
    if not found.consistent and not f.allow_inconsistent:
        raise EstimationError(found.inconsistency(written=f.output is not None))
    if written and out.human:
        out.show(f"written: {f.output}")

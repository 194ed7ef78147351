"""The ``rip`` commands: parsing, one call of the core, rendering, exit codes. No maths here.

This module holds the ``rip`` app (its group, its help) and the commands that build the
model: ``simulate``, ``identify``, ``linearize``, ``design``, ``show``; the commands that run
the closed loop on many plants (``verify``, ``sweep``, ``report``) are in
:mod:`rip_cli.cli.verify` and registered here. Each command parses its options, makes one
core call, writes what it produced and renders the result. Tables are built in
:mod:`rip_cli.cli.render`, output and error plumbing is in :mod:`rip_cli.cli.output`, option text is
parsed by :mod:`rip_cli.core.validation`, options shared by several commands are in
:mod:`rip_cli.cli.options`, and every default and bound comes from :mod:`rip_cli.core.options`
and :mod:`rip_cli.core.defaults`, the same values the core uses. Exit codes (``docs/contract.md``): 0 success, 1 bad input or
untrustworthy estimate (one message on stderr), 2 usage error, 3 ``verify`` ran and a
check failed, 130 interrupted.

Imports of the core (and so of NumPy, SciPy, pandas, python-control) happen inside the
commands, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer
from typer.core import TyperGroup

from rip_cli.cli import render
from rip_cli.cli.options import (
    JSON_OPTION,
    NO_QUANTIZE_OPTION,
    NOISE_STD_OPTION,
    QUIET_OPTION,
    SEED_OPTION,
    SUBSTEPS_OPTION,
    VELOCITY_CUTOFF_OPTION,
    spec_option,
)
from rip_cli.cli.output import Output, claim_outputs, echo, run
from rip_cli.cli.verify import report, sweep, verify

# Only what parsing needs is imported here; each command imports its core inside its body,
# so `rip --help` (and every other command) does not load SciPy, Matplotlib or the core.
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.errors import EstimationError
from rip_cli.core.validation import lookup_key, parse_angle, parse_floats, parse_state
from rip_cli.identify.differentiate import DIFFERENTIATORS, differentiator_help


class _RipGroup(TyperGroup):
    """rip's command group: one exit-code rule for option values, help whole at any width.

    A value click refuses while parsing (``--seed -1``, ``--seed abc``) is refused like any
    value rip's own checks refuse (``--q 1,2,3``): one ``rip: error:`` line, exit 1
    (docs/contract.md, Exit codes). Exit 2 stays for a command line that does not parse:
    an unknown command or option, a missing argument, an option without its value.
    """

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except typer.BadParameter as exc:  # click's, or the click typer carries
            import importlib

            if isinstance(exc, importlib.import_module(type(exc).__module__).MissingParameter):
                raise
            names = sorted(getattr(exc.param, "opts", None) or [], key=len)
            what = names[-1] if names else (exc.param_hint or "")
            message = " ".join(f"{what}: {exc.message}".split()) if what else exc.format_message()
            command = f" {ctx.invoked_subcommand}" if ctx.invoked_subcommand else ""
            typer.echo(f"rip: error: {message} (see rip{command} --help)", err=True)
            ctx.exit(1)

    def format_commands(self, ctx, formatter) -> None:
        # Each command's first sentence whole, wrapped to the width: click would cut it at
        # the column's width with "...".
        rows = [(name, command.get_short_help_str(limit=1000)) for name in self.list_commands(ctx)
                if (command := self.get_command(ctx, name)) is not None and not command.hidden]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


app = typer.Typer(
    cls=_RipGroup,
    name="rip",
    help=(
        "Toolchain for the rotary inverted pendulum (Furuta pendulum): simulate a rig, "
        "identify its model from encoder logs, linearize it, design state feedback and "
        "verify the loop before it touches hardware.\n\n"
        "Typical run:  rip simulate configs/qube_servo2.yaml -o log.csv && "
        "rip identify log.csv -o rho.npz && rip linearize rho.npz -o linear.npz && "
        "rip design linear.npz -o gains.npz && rip verify gains.npz --rig configs/qube_servo2.yaml --model rho.npz"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        from rip_cli import __version__

        typer.echo(f"rip {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """rip: rotary inverted pendulum toolchain."""


def _numbers(values) -> str:
    return ",".join(f"{v:g}" for v in values)


# How identify reads a log; report reads it again the same way, from the model's meta.
LOG = D.LOG_OPTIONS


# --------------------------------------------------------------------------------------
# simulate


@app.command()
@run
def simulate(
    rig_file: Path = typer.Argument(..., metavar="RIG.yaml", help="Rig file (YAML)."),
    output: str = typer.Option(..., "-o", "--output", metavar="LOG.csv", help="Encoder log to write ('-' = stdout)."),
    duration: float = spec_option(options.DURATION, "Length of the run (s)."),
    excitation: str = typer.Option(
        D.EXCITATION, metavar="KIND|FILE.csv",
        help="multisine, chirp, prbs, step, square, zero, or a CSV of t,v to replay.",
    ),
    amplitude: float = spec_option(options.AMPLITUDE, "Peak excitation voltage (V)."),
    band: str = typer.Option(
        _numbers(D.BAND_HZ), metavar="LO,HI",
        help="Frequency band of multisine/chirp/prbs (Hz). The default multisine swings both shipped pendulums ±1.4 rad or more.",
    ),
    frequency: float = spec_option(options.SQUARE_FREQUENCY, "Square-wave frequency (Hz)."),
    seed: int = SEED_OPTION,
    x0: str = typer.Option(",".join(map(repr, D.HANGING_REST)), metavar="A,B,AD,BD|random",
                           show_default="the hanging rest 0,π,0,0",
                           help="Initial state (rad, rad/s); 'random': mid-swing, from --seed."),
    substeps: Optional[int] = SUBSTEPS_OPTION,
    gains: Optional[Path] = typer.Option(None, metavar="gains.npz|CTRL.yaml", help="Close the loop u = -K x with these gains (gains from design --swing-up: the whole swing-up, catch and balance, with a mode column), or run a controller file (the lab's own, with its filter and clamp)."),
    velocity_cutoff: float = VELOCITY_CUTOFF_OPTION,
    no_quantize: bool = NO_QUANTIZE_OPTION,
    noise_std: float = NOISE_STD_OPTION,
    input_delay: Optional[float] = spec_option(
        options.INPUT_DELAY, metavar="SAMPLES",
        help="Input delay in samples, fractional (e.g. 1.5); replaces the rig's actuator.delay.",
    ),
    hidden_gains: Optional[str] = typer.Option(
        None, "--hidden-gains", metavar="GAINS.npz|k1,k2,k3,k4",
        help="A controller on the motor adds the excitation: the motor sees v - K (x - x_ref) - v0; only v is logged.",
    ),
    hidden_about: str = typer.Option("hanging", "--hidden-about", metavar="upright|hanging", help="x_ref of --hidden-gains."),
    hidden_v0: float = typer.Option(0.0, "--hidden-v0", metavar="V", help="Voltage offset v0 of --hidden-gains."),
    coulomb: float = spec_option(options.COULOMB, "Coulomb friction torque on the arm (N m), smoothed.", metavar="NM"),
    dropouts: int = spec_option(options.DROPOUTS, "Lose N runs of 5-12 samples; the time column stays regular.",
                                metavar="N"),
    model: Optional[str] = typer.Option(
        None, "--model", metavar="rho.npz", help="Simulate an identified plant (rip.rho/1) through the rig's sensors and actuator."
    ),
    inner_loop: bool = typer.Option(
        False, "--inner-loop", help="With --model: its identified inner loop acts too (under --gains, or adding the excitation)."
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Simulate an experiment on a rig and write its encoder log.

    Example:  rip simulate configs/qube_servo2.yaml -o log.csv --duration 20 --excitation multisine

    A real lab log (hidden controller, dropped samples, start mid-swing):  rip simulate configs/qube_servo2.yaml -o log.csv --duration 4 --excitation prbs --amplitude 7 --hidden-gains 1,-1.2,0.34,-0.11 --dropouts 2 --x0 random
    """
    from rip_cli.core.csvtable import format_log
    from rip_cli.core.inputs import SIMULATE_BYTES_PER_SAMPLE, check_memory
    from rip_cli.core.transaction import atomic_write
    from rip_cli.loop.simulate import EXCITATIONS, n_samples, simulate_experiment
    from rip_cli.plant.rig import load_rig

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    replay_file = excitation if excitation not in EXCITATIONS else None
    claim_outputs(("-o", output), inputs=(rig_file, gains, replay_file))
    rig = load_rig(rig_file)
    n = n_samples(duration, rig.require("sensors", "simulate").sample_time)
    check_memory(n * SIMULATE_BYTES_PER_SAMPLE, f"--duration {duration:g} s ({n} samples)",
                 "simulate a shorter run, or several runs with different --seed")
    state0 = "random" if x0.strip().lower() == "random" else parse_state(x0)
    f_lo, f_hi = parse_floats(band, "--band", count=2)
    result = simulate_experiment(
        rig, duration=duration, excitation_name=excitation, amplitude=amplitude, band=(f_lo, f_hi),
        frequency=frequency, seed=seed, x0=state0, substeps=substeps, gains=gains, velocity_cutoff=velocity_cutoff,
        quantized=not no_quantize, noise_std=noise_std, progress=out.progress("simulating"),
        input_delay=input_delay,
        hidden_gains=hidden_gains, hidden_about=hidden_about, hidden_v0=hidden_v0, coulomb=coulomb,
        dropouts=dropouts, model=model, inner_loop=inner_loop,
    )
    for message in result.warnings:
        out.warn(message)
    atomic_write(output, format_log(result.columns()))
    summary = result.to_dict()
    summary.update(output=output, model=model, inner_loop=bool(inner_loop))
    out.emit(summary)
    out.show(*render.simulate_tables(summary, rig.name))


# --------------------------------------------------------------------------------------
# identify


@app.command()
@run
def identify(
    logs: List[str] = typer.Argument(..., metavar="LOG.csv...",
                                     help="Encoder logs to fit ('-' = standard input; a folder or quoted pattern: its *.csv)."),
    output: Optional[str] = typer.Option(
        None, "-o", "--output", metavar="rho.npz", help="rip.rho/1 artefact to write ('-' = stdout); omit to only print."
    ),
    dt: Optional[float] = spec_option(options.SAMPLE_TIME, "Sample time (s) of logs without a time column.", metavar="S"),
    time_col: str = typer.Option(LOG["time_col"], "--time-col", metavar="NAME", help="Time column (in s)."),
    alpha_col: str = typer.Option(LOG["alpha_col"], "--alpha-col", metavar="NAME", help="Arm angle column."),
    beta_col: str = typer.Option(LOG["beta_col"], "--beta-col", metavar="NAME", help="Pendulum angle column."),
    v_col: str = typer.Option(LOG["v_col"], "--v-col", metavar="NAME", help="Motor voltage column (in V)."),
    segment_col: Optional[str] = typer.Option(
        LOG["segment_col"], "--segment-col", metavar="NAME",
        help="Column keying experiments in one file (default: 'segment' if present).",
    ),
    counts: Optional[float] = typer.Option(
        None, "--counts", metavar="CPR", help="Both angles are raw encoder counts, CPR counts per revolution."
    ),
    alpha_cpr: Optional[float] = typer.Option(LOG["alpha_cpr"], "--alpha-cpr", metavar="CPR",
                                              help="The arm angle is in counts (overrides --counts)."),
    beta_cpr: Optional[float] = typer.Option(LOG["beta_cpr"], "--beta-cpr", metavar="CPR",
                                             help="The pendulum angle is in counts (overrides --counts)."),
    alpha_sign: int = typer.Option(LOG["alpha_sign"], "--alpha-sign", metavar="±1", help="-1: the arm encoder counts the other way."),
    beta_sign: int = typer.Option(LOG["beta_sign"], "--beta-sign", metavar="±1", help="-1: the pendulum encoder counts the other way."),
    beta_offset: str = typer.Option(
        f"{LOG['beta_offset']:g}", "--beta-offset", metavar="RAD|pi",
        help="Added to the pendulum angle: 'pi' for an encoder reading 0 hanging.",
    ),
    v_sign: int = typer.Option(LOG["v_sign"], "--v-sign", metavar="±1", help="-1: the voltage is logged with the opposite sign."),
    delay: int = typer.Option(LOG["delay"], "--delay", metavar="N", help="Samples from a logged command to the motor seeing it."),
    skip: int = typer.Option(LOG["skip"], "--skip", metavar="N", help="Junk samples to drop at the start of each experiment."),
    time_tolerance: float = typer.Option(LOG["time_tolerance"], "--time-tolerance", metavar="F",
                                         help="Allowed relative jitter of the time step."),
    time_unit: Optional[str] = typer.Option(
        LOG["time_unit"], "--time-unit", metavar="s|ms|us",
        help="Unit of the time column (default: the file's units row, else s).",
    ),
    differentiator: str = typer.Option(
        D.DIFFERENTIATOR, "--differentiator", metavar="|".join(DIFFERENTIATORS), help=differentiator_help() + ".",
    ),
    window: Optional[int] = typer.Option(
        None, "--window", metavar="N", help="Savitzky-Golay window (odd number of samples); default: from sample time and encoder step."
    ),
    filter_cutoff: Optional[float] = typer.Option(
        None, "--filter-cutoff", metavar="HZ",
        help=f"Cut-off (Hz) of the low-pass applied to every regressor and target (default {D.FILTER_CUTOFF_HZ:g}; "
             f"{D.CLOSED_LOOP_CUTOFF_HZ:g} with --controller).",
    ),
    refine: bool = typer.Option(False, "--refine", help="Refine by an output-error fit (multiple shooting)."),
    refine_window: float = typer.Option(D.REFINE_WINDOW_S, "--refine-window", metavar="S", help="Window of the refinement (s)."),
    refine_delay: bool = typer.Option(
        False, "--refine-delay", help="Refinement: estimate a fractional input delay beyond --delay (0-4 samples)."
    ),
    refine_offset: bool = typer.Option(
        False, "--refine-offset", help="Refinement: estimate the pendulum's zero offset with rho."
    ),
    refine_loss: str = typer.Option(
        D.REFINE_LOSS, "--refine-loss", metavar="linear|soft_l1",
        help="Refinement loss: linear (squared errors; windows far off the rest are trimmed) or soft_l1.",
    ),
    refine_max_nfev: int = typer.Option(D.REFINE_MAX_NFEV, "--refine-max-nfev", metavar="N", help="Refinement: most cost evaluations per start."),
    start: Optional[List[Path]] = typer.Option(
        None, "--start", metavar="RIG.yaml",
        help="Refinement: also start from this rig's nominal rho (repeatable); the best fit is kept.",
    ),
    validate: Optional[List[str]] = typer.Option(
        None, "--validate", metavar="LOG.csv|FOLDER",
        help="Score the model on this log (read with the same options, not fitted); repeatable; a folder or quoted pattern: its *.csv."
    ),
    hold_out: Optional[str] = typer.Option(
        None, "--hold-out", metavar="every:K|NAME,...",
        help="Hold out every K-th experiment of the logs (or those named: a log, its file name, a --segment-col key), "
             "fit the rest and score those as --validate does.",
    ),
    validate_window: float = typer.Option(D.VALIDATE_WINDOW_S, "--validate-window", metavar="S",
                                          help="Prediction window of --validate (s)."),
    compare: Optional[Path] = typer.Option(None, "--compare", metavar="RIG.yaml", help="Show the difference from this rig's nominal rho."),
    allow_inconsistent: bool = typer.Option(
        False, "--allow-inconsistent", help="Write the artefact (and exit 0) even if rho is not a physical pendulum."
    ),
    feedback: Optional[str] = typer.Option(
        None, "--feedback", metavar="GAINS.npz|k1,k2,k3,k4",
        help="A known controller acted on the motor: it saw v - K (x - x_ref) (only v logged).",
    ),
    feedback_about: str = typer.Option(
        "upright", "--feedback-about", metavar="upright|hanging", help="Reference state x_ref of the feedback."
    ),
    estimate_feedback: bool = typer.Option(
        False, "--estimate-feedback", help="Estimate a hidden linear feedback (and a voltage offset) with rho."
    ),
    feedback_velocity_cutoff: Optional[float] = spec_option(
        options.FEEDBACK_VELOCITY_CUTOFF, metavar="HZ",
        help=f"Cut-off of the logging controller's velocity filter (filtered differences, as rip's loop; default "
             f"{D.VELOCITY_CUTOFF_HZ:g}; estimated with --estimate-feedback).",
    ),
    v_max: Optional[float] = typer.Option(
        None, "--v-max", metavar="V", help="The amplifier's clamp: the motor saw the feedback's voltage clamped to ±V."
    ),
    controller: Optional[Path] = typer.Option(
        None, "--controller", metavar="CTRL.yaml",
        help="The controller that ran while the logs were taken (a controller file): instrumental-variable least "
             "squares, a refinement and --validate that replay the closed loop.",
    ),
    validate_controller: Optional[Path] = typer.Option(
        None, "--validate-controller", metavar="CTRL.yaml",
        help="The controller of the --validate logs when another one ran them (default: --controller's).",
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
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
    from rip_cli.identify.logs import LogOptions
    from rip_cli.identify.pipeline import IdentifySettings

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    options = LogOptions(
        time_col=time_col, alpha_col=alpha_col, beta_col=beta_col, v_col=v_col, segment_col=segment_col, dt=dt,
        alpha_cpr=alpha_cpr if alpha_cpr is not None else counts,
        beta_cpr=beta_cpr if beta_cpr is not None else counts,
        alpha_sign=alpha_sign, beta_sign=beta_sign, beta_offset=parse_angle(beta_offset, "--beta-offset"),
        v_sign=v_sign, delay=delay, skip=skip, time_tolerance=time_tolerance, time_unit=time_unit,
    )
    claim_outputs(("-o", output), inputs=(*logs, *(validate or ()), compare, controller, validate_controller))
    settings = IdentifySettings(
        differentiator=differentiator, window=window, filter_cutoff=filter_cutoff, refine=refine,
        refine_window=refine_window, refine_delay=refine_delay, refine_offset=refine_offset, refine_loss=refine_loss,
        refine_max_nfev=refine_max_nfev, validate_window=validate_window, feedback_about=feedback_about,
        estimate_feedback=estimate_feedback, feedback_velocity_cutoff=feedback_velocity_cutoff, v_max=v_max,
    )
    found, provenance = identify_logs(
        logs, options, settings, validate=validate or (), compare=compare, starts=start or (), feedback=feedback,
        controller=controller, validate_controller=validate_controller, progress=out.progress("refining"),
        hold_out=hold_out,
    )
    result = found.to_dict()
    written = output is not None and (found.consistent or allow_inconsistent)
    if written and output is not None:
        save_artefact(output, "rip.rho/1", found.arrays(), provenance.meta(**found.meta()))
    result["output"] = output if written else None
    out.emit(result)
    out.show(*render.identify_tables(result))
    for message in result["warnings"]:
        out.warn(message)
    if not found.consistent and not allow_inconsistent:
        raise EstimationError(found.inconsistency(written=output is not None))
    if written and out.human:
        out.show(f"written: {output}")


# --------------------------------------------------------------------------------------
# linearize


@app.command()
@run
def linearize(
    source: str = typer.Argument(
        ..., metavar="rho.npz|RIG.yaml",
        help="Identified model (rip.rho/1 artefact from rip identify; '-' = stdin) or a rig file (YAML).",
    ),
    output: str = typer.Option(..., "-o", "--output", metavar="linear.npz", help="rip.linear/1 artefact to write ('-' = stdout)."),
    dt: Optional[float] = spec_option(
        options.SAMPLE_TIME, metavar="S",
        help="Also give the zero-order-hold model at this sample time (s). Default: the rig's sensors.sample_time; none for a rho artefact.",
    ),
    delay: Optional[float] = typer.Option(
        None, "--delay", metavar="D", min=0,
        help="Input delay of the discrete model (samples, fractional allowed), as ceil(D) extra states. "
             "Default: the rig's actuator.delay, or the rho artefact's identified delay, else 0.",
    ),
    inner_loop: bool = typer.Option(
        False, "--inner-loop", help="Close the identified inner loop (the rho artefact's feedback): A - B K_inner."
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Linearize the model about the upright: sigmas, A and B of (9-18), eigenvalues, controllability.

    Example:  rip linearize rho.npz -o linear.npz --dt 0.002

    From a rig file (its sample time and actuator delay):  rip linearize configs/qube_servo2.yaml -o linear.npz
    """
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.chain.linearize import linearize_source

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    claim_outputs(("-o", output), inputs=(source,))
    model, provenance, origin, notes, source_warnings = linearize_source(source, dt=dt, delay=delay,
                                                                          inner_loop=inner_loop)
    save_artefact(output, "rip.linear/1", model.arrays(), provenance.meta(
        source=source, dt=model.dt, delay=model.delay, inner_loop=getattr(model, "inner_loop", None)))
    result = model.to_dict()
    result.update(source=source, output=output)
    for warning in result["warnings"]:
        out.warn(f"{source}: {warning}")
    for warning in source_warnings:
        out.warn(warning)
    result["warnings"] += source_warnings
    out.emit(result)
    if out.human:
        out.show(*render.linearize_tables(result, model, origin, notes, output))


# --------------------------------------------------------------------------------------
# design


@app.command()
@run
def design(
    linear_file: str = typer.Argument(..., metavar="linear.npz", help="Linear model (rip.linear/1 artefact from rip linearize; '-' = stdin)."),
    output: str = typer.Option(..., "-o", "--output", metavar="gains.npz", help="rip.gains/1 artefact to write ('-' = stdout)."),
    lqr: bool = typer.Option(False, "--lqr", help="LQR (the default unless --poles is given)."),
    q: Optional[str] = typer.Option(
        None, "--q", metavar="q1,q2,q3,q4",
        help=f"LQR: diagonal of Q on alpha, beta, alpha_dot, beta_dot (default {_numbers(D.LQR_Q)}).",
    ),
    r: Optional[str] = typer.Option(None, "--r", metavar="R", help=f"LQR: weight on the voltage, > 0 (default {D.LQR_R:g})."),
    poles: Optional[str] = typer.Option(
        None, "--poles", metavar="p1,p2,p3,p4",
        help="Place the closed-loop poles instead (1/s): complex as -3+2j, in conjugate pairs; repeats allowed.",
    ),
    discrete: bool = typer.Option(
        False, "--discrete",
        help="Design on the zero-order-hold model at its sample time: DLQR, or --poles placed at z = exp(p dt).",
    ),
    dt: Optional[float] = spec_option(options.SAMPLE_TIME, "Sample time of the sampled model (s); default: the linear artefact's.",
                                      metavar="S"),
    export_c: Optional[Path] = typer.Option(
        None, "--export-c", metavar="gains.h",
        help="Also write the controller as one C99 file for the firmware: counts to radians, velocity filter, "
        "u = -K x, clamp, one rip_update() (needs --rig).",
    ),
    rig_file: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help="Rig file, for --export-c and --swing-up: encoder scales, sample time and v_max."),
    swing_up: bool = typer.Option(
        False, "--swing-up", help="Add an energy swing-up and catch (from the hanging rest) to the gains; needs --rig.",
    ),
    arm_limit: Optional[float] = typer.Option(None, "--arm-limit", metavar="RAD", help="Swing-up: the arm's travel limit (default: the rig's actuator.arm_limit, else pi/2)."),
    energy_gain: Optional[float] = typer.Option(None, "--energy-gain", metavar="K", help="Swing-up: arm acceleration per unit of energy error (default from rho)."),
    catch_angle: Optional[float] = typer.Option(
        None, "--catch-angle", metavar="RAD",
        help="Swing-up: |beta| below which the balance loop takes over (default: at most 0.6, shrunk until the balance loop holds the catch region).",
    ),
    model: Optional[Path] = typer.Option(None, "--model", metavar="rho.npz", help="Swing-up: the model (rip.rho/1) to take rho from when linear.npz carries none."),
    velocity_cutoff: float = VELOCITY_CUTOFF_OPTION,
    compare: Optional[Path] = typer.Option(
        None, "--compare", metavar="CTRL.yaml",
        help="Show a controller file's law (the lab's own controller) on the same loop, beside the design.",
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Design state feedback u = -K x: K, closed-loop poles and margins at the plant input.

    Example:  rip design linear.npz -o gains.npz --q 5,50,0.1,0.5 --r 1

    Poles, sampled:  rip design linear.npz -o gains.npz --poles -3+2j,-3-2j,-12,-20 --discrete

    For the firmware:  rip design linear.npz -o gains.npz --export-c gains.h --rig configs/qube_servo2.yaml

    Swing-up and catch:  rip design linear.npz -o gains.npz --swing-up --rig configs/qube_servo2.yaml --arm-limit 1.5

    Beside the lab's controller:  rip design linear.npz -o gains.npz --discrete --compare configs/controllers/qube_decar_pd.yaml
    """
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.chain.design import design_from_file
    from rip_cli.core.transaction import atomic_write
    from rip_cli.swingup.design import check_swingup_options, swingup_for_run

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    claim_outputs(("-o", output), ("--export-c", export_c), inputs=(linear_file, rig_file, compare))
    check_swingup_options(swing_up, rig_file, arm_limit=arm_limit, energy_gain=energy_gain, catch_angle=catch_angle,
                          model=model)
    job = design_from_file(
        linear_file, lqr=lqr, discrete=discrete, dt=dt, rig_file=rig_file, export_c=export_c,
        velocity_cutoff=velocity_cutoff, compare=compare,
        q=parse_floats(q, "--q", count=4) if q is not None else None,
        r=parse_floats(r, "--r", count=1)[0] if r is not None else None,
        poles=parse_floats(poles, "--poles", count=4, complex_ok=True) if poles is not None else None,
    )
    arrays, meta = job.design.arrays(), job.meta()
    swingup = None
    if swing_up:
        swingup = swingup_for_run(job, arm_limit=arm_limit, energy_gain=energy_gain, catch_angle=catch_angle,
                                  model=model, progress=out.progress("designing the swing-up"))
        arrays.update(swingup.arrays())
        meta = {**job.meta(), "swingup": swingup.params.to_dict()}
    gains_sha256 = save_artefact(output, "rip.gains/1", arrays, meta)
    summary = job.design.to_dict()
    summary.update(source=linear_file, output=output, gains_sha256=gains_sha256, header=None,
                   swingup=None if swingup is None else swingup.to_dict(), compare=job.compare)
    if export_c is not None:
        text, warnings = job.header(gains_sha256, **({} if swingup is None else swingup.header_modes(job.design.K)))
        atomic_write(export_c, text)
        summary["header"] = str(export_c)
        for warning in warnings:
            out.warn(warning)
    out.emit(summary)
    if out.human:
        out.show(*render.design_tables(summary))


# --------------------------------------------------------------------------------------
# show


@app.command()
@run
def show(
    artefact_file: str = typer.Argument(
        ..., metavar="ARTEFACT.npz|RIG.yaml|CTRL.yaml",
        help="Any rip artefact (rho, linear, gains; '-' = stdin), a rig file or a controller file."
    ),
    get: Optional[str] = typer.Option(
        None, "--get", metavar="KEY",
        help="Print one value only, by dotted key: sensors.sample_time, actuator.delay (rig); dt, meta.command (artefact).",
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Print what an artefact holds (schema, provenance with its whole lineage, every array) or a rig file's values.

    With --json: {"schema", "sha256", "meta", "arrays": {name: value}, "shapes"}; complex
    numbers as pairs (re, im), non-finite numbers as null. For a rig file:
    {"name", "plant", "sensors", "actuator", "warnings"}; for a controller file its values
    (docs/contract.md, Controller file).

    Example:  rip show gains.npz --json

    In a Makefile or script:  rip show configs/srv02_rotpen.yaml --get actuator.delay
    """
    from rip_cli.artefacts.store import SCHEMAS, load_artefact

    out = Output(json_out, quiet)
    is_rig = artefact_file.lower().endswith((".yaml", ".yml"))
    from rip_cli.loop.controller_file import is_controller_file, load_controller

    is_controller = is_rig and is_controller_file(artefact_file)
    if is_controller:
        document = load_controller(artefact_file).to_dict()
    elif is_rig:
        from rip_cli.plant.rig import load_rig

        rig = load_rig(artefact_file)
        document = rig.to_dict()
    else:
        artefact = load_artefact(artefact_file, SCHEMAS)
        document = {
            "path": artefact_file,
            "schema": artefact.schema,
            "sha256": artefact.sha256,
            "meta": artefact.meta,
            "arrays": {key: render.json_array(value) for key, value in artefact.arrays.items()},
            "shapes": {key: list(value.shape) for key, value in artefact.arrays.items()},
        }
    if get is not None:
        value = lookup_key(document, get, f"{artefact_file}")
        if json_out:
            out.emit({"key": get, "value": value})
        else:
            # Plain text for $(shell ...) and $(...): a number as Python prints it, text as is.
            echo(value if isinstance(value, str) else json.dumps(value))
        return
    out.emit(document)
    if not out.human:
        return
    if is_controller:
        out.show(*render.controller_tables(document, artefact_file))
        return
    out.show(*(render.rig_tables(document, artefact_file) if is_rig else render.show_tables(artefact, artefact_file)))


# --------------------------------------------------------------------------------------
# verify, sweep, report (rip_cli.cli.verify), in the order --help lists them

app.command()(verify)
app.command()(sweep)
app.command()(report)


def entry() -> None:
    """Console-script entry point."""
    from rip_cli.cli.output import finish_streams

    try:
        app()
    finally:
        finish_streams()


if __name__ == "__main__":
    entry()

"""The ``rip`` commands: parsing, one call of the core, rendering, exit codes. No maths here.

Tables are built in :mod:`rip_cli.render`, output and error plumbing is in
:mod:`rip_cli.output`, option text is parsed by :mod:`rip_cli.validation`. Exit codes
(``docs/contract.md``): 0 success, 1 bad input or untrustworthy estimate (one message on
stderr), 2 usage error, 3 ``verify`` ran and a check failed, 130 interrupted.

Imports of the core (and so of NumPy, SciPy, pandas, python-control) happen inside the
commands, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import List, Optional

import typer

from . import render
from .output import EXIT_CHECK_FAILED, Output, json_default, run
from .validation import parse_angle, parse_floats, parse_state

app = typer.Typer(
    name="rip",
    help=(
        "Toolchain for the rotary inverted pendulum (Furuta pendulum): simulate a rig, "
        "identify its model from encoder logs, linearize it, design state feedback and "
        "verify the loop before it touches hardware.\n\n"
        "Typical run:  rip simulate configs/qube_servo2.yaml -o log.csv && "
        "rip identify log.csv -o rho.npz && rip linearize rho.npz -o linear.npz && "
        "rip design linear.npz -o gains.npz && rip verify gains.npz --rig configs/qube_servo2.yaml"
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)


def _version(value: bool) -> None:
    if value:
        from . import __version__

        typer.echo(f"rip {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """rip: rotary inverted pendulum toolchain."""


# --------------------------------------------------------------------------------------
# Options several commands share


JSON_OPTION = typer.Option(False, "--json", help="Print one JSON object on stdout instead of tables.")
QUIET_OPTION = typer.Option(False, "--quiet", "-q", help="Print nothing but errors.")


# --------------------------------------------------------------------------------------
# simulate


@app.command()
@run
def simulate(
    rig_file: Path = typer.Argument(..., metavar="RIG.yaml", help="Rig file (YAML)."),
    output: str = typer.Option(..., "-o", "--output", metavar="LOG.csv", help="Encoder log to write ('-' = stdout)."),
    duration: float = typer.Option(20.0, help="Length of the run (s)."),
    excitation: str = typer.Option(
        "multisine", metavar="KIND|FILE.csv",
        help="multisine, chirp, prbs, step, square, zero, or a CSV of t,v to replay.",
    ),
    amplitude: float = typer.Option(5.0, help="Peak excitation voltage (V)."),
    band: str = typer.Option(
        "0.5,3", metavar="LO,HI",
        help="Frequency band of multisine/chirp/prbs (Hz). The default multisine swings both shipped pendulums ±1.4 rad or more.",
    ),
    frequency: float = typer.Option(0.5, help="Square-wave frequency (Hz)."),
    seed: int = typer.Option(0, help="Random seed (excitation and noise)."),
    x0: str = typer.Option("0,3.141592653589793,0,0", metavar="A,B,AD,BD", help="Initial state; default hanging rest."),
    substeps: Optional[int] = typer.Option(None, help="RK4 steps per sample (default: steps of at most 1 ms)."),
    gains: Optional[Path] = typer.Option(None, metavar="gains.npz", help="Close the loop u = -K x with these gains (with a swing-up from design --swing-up: the whole swing-up, catch and balance, and a mode column)."),
    velocity_cutoff: float = typer.Option(8.0, help="Closed loop: cutoff of the velocity filter (Hz); 8 Hz is the QUBE courseware's 50 rad/s."),
    no_quantize: bool = typer.Option(False, "--no-quantize", help="Ideal encoders: no quantization."),
    noise_std: float = typer.Option(0.0, help="Gaussian angle noise before quantization (rad)."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Simulate an experiment on a rig and write its encoder log.

    Example:  rip simulate configs/qube_servo2.yaml -o log.csv --duration 20 --excitation multisine
    """
    from .artefacts import atomic_write, load_gains, read_input_bytes
    from .logs import format_log
    from .loop import gains_timing
    from .rig import load_rig
    from .simulate import EXCITATIONS, excitation as make_excitation, n_samples, replay, simulate_rig

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    rig = load_rig(rig_file)
    sensors = rig.require("sensors", "simulate")
    state0 = parse_state(x0)
    f_lo, f_hi = parse_floats(band, "--band", count=2)
    K = gains_dt = gains_delay = controller = None
    if gains is not None:
        K, _, gains_artefact = load_gains(gains)
        gains_dt, gains_delay = gains_timing(gains_artefact)
        from .swingup import load_swingup

        found = load_swingup(gains_artefact)
        if found is not None:
            # Gains with a swing-up run the whole controller: swing, catch, balance.
            from .swingup import SwingUpController

            controller = SwingUpController(K, *found)
    n = n_samples(duration, sensors.sample_time)
    v = None
    if K is None:
        if excitation in EXCITATIONS:
            v = make_excitation(excitation, n, sensors.sample_time, amplitude, seed, (f_lo, f_hi), frequency)
        elif excitation.lower().endswith(".csv") or Path(excitation).is_file():
            v = replay(read_input_bytes(excitation, "replay file"), f"replay file {excitation}", n, sensors.sample_time)
        else:
            from .errors import InputError

            raise InputError(
                f"--excitation: unknown excitation '{excitation}' "
                f"(expected one of: {', '.join(EXCITATIONS)}, or a CSV file of t,v)"
            )
    result = simulate_rig(
        rig, duration, v=v, excitation_name=excitation, x0=state0, substeps=substeps,
        quantized=not no_quantize, noise_std=noise_std, seed=seed, K=K, velocity_cutoff=velocity_cutoff,
        progress=out.progress("simulating"), gains_dt=gains_dt, gains_delay=gains_delay, controller=controller,
    )
    for message in result.warnings:
        out.warn(message)
    atomic_write(output, format_log(result.columns()))
    summary = result.to_dict()
    summary["output"] = output
    out.emit(summary)
    out.show(*render.simulate_tables(summary, rig.name))


# --- identify ---


@app.command()
@run
def identify(
    logs: List[str] = typer.Argument(..., metavar="LOG.csv...", help="Encoder logs to fit ('-' = standard input)."),
    output: Optional[str] = typer.Option(
        None, "-o", "--output", metavar="rho.npz", help="rip.rho/1 artefact to write ('-' = stdout); omit to only print."
    ),
    dt: Optional[float] = typer.Option(None, "--dt", metavar="S", help="Sample time (s) of logs without a time column."),
    time_col: str = typer.Option("t", "--time-col", metavar="NAME", help="Time column (in s)."),
    alpha_col: str = typer.Option("alpha", "--alpha-col", metavar="NAME", help="Arm angle column."),
    beta_col: str = typer.Option("beta", "--beta-col", metavar="NAME", help="Pendulum angle column."),
    v_col: str = typer.Option("v", "--v-col", metavar="NAME", help="Motor voltage column (in V)."),
    segment_col: Optional[str] = typer.Option(
        None, "--segment-col", metavar="NAME", help="Column keying experiments in one file (default: 'segment' if present)."
    ),
    counts: Optional[float] = typer.Option(
        None, "--counts", metavar="CPR", help="Both angles are raw encoder counts, CPR counts per revolution."
    ),
    alpha_cpr: Optional[float] = typer.Option(None, "--alpha-cpr", metavar="CPR", help="The arm angle is in counts (overrides --counts)."),
    beta_cpr: Optional[float] = typer.Option(None, "--beta-cpr", metavar="CPR", help="The pendulum angle is in counts (overrides --counts)."),
    alpha_sign: int = typer.Option(1, "--alpha-sign", metavar="±1", help="-1: the arm encoder counts the other way."),
    beta_sign: int = typer.Option(1, "--beta-sign", metavar="±1", help="-1: the pendulum encoder counts the other way."),
    beta_offset: str = typer.Option(
        "0", "--beta-offset", metavar="RAD|pi", help="Added to the pendulum angle: 'pi' for an encoder reading 0 hanging."
    ),
    v_sign: int = typer.Option(1, "--v-sign", metavar="±1", help="-1: the voltage is logged with the opposite sign."),
    delay: int = typer.Option(0, "--delay", metavar="N", help="Samples from a logged command to the motor seeing it."),
    skip: int = typer.Option(0, "--skip", metavar="N", help="Junk samples to drop at the start of each experiment."),
    time_tolerance: float = typer.Option(0.05, "--time-tolerance", metavar="F", help="Allowed relative jitter of the time step."),
    differentiator: str = typer.Option("savgol", "--differentiator", help="savgol (Savitzky-Golay) or butterworth."),
    window: Optional[int] = typer.Option(
        None, "--window", metavar="N", help="Savitzky-Golay window (odd number of samples); default: from sample time and encoder step."
    ),
    filter_cutoff: Optional[float] = typer.Option(
        None, "--filter-cutoff", metavar="HZ",
        help="Cut-off (Hz) of the low-pass applied to every regressor and target; default 3.",
    ),
    refine: bool = typer.Option(False, "--refine", help="Refine by an output-error fit (multiple shooting)."),
    refine_window: float = typer.Option(0.5, "--refine-window", metavar="S", help="Window of the refinement (s)."),
    validate: Optional[List[str]] = typer.Option(
        None, "--validate", metavar="LOG.csv", help="Score the model on this log (read with the same options, not fitted); repeatable."
    ),
    validate_window: float = typer.Option(1.0, "--validate-window", metavar="S", help="Prediction window of --validate (s)."),
    compare: Optional[Path] = typer.Option(None, "--compare", metavar="RIG.yaml", help="Show the difference from this rig's nominal rho."),
    allow_inconsistent: bool = typer.Option(
        False, "--allow-inconsistent", help="Write the artefact (and exit 0) even if rho is not a physical pendulum."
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
    """
    from .artefacts import Provenance, read_input_bytes, save_artefact
    from .differentiate import ButterworthDifference, SavitzkyGolay
    from .errors import EstimationError, InputError
    from .identify import CUTOFF_HZ, identify as run_identify
    from .logs import LogOptions, read_log

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    filter_cutoff = CUTOFF_HZ if filter_cutoff is None else filter_cutoff
    validate = list(validate or [])
    if [*logs, *validate].count("-") > 1:
        raise InputError("standard input ('-') can be read only once; give the other logs as files")
    options = LogOptions(
        time_col=time_col, alpha_col=alpha_col, beta_col=beta_col, v_col=v_col, segment_col=segment_col, dt=dt,
        alpha_cpr=alpha_cpr if alpha_cpr is not None else counts,
        beta_cpr=beta_cpr if beta_cpr is not None else counts,
        alpha_sign=alpha_sign, beta_sign=beta_sign, beta_offset=parse_angle(beta_offset, "--beta-offset"),
        v_sign=v_sign, delay=delay, skip=skip, time_tolerance=time_tolerance,
    ).validate()
    if differentiator == "savgol":
        diff = None if window is None else SavitzkyGolay(window=window)
    elif differentiator == "butterworth":
        if window is not None:
            raise InputError("--window sets the Savitzky-Golay window; it does not apply to --differentiator butterworth")
        diff = ButterworthDifference(cutoff_hz=max(15.0, 3.0 * filter_cutoff))
    else:
        raise InputError(f"--differentiator: unknown '{differentiator}' (expected savgol or butterworth)")

    provenance = Provenance()
    inputs, segments = [], []
    seen: dict[str, str] = {}
    for path in logs:
        data = read_input_bytes(path, "log")
        provenance.add_file(path, data)
        digest = provenance.inputs[-1]["sha256"]
        if digest in seen:
            # Pooled twice, the same samples would halve the variance the fit reports.
            raise InputError(f"log {path} holds the same data as log {seen[digest]}; give each experiment once")
        seen[digest] = path
        found = read_log(data, f"log {path}", options)
        segments += found
        inputs.append({"path": path, "sha256": provenance.inputs[-1]["sha256"], "segments": len(found),
                       "samples": int(sum(len(s) for s in found))})
    validation_segments = []
    for path in validate:
        data = read_input_bytes(path, "validation log")
        provenance.add_file(path, data)
        provenance.inputs[-1]["role"] = "validation"
        validation_segments += read_log(data, f"validation log {path}", options)
    nominal = None
    if compare is not None:
        from .rig import load_rig

        rig = load_rig(compare)
        provenance.add_file(compare, read_input_bytes(compare, "rig file"))
        provenance.inputs[-1]["role"] = "compare"
        nominal = {"rig": rig.name, "file": str(compare), "rho": rig.plant.rho()}

    found = run_identify(
        segments, differentiator=diff, cutoff_hz=filter_cutoff, refine=refine, refine_window=refine_window,
        validation_segments=validation_segments, validate_window=validate_window, nominal=nominal, logs=inputs,
        delay=delay, skip=skip,
    )
    result = found.to_dict()
    written = False
    if output is not None and (found.consistent or allow_inconsistent):
        meta = provenance.meta(
            method=result["method"],
            samples=result["samples"],
            fit=result["fit"],
            consistent=found.consistent,
            problems=result["problems"],
            warnings=result["warnings"],
            log_options={k: getattr(options, k) for k in options.__dataclass_fields__},
            identifier={"filter_cutoff": filter_cutoff, "differentiator": differentiator, "window": window},
        )
        save_artefact(output, "rip.rho/1", found.arrays(), meta)
        written = True
    result["output"] = output if written else None

    out.emit(result)
    out.show(*render.identify_tables(result))
    for message in result["warnings"]:
        out.warn(message)
    if not found.consistent and not allow_inconsistent:
        raise EstimationError(
            "the estimate is not a physical pendulum (" + "; ".join(result["problems"]) + "); "
            + ("nothing was written; " if output is not None else "")
            + "see the warnings for what to change, or pass --allow-inconsistent to write it anyway"
        )
    if written and out.human:
        out.show(f"written: {output}")


# --- linearize ---


@app.command()
@run
def linearize(
    source: str = typer.Argument(
        ..., metavar="rho.npz|RIG.yaml",
        help="Identified model (rip.rho/1 artefact from rip identify; '-' = stdin) or a rig file (YAML).",
    ),
    output: str = typer.Option(..., "-o", "--output", metavar="linear.npz", help="rip.linear/1 artefact to write ('-' = stdout)."),
    dt: Optional[float] = typer.Option(
        None, "--dt", metavar="S",
        help="Also give the zero-order-hold model at this sample time (s). Default: the rig's sensors.sample_time; none for a rho artefact.",
    ),
    delay: Optional[int] = typer.Option(
        None, "--delay", metavar="D", min=0,
        help="Input delay of the discrete model (samples), added as D extra states. Default: the rig's actuator.delay, else 0.",
    ),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Linearize the model about the upright: sigmas, A and B of (9-18), eigenvalues, controllability.

    Example:  rip linearize rho.npz -o linear.npz --dt 0.002

    From a rig file (its sample time and actuator delay):  rip linearize configs/qube_servo2.yaml -o linear.npz
    """
    from .artefacts import Provenance, load_rho, read_input_bytes, save_artefact
    from .errors import InputError
    from .linearize import check_dt, linearize as linear_model

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    provenance = Provenance()
    notes: list[str] = []
    if source.lower().endswith((".yaml", ".yml")):
        from .rig import load_rig

        rig = load_rig(source)
        provenance.add_file(source, read_input_bytes(source, "rig file"))
        rho = rig.plant.rho()
        origin = f"rig {rig.name} ({source}), through phi and rho"
        if dt is None and rig.sensors is not None:
            dt = rig.sensors.sample_time
            notes.append(f"dt = {dt:g} s is the rig's sensors.sample_time (override with --dt)")
        if delay is None and rig.actuator is not None and dt is not None:
            delay = rig.actuator.delay
            notes.append(f"delay = {delay} sample(s) is the rig's actuator.delay (override with --delay)")
    else:
        rho, _, artefact = load_rho(source)
        provenance.add_artefact(artefact)
        origin = f"identified model {source}"
    if delay and dt is None:
        raise InputError(f"--delay {delay} needs a sample time to count samples in: give --dt")
    if dt is not None:
        dt = check_dt(dt, "--dt")
    model = linear_model(rho, dt=dt, delay=delay or 0, notes=notes)
    save_artefact(output, "rip.linear/1", model.arrays(), provenance.meta(source=source, dt=dt, delay=model.delay))

    result = model.to_dict()
    result.update(source=source, output=output)
    for warning in result["warnings"]:
        out.warn(f"{source}: {warning}")
    out.emit(result)
    if not out.human:
        return
    out.show(*render.linearize_tables(result, model, origin, notes, output))


# --- design ---


@app.command()
@run
def design(
    linear_file: str = typer.Argument(..., metavar="linear.npz", help="Linear model (rip.linear/1 artefact from rip linearize; '-' = stdin)."),
    output: str = typer.Option(..., "-o", "--output", metavar="gains.npz", help="rip.gains/1 artefact to write ('-' = stdout)."),
    lqr: bool = typer.Option(False, "--lqr", help="LQR (the default unless --poles is given)."),
    q: Optional[str] = typer.Option(
        None, "--q", metavar="q1,q2,q3,q4",
        help="LQR: diagonal of Q on alpha, beta, alpha_dot, beta_dot (default 5,50,0.1,0.5).",
    ),
    r: Optional[str] = typer.Option(None, "--r", metavar="R", help="LQR: weight on the voltage, > 0 (default 1)."),
    poles: Optional[str] = typer.Option(
        None, "--poles", metavar="p1,p2,p3,p4",
        help="Place the closed-loop poles instead (1/s): complex as -3+2j, in conjugate pairs; repeats allowed.",
    ),
    discrete: bool = typer.Option(
        False, "--discrete",
        help="Design on the zero-order-hold model at its sample time: DLQR, or --poles placed at z = exp(p dt).",
    ),
    dt: Optional[float] = typer.Option(None, "--dt", metavar="S", help="Sample time of the sampled model (s); default: the linear artefact's."),
    export_c: Optional[Path] = typer.Option(
        None, "--export-c", metavar="gains.h",
        help="Also write a C header with K, sample time, encoder scales, v_max and provenance (needs --rig).",
    ),
    rig_file: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help="Rig file, for --export-c and --swing-up: encoder scales, sample time and v_max."),
    swing_up: bool = typer.Option(
        False, "--swing-up",
        help="Add an energy swing-up and catch (from the hanging rest) to the gains; needs --rig.",
    ),
    arm_limit: Optional[float] = typer.Option(None, "--arm-limit", metavar="RAD", help="Swing-up: the arm's travel limit (default pi/2)."),
    energy_gain: Optional[float] = typer.Option(None, "--energy-gain", metavar="K", help="Swing-up: arm acceleration per unit of energy error (default from rho)."),
    catch_angle: Optional[float] = typer.Option(None, "--catch-angle", metavar="RAD", help="Swing-up: |beta| below which the balance loop takes over (default: the largest region the balance loop holds, at most 0.4)."),
    swingup_model: Optional[Path] = typer.Option(None, "--model", metavar="rho.npz", help="Swing-up: the model (rip.rho/1) to take rho from when linear.npz carries none."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Design state feedback u = -K x: K, closed-loop poles and margins at the plant input.

    Example:  rip design linear.npz -o gains.npz --q 5,50,0.1,0.5 --r 1

    Poles, sampled:  rip design linear.npz -o gains.npz --poles -3+2j,-3-2j,-12,-20 --discrete

    For the firmware:  rip design linear.npz -o gains.npz --export-c gains.h --rig configs/qube_servo2.yaml

    Swing-up and catch:  rip design linear.npz -o gains.npz --swing-up --rig configs/qube_servo2.yaml --arm-limit 1.5
    """
    from .artefacts import Provenance, atomic_write, read_input_bytes, save_artefact
    from .errors import InputError

    if not swing_up:
        for given, option in ((arm_limit, "--arm-limit"), (energy_gain, "--energy-gain"),
                              (catch_angle, "--catch-angle"), (swingup_model, "--model")):
            if given is not None:
                raise InputError(f"{option} shapes the swing-up: give it with --swing-up")
    elif rig_file is None:
        raise InputError("--swing-up needs --rig RIG.yaml: the swing-up is tuned to the rig's v_max and sample time")

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    if lqr and poles is not None:
        raise InputError("--lqr and --poles ask for different designs; give one of them")
    q_values = parse_floats(q, "--q", count=4) if q is not None else None
    r_value = parse_floats(r, "--r", count=1)[0] if r is not None else None
    pole_values = parse_floats(poles, "--poles", count=4, complex_ok=True) if poles is not None else None
    if dt is not None:
        from .linearize import check_dt

        dt = check_dt(dt, "--dt")
    rig = None
    if export_c is not None:
        if rig_file is None:
            raise InputError(
                "--export-c needs --rig RIG.yaml: the header carries the encoder counts-to-radian "
                "scales and v_max of the rig"
            )
        if not export_c.parent.is_dir():
            raise InputError(f"--export-c {export_c}: directory {export_c.parent} does not exist")
    if rig_file is not None:
        from .design import export_requirements
        from .rig import load_rig

        rig = load_rig(rig_file)
        if export_c is not None:
            export_requirements(rig)

    from .design import c_header, design_for
    from .linearize import load_linear

    model, artefact = load_linear(linear_file)
    result = design_for(model, q=q_values, r=r_value, poles=pole_values, discrete=discrete, dt=dt)
    provenance = Provenance()
    provenance.add_artefact(artefact)
    if rig is not None:
        provenance.add_file(rig_file, read_input_bytes(rig_file, "rig file"))
    arrays = result.arrays()
    swingup = None
    if swing_up:
        from .swingup import swingup_for

        rho = model.rho
        if swingup_model is not None:
            from .artefacts import load_rho

            rho, _, rho_artefact = load_rho(swingup_model)
            provenance.add_artefact(rho_artefact)
        elif rho is None:
            raise InputError(
                f"{linear_file} carries no rho (the nonlinear model the swing-up needs): give the identified "
                "model with --model rho.npz"
            )
        swingup = swingup_for(result.K, rho, rig, arm_limit=arm_limit, energy_gain=energy_gain,
                              catch_angle=catch_angle)
        arrays.update(swingup.arrays())
    gains_sha256 = save_artefact(
        output, "rip.gains/1", arrays,
        provenance.meta(method=result.method, settings=result.settings, dt=result.dt, delay=result.run_loop.delay,
                        swingup=None if swingup is None else swingup.params.to_dict()),
    )
    summary = result.to_dict()
    summary["swingup"] = None if swingup is None else swingup.to_dict()
    summary.update(source=linear_file, output=output, gains_sha256=gains_sha256, header=None)
    if export_c is not None:
        text, warnings = c_header(result, rig, gains_sha256, artefact.sha256)
        atomic_write(export_c, text)
        summary["header"] = str(export_c)
        for warning in warnings:
            out.warn(warning)
    out.emit(summary)
    if out.human:
        out.show(*render.design_tables(summary))


@app.command()
@run
def show(
    artefact_file: str = typer.Argument(..., metavar="ARTEFACT.npz", help="Any rip artefact (rho, linear, gains; '-' = stdin)."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Print what an artefact holds: schema, provenance and every array.

    With --json: {"schema", "sha256", "meta", "arrays": {name: value}, "shapes"}; complex
    numbers as pairs (re, im), non-finite numbers as null.

    Example:  rip show gains.npz --json
    """
    from .artefacts import SCHEMAS, load_artefact

    out = Output(json_out, quiet)
    artefact = load_artefact(artefact_file, SCHEMAS)
    arrays = {key: render.json_array(value) for key, value in artefact.arrays.items()}
    out.emit(
        {
            "path": artefact_file,
            "schema": artefact.schema,
            "sha256": artefact.sha256,
            "meta": artefact.meta,
            "arrays": arrays,
            "shapes": {key: list(value.shape) for key, value in artefact.arrays.items()},
        }
    )
    if out.human:
        out.show(*render.show_tables(artefact, artefact_file))


# --- verify ---


@app.command()
@run
def verify(
    ctx: typer.Context,
    gains: Path = typer.Argument(..., metavar="gains.npz", help="Gains artefact (rip.gains/1) for u = -K x."),
    rig_file: Path = typer.Option(
        ..., "--rig", metavar="RIG.yaml",
        help="Rig file: the plant, and the sensors and actuator the loop runs through.",
    ),
    model: Optional[Path] = typer.Option(
        None, "--model", metavar="rho.npz",
        help="Test against an identified model (rip.rho/1) instead of the rig's plant.",
    ),
    x0: Optional[List[str]] = typer.Option(
        None, "--x0", metavar="A,B,AD,BD|hanging",
        help="Initial state; repeat it or separate states with ';'. Default: beta = ±0.05, ±0.1 rad at rest. "
        "'hanging': swing up from the hanging rest (gains from design --swing-up).",
    ),
    duration: float = typer.Option(10.0, help="Length of each run (s); from hanging, default --catch-time + 5."),
    catch_time: float = typer.Option(10.0, "--catch-time", metavar="S", help="From hanging, check 'caught': caught (for good) within this time (s)."),
    max_attempts: int = typer.Option(2, "--max-attempts", metavar="N", help="From hanging, check 'catch_attempts': catches allowed."),
    velocity_cutoff: float = typer.Option(8.0, help="Cutoff of the controller's velocity filter (Hz); 8 Hz is the QUBE courseware's 50 rad/s."),
    max_beta: float = typer.Option(0.35, help="Check 'upright': bound on |beta| (rad)."),
    settle_band: float = typer.Option(0.02, help="Check 'settled': band for |beta| after --settle-time (rad)."),
    settle_time: float = typer.Option(3.0, help="Check 'settled': when the band starts to apply (s)."),
    max_alpha: float = typer.Option(1.0, help="Check 'arm_excursion': bound on |alpha| (rad)."),
    max_saturation: float = typer.Option(0.05, help="Check 'saturation': largest share of samples at ±v_max."),
    monte_carlo: int = typer.Option(0, "--monte-carlo", metavar="N", help="Plants drawn around the nominal."),
    spread: Optional[float] = typer.Option(
        None, metavar="F",
        help="Monte Carlo on a rig: each physical parameter scaled within ±F (default 0.1). "
        "With --model, plants are drawn from the identification's rho_cov instead.",
    ),
    min_success: float = typer.Option(0.95, help="Check 'monte_carlo_success': smallest share of plants passing."),
    seed: int = typer.Option(0, help="Random seed (Monte Carlo draws, encoder noise)."),
    region: bool = typer.Option(False, "--region", help="Estimate the largest initial tilt the gains catch."),
    region_max: float = typer.Option(0.8, help="Largest tilt the region search tries (rad)."),
    min_region: Optional[float] = typer.Option(
        None, metavar="RAD", help="Check 'region': smallest acceptable largest tilt caught (rad; implies --region).",
    ),
    plot: Optional[Path] = typer.Option(None, metavar="OUT.png", help="Plot beta, alpha and v of the nominal runs."),
    report: Optional[str] = typer.Option(None, metavar="FILE.json", help="Write the JSON report to a file."),
    substeps: Optional[int] = typer.Option(None, help="RK4 steps per sample (default: steps of at most 1 ms)."),
    no_quantize: bool = typer.Option(False, "--no-quantize", help="Ideal encoders: no quantization."),
    noise_std: float = typer.Option(0.0, help="Gaussian angle noise before quantization (rad)."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Check gains on the closed loop as it runs on the rig; exit 3 when a check fails.

    The nonlinear model runs under u = -K x with quantized encoders, filtered-difference
    velocities, sample-and-hold, saturation and the input delay.

    Example:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 500 --spread 0.1 --region

    Swing-up from hanging:  rip verify gains.npz --rig configs/qube_servo2.yaml --x0 hanging --monte-carlo 200
    """
    if x0 and any(part.strip().lower() == "hanging" for item in x0 for part in item.split(";")):
        return _verify_hanging(ctx, gains, rig_file, model, x0, duration, velocity_cutoff, catch_time, max_attempts,
                               max_beta, settle_band, settle_time, max_alpha, max_saturation, monte_carlo, spread,
                               min_success, seed, plot, report, substeps, no_quantize, noise_std, json_out, quiet,
                               region or min_region is not None)
    from .artefacts import atomic_write, load_gains, provenance_mismatch, read_input_bytes, sha256_bytes
    from .loop import gains_timing
    from .rig import load_rig
    from .verify import IdentifiedModel, Limits, plot_format, plot_nominal, verify as run_verify

    out = Output(json_out, quiet, data_on_stdout=(report == "-"))
    if plot is not None:
        plot_format(plot)
    rig = load_rig(rig_file)
    K, _, gains_artefact = load_gains(gains)
    gains_dt, gains_delay = gains_timing(gains_artefact)
    identified = None
    if model is not None:
        identified = IdentifiedModel.from_artefact(model)
    states = None
    if x0:
        states = [parse_state(part) for item in x0 for part in item.split(";") if part.strip()]
    limits = Limits(
        max_beta=max_beta, settle_band=settle_band, settle_time=settle_time, max_alpha=max_alpha,
        max_saturation=max_saturation, min_success=min_success, min_region=min_region,
    )
    result = run_verify(
        K, rig, identified, x0=states, duration=duration, velocity_cutoff=velocity_cutoff, limits=limits,
        monte_carlo=monte_carlo, spread=spread, seed=seed, region=region, region_max=region_max,
        gains_dt=gains_dt, gains_delay=gains_delay, substeps=substeps, quantized=not no_quantize, noise_std=noise_std,
        progress=out.progress("verifying"),
    )
    if identified is not None:
        mismatch = provenance_mismatch(gains_artefact, identified.sha256, str(model))
    else:
        mismatch = provenance_mismatch(gains_artefact, sha256_bytes(read_input_bytes(rig_file, "rig file")), str(rig_file))
    if mismatch:
        result.warnings.append(mismatch)
    summary = result.to_dict()
    for message in result.warnings:
        out.warn(message)
    if plot is not None:
        plot_nominal(result, plot)
    if report is not None:
        atomic_write(report, json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    out.emit(summary)
    out.show(*render.verify_tables(summary))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)


def _verify_hanging(ctx, gains, rig_file, model, x0, duration, velocity_cutoff, catch_time, max_attempts, max_beta,
                    settle_band, settle_time, max_alpha, max_saturation, monte_carlo, spread, min_success, seed, plot,
                    report, substeps, no_quantize, noise_std, json_out, quiet, region) -> None:
    """``rip verify --x0 hanging``: the swing-up and catch, checked from the hanging rest."""
    from click.core import ParameterSource

    from .artefacts import atomic_write, load_artefact
    from .errors import InputError
    from .loop import gains_timing
    from .rig import load_rig
    from .swingup import SwingUpLimits, load_swingup, plot_swingup, verify_swingup
    from .validation import check_gains
    from .verify import IdentifiedModel, plot_format

    out = Output(json_out, quiet, data_on_stdout=(report == "-"))
    if plot is not None:
        plot_format(plot)
    parts = [part.strip() for item in x0 for part in item.split(";") if part.strip()]
    if any(part.lower() != "hanging" for part in parts):
        raise InputError("--x0 hanging swings up from the hanging rest; it cannot be mixed with other states")
    if region:
        raise InputError("--region searches the tilts the balance loop catches; it does not apply to --x0 hanging")
    rig = load_rig(rig_file)
    artefact = load_artefact(gains, "rip.gains/1")
    K = check_gains(artefact.array("K", (1, 4)))
    found = load_swingup(artefact)
    if found is None:
        raise InputError(
            f"gains {gains} have no swing-up (no 'swingup_params'): design them with "
            "rip design linear.npz --swing-up --rig RIG.yaml"
        )
    params, design_rho = found
    gains_dt, gains_delay = gains_timing(artefact)

    def given(name: str) -> bool:
        return ctx is not None and ctx.get_parameter_source(name) == ParameterSource.COMMANDLINE

    limits = SwingUpLimits(
        catch_time=catch_time, max_attempts=max_attempts, min_success=min_success,
        **{key: value for key, value, option in (
            ("max_beta", max_beta, "max_beta"), ("settle_band", settle_band, "settle_band"),
            ("settle_time", settle_time, "settle_time"), ("arm_limit", max_alpha, "max_alpha"),
            ("max_saturation", max_saturation, "max_saturation")) if given(option)},
    )
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    result = verify_swingup(
        K, params, design_rho, rig, identified, duration=duration if given("duration") else None, velocity_cutoff=velocity_cutoff, limits=limits,
        monte_carlo=monte_carlo, spread=spread, seed=seed, gains_dt=gains_dt, gains_delay=gains_delay,
        substeps=substeps, quantized=not no_quantize, noise_std=noise_std, progress=out.progress("swinging up"),
    )
    summary = result.to_dict()
    for message in result.warnings:
        out.warn(message)
    if plot is not None:
        plot_swingup(result, plot)
    if report is not None:
        atomic_write(report, json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    out.emit(summary)
    out.show(*render.swingup_verify_tables(summary))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)


# --- report ---


@app.command()
@run
def report(
    gains: Path = typer.Option(..., "--gains", metavar="gains.npz", help="Gains artefact (rip.gains/1)."),
    rig_file: Path = typer.Option(..., "--rig", metavar="RIG.yaml", help="Rig file: sensors and actuator for the closed loop."),
    model: Optional[Path] = typer.Option(None, "--model", metavar="rho.npz", help="Identified model (rip.rho/1) to report and verify against."),
    logs: Optional[List[str]] = typer.Option(
        None, "--log", metavar="LOG.csv", help="Identification log for the fit plot, read as rip identify read it; repeatable."
    ),
    output: str = typer.Option(..., "-o", "--output", metavar="report.html", help="HTML page to write ('-' = stdout)."),
    duration: float = typer.Option(10.0, help="Length of the verify runs (s)."),
    velocity_cutoff: float = typer.Option(8.0, help="Cutoff of the controller's velocity filter (Hz); 8 Hz is the QUBE courseware's 50 rad/s."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Write one self-contained HTML page: fit, parameters, poles, closed-loop responses, provenance.

    Example:  rip report --gains gains.npz --rig configs/qube_servo2.yaml --model rho.npz --log log.csv -o report.html
    """
    from .artefacts import atomic_write, load_gains, read_input_bytes, sha256_bytes
    from .identify import CUTOFF_HZ
    from .logs import LogOptions, read_log
    from .report import build_report
    from .rig import load_rig
    from .verify import IdentifiedModel

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    rig = load_rig(rig_file)
    gains_loaded = load_gains(gains)
    identified = IdentifiedModel.from_artefact(model) if model is not None else None
    segments = []
    if logs:
        if identified is None:
            from .errors import InputError

            raise InputError("--log shows the identification fit of a model: give the model with --model")
        from .artefacts import load_artefact

        meta = load_artefact(model, "rip.rho/1").meta
        known = {entry.get("sha256") for entry in meta.get("inputs", [])}
        stored = meta.get("log_options") or {}
        options = LogOptions(**{k: v for k, v in stored.items() if k in LogOptions.__dataclass_fields__}).validate()
        for path in logs:
            data = read_input_bytes(path, "log")
            if known and sha256_bytes(data) not in known:
                out.warn(f"log {path} is not one {model} was identified from (its sha256 is not in the model's meta)")
            segments += read_log(data, f"log {path}", options)
        cutoff = (meta.get("identifier") or {}).get("filter_cutoff", CUTOFF_HZ)
    else:
        cutoff = CUTOFF_HZ
    result = build_report(gains_loaded, rig, identified, segments, duration=duration,
                          velocity_cutoff=velocity_cutoff, filter_cutoff=cutoff)
    atomic_write(output, result.html)
    summary = result.to_dict()
    summary["output"] = output
    for message in result.warnings:
        out.warn(message)
    out.emit(summary)
    out.show(f"report: {', '.join(result.sections)}; {result.plots} plots; verify "
             f"{'passed' if result.verify_passed else 'FAILED'}; written: {output}")


def entry() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    entry()

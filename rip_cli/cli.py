"""The ``rip`` command line: parsing, I/O, rendering and exit codes. No maths here.

Exit codes (SPEC.md): 0 success, 1 bad input or untrustworthy estimate (one message on
stderr), 2 usage error, 3 ``verify`` ran and a check failed.

Imports of the core (and so of NumPy, SciPy, pandas, python-control) happen inside the
commands, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Any, Callable, List, Optional

import typer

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

EXIT_CHECK_FAILED = 3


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
# Shared plumbing


class Output:
    """Where a command's human output, JSON and progress go.

    Tables go to stdout, or to stderr when stdout carries data (``-o -``); with
    ``--json`` they are replaced by one JSON object on stdout; ``--quiet`` drops them.
    """

    def __init__(self, json_mode: bool, quiet: bool, data_on_stdout: bool = False):
        if json_mode and data_on_stdout:
            raise typer.BadParameter("--json and '-o -' both want standard output; choose one")
        self.json_mode = json_mode
        self.quiet = quiet
        self.data_on_stdout = data_on_stdout
        self._console = None
        self._err = None

    @property
    def console(self):
        if self._console is None:
            from rich.console import Console

            to_stderr = self.json_mode or self.data_on_stdout
            self._console = Console(stderr=to_stderr, highlight=False, soft_wrap=False)
        return self._console

    @property
    def err(self):
        if self._err is None:
            from rich.console import Console

            # soft_wrap: a warning stays one line, so scripts can grep stderr.
            self._err = Console(stderr=True, highlight=False, soft_wrap=True)
        return self._err

    @property
    def human(self) -> bool:
        return not (self.quiet or self.json_mode)

    def show(self, *renderables) -> None:
        if self.human:
            for item in renderables:
                self.console.print(item)

    def warn(self, message: str) -> None:
        if not self.quiet:
            self.err.print(f"[yellow]warning:[/] {message}", markup=True, highlight=False)

    def emit(self, result: dict) -> None:
        if self.json_mode:
            sys.stdout.write(json.dumps(result, allow_nan=False, default=_json_default) + "\n")
            sys.stdout.flush()

    def progress(self, description: str, lines: bool = False):
        """A ``progress(done, total)`` callback drawing a bar on stderr, or ``None``.

        ``lines``: when stderr is not a terminal, write a line at every tenth of the
        work instead (long runs in CI logs and batch jobs).
        """
        if self.quiet:
            return None
        if not self.err.is_terminal:
            return _progress_lines(description) if lines else None
        from rich.progress import Progress

        bar = Progress(console=self.err, transient=True)
        task = bar.add_task(description, total=None)
        bar.start()

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if done >= total:
                bar.stop()

        return update


def _progress_lines(description: str):
    """A ``progress(done, total)`` writing ``description: 30% (done/total)`` at each tenth."""
    last = [-1]

    def update(done: int, total: int) -> None:
        tenth = 10 * done // max(1, total)
        if tenth > last[0]:
            last[0] = tenth
            typer.echo(f"{description}: {10 * tenth}%", err=True)

    return update


def _json_default(value: Any):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def run(body: Callable) -> Callable:
    """Run a command body, mapping rip's errors to one line on stderr and exit 1."""

    @functools.wraps(body)
    def wrapper(*args, **kwargs):
        import warnings

        from .errors import RipError

        try:
            with warnings.catch_warnings():
                # NumPy/SciPy overflow and invalid-value warnings are not for the user:
                # every result the core returns is checked (finite, physical, stable)
                # and a failure is reported as one rip error instead.
                warnings.simplefilter("ignore", RuntimeWarning)
                return body(*args, **kwargs)
        except RipError as exc:
            # One line, whatever a user's value put in the message (newlines, form feeds).
            message = " ".join(str(exc).split())
            typer.echo(f"rip: error: {message}", err=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            typer.echo("rip: interrupted; no output written", err=True)
            raise typer.Exit(130) from None

    return wrapper


def parse_floats(text: str, option: str, count: int | None = None, complex_ok: bool = False) -> list:
    """Parse comma-separated numbers; nothing the user typed is evaluated."""
    from .errors import InputError

    parts = [p.strip() for p in text.split(",") if p.strip()]
    if count is not None and len(parts) != count:
        raise InputError(f"{option} needs {count} comma-separated numbers, got {len(parts)} in {text!r}")
    values = []
    for part in parts:
        try:
            value = complex(part.replace("i", "j")) if complex_ok else float(part)
        except ValueError:
            kind = "a number (complex as -3+2j)" if complex_ok else "a number"
            raise InputError(f"{option}: {part!r} is not {kind}") from None
        if not (math.isfinite(value.real) and math.isfinite(value.imag) if complex_ok else math.isfinite(value)):
            raise InputError(f"{option}: {part!r} is not finite")
        values.append(value)
    if not values:
        raise InputError(f"{option}: no numbers given")
    return values


def _table(title: str, columns: list[str], rows: list[list[Any]]):
    from rich.table import Table

    from rich.markup import escape
    from rich.text import Text

    def cell(value):
        # Strings are text, not markup: units such as "[V]" print as written. A rich
        # Text (a coloured verdict) passes as it is.
        return value if isinstance(value, Text) else escape(_fmt(value))

    from rich.console import Group

    table = Table(show_edge=False, pad_edge=False)
    for i, column in enumerate(columns):
        table.add_column(cell(column), justify="left" if i == 0 else "right")
    for row in rows:
        table.add_row(*[cell(value) for value in row])
    # The title on a line of its own: as a table title it would wrap to the columns' width.
    title_text = title if isinstance(title, Text) else Text(str(title), style="bold")
    return Group(title_text, table)


def _verdict(passed: bool, yes: str = "pass", no: str = "FAIL"):
    from rich.text import Text

    return Text(yes, style="green") if passed else Text(no, style="bold red")


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _matrix_table(title: str, matrix, row_names: list[str], col_names: list[str]):
    rows = [[name] + [float(v) for v in matrix[i]] for i, name in enumerate(row_names)]
    return _table(title, [""] + col_names, rows)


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
    gains: Optional[Path] = typer.Option(None, metavar="gains.npz", help="Close the loop u = -K x with these gains."),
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
    from .rig import load_rig
    from .simulate import EXCITATIONS, excitation as make_excitation, n_samples, parse_state, replay, simulate_rig

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    rig = load_rig(rig_file)
    sensors = rig.require("sensors", "simulate")
    state0 = parse_state(x0)
    f_lo, f_hi = parse_floats(band, "--band", count=2)
    K = None
    if gains is not None:
        K, gains_dt, _ = load_gains(gains)
        if gains_dt and abs(gains_dt - sensors.sample_time) > 1e-12:
            out.warn(
                f"gains {gains} were designed for dt = {gains_dt:g} s but the rig samples at "
                f"{sensors.sample_time:g} s"
            )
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
        progress=out.progress("simulating"),
    )
    atomic_write(output, format_log(result.columns()))
    summary = result.to_dict()
    summary["output"] = output
    out.emit(summary)
    out.show(
        _table(
            f"simulate: {rig.name} ({summary['excitation']})",
            ["", "value"],
            [
                ["duration (s)", summary["duration"]],
                ["samples", summary["samples"]],
                ["sample time (s)", summary["sample_time"]],
                ["alpha range (rad)", f"{summary['alpha_range'][0]:.4g} … {summary['alpha_range'][1]:.4g}"],
                ["beta range (rad)", f"{summary['beta_range'][0]:.4g} … {summary['beta_range'][1]:.4g}"],
                ["v range (V)", f"{summary['v_range'][0]:.4g} … {summary['v_range'][1]:.4g}"],
                ["saturated (s)", f"{summary['saturation_time']:.4g} ({summary['saturation_fraction']:.1%})"],
                ["written", output],
            ],
        )
    )


# --- identify ---


def _parse_angle(text: str, option: str) -> float:
    """An angle in rad, or ``pi``/``-pi`` (``rad`` suffix allowed); nothing is evaluated."""
    from .errors import InputError

    word = text.strip().lower().replace("π", "pi").removesuffix("rad").strip()
    sign = -1.0 if word.startswith("-") else 1.0
    bare = word.lstrip("+-").strip()
    if bare == "pi":
        return sign * math.pi
    try:
        value = float(word)
    except ValueError:
        raise InputError(f"{option}: {text!r} is not an angle (a number in rad, or pi)") from None
    if not math.isfinite(value):
        raise InputError(f"{option}: {text!r} is not finite")
    return value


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
        alpha_sign=alpha_sign, beta_sign=beta_sign, beta_offset=_parse_angle(beta_offset, "--beta-offset"),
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
    out.show(*_identify_tables(result))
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


def _identify_tables(result: dict) -> list:
    compare = result.get("compare")
    least_squares = result.get("least_squares")
    columns = ["", "estimate", "std", "rel.", "95% ±"]
    if least_squares is not None:
        columns.insert(1, "least sq.")
    if compare:
        columns += ["nominal", "diff."]
    rows = []
    for name in result["rho"]:
        rho, std = result["rho"][name], result["std"][name]
        low, high = result["ci95"][name]
        rel = std / abs(rho) if rho != 0 else math.inf
        row = [name, f"{rho:.6g}", f"{std:.3g}", f"{rel:.2%}", f"{(high - low) / 2:.3g}"]
        if least_squares is not None:
            row.insert(1, f"{least_squares['rho'][name]:.6g}")
        if compare:
            row += [f"{compare['nominal'][name]:.6g}", f"{compare['relative_difference'][name]:+.2%}"]
        rows.append(row)
    count = len(result["segments"])
    title = (f"identify: rho ({result['method']}; {result['samples']} samples from {count} "
             f"experiment{'s' if count != 1 else ''})")
    if compare:
        title += f"; nominal: {compare['rig']}"
    tables = [_table(title, columns, rows)]
    fit = result["fit"]
    tables.append(
        _table(
            "least-squares fit",
            ["", "value"],
            [
                ["R² pendulum equation (9-10)", f"{fit['r2_E']:.6f}"],
                ["R² arm equation (9-11)", f"{fit['r2_F']:.6f}"],
                ["cond(G), unit-RMS columns", fit["cond_G"]],
                ["cond(H), unit-RMS columns", fit["cond_H"]],
                ["largest swing from rest (rad)", fit["swing"]],
                ["differentiator", _settings_text(fit["differentiator"])],
                ["filter", f"{fit['filter']['name']}, {fit['filter']['cutoff_hz']:g} Hz, order {fit['filter']['order']}"],
                ["consistent", result["consistent"]],
            ],
        )
    )
    if "refine" in result:
        before, after = result["refine"]["fit_before"], result["refine"]["fit_after"]
        rows = [
            [f"{angle} {kind}", before.get(f"{angle}_{kind}"), after.get(f"{angle}_{kind}")]
            for angle in ("alpha", "beta") for kind in ("rmse", "nrmse")
        ]
        tables.append(_table(f"refinement ({result['refine']['windows']} windows of {result['refine']['window_s']:g} s)",
                             ["simulation fit", "before", "after"], rows))
    if "validation" in result:
        val = result["validation"]
        rows = [
            [angle, val.get(f"{angle}_nrmse"), val.get(f"{angle}_nrmse_mean"), val.get(f"{angle}_nrmse_worst"),
             val.get(f"{angle}_rmse")]
            for angle in ("alpha", "beta")
        ]
        tables.append(_table(f"validation ({val['windows']} windows of {val['window_s']:g} s)",
                             ["angle", "NRMSE", "mean", "worst window", "RMSE (rad)"], rows))
    return tables


def _settings_text(settings) -> str:
    items = settings if isinstance(settings, list) else [settings]
    return "; ".join(", ".join(f"{k} {v}" if k != "name" else str(v) for k, v in item.items()) for item in items)

# --- linearize ---


def _complex_rows(values, discrete: bool = False) -> list[list[Any]]:
    rows = []
    for i, (re, im) in enumerate(values, 1):
        row = [f"{i}", re, im]
        if discrete:
            row.append(math.hypot(re, im))
        rows.append(row)
    return rows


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
    from .linearize import SIGMA_DEFINITIONS, STATE_NAMES, check_dt, linearize as linear_model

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
    states = list(STATE_NAMES)
    rank = result["controllability"]["rank"]
    cond = result["controllability"]["condition_number"]
    tables = [
        _table(
            f"linearize: {origin}",
            ["", "value", "definition"],
            [[name, value, SIGMA_DEFINITIONS[name]] for name, value in result["sigma"].items()],
        ),
        _matrix_table("A  (x' = A x + B u, (9-18))", model.A, states, states),
        _matrix_table("B", model.B, states, ["u [V]"]),
        _table("open-loop eigenvalues (1/s)", ["", "re", "im"], _complex_rows(result["eigenvalues"])),
        _table(
            "controllability",
            ["", "value"],
            [
                ["rank", f"{rank} of {len(states)}"],
                ["condition number", "inf" if cond is None else cond],
                ["controllable", result["controllable"]],
            ],
        ),
    ]
    discrete = result["discrete"]
    if discrete is not None:
        tables += [
            _matrix_table(f"Ad  (zero-order hold, dt = {discrete['dt']:g} s)", model.Ad, states, states),
            _matrix_table("Bd", model.Bd, states, ["u [V]"]),
            _table("discrete eigenvalues", ["", "re", "im", "|z|"], _complex_rows(discrete["eigenvalues"], discrete=True)),
        ]
        if model.delay:
            tables.append(
                f"input delay: {model.delay} sample(s), as {model.delay} extra state(s) holding the pending "
                f"commands: Ad_aug is {4 + model.delay}x{4 + model.delay} in {output}"
            )
    tables += [f"note: {note}" for note in notes]
    tables.append(f"written: {output}")
    out.show(*tables)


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
    rig_file: Optional[Path] = typer.Option(None, "--rig", metavar="RIG.yaml", help="Rig file, for --export-c: encoder scales and v_max."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Design state feedback u = -K x: K, closed-loop poles and margins at the plant input.

    Example:  rip design linear.npz -o gains.npz --q 5,50,0.1,0.5 --r 1

    Poles, sampled:  rip design linear.npz -o gains.npz --poles -3+2j,-3-2j,-12,-20 --discrete

    For the firmware:  rip design linear.npz -o gains.npz --export-c gains.h --rig configs/qube_servo2.yaml
    """
    from .artefacts import Provenance, atomic_write, read_input_bytes, save_artefact
    from .errors import InputError

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    if lqr and poles is not None:
        raise InputError("--lqr and --poles ask for different designs; give one of them")
    q_values = parse_floats(q, "--q", count=4) if q is not None else None
    r_value = parse_floats(r, "--r", count=1)[0] if r is not None else None
    if r_value is not None and not r_value > 0:
        raise InputError(f"--r must be positive (it weights the voltage), got {r_value:g}")
    if q_values is not None and min(q_values) < 0:
        raise InputError(f"--q weights must be zero or positive, got {q}")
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
    gains_sha256 = save_artefact(
        output, "rip.gains/1", result.arrays(),
        provenance.meta(method=result.method, settings=result.settings, dt=result.dt, delay=result.run_loop.delay),
    )
    summary = result.to_dict()
    summary.update(source=linear_file, output=output, gains_sha256=gains_sha256, header=None)
    if export_c is not None:
        text, warnings = c_header(result, rig, gains_sha256, artefact.sha256)
        atomic_write(export_c, text)
        summary["header"] = str(export_c)
        for warning in warnings:
            out.warn(warning)
    out.emit(summary)
    if out.human:
        out.show(*_design_tables(summary))


def _design_tables(summary: dict) -> list:
    states = summary["states"]
    discrete = bool(summary["dt"])
    tables = [
        _table(
            f"design: {summary['method']} on {summary['source']}"
            + (f" (dt = {summary['dt']:g} s)" if discrete else " (continuous time)"),
            ["", *states],
            [["K  (u = -K x)", *summary["K"]], ["unit", "V/rad", "V/rad", "V s/rad", "V s/rad"]],
        ),
        _poles_table(
            "closed-loop poles"
            + ((" (z-plane, delay states included)" if summary["delay"] else " (z-plane)") if discrete else ""),
            summary,
        ),
        _margins_table("margins at the plant input", summary["margins"]),
    ]
    sampled = summary["sampled"]
    if sampled is not None:
        title = f"as run at dt = {sampled['dt']:g} s"
        if sampled["delay"]:
            title += f" with {sampled['delay']} sample(s) of input delay"
        tables.append(_poles_table(f"{title}: closed-loop poles", sampled))
        tables.append(_margins_table(f"{title}: margins", sampled["margins"]))
    tables += [f"note: {note}" for note in summary["notes"]]
    tables.append(f"written: {summary['output']}" + (f", {summary['header']}" if summary["header"] else ""))
    return tables


def _poles_table(title: str, loop: dict):
    discrete = bool(loop["dt"])
    poles = loop.get("closed_loop_poles", loop.get("poles"))
    rows = []
    for i, ((re, im), zeta, wn) in enumerate(zip(poles, loop["damping"], loop["natural_frequency"]), 1):
        row = [f"{i}", re, im]
        if discrete:
            row.append(math.hypot(re, im))
        row += [zeta, "inf" if wn is None else wn]
        rows.append(row)
    columns = ["", "re", "im"] + (["|z|"] if discrete else []) + ["damping", "wn (rad/s)"]
    return _table(title, columns, rows)


def _margins_table(title: str, m: dict):
    def db(value):
        return "" if value is None else f" ({value:+.3g} dB)"

    upper = "inf" if m["gain_upper"] is None else f"{m['gain_upper']:.4g}"
    gain = f"x{m['gain_lower']:.4g}{db(m['gain_lower_db'])} … x{upper}{db(m['gain_upper_db'])}"
    phase = "none (no gain crossover)" if m["phase_deg"] is None else f"{m['phase_deg']:.4g} deg at {m['phase_frequency']:.4g} rad/s"
    delay = "inf" if m["delay_s"] is None else f"{m['delay_s'] * 1e3:.4g} ms"
    disk_upper = "inf" if m["disk_gain"][1] is None else f"{m['disk_gain'][1]:.4g}"
    disk_db = "" if m["disk_gain_db"] is None else f" (±{m['disk_gain_db']:.3g} dB)"
    return _table(
        title,
        ["", "value"],
        [
            ["gain margin (stable gain factors)", gain],
            ["phase margin", phase],
            ["delay margin", delay],
            ["disk margin alpha", f"{m['disk']:.4g} at {m['disk_frequency']:.4g} rad/s"],
            ["disk gain margin", f"x{m['disk_gain'][0]:.4g} … x{disk_upper}" + disk_db],
            ["disk phase margin", f"{m['disk_phase_deg']:.4g} deg"],
        ],
    )


def _json_array(value):
    import numpy as np

    if value.dtype.kind == "U":
        return value.tolist()
    if value.dtype.kind == "c":
        return _json_array(np.stack([value.real, value.imag], axis=-1))
    if value.dtype.kind == "b":
        return value.tolist()
    as_float = value.astype(float)
    if np.all(np.isfinite(as_float)):
        return value.tolist()
    return _nan_to_none(as_float.tolist())  # JSON has no NaN or infinity


def _nan_to_none(value):
    if isinstance(value, list):
        return [_nan_to_none(v) for v in value]
    return value if math.isfinite(value) else None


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
    import numpy as np

    from .artefacts import SCHEMAS, load_artefact

    out = Output(json_out, quiet)
    artefact = load_artefact(artefact_file, SCHEMAS)
    arrays = {key: _json_array(value) for key, value in artefact.arrays.items()}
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
    if not out.human:
        return
    meta = artefact.meta
    rows = [
        ["schema", artefact.schema],
        ["sha256", artefact.sha256],
        ["tool", f"{meta.get('tool', '?')} {meta.get('version', '')}".strip()],
        ["created (UTC)", meta.get("created_utc", "?")],
        ["command", " ".join(map(str, meta.get("command", [])))],
    ]
    for entry in meta.get("inputs", []):
        rows.append(["input", f"{entry.get('path')}  {entry.get('schema', 'file')}  sha256 {str(entry.get('sha256', ''))[:16]}…"])
    tables = [_table(f"artefact {artefact_file}", ["", "value"], rows)]
    scalars = []
    for key, value in artefact.arrays.items():
        if value.ndim == 0 or value.dtype.kind == "U":
            scalars.append([key, str(value) if value.dtype.kind == "U" else value.item()])
        elif value.dtype.kind == "c" or value.ndim > 2 or max(value.shape) > 12:
            finite = value.real[np.isfinite(value.real)] if value.dtype.kind != "b" else value
            span = f"min {finite.min():.4g}, max {finite.max():.4g}" if finite.size else "no finite values"
            scalars.append([key, f"{value.dtype} array of shape {value.shape}: {span}"])
        else:
            matrix = np.atleast_2d(value).astype(float)
            rows_names = [f"{i}" for i in range(matrix.shape[0])] if value.ndim == 2 else [""]
            tables.append(_matrix_table(f"{key} {value.shape}", matrix, rows_names, [f"{j}" for j in range(matrix.shape[1])]))
    if scalars:
        tables.insert(1, _table("values", ["", "value"], scalars))
    out.show(*tables)


# --- verify ---


@app.command()
@run
def verify(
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
        None, "--x0", metavar="A,B,AD,BD",
        help="Initial state; repeat it or separate states with ';'. Default: beta = ±0.05, ±0.1 rad at rest.",
    ),
    duration: float = typer.Option(10.0, help="Length of each run (s)."),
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
    dask: Optional[str] = typer.Option(
        None, "--dask", metavar="ADDRESS",
        help="Run the Monte Carlo chunks on Dask: local, local:W (W worker processes) or tcp://HOST:PORT. "
        "Same answer as in-process for the same --seed.",
    ),
    chunk_size: int = typer.Option(2000, metavar="N", help="Monte Carlo plants per chunk (a multiple of 250); does not change the answer."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Check gains on the closed loop as it runs on the rig; exit 3 when a check fails.

    The nonlinear model runs under u = -K x with quantized encoders, filtered-difference
    velocities, sample-and-hold, saturation and the input delay.

    Example:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 500 --spread 0.1 --region

    On a cluster:  rip verify gains.npz --rig configs/qube_servo2.yaml --monte-carlo 100000 --dask local:2
    """
    from .artefacts import atomic_write, load_gains, provenance_mismatch, read_input_bytes, sha256_bytes
    from .rig import load_rig
    from .simulate import parse_state
    from .verify import IdentifiedModel, Limits, plot_format, plot_nominal, verify as run_verify

    out = Output(json_out, quiet, data_on_stdout=(report == "-"))
    if plot is not None:
        plot_format(plot)
    rig = load_rig(rig_file)
    K, gains_dt, gains_artefact = load_gains(gains)
    gains_delay = None
    if "delay" in gains_artefact.arrays:
        delay_value = float(gains_artefact.array("delay", ()))
        gains_delay = int(delay_value) if delay_value.is_integer() and delay_value >= 0 else None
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
    from .montecarlo import check_chunk_size

    check_chunk_size(chunk_size)  # before a cluster starts
    if dask is not None and not monte_carlo:
        out.warn("--dask runs the Monte Carlo plants; without --monte-carlo N it is ignored")
        dask = None
    with _executor(dask, out) as executor:
        result = run_verify(
            K, rig, identified, x0=states, duration=duration, velocity_cutoff=velocity_cutoff, limits=limits,
            monte_carlo=monte_carlo, spread=spread, seed=seed, region=region, region_max=region_max,
            gains_dt=gains_dt, gains_delay=gains_delay, substeps=substeps, quantized=not no_quantize,
            noise_std=noise_std, progress=out.progress("verifying", lines=monte_carlo > 0),
            chunk_size=chunk_size, executor=executor,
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
        atomic_write(report, json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    out.emit(summary)
    out.show(*_verify_tables(summary))
    if not summary["passed"]:
        raise typer.Exit(EXIT_CHECK_FAILED)


def _executor(address: Optional[str], out: Output):
    """A context giving the Monte Carlo executor: in-process (``None``) or the Dask cluster named."""
    import contextlib

    if address is None:
        return contextlib.nullcontext(None)

    @contextlib.contextmanager
    def cluster():
        from .distributed import connect

        with connect(address) as executor:
            if not out.quiet:
                link = executor.dashboard_link
                out.err.print(f"running on {executor.description}" + (f"; dashboard: {link}" if link else ""),
                              markup=False, highlight=False)
            yield executor

    return cluster()


def _verify_tables(summary: dict) -> list:
    """The tables of ``rip verify``, from its JSON summary."""
    def num(value, unit=""):
        if value is None:
            return "inf"
        if unit == "fraction":
            return f"{value:.1%}"
        text = f"{value:.4g}"
        return f"{text} {unit}" if unit else text

    from rich.markup import escape
    from rich.table import Table

    verdict = "[green]PASSED[/]" if summary["passed"] else "[red]FAILED[/]"
    plant = summary["plant"]
    name = escape(plant.get("model") or plant["rig"])
    symbols = {"<=": "≤", "<": "<", ">=": "≥"}
    rows = [
        [
            check["name"], num(check["value"], check["unit"]),
            f"{symbols[check['comparison']]} {num(check['limit'], check['unit'])}",
            "[green]pass[/]" if check["passed"] else "[red]FAIL[/]", check["description"],
        ]
        for check in summary["checks"]
    ]
    loop = summary["loop"]
    checks = Table(
        title=f"verify: {name} at {loop['sample_time']:g} s, delay {loop['delay']}, "
        f"v_max {num(loop['v_max'], 'V')}, {loop['duration']:g} s runs: {verdict}",
        title_justify="left", show_edge=False, pad_edge=False,
    )
    for column, justify in (("check", "left"), ("value", "right"), ("limit", "right"), ("result", "center"),
                            ("what", "left")):
        checks.add_column(column, justify=justify)
    for row in rows:
        checks.add_row(*row)
    tables = [checks]
    tables.append(_table(
        "nominal runs (x0 = alpha, beta, rates)",
        ["x0", "max |beta| [rad]", "settled [rad]", "max |alpha| [rad]", "clamped", "t_settle [s]", "result"],
        [
            [
                ",".join(f"{v:g}" for v in run["x0"]), num(run["max_abs_beta"]),
                num(run["settled_beta"]), num(run["max_abs_alpha"]),
                num(run["saturation_fraction"], "fraction"), num(run["settling_time"]),
                _verdict(run["passed"], no="FAIL (diverged)" if run["diverged"] else "FAIL"),
            ]
            for run in summary["nominal"]
        ],
    ))
    mc = summary["monte_carlo"]
    if mc is not None:
        worst = mc["worst"]
        if mc["source"] == "physical":
            what = f"parameters scaled within ±{mc['spread']:g}"
            deviations = ", ".join(f"{d['name']} ×{d['factor']:.3f}" for d in worst["largest_deviations"])
        else:
            what = "rho drawn from the identification's rho_cov"
            deviations = ", ".join(f"{d['name']} {d['z']:+.2f} σ" for d in worst["largest_deviations"])
        influence = ", ".join(f"{k} ({v:+.2f})" for k, v in list(mc["sensitivity"].items())[:3]) or "none"
        failures = ", ".join(f"{k} {v}" for k, v in mc["failures"].items() if v) or "none"
        tables.append(_table(
            f"Monte Carlo: {mc['plants']} plants ({what}), {mc['runs']} runs, seed {mc['seed']}",
            ["", "value"],
            [
                ["success rate", f"{mc['success_rate']:.1%} ({mc['passed_plants']} of {mc['plants']}; "
                 f"{mc['confidence']:.0%} interval {mc['success_interval'][0]:.1%} … {mc['success_interval'][1]:.1%})"],
                ["plants failing, by check", failures],
                ["rejected unphysical draws", mc["rejected_draws"]],
                [
                    "worst plant",
                    f"#{worst['plant']} ({'passes' if worst['passed'] else 'fails'}): {worst['check']} "
                    f"{num(worst['value'], worst['unit'])} vs {num(worst['limit'], worst['unit'])}",
                ],
                ["worst plant's largest deviations", deviations],
                ["most influential (corr. with stress)", influence],
            ],
        ))
    found = summary["region"]
    if found is not None:
        at_least = "" if found["bounded"] else "at least "
        tables.append(_table(
            "region of attraction (from rest, either side)", ["", "value"],
            [
                ["largest tilt caught", f"{at_least}{found['max_tilt']:.4g} rad ({found['max_tilt_deg']:.1f}°)"],
                ["resolution", f"{found['resolution']:.2g} rad"],
                ["runs", found["runs"]],
            ],
        ))
    return tables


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



# --- sweep ---


@app.command()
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
    monte_carlo: int = typer.Option(1000, "--monte-carlo", metavar="N", help="Plants per design (the same plants for every design)."),
    spread: Optional[float] = typer.Option(None, metavar="F", help="Physical parameters scaled within ±F (default 0.1); ignored with --model."),
    seed: int = typer.Option(0, help="Random seed of the Monte Carlo plants."),
    duration: float = typer.Option(10.0, help="Length of each run (s)."),
    settle_time: float = typer.Option(3.0, help="Check 'settled': when the band starts to apply (s)."),
    min_success: float = typer.Option(0.95, help="Smallest share of plants passing (marks designs in the table)."),
    x0: Optional[List[str]] = typer.Option(None, "--x0", metavar="A,B,AD,BD", help="Initial state(s), as for rip verify."),
    plot: Optional[Path] = typer.Option(None, metavar="PARETO.png", help="Plot success rate against response time, the Pareto front marked."),
    dask: Optional[str] = typer.Option(None, "--dask", metavar="ADDRESS", help="Run the Monte Carlo chunks on Dask: local, local:W or tcp://HOST:PORT."),
    chunk_size: int = typer.Option(2000, metavar="N", help="Monte Carlo plants per chunk (a multiple of 250); does not change the answer."),
    json_out: bool = JSON_OPTION,
    quiet: bool = QUIET_OPTION,
) -> None:
    """Design over a grid of LQR weights and verify each under the same Monte Carlo; rank them.

    The table (one row per design) holds the weights, K, closed-loop poles, margins,
    the nominal settling time (response time), the Monte Carlo success rate with its
    95 % interval, worst-case values, the rank (most robust, then fastest) and the
    Pareto front of robustness against response time.

    Example:  rip sweep --rig configs/qube_servo2.yaml --q1 1:100:5log --q2 10:500:10log --monte-carlo 1000 -o sweep.csv --plot pareto.png
    """
    from .errors import InputError
    from .montecarlo import check_chunk_size
    from .rig import load_rig
    from .simulate import parse_state
    from .sweep import grid, parse_range, plot_pareto, read_designs, sweep as run_sweep, table_format, write_table
    from .verify import IdentifiedModel, Limits, plot_format

    out = Output(json_out, quiet, data_on_stdout=(output == "-"))
    table_format(output)
    if plot is not None:
        plot_format(plot)
    check_chunk_size(chunk_size)
    ranges = {name: parse_range(text, f"--{name}") for name, text in
              (("q1", q1), ("q2", q2), ("q3", q3), ("q4", q4), ("r", r)) if text is not None}
    if designs is not None:
        from .artefacts import read_input_bytes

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
            progress=out.progress("sweeping", lines=True),
        )
    write_table(result, output)
    if plot is not None:
        plot_pareto(result, plot)
    summary = result.to_dict()
    summary["output"] = output
    out.emit(summary)
    out.show(*_sweep_tables(summary, min_success))


def _sweep_tables(summary: dict, min_success: float) -> list:
    """The ranking of ``rip sweep``, best first, from its JSON summary."""
    rows = sorted((row for row in summary["rows"] if row["rank"] is not None), key=lambda row: row["rank"])

    def g(value):
        return "K given" if value is None else f"{value:.3g}"

    table = _table(
        f"sweep: {summary['designs']} designs × {summary['monte_carlo']} plants (seed {summary['seed']}), "
        f"most robust first; * = Pareto front",
        ["rank", "#", "q1", "q2", "q3", "q4", "r", "success", "95 % interval", "t_settle [s]", ""],
        [
            [
                row["rank"], row["design"], *(g(row[k]) for k in ("q1", "q2", "q3", "q4", "r")),
                f"{row['success_rate']:.1%}" + ("" if row["success_rate"] >= min_success else " low"),
                f"{row['success_lo']:.1%}…{row['success_hi']:.1%}", f"{row['settling_time']:.3g}",
                "*" if row["pareto"] else "",
            ]
            for row in rows[:20]
        ],
    )
    tables = [table]
    failed = [row for row in summary["rows"] if row["error"] is not None]
    if failed:
        tables.append(f"{len(failed)} design(s) refused: " + "; ".join(f"#{row['design']}: {row['error']}" for row in failed[:3]))
    if len(rows) > 20:
        tables.append(f"… {len(rows) - 20} more in {summary['output']}")
    tables.append(f"written: {summary['output']}")
    return tables


def entry() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    entry()

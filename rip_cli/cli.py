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

            self._err = Console(stderr=True, highlight=False)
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

    def progress(self, description: str):
        """A ``progress(done, total)`` callback drawing a bar on stderr, or ``None``."""
        if self.quiet or not self.err.is_terminal:
            return None
        from rich.progress import Progress

        bar = Progress(console=self.err, transient=True)
        task = bar.add_task(description, total=None)
        bar.start()

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if done >= total:
                bar.stop()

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
        from .errors import RipError

        try:
            return body(*args, **kwargs)
        except RipError as exc:
            message = " ".join(str(exc).split("\n"))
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

    table = Table(title=title, title_justify="left", show_edge=False, pad_edge=False)
    for i, column in enumerate(columns):
        table.add_column(column, justify="left" if i == 0 else "right")
    for row in rows:
        table.add_row(*[_fmt(cell) for cell in row])
    return table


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
    duration: float = typer.Option(20.0, help="Length of the run [s]."),
    excitation: str = typer.Option(
        "multisine", metavar="KIND|FILE.csv",
        help="multisine, chirp, prbs, step, square, zero, or a CSV of t,v to replay.",
    ),
    amplitude: float = typer.Option(2.0, help="Peak excitation voltage [V]."),
    band: str = typer.Option("0.1,10", metavar="LO,HI", help="Frequency band of multisine/chirp/prbs [Hz]."),
    frequency: float = typer.Option(0.5, help="Square-wave frequency [Hz]."),
    seed: int = typer.Option(0, help="Random seed (excitation and noise)."),
    x0: str = typer.Option("0,3.141592653589793,0,0", metavar="A,B,AD,BD", help="Initial state; default hanging rest."),
    substeps: Optional[int] = typer.Option(None, help="RK4 steps per sample (default: steps of at most 1 ms)."),
    gains: Optional[Path] = typer.Option(None, metavar="gains.npz", help="Close the loop u = -K x with these gains."),
    velocity_cutoff: float = typer.Option(50.0, help="Closed loop: cutoff of the velocity filter [Hz]."),
    no_quantize: bool = typer.Option(False, "--no-quantize", help="Ideal encoders: no quantization."),
    noise_std: float = typer.Option(0.0, help="Gaussian angle noise before quantization [rad]."),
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
                ["duration [s]", summary["duration"]],
                ["samples", summary["samples"]],
                ["sample time [s]", summary["sample_time"]],
                ["alpha range [rad]", f"{summary['alpha_range'][0]:.4g} … {summary['alpha_range'][1]:.4g}"],
                ["beta range [rad]", f"{summary['beta_range'][0]:.4g} … {summary['beta_range'][1]:.4g}"],
                ["v range [V]", f"{summary['v_range'][0]:.4g} … {summary['v_range'][1]:.4g}"],
                ["saturated [s]", f"{summary['saturation_time']:.4g} ({summary['saturation_fraction']:.1%})"],
                ["written", output],
            ],
        )
    )


# --- identify ---

# --- linearize ---

# --- design ---

# --- verify ---

# --- report ---


def entry() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    entry()

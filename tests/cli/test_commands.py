"""The command line as a whole: every default is the core's, commands stay thin."""

from __future__ import annotations

import ast
import dataclasses
import inspect
from pathlib import Path

import pytest
import typer

from rip_cli.cli import app as cli
from rip_cli.cli import design as cli_design
from rip_cli.cli import executor as cli_executor
from rip_cli.cli import identify as cli_identify
from rip_cli.cli import linearize as cli_linearize
from rip_cli.cli import options as cli_options
from rip_cli.cli import report as cli_report
from rip_cli.cli import show as cli_show
from rip_cli.cli import simulate as cli_simulate
from rip_cli.cli import sweep as cli_sweep
from rip_cli.cli import verify as cli_verify
from rip_cli.cli.app import app
from rip_cli.core import defaults as D

#: The command modules (one per command), the app, the shared options and executor.
CLI_MODULES = (cli, cli_options, cli_executor, cli_simulate, cli_identify, cli_linearize, cli_design, cli_show,
               cli_verify, cli_sweep, cli_report)
CLI_SOURCES = {module.__name__: Path(module.__file__).read_text() for module in CLI_MODULES}


def _cli_defaults(command: str) -> dict:
    params = typer.main.get_command(app).commands[command].params
    return {p.name: p.default for p in params}


def _signature_defaults(fn) -> dict:
    return {name: p.default for name, p in inspect.signature(fn).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _core_defaults() -> dict[str, dict]:
    """What each command's core call uses when an option is not given, by CLI option name."""
    from rip_cli.identify.differentiate import DIFFERENTIATORS
    from rip_cli.identify.logs import LogOptions
    from rip_cli.identify.pipeline import IdentifySettings
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.loop.simulate import excitation, simulate_experiment
    from rip_cli.report.build import report_files
    from rip_cli.verify.balance import verify
    from rip_cli.verify.batches import Limits
    from rip_cli.verify.montecarlo import DEFAULT_CHUNK
    from rip_cli.verify.sweep import sweep

    sim = _signature_defaults(simulate_experiment)
    loop = {f.name: f.default for f in dataclasses.fields(ClosedLoop)}
    log = {f.name: f.default for f in dataclasses.fields(LogOptions)}
    ident = {f.name: f.default for f in dataclasses.fields(IdentifySettings)}
    limits = {f.name: f.default for f in dataclasses.fields(Limits)}
    ver = _signature_defaults(verify)
    swept = _signature_defaults(sweep)
    assert set(DIFFERENTIATORS) >= {ident["differentiator"]}
    assert _signature_defaults(excitation)["band"] == sim["band"]
    return {
        "simulate": {
            "duration": sim["duration"], "excitation": sim["excitation_name"], "amplitude": sim["amplitude"],
            "band": ",".join(f"{v:g}" for v in sim["band"]), "frequency": sim["frequency"], "seed": sim["seed"],
            "x0": sim["x0"], "velocity_cutoff": loop["velocity_cutoff"], "noise_std": loop["noise_std"],
            "substeps": loop["substeps"],
        },
        "identify": {
            **{name: log[name] for name in log},
            "beta_offset": log["beta_offset"],
            # None: resolved in the core (3 Hz, or 10 Hz for balancing logs under a controller file).
            "differentiator": ident["differentiator"], "filter_cutoff": ident["filter_cutoff"],
            "refine_window": ident["refine_window"], "validate_window": ident["validate_window"],
        },
        "verify": {
            **{name: limits[name] for name in limits},
            "duration": ver["duration"], "velocity_cutoff": ver["velocity_cutoff"], "monte_carlo": ver["monte_carlo"],
            "seed": ver["seed"], "region_max": ver["region_max"], "noise_std": ver["noise_std"],
            "substeps": ver["substeps"],
        },
        "report": {"duration": _signature_defaults(report_files)["duration"],
                   "velocity_cutoff": _signature_defaults(report_files)["velocity_cutoff"]},
        "sweep": {
            "discrete": swept["discrete"], "monte_carlo": swept["monte_carlo"], "seed": swept["seed"],
            "duration": swept["duration"], "settle_time": limits["settle_time"], "min_success": limits["min_success"],
            # None in the core means the Monte Carlo's own chunk size.
            "chunk_size": DEFAULT_CHUNK if swept["chunk_size"] is None else swept["chunk_size"],
        },
    }


def _same(cli, core) -> bool:
    if isinstance(core, tuple) and isinstance(cli, str):  # a state typed as text
        return tuple(float(v) for v in cli.split(",")) == core
    if isinstance(core, float) and isinstance(cli, str):  # an angle typed as text
        return float(cli) == core
    return cli == core


@pytest.mark.parametrize("command", ["simulate", "identify", "verify", "report", "sweep"])
def test_every_cli_default_is_the_core_default(command):
    cli = _cli_defaults(command)
    core = _core_defaults()[command]
    checked = 0
    for name, value in core.items():
        if name in cli:
            assert _same(cli[name], value), f"rip {command} --{name.replace('_', '-')}: CLI {cli[name]!r}, core {value!r}"
            checked += 1
    assert checked == len(core) if command in ("report", "sweep") else checked >= 10


def test_design_help_shows_the_core_weights():
    from rip_cli.control.design import DEFAULT_Q, DEFAULT_R

    params = {p.name: p for p in typer.main.get_command(app).commands["design"].params}
    assert ",".join(f"{v:g}" for v in DEFAULT_Q) in params["q"].help and f"{DEFAULT_R:g}" in params["r"].help


def test_defaults_live_once():
    """Core modules take their defaults from rip_cli.core.defaults rather than retyping them."""
    from rip_cli.control import design
    from rip_cli.identify import leastsquares, refine
    from rip_cli.identify import pipeline as identify
    from rip_cli.loop import closed_loop as loop
    from rip_cli.loop import simulate
    from rip_cli.verify import batches

    assert inspect.signature(loop.ClosedLoop.from_rig).parameters["velocity_cutoff"].default == D.VELOCITY_CUTOFF_HZ
    assert inspect.signature(simulate.simulate_rig).parameters["velocity_cutoff"].default == D.VELOCITY_CUTOFF_HZ
    assert inspect.signature(leastsquares.LeastSquaresIdentifier).parameters["cutoff_hz"].default == D.FILTER_CUTOFF_HZ
    assert identify.IdentifySettings().refine_window == D.REFINE_WINDOW_S and design.DEFAULT_Q == D.LQR_Q
    assert inspect.signature(refine.OutputErrorRefiner).parameters["window"].default == D.REFINE_WINDOW_S
    assert dataclasses.asdict(batches.Limits()) == D.LIMITS
    # No literal 8.0, 0.5 s window or limit typed again in the command modules.
    for name, source in CLI_SOURCES.items():
        numbers = {node.value for node in ast.walk(ast.parse(source)) if isinstance(node, ast.Constant)
                   and isinstance(node.value, float)}
        assert not numbers & {8.0, 0.35, 0.02, 3.0, 0.95, 0.8, 20.0, 10.0, 0.05}, (name, numbers)


def test_commands_are_thin():
    """Each command parses, calls the core once, renders: no body over ~60 lines."""
    names = {c.callback.__name__ for c in app.registered_commands}
    assert {"simulate", "identify", "linearize", "design", "show", "verify", "sweep", "report"} <= names
    seen = set()
    for source in CLI_SOURCES.values():
        for node in ast.parse(source).body:
            if isinstance(node, ast.FunctionDef) and node.name in names:
                body = node.body[1:] if isinstance(node.body[0], ast.Expr) else node.body
                assert body[-1].end_lineno - body[0].lineno + 1 <= 60, node.name
                seen.add(node.name)
    assert seen == names


def test_differentiator_choices_and_help_come_from_the_registry(rip):
    from rip_cli.identify.differentiate import DIFFERENTIATORS

    params = {p.name: p for p in typer.main.get_command(app).commands["identify"].params}
    for name, cls in DIFFERENTIATORS.items():
        assert name in params["differentiator"].help and cls.summary in params["differentiator"].help
    res = rip("identify", "x.csv", "--differentiator", "spline")
    assert res.exit_code == 1 and "expected savgol or butterworth" in res.stderr


def test_no_maths_in_the_cli():
    for source in CLI_SOURCES.values():
        assert "import math" not in source and "import numpy" not in source


def test_a_commands_flags_are_its_options_in_order_and_given_names_what_was_typed():
    from dataclasses import dataclass

    from typer.testing import CliRunner

    from rip_cli.cli.options import Flags, command, flag

    @dataclass(frozen=True, kw_only=True)
    class Tiny(Flags):
        path: str = flag(typer.Argument(..., metavar="FILE"))
        count: int = flag(typer.Option(3, "--count"))
        loud: bool = flag(typer.Option(False, "--loud"))

    seen = []
    tiny = typer.Typer(add_completion=False)
    tiny.command()(command(Tiny)(seen.append))
    assert [p.name for p in typer.main.get_command(tiny).params] == ["path", "count", "loud"]
    assert CliRunner().invoke(tiny, ["x.csv", "--count", "3"]).exit_code == 0
    assert seen == [Tiny(path="x.csv", count=3, loud=False, given=frozenset({"path", "count"}))]


def test_no_long_function_or_module_in_the_command_line_and_the_chain():
    """docs: no function over ~80 lines, no module over ~600 (the house's rule), in cli/ and chain/."""
    root = Path(cli.__file__).resolve().parents[1]
    for path in sorted([*root.joinpath("cli").rglob("*.py"), *root.joinpath("chain").rglob("*.py")]):
        source = path.read_text()
        assert len(source.splitlines()) <= 600, path
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert node.end_lineno - node.lineno + 1 <= 80, f"{path.name}: {node.name}"

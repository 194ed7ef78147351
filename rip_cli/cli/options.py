"""The typer options several ``rip`` commands share, each built from its spec.

An option rip checks is described once, in :mod:`rip_cli.core.options` (field, flag, default,
bounds); :func:`spec_option` turns a spec into the typer option, so ``--help`` shows the
default the core uses and the flag the core's errors are printed with. The contract's
option tables are held to these (``tests/cli/test_contract_options.py``).

Plain Python and typer only: every command module imports this while ``rip --help`` runs.
"""

from __future__ import annotations

import functools
import inspect
from dataclasses import dataclass, field, fields
from typing import Any, Callable, get_type_hints

import typer

from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.options import Option

#: A value's name in --help from the unit its help gives, e.g. ``--duration S`` for "(s)".
UNIT_METAVARS = {"s": "S", "rad": "RAD", "Hz": "HZ", "V": "V", "samples": "N", "rad/s": "RAD/S"}


def metavar_for(spec: Option, help: str) -> str:
    """What ``--help`` calls the value: N for a count, else its unit (S, RAD, HZ, V), else X."""
    if spec.whole:
        return "N"
    for unit, name in UNIT_METAVARS.items():
        if f"({unit})" in help or f"({unit};" in help or f"({unit}," in help:
            return name
    return "X"


def spec_option(spec: Option, help: str, **kwargs):
    """The typer option of ``spec``: its flag and default; ``kwargs`` as for ``typer.Option``.

    Its metavar names the value (:func:`metavar_for`), never typer's ``<float>``.
    """
    kwargs.setdefault("metavar", metavar_for(spec, help))
    return typer.Option(spec.default, spec.flag, help=help, **kwargs)


def given(ctx: typer.Context, name: str) -> bool:
    """Whether option ``name`` (its parameter name) was given rather than left at its default."""
    # The source's name, not click's enum: click is typer's (vendored) business, not a dependency of ours.
    return getattr(ctx.get_parameter_source(name), "name", "DEFAULT") != "DEFAULT"


JSON_OPTION = typer.Option(False, "--json", help="Print one JSON object on stdout instead of tables.")
QUIET_OPTION = typer.Option(False, "--quiet", "-q", help="Print nothing but warnings and errors (no tables, no progress).")
# click refuses a negative seed while parsing (exit 1, docs/contract.md, Exit codes).
SEED_OPTION = spec_option(options.SEED, "Random seed (excitation, encoder noise, Monte Carlo draws), >= 0.",
                          min=options.SEED.low)
# verify, sweep and report excite nothing: their seed draws the noise and the plants.
CHECK_SEED_OPTION = spec_option(options.SEED, "Random seed (encoder noise, Monte Carlo draws), >= 0.",
                                min=options.SEED.low)
# The closed loop as it runs on the rig: simulate --gains, verify, report.
VELOCITY_CUTOFF_OPTION = spec_option(
    options.VELOCITY_CUTOFF,
    "Closed loop: cutoff of the controller's velocity filter (Hz); 8 Hz is the QUBE courseware's 50 rad/s.",
)
SUBSTEPS_OPTION = spec_option(options.SUBSTEPS, "RK4 steps per sample (default: steps of at most 1 ms).")
NO_QUANTIZE_OPTION = typer.Option(False, "--no-quantize", help="Ideal encoders: no quantization.")
NOISE_STD_OPTION = spec_option(options.NOISE_STD, "Gaussian angle noise before quantization (rad).")
VERIFY_DURATION_OPTION = spec_option(options.VERIFY_DURATION, "Length of each closed-loop run (s).")
DASK_OPTION = typer.Option(
    None, "--dask", metavar="ADDRESS",
    help="Run the Monte Carlo chunks on Dask: local, local:W (W worker processes) or tcp://HOST:PORT. "
    "Same answer as in-process for the same --seed.",
)
CHUNK_SIZE_OPTION = typer.Option(
    D.CHUNK_PLANTS, "--chunk-size", metavar="N",
    help="Monte Carlo plants per chunk (a multiple of 250); does not change the answer.",
)


# --------------------------------------------------------------------------------------
# A command's options as one typed bundle

#: A command's flags that were given rather than left at their default (``ctx`` is click's).
Given = frozenset


def flag(info) -> Any:
    """A field of a command's :class:`Flags`: its typer option or argument, as ``--help`` shows it."""
    return field(metadata={"typer": info})


@dataclass(frozen=True, kw_only=True)
class Flags:
    """A command's options as parsed, one frozen dataclass: each field declared by :func:`flag`.

    ``given`` holds the names of the options given on the command line (not left at their
    default): a mode refuses options it does not use, and the swing-up keeps its own limits
    unless one is given (docs/contract.md, rip verify). The values are checked where the bundle
    the core takes is built from them (each ``to_*`` method), once.
    """

    given: Given = field(default=frozenset())


def command(flags: type[Flags]) -> Callable[[Callable[[Any], None]], Callable[..., None]]:
    """Decorate a command body taking one ``flags`` bundle: typer sees the bundle's fields as its options.

    The command's parameters are the fields of ``flags`` in their order (so ``--help`` lists
    them as declared), each with the typer option :func:`flag` gave it; the body receives the
    bundle, with ``given`` filled from click's context.
    """
    hints = get_type_hints(flags)
    declared = [f for f in fields(flags) if "typer" in f.metadata]
    parameters = [inspect.Parameter("ctx", inspect.Parameter.POSITIONAL_OR_KEYWORD, annotation=typer.Context)]
    parameters += [inspect.Parameter(f.name, inspect.Parameter.KEYWORD_ONLY, annotation=hints[f.name],
                                     default=f.metadata["typer"]) for f in declared]

    def decorate(body: Callable[[Any], None]) -> Callable[..., None]:
        @functools.wraps(body)
        def parsed(ctx: typer.Context, **values) -> None:
            return body(flags(given=frozenset(name for name in values if given(ctx, name)), **values))

        parsed.__signature__ = inspect.Signature(parameters)  # type: ignore[attr-defined]  # typer reads it
        parsed.__annotations__ = {p.name: p.annotation for p in parameters}
        return parsed

    return decorate


def numbers(values) -> str:
    """Numbers as an option's text default shows them: ``0.5,3``."""
    return ",".join(f"{v:g}" for v in values)

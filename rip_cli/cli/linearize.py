"""``rip linearize``: the linear model (9-14)…(9-18) of a rho artefact or a rig file.

The core is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import JSON_OPTION, QUIET_OPTION, Flags, command, flag, spec_option
from rip_cli.cli.output import Output, claim_outputs, run
from rip_cli.core import options


@dataclass(frozen=True, kw_only=True)
class LinearizeFlags(Flags):
    """``rip linearize``'s options, as ``--help`` lists them."""

    source: str = flag(typer.Argument(
        ..., metavar="rho.npz|RIG.yaml",
        help="Identified model (rip.rho/1 artefact from rip identify; '-' = stdin) or a rig file (YAML).",
    ))
    output: str = flag(typer.Option(..., "-o", "--output", metavar="linear.npz", help="rip.linear/1 artefact to write ('-' = stdout)."))
    dt: Optional[float] = flag(spec_option(
        options.SAMPLE_TIME, metavar="S",
        help="Also give the zero-order-hold model at this sample time (s). Default: the rig's sensors.sample_time; none for a rho artefact.",
    ))
    delay: Optional[float] = flag(typer.Option(
        None, "--delay", metavar="D", min=0,
        help="Input delay of the discrete model (samples, fractional allowed), as ceil(D) extra states. "
             "Default: the rig's actuator.delay, or the rho artefact's identified delay, else 0.",
    ))
    inner_loop: bool = flag(typer.Option(
        False, "--inner-loop", help="Close the identified inner loop (the rho artefact's feedback): A - B K_inner."
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)



@run
@command(LinearizeFlags)
def linearize(flags: LinearizeFlags) -> None:
    """Linearize the model about the upright: sigmas, A and B of (9-18), eigenvalues, controllability.

    Example:  rip linearize rho.npz -o linear.npz --dt 0.002

    From a rig file (its sample time and actuator delay):  rip linearize configs/qube_servo2.yaml -o linear.npz
    """
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.chain.linearize import linearize_source

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    claim_outputs(("-o", f.output), inputs=(f.source,))
    linear_model, provenance, origin, notes, source_warnings = linearize_source(f.source, dt=f.dt, delay=f.delay,
                                                                          inner_loop=f.inner_loop)
    save_artefact(f.output, "rip.linear/1", linear_model.arrays(), provenance.meta(
        source=f.source, dt=linear_model.dt, delay=linear_model.delay, inner_loop=getattr(linear_model, "inner_loop", None)))
    result = linear_model.to_dict()
    result.update(source=f.source, output=f.output)
    for warning in result["warnings"]:
        out.warn(f"{f.source}: {warning}")
    for warning in source_warnings:
        out.warn(warning)
    result["warnings"] += source_warnings
    out.emit(result)
    if out.human:
        out.show(*render.linearize_tables(result, linear_model, origin, notes, f.output))

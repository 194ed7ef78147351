"""``rip show``: what an artefact, a rig file or a controller file holds.

The core is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import JSON_OPTION, QUIET_OPTION, Flags, command, flag
from rip_cli.cli.output import Output, echo, run
from rip_cli.core.checks import lookup_key


@dataclass(frozen=True, kw_only=True)
class ShowFlags(Flags):
    """``rip show``'s options, as ``--help`` lists them."""

    artefact_file: str = flag(typer.Argument(
        ..., metavar="ARTEFACT.npz|RIG.yaml|CTRL.yaml",
        help="Any rip artefact (rho, linear, gains; '-' = stdin), a rig file or a controller file."
    ))
    get: Optional[str] = flag(typer.Option(
        None, "--get", metavar="KEY",
        help="Print one value only, by dotted key: sensors.sample_time, actuator.delay (rig); dt, meta.command (artefact).",
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)



@run
@command(ShowFlags)
def show(flags: ShowFlags) -> None:
    """Print what an artefact holds (schema, provenance with its whole lineage, every array) or a rig file's values.

    With --json: {"schema", "sha256", "meta", "arrays": {name: value}, "shapes"}; complex
    numbers as pairs (re, im), non-finite numbers as null. For a rig file:
    {"name", "plant", "sensors", "actuator", "warnings"}; for a controller file its values
    (docs/contract.md, Controller file).

    Example:  rip show gains.npz --json

    In a Makefile or script:  rip show configs/srv02_rotpen.yaml --get actuator.delay
    """
    f = flags
    out = Output(f.json_out, f.quiet)
    is_rig = f.artefact_file.lower().endswith((".yaml", ".yml"))
    data = None
    if is_rig:
        from rip_cli.core.inputs import read_input_bytes
        from rip_cli.loop.controller_file import holds_controller

        data = read_input_bytes(f.artefact_file, "rig file")  # read once: its kind, then its values
    is_controller = data is not None and holds_controller(data, f.artefact_file)
    artefact, document = _document(f.artefact_file, is_rig, is_controller, data)
    if f.get is not None:
        value = lookup_key(document, f.get, f"{f.artefact_file}")
        if f.json_out:
            out.emit({"key": f.get, "value": value})
        else:
            # Plain text for $(shell ...) and $(...): a number as Python prints it, text as is.
            echo(value if isinstance(value, str) else json.dumps(value))
        return
    out.emit(document)
    if not out.human:
        return
    if is_controller:
        out.show(*render.controller_tables(document, f.artefact_file))
        return
    out.show(*(render.rig_tables(document, f.artefact_file) if is_rig else render.show_tables(artefact, f.artefact_file)))


def _document(path: str, is_rig: bool, is_controller: bool, data: bytes | None = None):
    """``(artefact or None, document)``: what ``rip show --json`` prints of ``path`` (``data``:
    the YAML file's bytes, read once by the caller)."""
    if is_controller:
        from rip_cli.loop.controller_file import load_controller

        return None, load_controller(path, data=data).to_dict()
    if is_rig:
        from rip_cli.plant.rig import load_rig

        return None, load_rig(path, data=data).to_dict()
    from rip_cli.artefacts.store import SCHEMAS, load_artefact

    artefact = load_artefact(path, SCHEMAS)
    return artefact, {
        "path": path,
        "schema": artefact.schema,
        "sha256": artefact.sha256,
        "meta": artefact.meta,
        "arrays": {key: render.json_array(value) for key, value in artefact.arrays.items()},
        "shapes": {key: list(value.shape) for key, value in artefact.arrays.items()},
    }

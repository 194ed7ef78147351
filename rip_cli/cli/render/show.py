"""``rip show``'s tables: an artefact (schema, lineage, arrays), a rig file, a controller file."""

from __future__ import annotations

from typing import Any, cast

from rip_cli.cli.render.identify import feedback_tables
from rip_cli.cli.render.tables import fmt, matrix_table, table
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ
from rip_cli.core.messages import clip_path


def rig_tables(document: dict, source: str) -> list:
    rows = [["name", document["name"]]]
    for section in ("plant", "sensors", "actuator"):
        values = document[section]
        if values is None:
            rows.append([section, "(none)"])
            continue
        rows += [[f"{section}.{key}", "null" if value is None else value] for key, value in values.items()]
    return [table(f"rig file {source}", ["", "value"], rows)]


def controller_tables(document: dict, source: str) -> list:
    """``rip show CTRL.yaml``: the file's values (its ``to_dict()``) and the law in rip's frame."""
    rows = [["sample_time [s]", document["sample_time"]], ["law", document["law"]]]
    rows += [[f"angles.{key}", value] for key, value in document["angles"].items()]
    for key in ("kp", "kd"):
        if document[key] is not None:
            rows += [[f"{key}.{angle}", value] for angle, value in document[key].items()]
    if document["K"] is not None:
        rows.append(["K", ", ".join(fmt(float(v)) for v in document["K"])])
    velocity = document["velocity"]
    rows += [["velocity.filter", velocity["filter"]], ["velocity.tau [rad/s]", velocity["tau"]],
             ["velocity pole", velocity["pole"]]]
    rows += [[f"reference.{angle}", value] for angle, value in document["reference"].items()]
    rows += [["feedforward", document["feedforward"]],
             ["v_max [V]", "none" if document["v_max"] is None else document["v_max"]],
             ["delay [samples]", document["delay"]], ["voltage", document["voltage"]]]
    gains = table("the law as u = -K x in rip's frame (x = [alpha, beta - beta_offset, alpha_dot, beta_dot])",
                  ["", "alpha", "beta", "alpha_dot", "beta_dot"], [["K"] + [float(v) for v in document["rip_gains"]]])
    return [table(f"controller file {source}", ["", "value"], rows), gains]


#: Longest command line ``rip show`` prints whole (a longer one, from a forged or odd meta,
#: loses its middle); the table wraps it to the screen's width.
COMMAND_CHARS = 1000


def lineage_rows(meta: dict, depth: int = 0) -> list[list[Any]]:
    """Rows of the chain that made an artefact: each parent's command and its inputs, indented."""

    rows = []
    for parent in meta.get("lineage", [])[:16]:
        indent = "  " * depth + "← "
        command = clip_path(" ".join(map(str, parent.get("command", []))) or "?", COMMAND_CHARS)
        rows.append([f"{indent}made by", f"{command}  ({parent.get('created_utc', '?')})"])
        for entry in parent.get("inputs", [])[:16]:
            rows.append([f"{'  ' * depth}   input", input_text(entry)])
        rows += lineage_rows(parent, depth + 1)
    return rows


def input_text(entry: dict) -> str:

    role = f" ({entry['role']})" if entry.get("role") else ""
    return (f"{clip_path(entry.get('path'), 400)}{role}  {entry.get('schema', 'file')}  "
            f"sha256 {str(entry.get('sha256', ''))[:16]}…")


def show_tables(artefact, artefact_file: str) -> list:
    """The tables of ``rip show``: provenance, its lineage, scalars, and every small array as a matrix."""
    import numpy as np


    meta = artefact.meta
    rows = [
        ["schema", artefact.schema],
        ["sha256", artefact.sha256],
        ["tool", f"{meta.get('tool', '?')} {meta.get('version', '')}".strip()],
        ["created (UTC)", meta.get("created_utc", "?")],
        ["command", clip_path(" ".join(map(str, meta.get("command", []))), COMMAND_CHARS)],
    ]
    for entry in meta.get("inputs", [])[:32]:
        rows.append(["input", input_text(entry)])
    tables = [table(f"artefact {artefact_file}", ["", "value"], rows)]
    lineage = lineage_rows(meta)
    if lineage:
        tables.append(table("lineage (what made its inputs, back to the logs)", ["", "value"], lineage))
    scalars = []
    for key, value in artefact.arrays.items():
        if value.ndim == 0 or value.dtype.kind == "U":
            scalars.append([key, clip_path(str(value), 200) if value.dtype.kind == "U" else value.item()])
        elif value.dtype.kind == "c" or value.ndim > 2 or max(value.shape) > 12:
            finite = value.real[np.isfinite(value.real)] if value.dtype.kind != "b" else value
            span = f"min {finite.min():.4g}, max {finite.max():.4g}" if finite.size else "no finite values"
            scalars.append([key, f"{value.dtype} array of shape {value.shape}: {span}"])
        else:
            matrix = np.atleast_2d(value).astype(float)
            rows_names = [f"{i}" for i in range(matrix.shape[0])] if value.ndim == 2 else [""]
            tables.append(matrix_table(f"{key} {value.shape}", matrix, rows_names, [f"{j}" for j in range(matrix.shape[1])]))
    if scalars:
        tables.insert(1, table("values", ["", "value"], scalars))
    if artefact.schema == "rip.rho/1":
        tables += rho_extras_tables(artefact)
    return tables


def rho_extras_tables(artefact) -> list:
    """A rho artefact's inner loop and pendulum zero, as ``rip identify`` printed them."""
    import numpy as np

    from rip_cli.loop.feedback import from_artefact

    out = []
    inner = from_artefact(artefact)
    if inner is not None:
        summary = {"mode": "estimated" if inner.estimated else "known", "about": inner.about,
                   "K": inner.K.tolist(), "v0": inner.v0,
                   "velocity_cutoff_hz": float(artefact.arrays.get("feedback_velocity_cutoff", np.array(VELOCITY_CUTOFF_HZ)))}
        if inner.estimated:
            std = np.sqrt(np.clip(np.diag(cast(np.ndarray, inner.cov)), 0.0, None))
            summary["std"] = {"k1": std[0], "k2": std[1], "k4": std[3], "v0": std[4]}
        if inner.estimated and inner.K[2] != 0:
            # Estimated whole by the refinement (docs/contract.md, "closed-loop logs"): k3 too.
            summary["std"]["k3"] = std[2]
        elif inner.estimated:
            summary["K"][2] = None
            summary["arbitrary"] = ("rho4 holds rho4_eff = rho4 + rho6 k3 (arm damping incl. the feedback's "
                                    "alpha_dot gain); how it splits is not identifiable, k3 = 0 by convention")
        out += feedback_tables(summary)
    if "beta_offset" in artefact.arrays:
        offset_std = float(artefact.arrays["beta_offset_std"]) if "beta_offset_std" in artefact.arrays else float("nan")
        out.append(f"pendulum zero offset: {float(artefact.arrays['beta_offset']):+.4g} ± {offset_std:.2g} rad "
                   "(true beta = logged + offset)")
    return out

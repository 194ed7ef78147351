"""``rip linearize``'s and ``rip design``'s tables: the linear model, the gains, poles, margins, the swing-up."""

from __future__ import annotations

import math
from typing import Any

from rip_cli.cli.render.tables import complex_rows, matrix_table, table


def linearize_tables(result: dict, model, origin: str, notes: list[str], output: str) -> list:
    """The tables of ``rip linearize``: sigmas, A, B, eigenvalues, controllability, sampled model."""
    from rip_cli.plant.linearize import SIGMA_DEFINITIONS, STATE_NAMES

    states = list(STATE_NAMES)
    rank = result["controllability"]["rank"]
    cond = result["controllability"]["condition_number"]
    tables = [
        table(
            f"linearize: {origin}",
            ["", "value", "definition"],
            [[name, value, SIGMA_DEFINITIONS[name]] for name, value in result["sigma"].items()],
        ),
        matrix_table("A  (x' = A x + B u, (9-18))", model.A, states, states),
        matrix_table("B", model.B, states, ["u [V]"]),
        table("open-loop eigenvalues (1/s)", ["", "re", "im"], complex_rows(result["eigenvalues"])),
        table(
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
            matrix_table(f"Ad  (zero-order hold, dt = {discrete['dt']:g} s)", model.Ad, states, states),
            matrix_table("Bd", model.Bd, states, ["u [V]"]),
            table("discrete eigenvalues", ["", "re", "im", "|z|"], complex_rows(discrete["eigenvalues"], discrete=True)),
        ]
        if model.delay:
            tables.append(
                f"input delay: {model.delay:g} sample(s), as {math.ceil(model.delay)} extra state(s) holding the "
                f"pending commands: Ad_aug is {4 + math.ceil(model.delay)}x{4 + math.ceil(model.delay)} in {output}"
            )
    tables += [f"note: {note}" for note in notes]
    tables.append(f"written: {output}")
    return tables


def design_tables(summary: dict) -> list:
    states = summary["states"]
    discrete = bool(summary["dt"])
    tables = [
        table(
            f"design: {summary['method']} on {summary['source']}"
            + (f" (dt = {summary['dt']:g} s)" if discrete else " (continuous time)"),
            ["", *states],
            [["K  (u = -K x)", *summary["K"]], ["unit", "V/rad", "V/rad", "V s/rad", "V s/rad"]],
        ),
        poles_table(
            "closed-loop poles"
            + ((" (z-plane, delay states included)" if summary["delay"] else " (z-plane)") if discrete else ""),
            summary,
        ),
        margins_table("margins at the plant input", summary["margins"]),
    ]
    sampled = summary["sampled"]
    if sampled is not None:
        title = f"as run at dt = {sampled['dt']:g} s"
        if sampled["delay"]:
            title += f" with {sampled['delay']} sample(s) of input delay"
        tables.append(poles_table(f"{title}: closed-loop poles", sampled))
        tables.append(margins_table(f"{title}: margins", sampled["margins"]))
    compared = summary.get("compare")
    if compared is not None:
        run = sampled or summary
        tables.append(table(f"beside the controller of {compared['source']} (as state feedback in rip's frame)",
                            ["", "this design", "that controller"],
                            [["K", ", ".join(f"{k:.4g}" for k in summary["K"]), ", ".join(f"{k:.4g}" for k in compared["K"])],
                             ["stable", run["stable"], compared["stable"]],
                             ["spectral radius" if compared["dt"] else "max real part (1/s)",
                              _stability_measure(run), _stability_measure(compared)]]))
        if compared["margins"] is not None:
            tables.append(margins_table(f"{compared['source']}: margins", compared["margins"]))
    tables += [f"note: {note}" for note in summary["notes"]]
    if summary.get("swingup"):
        tables += swingup_tables(summary["swingup"])
    tables.append(f"written: {summary['output']}" + (f", {summary['header']}" if summary["header"] else ""))
    return tables


def _stability_measure(loop: dict) -> float:
    """Largest |z| of a sampled loop's poles, or largest real part of a continuous one's."""
    poles: Any = loop.get("closed_loop_poles", loop.get("poles"))
    return max(math.hypot(re, im) for re, im in poles) if loop["dt"] else max(re for re, _ in poles)


def swingup_tables(swingup: dict) -> list:
    """The swing-up's parameters (``design --swing-up``) and how they were chosen."""
    rows = [[name, value, swingup["units"].get(name, "")] for name, value in swingup["params"].items()]
    rows.append(["energy hanging / upright", f"{swingup['energy_hanging']:.4g} / 0", "rad^2/s^2"])
    return [table("swing-up (energy pumping, then u = -K x inside the catch region)", ["", "value", "unit"], rows)] + [
        f"note: {note}" for note in swingup["notes"]]


def poles_table(title: str, loop: dict):
    discrete = bool(loop["dt"])
    poles: Any = loop.get("closed_loop_poles", loop.get("poles"))
    rows = []
    for i, ((re, im), zeta, wn) in enumerate(zip(poles, loop["damping"], loop["natural_frequency"]), 1):
        row = [f"{i}", re, im]
        if discrete:
            row.append(math.hypot(re, im))
        row += [zeta, "inf" if wn is None else wn]
        rows.append(row)
    columns = ["", "re", "im"] + (["|z|"] if discrete else []) + ["damping", "wn (rad/s)"]
    return table(title, columns, rows)


def margins_table(title: str, m: dict):
    def db(value):
        return "" if value is None else f" ({value:+.3g} dB)"

    upper = "inf" if m["gain_upper"] is None else f"{m['gain_upper']:.4g}"
    gain = f"x{m['gain_lower']:.4g}{db(m['gain_lower_db'])} … x{upper}{db(m['gain_upper_db'])}"
    phase = "none (no gain crossover)" if m["phase_deg"] is None else f"{m['phase_deg']:.4g} deg at {m['phase_frequency']:.4g} rad/s"
    delay = "inf" if m["delay_s"] is None else f"{m['delay_s'] * 1e3:.4g} ms"
    disk_upper = "inf" if m["disk_gain"][1] is None else f"{m['disk_gain'][1]:.4g}"
    disk_db = "" if m["disk_gain_db"] is None else f" (±{m['disk_gain_db']:.3g} dB)"
    return table(
        title,
        ["", "value"],
        [
            ["gain margin (stable gain factors)", gain],
            ["phase margin", phase],
            ["delay margin", delay],
            ["disk margin (disk size)", f"{m['disk']:.4g} at {m['disk_frequency']:.4g} rad/s"],
            ["disk gain margin", f"x{m['disk_gain'][0]:.4g} … x{disk_upper}" + disk_db],
            ["disk phase margin", f"{m['disk_phase_deg']:.4g} deg"],
        ],
    )

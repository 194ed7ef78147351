"""Rendering of the commands' results as tables for a terminal.

Each function takes what a command's core call returned (mostly its ``to_dict()``, the
``--json`` output) and returns rich renderables; nothing here computes a result or
prints. ``cli.py`` imports this module at its top, so Rich, NumPy and the core modules
are imported inside the functions that use them: ``rip --help`` loads none of them.
"""

from __future__ import annotations

import math
from typing import Any, cast

from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ
from rip_cli.core.messages import check_value, clip_path, interval, percent, value_and_limit
from rip_cli.core.validation import finite_or_none


class Fitted:
    """A table that never splits a number: laid out to the screen, else printed vertically.

    ``columns`` are ``(header, justify, number)``. A number column is exactly as wide as
    its widest value (its header wraps at spaces above it); text columns share the rest
    and fold. When the numbers alone leave text no room (at 80 columns when piped), each
    row is printed as lines of ``column: value`` instead: no number is ever broken across
    lines or cut (docs/contract.md, Every command). Cells are markup strings or Text.
    """

    #: Narrowest a text column is squeezed to before the table goes vertical.
    TEXT_MIN = 12
    #: Between two columns: a space, the rule, a space.
    GAP = 3

    def __init__(self, title, columns: list[tuple], rows: list[list]):
        from rich.text import Text

        self.title = title
        self.columns = columns
        self.rows = [[c if isinstance(c, Text) else Text.from_markup(str(c)) for c in row] for row in rows]
        self.headers = [h if isinstance(h, Text) else Text.from_markup(str(h)) for h, _, _ in columns]

    def widths(self, max_width: int) -> list[int] | None:
        """Each column's width for a screen of ``max_width``, or None when the numbers do not fit."""
        def longest_word(text) -> int:
            return max((len(w) for w in text.plain.split()), default=0)

        natural, minimum = [], []
        for i, (_, _, number) in enumerate(self.columns):
            cells = [row[i] for row in self.rows if i < len(row)]
            widest = max((c.cell_len for c in cells), default=0)
            if number:  # its header may wrap at spaces, its values never
                natural.append(max(widest, self.headers[i].cell_len, 1))
                minimum.append(max(widest, longest_word(self.headers[i]), 1))
            else:
                width = max(widest, self.headers[i].cell_len, 1)
                natural.append(width)
                minimum.append(min(width, self.TEXT_MIN))
        gaps = self.GAP * (len(self.columns) - 1)
        if sum(minimum) + gaps > max_width:
            return None
        if sum(natural) + gaps <= max_width:
            return natural
        numbers = [i for i, (_, _, number) in enumerate(self.columns) if number]
        text = [i for i in range(len(self.columns)) if i not in numbers]
        widths = list(natural)
        # Wrap the number columns' headers first, then narrow the widest text; none below its minimum.
        for group in (numbers, text):
            while group and sum(widths) + gaps > max_width:
                i = max(group, key=lambda j: widths[j] - minimum[j])
                if widths[i] <= minimum[i]:
                    break
                widths[i] -= 1
        return widths

    def __rich_console__(self, console, options):
        from rich.table import Table
        from rich.text import Text

        if self.title is not None:
            yield self.title
        widths = self.widths(options.max_width)
        if widths is None:
            heads = [h.plain for h in self.headers]
            for row in self.rows:
                yield Text.assemble(f"{heads[0]}: " if heads[0] else "", row[0], style="bold")
                for head, cell in zip(heads[1:], row[1:]):
                    yield Text.assemble("  ", f"{head}: " if head else "", cell)
            return
        grid = Table(show_edge=False, pad_edge=False)
        for (_, justify, _number), header, width in zip(self.columns, self.headers, widths):
            grid.add_column(header, justify=justify, width=width, overflow="fold", no_wrap=False)
        for row in self.rows:
            grid.add_row(*row)
        yield grid


def table(title, columns: list, rows: list[list[Any]]):
    """A titled table: the title on a line of its own, then the columns (first left-aligned)."""
    from rich.markup import escape
    from rich.text import Text

    def cell(value):
        # Strings are text, not markup: units such as "[V]" print as written. A rich
        # Text (a coloured verdict) passes as it is.
        return value if isinstance(value, Text) else escape(fmt(value))

    specs = []
    for i, column in enumerate(columns):
        # Text (a command line, a path) reads left-aligned and folds onto the next line,
        # never cut; a number is right-aligned and never wrapped (see Fitted).
        text = i == 0 or any(isinstance(row[i], str) and len(row[i]) > 24 for row in rows if i < len(row))
        specs.append((cell(column), "left" if text else "right", not text))
    # The title on a line of its own: as a table title it would wrap to the columns' width.
    title_text = title if isinstance(title, Text) else Text(str(title), style="bold")
    return Fitted(title_text, specs, [[cell(value) for value in row] for row in rows])


def verdict(passed: bool, yes: str = "pass", no: str = "FAIL"):
    from rich.text import Text

    return Text(yes, style="green") if passed else Text(no, style="bold red")


def fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def matrix_table(title: str, matrix, row_names: list[str], col_names: list[str]):
    rows = [[name] + [float(v) for v in matrix[i]] for i, name in enumerate(row_names)]
    return table(title, [""] + col_names, rows)


def identify_tables(result: dict) -> list:
    compare = result.get("compare")
    least_squares = result.get("least_squares")
    columns = ["", "estimate", "std", "rel.", "95% ±"]
    if least_squares is not None:
        columns.insert(1, "least sq.")
    if compare:
        columns += ["nominal", "diff."]
    rows = []
    feedback = result.get("feedback")
    # rho4 is rho4_eff when the alpha-rate gain was folded into it (k3 null), not when estimated apart.
    estimated = feedback is not None and feedback["mode"] == "estimated" and feedback["K"][2] is None
    for name in result["rho"]:
        rho, std = result["rho"][name], result["std"][name]
        low, high = result["ci95"][name]
        rel = std / abs(rho) if rho != 0 else math.inf
        label = "rho4_eff (arm damping incl. feedback)" if estimated and name == "rho4" else name
        row = [label, f"{rho:.6g}", f"{std:.3g}", f"{rel:.2%}", f"{(high - low) / 2:.3g}"]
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
    tables = [table(title, columns, rows)]
    fit = result["fit"]
    tables.append(
        table(
            "least-squares fit",
            ["", "value"],
            [
                ["R² pendulum equation (9-10)", f"{fit['r2_E']:.6f}"],
                ["R² arm equation (9-11)", f"{fit['r2_F']:.6f}"],
                ["cond(G), unit-RMS columns", fit["cond_G"]],
                ["cond(H), unit-RMS columns", fit["cond_H"]],
                ["largest swing from rest (rad, at most π/2)", fit["swing"]],
                ["differentiator", settings_text(fit["differentiator"])],
                ["filter", f"{fit['filter']['name']}, {fit['filter']['cutoff_hz']:g} Hz, order {fit['filter']['order']}"],
                # The least squares' own (the final model's is the rho table's, after a refinement).
                ["consistent", (result.get("least_squares") or result)["consistent"]],
            ]
            + ([["pendulum zero offset (rad)", f"{result['beta_offset']['value']:+.3g} ± "
                 f"{result['beta_offset']['std']:.2g} ({result['beta_offset']['source']}"
                 f"{', corrected' if result['beta_offset'].get('corrected') else ''})"]]
               if result.get("beta_offset") and result["beta_offset"].get("std") is not None else []),
        )
    )
    if feedback is not None:
        tables += feedback_tables(feedback)
    if "refine" in result:
        before, after = result["refine"]["fit_before"], result["refine"]["fit_after"]
        rows = [
            [f"{angle} {kind}", before.get(f"{angle}_{kind}"), after.get(f"{angle}_{kind}")]
            for angle in ("alpha", "beta") for kind in ("rmse", "nrmse")
        ]
        refined = result["refine"]
        rows.append(["verdict", refined["start"], refined["verdict"]])
        if refined["delay_fitted"]:
            total = result.get("delay", {})
            rows.append(["input delay (samples)", "", f"{total.get('samples', refined['delay']):.3f} "
                         f"± {refined['delay_std']:.2g}"])
        if refined["beta_offset_std"] is not None:
            rows.append(["pendulum offset (rad)", "", f"{refined['beta_offset']:.4g} ± {refined['beta_offset_std']:.2g}"])
        if refined["trimmed_windows"]:
            rows.append(["windows left out", "", len(refined["trimmed_windows"])])
        tables.append(table(f"refinement ({refined['windows']} windows of {refined['window_s']:g} s)",
                            ["simulation fit", "before", "after"], rows))
    held = result.get("hold_out")
    if held:
        from rich.text import Text

        tables.append(Text(f"held out (--hold-out {held['rule']}): {len(held['held_out'])} experiment(s) scored, "
                           f"{held['fitted']} fitted"))
    if "validation" in result and result["validation"].get("method") == "closed-loop replay":
        tables.append(replay_table(result["validation"], (compare or {}).get("validation"),
                                   (compare or {}).get("rig")))
    elif "validation" in result:
        val = result["validation"]
        nominal = (compare or {}).get("validation")
        rows = [
            [angle, val.get(f"{angle}_nrmse"), val.get(f"{angle}_nrmse_mean"), val.get(f"{angle}_nrmse_worst"),
             val.get(f"{angle}_rmse")] + ([nominal.get(f"{angle}_rmse")] if nominal else [])
            for angle in ("alpha", "beta")
        ]
        columns = ["angle", "NRMSE", "mean", "worst window", "RMSE (rad)"]
        if nominal:
            columns.append(f"RMSE {cast(dict, compare)['rig']} (rad)")
        tables.append(table(f"validation ({val['windows']} windows of {val['window_s']:g} s)", columns, rows))
    return tables


def replay_table(val: dict, nominal: dict | None = None, nominal_name: str | None = None):
    """Closed-loop replay fit (docs/contract.md, "Closed-loop validation"), the nominal's beside it.

    Each model's diverged windows are counted in the title; a fit far below 0 % is noted.
    """
    from rich.console import Group

    columns = ["angle", "fit %", "RMSE (rad)"] + ([f"fit % {nominal_name}"] if nominal else [])
    rows = [[angle, _pct_text(val.get(f"{angle}_fit")), val.get(f"{angle}_rmse")]
            + ([_pct_text(nominal.get(f"{angle}_fit"))] if nominal else []) for angle in ("alpha", "beta")]
    diverged = f"{val['diverged_windows']} diverged"
    if nominal:
        diverged = f"model: {diverged}; {nominal_name}: {nominal.get('diverged_windows', 0)} diverged"
    title = (f"closed-loop validation ({val['windows']} windows of {val['window_s']:g} s from t = "
             f"{val['start_s']:g} s; {diverged})")
    out = [table(title, columns, rows)]
    for name, scores in (("the model", val), (nominal_name, nominal or {})):
        worst = min((v for v in (scores.get("alpha_fit"), scores.get("beta_fit")) if v is not None), default=None)
        radius = scores.get("loop_spectral_radius")
        if radius is not None and radius >= 1.0:
            out.append(f"note: the controller's loop on {name} is unstable: spectral radius {radius:.6g} of its "
                       "sampled linear loop about the upright (the controller's filter and delay included), so "
                       "its replay runs away from the logged motion")
        elif worst is not None and worst < -100.0:
            stable = ("" if radius is None else f" its loop is stable (spectral radius {radius:.6g} of the sampled "
                      "linear loop about the upright), so the model drifts from the logged motion rather than "
                      "running away;")
            out.append(f"note: {name}'s replay fit {worst:.0f} % is far below 0 % (predicting the mean):{stable} "
                       "it predicts these logs worse than their mean")
    return Group(*out) if len(out) > 1 else out[0]


def _pct_text(value) -> str:
    return "diverged" if value is None else f"{value:.1f}"


def feedback_tables(feedback: dict, title: str | None = None) -> list:
    """The inner loop of an identification: gains, offset, and what is not identifiable."""
    std = feedback.get("std", {})
    rows = []
    for j, name in enumerate(("k1", "k2", "k3", "k4")):
        if feedback["mode"] == "estimated" and feedback["K"][j] is None:
            rows.append([name, "0 (convention)", "not identifiable"])
        else:
            rows.append([name, f"{feedback['K'][j]:.6g}", f"± {std[name]:.2g}" if name in std else "known"])
    rows.append(["v0 (V)", f"{feedback['v0']:.4g}", f"± {std['v0']:.2g}" if "v0" in std else "known"])
    rows.append(["reference", feedback["about"], "v_applied = v - K (x - x_ref) - v0"])
    cutoff_std = feedback.get("velocity_cutoff_std_hz")
    rows.append(["velocity filter (Hz)", f"{feedback['velocity_cutoff_hz']:g}",
                 "filtered differences" if cutoff_std is None else f"± {cutoff_std:.2g} (pole {feedback['pole']:.6g})"])
    if feedback.get("v_max") is not None:
        rows.append(["amplifier clamp (V)", f"±{feedback['v_max']:g}", ""])
    out = [table(title or f"inner loop ({feedback['mode']} feedback on the motor)", ["", "value", "note"], rows)]
    if feedback.get("arbitrary"):
        out.append(f"note: {feedback['arbitrary']}")
    return out


def settings_text(settings) -> str:
    items = settings if isinstance(settings, list) else [settings]
    return "; ".join(", ".join(f"{k} {v}" if k != "name" else str(v) for k, v in item.items()) for item in items)


def complex_rows(values, discrete: bool = False) -> list[list[Any]]:
    rows = []
    for i, (re, im) in enumerate(values, 1):
        row = [f"{i}", re, im]
        if discrete:
            row.append(math.hypot(re, im))
        rows.append(row)
    return rows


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


def json_array(value):
    import numpy as np

    if value.dtype.kind == "U":
        return value.tolist()
    if value.dtype.kind == "c":
        return json_array(np.stack([value.real, value.imag], axis=-1))
    if value.dtype.kind == "b":
        return value.tolist()
    as_float = value.astype(float)
    if np.all(np.isfinite(as_float)):
        return value.tolist()
    return nan_to_none(as_float.tolist())  # JSON has no NaN or infinity


def nan_to_none(value):
    if isinstance(value, list):
        return [nan_to_none(v) for v in value]

    return finite_or_none(value)


def checks_table(title: str, rows: list[list[str]]):
    """verify's checks (check, value, limit, result, what; markup strings): numbers never wrapped."""
    from rich.text import Text

    columns = [("check", "left", False), ("value", "right", True), ("limit", "right", True),
               ("result", "center", True), ("what", "left", False)]
    return Fitted(Text.from_markup(title), columns, rows)


def _check_rows(checks: list[dict]) -> list[list[str]]:
    """The rows of a checks table (verify's and the swing-up's): name, value and limit with their
    units and the digits that tell them apart, the verdict, what is checked."""
    from rich.markup import escape

    symbols = {"<=": "≤", "<": "<", ">=": "≥"}
    rows = []
    for check in checks:
        value, limit = value_and_limit(check["value"], check["limit"], check["unit"])
        rows.append([escape(check["name"]), value, f"{symbols[check['comparison']]} {limit}",
                     "[green]pass[/]" if check["passed"] else "[red]FAIL[/]", escape(check["description"])])
    return rows


def verify_tables(summary: dict) -> list:
    """The tables of ``rip verify``, from its JSON summary."""
    num = check_value
    from rich.markup import escape

    overall = "[green]PASSED[/]" if summary["passed"] else "[red]FAILED[/]"
    plant = summary["plant"]
    name = escape(plant.get("model") or plant["rig"])
    rows = _check_rows(summary["checks"])
    loop = summary["loop"]
    tables = [checks_table(
        f"verify: {name} at {loop['sample_time']:g} s, delay {loop['delay']}, "
        f"v_max {num(loop['v_max'], 'V')}, {loop['duration']:g} s runs: {overall}", rows)]
    tables.append(table(
        "nominal runs (x0 = alpha, beta, rates)",
        ["x0", "max |beta| [rad]", "settled [rad]", "max |alpha| [rad]", "clamped", "t_settle [s]", "result"],
        [
            [
                ",".join(f"{v:g}" for v in run["x0"]), num(run["max_abs_beta"]),
                num(run["settled_beta"]), num(run["max_abs_alpha"]),
                num(run["saturation_fraction"], "fraction"), num(run["settling_time"]),
                verdict(run["passed"], no="FAIL (diverged)" if run["diverged"] else "FAIL"),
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
        tables.append(table(
            f"Monte Carlo: {mc['plants']} plants ({what}), {mc['runs']} runs, seed {mc['seed']}",
            ["", "value"],
            [
                ["success rate", f"{percent(mc['success_rate'])} ({mc['passed_plants']} of {mc['plants']}; "
                 f"{mc['confidence']:.0%} interval {interval(*mc['success_interval'])})"],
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
        tables.append(table(
            "region of attraction (from rest, either side)", ["", "value"],
            [
                ["largest tilt caught", f"{at_least}{found['max_tilt']:.4g} rad ({found['max_tilt_deg']:.1f}°)"],
                ["resolution", f"{found['resolution']:.2g} rad"],
                ["runs", found["runs"]],
            ],
        ))
    return tables


def simulate_tables(summary: dict, rig_name: str) -> list:
    """The table of ``rip simulate``, from its JSON summary."""
    return [
        table(
            f"simulate: {rig_name} ({summary['excitation']})",
            ["", "value"],
            [
                ["duration (s)", summary["duration"]],
                ["samples", summary["samples"]],
                ["sample time (s)", summary["sample_time"]],
                ["alpha range (rad)", f"{summary['alpha_range'][0]:.4g} … {summary['alpha_range'][1]:.4g}"],
                ["beta range (rad)", f"{summary['beta_range'][0]:.4g} … {summary['beta_range'][1]:.4g}"],
                ["v range (V)", f"{summary['v_range'][0]:.4g} … {summary['v_range'][1]:.4g}"],
                ["saturated (s)", f"{summary['saturation_time']:.4g} ({summary['saturation_fraction']:.1%})"],
                ["initial state", ", ".join(f"{value:.4g}" for value in summary["x0"])],
                *([["mode switches (t s: mode)", ", ".join(f"{t:.3g}: {m}" for t, m in summary["mode_switches"])
                    or "none"], ["final mode (since s)", f"{summary['final_mode']} ({summary['final_mode_since']:.4g})"]]
                  if "modes" in summary else []),
            ]
            + ([["plant", f"identified model {summary['model']}"]] if summary.get("model") else [])
            + ([["hidden feedback", f"K = {summary['hidden_feedback']['K']} about {summary['hidden_feedback']['about']}"
                 f", v0 = {summary['hidden_feedback']['v0']:g} V (not logged)"]] if summary.get("hidden_feedback") else [])
            + ([["Coulomb friction (N m)", summary["coulomb_nm"]]] if summary.get("coulomb_nm") else [])
            + ([["dropped samples", "; ".join(f"{d['lost']} before row {d['at_sample'] + 2}" for d in summary["dropouts"])]]
               if summary.get("dropouts") else [])
            + [["written", summary["output"]]],
        )
    ]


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
def sweep_tables(summary: dict, min_success: float) -> list:
    """The ranking of ``rip sweep``, best first, from its JSON summary."""
    rows = sorted((row for row in summary["rows"] if row["rank"] is not None), key=lambda row: row["rank"])

    def g(value):
        return "K given" if value is None else f"{value:.3g}"

    out = table(
        f"sweep: {summary['designs']} designs × {summary['monte_carlo']} plants (seed {summary['seed']}), "
        f"most robust first; * = Pareto front",
        ["rank", "#", "q1", "q2", "q3", "q4", "r", "success", "95 % [%]", "t_settle [s]", "Pareto"],
        [
            [
                row["rank"], row["design"], *(g(row[k]) for k in ("q1", "q2", "q3", "q4", "r")),
                percent(row['success_rate']) + ("" if row["success_rate"] >= min_success else " low"),
                interval(row['success_lo'], row['success_hi']).replace("%", "").replace(" … ", "–"),
                f"{row['settling_time']:.3g}",
                "*" if row["pareto"] else "",
            ]
            for row in rows[:20]
        ],
    )
    tables = [out, "#: the design's number (from 1, its row in the table written); t_settle: the nominal runs' "
                   "largest settling time (lower is faster)"]
    failed = [row for row in summary["rows"] if row["error"] is not None]
    if failed:
        tables.append(f"{len(failed)} design(s) refused: " + "; ".join(f"#{row['design']}: {row['error']}" for row in failed[:3]))
    if len(rows) > 20:
        tables.append(f"… {len(rows) - 20} more in {summary['output']}")
    tables.append(f"written: {summary['output']}")
    return tables


def swingup_verify_tables(summary: dict) -> list:
    """The tables of ``rip verify --x0 hanging``, from its JSON summary."""
    from rich.markup import escape

    num = check_value
    overall = "[green]PASSED[/]" if summary["passed"] else "[red]FAILED[/]"
    plant = summary["plant"]
    loop = summary["loop"]
    rows = _check_rows(summary["checks"])
    tables = [checks_table(
        f"verify swing-up from hanging: {escape(plant.get('model') or plant['rig'])} at "
        f"{loop['sample_time']:g} s, delay {loop['delay']}, v_max {num(loop['v_max'], 'V')}, "
        f"{loop['duration']:g} s runs: {overall}", rows)]
    tables += [f"why {check['name']} failed: {check['why']}" for check in summary["checks"]
               if not check["passed"] and check.get("why")]
    tables.append(table(
        "nominal runs (x0 = alpha, beta, rates)",
        ["x0", "caught at [s]", "catches", "max |beta| after [rad]", "max |alpha| [rad]", "clamped", "result"],
        [
            [",".join(f"{v:.4g}" for v in run["x0"]), num(run["catch_time"]), run["attempts"],
             num(run["max_beta_after"]), num(run["max_abs_alpha"]), num(run["saturation"], "fraction"),
             verdict(run["passed"])]
            for run in summary["nominal"]
        ],
    ))
    region = summary["catch_region"]
    tables.append(table(
        "catch region (the balance loop alone, from its edge)", ["", "value"],
        [
            ["|beta| below", f"{region['catch_angle']:.4g} rad"],
            ["energy between", f"{-region['catch_energy_below']:.4g} … {region['catch_energy']:.4g} rad²/s²"],
            ["|alpha_dot| below", f"{region['catch_rate']:.4g} rad/s"],
            ["arm predicted within", f"{region['catch_arm']:.4g} rad over the next {region['catch_horizon']:.3g} s"],
            ["edge states held", f"{region['held']} of {region['states']}"],
            ["worst |alpha| from the edge", f"{num(region['worst_max_abs_alpha'])} rad"],
        ],
    ))
    mc = summary["monte_carlo"]
    if mc is not None:
        what = f"parameters scaled within ±{mc['spread']:g}" if mc["source"] == "physical" else "rho from rho_cov"
        low, high = mc["success_interval"]
        times = mc["catch_time"]
        pct = times["percentiles"]
        failures = ", ".join(f"{k} {v}" for k, v in mc["failures"].items() if v) or "none"
        rows = [
            ["success rate", f"{percent(mc['success_rate'])} ({mc['passed_plants']} of {mc['plants']}), "
                             f"95% CI {interval(low, high)}"],
            ["plants failing, by check", failures],
            ["catch time 5/50/95 %, max", (f"{pct['5']:.3g} / {pct['50']:.3g} / {pct['95']:.3g} s, {times['max']:.3g} s"
                                          if pct else "never caught")],
            ["catches per run (0, 1, 2, …)", ", ".join(str(c) for c in mc["attempts"])],
        ]
        for w in mc["worst"]:
            rows.append([f"worst plant #{w['plant']}",
                         f"{'passes' if w['passed'] else 'fails'} {w['check']}: caught at {num(w['catch_time'])} s, "
                         f"max |alpha| {num(w['max_abs_alpha'])} rad, {w['attempts']} catch(es)"])
        tables.append(table(f"Monte Carlo from near hanging: {mc['plants']} plants ({what}), seed {mc['seed']}",
                            ["", "value"], rows))
    return tables

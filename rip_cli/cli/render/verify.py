"""``rip verify``'s and ``rip sweep``'s tables: the checks, the Monte Carlo, the swing-up, the ranking."""

from __future__ import annotations

from rip_cli.cli.render.tables import check_rows, checks_table, table, verdict
from rip_cli.core.messages import check_value, interval, percent


def verify_tables(summary: dict) -> list:
    """The tables of ``rip verify``, from its JSON summary."""
    num = check_value
    from rich.markup import escape

    overall = "[green]PASSED[/]" if summary["passed"] else "[red]FAILED[/]"
    plant = summary["plant"]
    name = escape(plant.get("model") or plant["rig"])
    rows = check_rows(summary["checks"])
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


def swingup_verify_tables(summary: dict) -> list:
    """The tables of ``rip verify --x0 hanging``, from its JSON summary."""
    from rich.markup import escape

    num = check_value
    overall = "[green]PASSED[/]" if summary["passed"] else "[red]FAILED[/]"
    plant = summary["plant"]
    loop = summary["loop"]
    rows = check_rows(summary["checks"])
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

"""``rip identify``'s tables: rho with its spread, the fit, the inner loop, refinement, validation."""

from __future__ import annotations

import math
from typing import cast

from rip_cli.cli.render.tables import settings_text, table


def identify_tables(result: dict) -> list:
    """The tables of ``rip identify``: rho, the least-squares fit, then what the run added."""
    compare = result.get("compare")
    feedback = result.get("feedback")
    tables = [_rho_table(result), _fit_table(result)]
    if feedback is not None:
        tables += feedback_tables(feedback)
    if "refine" in result:
        tables.append(_refine_table(result))
    held = result.get("hold_out")
    if held:
        from rich.text import Text

        tables.append(Text(f"held out (--hold-out {held['rule']}): {len(held['held_out'])} experiment(s) scored, "
                           f"{held['fitted']} fitted"))
    if "validation" in result and result["validation"].get("method") == "closed-loop replay":
        tables.append(replay_table(result["validation"], (compare or {}).get("validation"),
                                   (compare or {}).get("rig")))
    elif "validation" in result:
        tables.append(_validation_table(result["validation"], compare))
    return tables


def _rho_table(result: dict):
    """rho with its spread, the least squares' beside a refinement, the compared rig's nominal."""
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
    return table(title, columns, rows)


def _fit_table(result: dict):
    """The least squares' fit: R², conditioning, the swing, the differentiator and filter."""
    fit = result["fit"]
    rows = [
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
    offset = result.get("beta_offset")
    if offset and offset.get("std") is not None:
        rows.append(["pendulum zero offset (rad)", f"{offset['value']:+.3g} ± {offset['std']:.2g} ({offset['source']}"
                     f"{', corrected' if offset.get('corrected') else ''})"])
    return table("least-squares fit", ["", "value"], rows)


def _refine_table(result: dict):
    """The refinement: the simulation fit before and after, and what it estimated beside rho."""
    refined = result["refine"]
    before, after = refined["fit_before"], refined["fit_after"]
    rows = [
        [f"{angle} {kind}", before.get(f"{angle}_{kind}"), after.get(f"{angle}_{kind}")]
        for angle in ("alpha", "beta") for kind in ("rmse", "nrmse")
    ]
    rows.append(["verdict", refined["start"], refined["verdict"]])
    if refined["delay_fitted"]:
        total = result.get("delay", {})
        rows.append(["input delay (samples)", "", f"{total.get('samples', refined['delay']):.3f} "
                     f"± {refined['delay_std']:.2g}"])
    if refined["beta_offset_std"] is not None:
        rows.append(["pendulum offset (rad)", "", f"{refined['beta_offset']:.4g} ± {refined['beta_offset_std']:.2g}"])
    if refined["trimmed_windows"]:
        rows.append(["windows left out", "", len(refined["trimmed_windows"])])
    return table(f"refinement ({refined['windows']} windows of {refined['window_s']:g} s)",
                 ["simulation fit", "before", "after"], rows)


def _validation_table(val: dict, compare: dict | None):
    """Open-loop validation: each angle's prediction error over the windows, the nominal's beside it."""
    nominal = (compare or {}).get("validation")
    rows = [
        [angle, val.get(f"{angle}_nrmse"), val.get(f"{angle}_nrmse_mean"), val.get(f"{angle}_nrmse_worst"),
         val.get(f"{angle}_rmse")] + ([nominal.get(f"{angle}_rmse")] if nominal else [])
        for angle in ("alpha", "beta")
    ]
    columns = ["angle", "NRMSE", "mean", "worst window", "RMSE (rad)"]
    if nominal:
        columns.append(f"RMSE {cast(dict, compare)['rig']} (rad)")
    return table(f"validation ({val['windows']} windows of {val['window_s']:g} s)", columns, rows)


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

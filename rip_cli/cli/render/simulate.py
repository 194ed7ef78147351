"""``rip simulate``'s table: what the run did."""

from __future__ import annotations

from rip_cli.cli.render.tables import table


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

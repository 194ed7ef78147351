"""``verify``'s answer as the report gives it: its JSON report read and checked, or a run here.

With ``--verify verify.json`` the checks, Monte Carlo, limits, loop and initial states are
the file's; its nominal runs are re-run here only for the pictures and held to its numbers,
and its pass/fail is re-derived from each check's value, limit and comparison, never
believed (docs/contract.md, rip report). Without it, verify runs here with the report's
settings. Each check's margin (:func:`margin`) is what the page and its JSON report.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import cast

import numpy as np

from rip_cli.artefacts.gains import GainsArtefact
from rip_cli.core.errors import InputError
from rip_cli.core.messages import clip
from rip_cli.plant.model import RHO_NAMES
from rip_cli.verify.balance import Verification, verify_gains
from rip_cli.verify.batches import Limits
from rip_cli.verify.engine import make_check
from rip_cli.verify.montecarlo import clopper_pearson
from rip_cli.verify.runs import BalanceOptions, LoopOptions

COMPARISON_SYMBOLS = {"<=": "≤", "<": "<", ">=": "≥"}


#: Headed the checks' column of the margin (:func:`margin`); the report's words for it.
MARGIN_HEADER = "margin (room left to the limit; below 0 fails)"


def margin(check: dict) -> float | None:
    """How far a check is from failing, as a share of the room its limit leaves: > 0 passes.

    An upper bound (``<=``, ``<``) leaves the room from 0 to the limit: ``(limit - value) /
    limit``. A lower bound on a fraction (the Monte Carlo's share of plants, ``>=``)
    leaves the room from the limit up to all of them: ``(value - limit) / (1 - limit)``;
    on anything else (the region's tilt) ``(value - limit) / limit``. So 1 of 1 plants
    against 0.95 is 100 % (no plant more could pass), 0.1 rad against <= 0.2 is 50 %. The
    sampled loop's spectral radius has none (``None``): any fast-sampled loop sits near
    |z| = 1, so its room says nothing; the design's gain, phase, delay and disk margins do.
    """
    value, limit = check.get("value"), check.get("limit")
    if check.get("name") == "discrete_stability":
        return None
    if value is None or limit is None or not (math.isfinite(value) and math.isfinite(limit)):
        return -math.inf if not check.get("passed") else None
    if check["comparison"] in ("<=", "<"):
        return (limit - value) / limit if limit else (0.0 if value <= limit else -math.inf)
    room = (1.0 - limit) if check.get("unit") == "fraction" and limit < 1 else abs(limit)
    return (value - limit) / room if room else (0.0 if value >= limit else -math.inf)


def margin_text(check: dict) -> str:
    m = margin(check)
    if m is None:
        return "— (see the design's margins)" if check.get("name") == "discrete_stability" else "—"
    if m == -math.inf:
        return "none: over the limit"
    return f"{100 * m:+.1f} %" if abs(m) < 0.01 else f"{100 * m:+.0f} %"  # a small margin keeps its sign


def limit_used(check: dict) -> float | None:
    """How much of its limit a check uses (< 1 passes for <=; > 1 is a failure)."""
    value, limit = check.get("value"), check.get("limit")
    if value is None or limit is None:
        return math.inf
    if check["comparison"] in ("<=", "<"):
        return value / limit if limit else math.inf
    return limit / value if value > 0 else math.inf


@dataclass
class Checked:
    """``verify``'s answer as the report gives it: from its JSON report or run here.

    ``result`` is a :class:`~rip_cli.verify.balance.Verification` of the nominal runs (for the
    pictures: their traces are stored nowhere); ``checks``, ``monte_carlo``, ``limits``,
    ``loop`` (sample time, delay, v_max, velocity cut-off, encoder counts) and ``x0``
    (the nominal runs' initial states, (n, 4)) are what is reported, in
    ``Verification.to_dict`` form: the file's with ``--verify``, else the run's.
    """

    result: Verification
    checks: list[dict]
    monte_carlo: dict | None
    limits: dict
    loop: dict
    x0: np.ndarray
    warnings: list[str]
    mismatches: list[str]
    source: str
    checks_passed: bool
    #: The ``--verify`` file read, or None when verify ran here.
    report_path: str | None = None

    @property
    def verdict(self) -> str:
        """``mismatch`` (never PASSED), ``failed`` or ``passed``."""
        if self.mismatches:
            return "mismatch"
        return "passed" if self.checks_passed else "failed"

    @property
    def headline(self) -> tuple[str, str]:
        """CSS class and words of the verdict."""
        if self.verdict == "mismatch":
            return "fail", "NOT VERIFIED: the artefacts do not belong together"
        if self.verdict == "failed":
            return "fail", "FAILED"
        if not self.monte_carlo:
            return "caution", "PASSED on the nominal plant only (no Monte Carlo)"
        return "pass", "PASSED"

    @property
    def success_interval(self) -> tuple[float, float] | None:
        """95 % exact (Clopper-Pearson) interval of the Monte Carlo success rate, as verify gives it."""
        mc = self.monte_carlo
        if not mc:
            return None
        return cast(tuple[float, float],
                    tuple(mc.get("success_interval") or clopper_pearson(int(mc["passed_plants"]), int(mc["plants"]))))

    def closest(self) -> dict | None:
        """The trajectory check (or region) that came closest to its limit.

        The sampled loop's radius sits near 1 for any fast-sampled loop (the margins say
        more) and the Monte Carlo has its own interval: neither is a run's headroom.
        """
        runs = [c for c in self.checks if c["name"] not in ("monte_carlo_success", "discrete_stability")]
        return min(runs, key=lambda c: cast(float, math.inf if margin(c) is None else margin(c))) if runs else None


def check_chain(gains: GainsArtefact, rig, model, verify_report: dict | None, verify_report_path: str,
                run: BalanceOptions | None = None, progress=None) -> Checked:
    """Take ``verify``'s JSON report (re-running its nominal runs, held to its numbers) or run verify.

    ``run``: verify's run here, without ``verify_report`` (default: verify's own); with one,
    the run is the report's (:func:`_run_of`). ``progress(done, total)``, optional, follows
    verify's runs.
    """
    if verify_report is None:
        run = BalanceOptions() if run is None else run
        result = verify_gains(gains, rig, model, run, progress)
        report = result.to_dict()
        plants = run.loop.monte_carlo
        return Checked(result, report["checks"], report["monte_carlo"], report["limits"], report["loop"],
                       np.array([r["x0"] for r in report["nominal"]], dtype=float), list(report["warnings"]),
                       list(report["mismatches"]),
                       f"run here with {plants} Monte Carlo plants" if plants else "run here, without Monte Carlo",
                       bool(report["passed"]))
    rerun_of = _run_of(verify_report, verify_report_path)
    result = verify_gains(gains, rig, model, rerun_of, progress)
    rerun = result.to_dict()
    problems = _json_mismatches(verify_report, rerun, gains.K, verify_report_path)
    derived, forged = _rederived(verify_report, verify_report_path)
    problems += forged
    return Checked(
        result, verify_report["checks"], verify_report.get("monte_carlo"), verify_report["limits"],
        {**rerun["loop"], **verify_report["loop"]}, np.asarray(rerun_of.x0, dtype=float),
        list(dict.fromkeys([*verify_report.get("warnings", []), *rerun["warnings"], *problems])),
        list(dict.fromkeys([*verify_report.get("mismatches", []), *rerun["mismatches"], *problems])),
        f"from {verify_report_path}, its nominal runs re-run here for the pictures",
        derived, str(verify_report_path),
    )


def _run_of(summary: dict, where: str) -> BalanceOptions:
    """The run of a verify JSON report (its nominal runs, no Monte Carlo), as :func:`verify_gains` takes it.

    A loop, limits or initial states that are not a verify report's are refused naming the
    file; the values are then checked by their option specs, as a run of verify checks them.
    """
    try:
        loop, limits = summary["loop"], dict(summary["limits"])
        x0 = np.array([run["x0"] for run in summary["nominal"]], dtype=float)
        duration, velocity_cutoff = float(loop["duration"]), float(loop["velocity_cutoff"])
        checked_limits = Limits(**limits)
        substeps, quantized, noise_std = int(loop["substeps"]), bool(loop["quantized"]), float(loop["noise_std"])
        seed = int(loop.get("seed", 0))
    except (KeyError, TypeError, ValueError):
        raise InputError(f"--verify {where}: its loop, limits or initial states are not those of "
                         "a rip verify report; write it again with rip verify --report") from None
    return BalanceOptions(x0=x0, duration=duration, limits=checked_limits, loop=LoopOptions(
        velocity_cutoff=velocity_cutoff, substeps=substeps, quantized=quantized, noise_std=noise_std, seed=seed))


def _json_mismatches(saved: dict, rerun: dict, K: np.ndarray, where: str) -> list[str]:
    """Where a verify JSON report is not a report of these gains on this rig and model."""
    out = []
    saved_K = np.asarray(saved.get("K", []), dtype=float)
    if saved_K.shape != (4,) or not np.allclose(saved_K, K.ravel(), rtol=1e-12, atol=0):
        out.append(f"{where} checked the gains K = {saved.get('K')}, not these gains K = {K.ravel().tolist()}")
    rho_saved = np.array([saved.get("rho", {}).get(name, np.nan) for name in RHO_NAMES], dtype=float)
    rho_now = np.array([rerun["rho"][name] for name in RHO_NAMES])
    if not np.allclose(rho_saved, rho_now, rtol=1e-12, atol=0):
        out.append(f"{where} checked another plant (rho differs from the "
                   f"{'model' if rerun['plant']['kind'] == 'identified' else 'rig'} given here)")
    for key in ("sample_time", "delay", "v_max", "alpha_cpr", "beta_cpr"):
        if saved["loop"].get(key) != rerun["loop"].get(key):
            out.append(f"{where} ran with {key} = {saved['loop'].get(key)}, but the rig here has {rerun['loop'].get(key)}")
    if not out:
        # Same gains, plant and loop: the nominal runs must come out the same again.
        for a, b in zip(saved["checks"], rerun["checks"]):
            if a["name"] == b["name"] and a["value"] is not None and b["value"] is not None and not math.isclose(
                    a["value"], b["value"], rel_tol=1e-6, abs_tol=1e-12):
                out.append(f"{where}: check '{a['name']}' was {a['value']:.6g} there but {b['value']:.6g} when "
                           "re-run on these artefacts")
    return out


def _rederived(report: dict, where: str) -> tuple[bool, list[str]]:
    """Pass/fail of a verify JSON re-derived from each check's value, limit and comparison.

    Returns whether every check passes by its own numbers, and where the file's flags say
    otherwise (a ``passed`` edited to true, ``"yes"``, NaN; a Monte Carlo whose counts and
    rate disagree): such a file is NOT VERIFIED, whatever it claims (docs/contract.md,
    rip report).
    """
    problems, verdicts = [], []
    for check in report["checks"]:
        value, limit = check["value"], check["limit"]
        # No value (JSON's null for a non-finite one): nothing to pass on.
        passes = value is not None and make_check(check["name"], value, limit, check["comparison"], "", "").passed
        verdicts.append(passes)
        if check.get("passed") is not passes:
            problems.append(f"{where}: check '{check['name'][:40]}' says passed = {clip(check.get('passed'), 20)}, "
                            f"but its value {value} against {check['comparison']} {limit:g} "
                            f"{'passes' if passes else 'fails'}")
    if report["passed"] is not all(verdicts):
        problems.append(f"{where}: says passed = {clip(report['passed'], 20)}, but its checks "
                        f"{'pass' if all(verdicts) else 'do not all pass'} by their own values")
    mc = report.get("monte_carlo")
    if mc:
        rate = mc["passed_plants"] / mc["plants"] if mc["plants"] > 0 else math.nan
        if not math.isclose(rate, mc["success_rate"], rel_tol=1e-9, abs_tol=1e-12):
            problems.append(f"{where}: its Monte Carlo says {mc['passed_plants']:g} of {mc['plants']:g} plants "
                            f"passed but a success rate of {mc['success_rate']:g}")
        for check in report["checks"]:
            if check["name"] == "monte_carlo_success" and check["value"] is not None and not math.isclose(
                    check["value"], mc["success_rate"], rel_tol=1e-9, abs_tol=1e-12):
                problems.append(f"{where}: check 'monte_carlo_success' is {check['value']:g} but its Monte Carlo's "
                                f"success rate is {mc['success_rate']:g}")
    return all(verdicts) and not problems, problems


def load_verify_report(path, data: bytes) -> dict:
    """A ``rip verify --report`` JSON object, or an InputError naming the file and what is wrong."""
    try:
        report = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError):
        raise InputError(f"--verify {path}: not a JSON file (expected the output of rip verify --report)") from None
    required = ("passed", "checks", "K", "rho", "loop", "limits", "nominal")
    if not isinstance(report, dict) or any(key not in report for key in required):
        raise InputError(f"--verify {path}: not a rip verify report (expected the keys {', '.join(required)})")
    if not _well_formed(report):
        raise InputError(f"--verify {path}: a rip verify report with missing or malformed entries; "
                         "write it again with rip verify --report")
    return report


def _well_formed(report: dict) -> bool:
    """Every entry the report reads has the type ``rip verify`` writes."""
    def number(value, none_ok: bool = False) -> bool:
        return (value is None and none_ok) or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                               and math.isfinite(value))

    loop, checks, nominal, mc = report["loop"], report["checks"], report["nominal"], report.get("monte_carlo")
    if not (isinstance(checks, list) and isinstance(nominal, list) and nominal and isinstance(loop, dict)
            and isinstance(report["limits"], dict) and isinstance(report["rho"], dict)):
        return False
    if not (isinstance(report["K"], list) and len(report["K"]) == 4 and all(number(k) for k in report["K"])
            and all(number(report["rho"].get(name)) for name in RHO_NAMES)):
        return False
    if not all(isinstance(report.get(key, []), list) and all(isinstance(m, str) for m in report.get(key, []))
               for key in ("warnings", "mismatches")):
        return False
    # A check's ``passed`` may hold anything: it is re-derived (_rederived), not believed.
    if not all(isinstance(c, dict) and isinstance(c.get("name"), str)
               and c.get("comparison") in COMPARISON_SYMBOLS and number(c.get("value"), none_ok=True) and number(c.get("limit"))
               and isinstance(c.get("description", ""), str) for c in checks):
        return False
    if not all(isinstance(run, dict) and isinstance(run.get("x0"), list) and len(run["x0"]) == 4 for run in nominal):
        return False
    if any(key not in loop for key in ("duration", "velocity_cutoff", "substeps", "quantized", "noise_std",
                                       "sample_time")):
        return False
    # The page reads the loop from the file (docs/contract.md, rip report): what it shows has a number.
    if not (number(loop["sample_time"]) and number(loop["velocity_cutoff"])
            and all(number(loop[key], none_ok=True) for key in ("delay", "v_max", "alpha_cpr", "beta_cpr")
                    if key in loop)):
        return False
    if mc is None:
        return True
    if not (isinstance(mc, dict) and all(number(mc.get(key)) for key in ("plants", "passed_plants", "success_rate"))
            and isinstance(mc.get("worst"), dict)):
        return False
    cases = mc.get("worst_cases", [])
    return isinstance(cases, list) and all(
        isinstance(w, dict) and isinstance(w.get("values"), dict) and isinstance(w.get("x0", []), list)
        and all(number(v, none_ok=True) for v in w["values"].values()) for w in [mc["worst"], *cases])

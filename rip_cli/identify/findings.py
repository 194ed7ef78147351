"""What the model's own validation decides (docs/contract.md, "rip identify", "The validation decides").

A model scored on held-out logs (``--validate`` or ``--hold-out``) is judged by that score:
a fit below the ``--compare`` rig's on the same windows, a fit below 0 % (worse than the
held-out angle's mean), a refinement that predicts the held-out windows worse than its own
start, and a refinement that did not converge are *findings*. Each is a warning (so
``--strict`` exits 1 and writes nothing) and a key of the ``findings`` object of
``--json``. The percentages are the ones the validation table prints: a closed-loop replay's
``fit %``, and for an open-loop prediction ``100 (1 - NRMSE)`` of the NRMSE column.
"""

from __future__ import annotations

import math

import numpy as np

ANGLES = ("alpha", "beta")
#: How far [points of fit %] a model may trail a baseline on the same held-out windows before
#: it is a finding: what a log's noise moves a fit by (an encoder count moves none by more,
#: docs/contract.md, "The validation decides"). A model fitted to logs of the compared rig
#: itself trails that rig, the truth there, by less; a wrong model by tens of points.
MARGIN = 1.0


def fit_percent(validation) -> np.ndarray:
    """The fit [%] of each angle (2,) of a validation, higher is better (``-inf``: diverged).

    A closed-loop replay (:class:`rip_cli.identify.replay.ReplayFit`) gives its own; an
    open-loop prediction (:class:`rip_cli.identify.prediction.Validation`) ``100 (1 - NRMSE)``
    of its pooled NRMSE.
    """
    if getattr(validation, "method", None) == "closed-loop replay":
        fit = np.asarray(validation.fit, dtype=float)
    else:
        fit = 100.0 * (1.0 - np.asarray(validation.pooled_nrmse, dtype=float))
    return np.where(np.isfinite(fit), fit, -np.inf)


def _figures(validation, error: str = "nrmse") -> dict:
    """Each angle's figure as the validation table prints it: a replay's ``fit %``; an
    open-loop prediction's ``NRMSE`` (``error="nrmse"``) or ``RMSE`` [rad] (``"rmse"``, the
    column the compared rig has beside it)."""
    fit = fit_percent(validation)
    if getattr(validation, "method", None) == "closed-loop replay":
        return {a: (f"fit {f:.1f} %" if math.isfinite(f) else "diverged") for a, f in zip(ANGLES, fit)}
    if error == "rmse":
        rmse = np.asarray(validation.pooled_rmse, dtype=float)
        return {a: (f"RMSE {r:.3g} rad" if math.isfinite(r) else "diverged") for a, r in zip(ANGLES, rmse)}
    nrmse = np.asarray(validation.pooled_nrmse, dtype=float)
    return {a: (f"NRMSE {n:.3g}" if math.isfinite(n) else "diverged") for a, n in zip(ANGLES, nrmse)}


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def judge(validation, nominal_validation=None, start_validation=None, refiner=None,
          nominal_name: str | None = None, start_name: str | None = None) -> tuple[dict, list[str]]:
    """The findings of a model's validation, and their warnings.

    Parameters
    ----------
    validation : Validation or ReplayFit or None
        The final model on the held-out windows.
    nominal_validation : same type, optional
        The ``--compare`` rig's nominal model on the same windows.
    start_validation : same type, optional
        The refinement's start on the same windows.
    refiner : OutputErrorRefiner, optional
        The refinement (its ``converged_`` and ``verdict_``).
    nominal_name, start_name : str, optional
        The rig and start, named in the warnings.

    Returns
    -------
    findings : dict
        ``refine_not_converged``, ``validation_below_zero``, ``validation_below_compare``,
        ``refine_worse_than_start``: only those found, each with the angles and figures.
    warnings : list of str
    """
    findings: dict = {}
    warnings: list[str] = []
    if refiner is not None and not refiner.converged_:
        findings["refine_not_converged"] = {"verdict": refiner.verdict_, "nfev": int(refiner.nfev_)}
        # (The refinement's own warning says it and names --refine-max-nfev.)
    if validation is None:
        return findings, warnings
    fit, shown = fit_percent(validation), _figures(validation)
    below = [a for a, f in zip(ANGLES, fit) if f < 0.0]
    if below:
        # (An open-loop NRMSE above 1 is a fit below 0 %.)
        findings["validation_below_zero"] = {"angles": below, "fit": {a: _number(f) for a, f in zip(ANGLES, fit)}}
        baseline = ("their mean" if getattr(validation, "method", None) == "closed-loop replay"
                    else "holding each window's first angle")
        warnings.append(
            f"the model predicts the held-out logs worse than {baseline}: "
            + ", ".join(f"{a} {shown[a]}" for a in below)
            + " (a fit below 0 %); it is not to be trusted there")
    trailed = _trailing(validation, nominal_validation)
    if trailed is not None:
        worse, nominal, against = trailed
        findings["validation_below_compare"] = {
            "angles": worse, "fit": {a: _number(f) for a, f in zip(ANGLES, fit)},
            "compare_fit": {a: _number(g) for a, g in zip(ANGLES, nominal)}}
        warnings.append(
            f"the model predicts the held-out logs worse than the nominal model of {nominal_name or '--compare'}: "
            f"{against}; the datasheet is the better model there")
    trailed = _trailing(validation, start_validation)
    if trailed is not None:
        worse, start, against = trailed
        findings["refine_worse_than_start"] = {
            "start": start_name, "angles": worse, "fit": {a: _number(f) for a, f in zip(ANGLES, fit)},
            "start_fit": {a: _number(g) for a, g in zip(ANGLES, start)}}
        warnings.append(
            f"the refinement predicts the held-out logs worse than its start ({start_name or 'the least squares'}): "
            f"{against}; the refined model fits the fitted logs at the cost of the others")
    return findings, warnings


def _trailing(validation, baseline) -> tuple[list[str], np.ndarray, str] | None:
    """The angles ``validation`` predicts more than :data:`MARGIN` points worse than ``baseline``
    (on the same windows), the baseline's fits, and the figures the warning quotes; None if none."""
    if baseline is None:
        return None
    fit, theirs = fit_percent(validation), fit_percent(baseline)
    worse = [a for a, f, g in zip(ANGLES, fit, theirs) if f < g - MARGIN]
    if not worse:
        return None
    shown, quoted = _figures(validation, "rmse"), _figures(baseline, "rmse")
    return worse, theirs, ", ".join(f"{a} {shown[a]} against {quoted[a]}" for a in worse)

"""What a refinement reports: its warnings about its own fit (a delay at its bound, a damping
at its floor, the evaluations run out, a model that still misses the data:
:func:`fit_warnings`) and its JSON (:func:`refinement_dict`)."""

from __future__ import annotations

import math

from rip_cli.core.checks import finite_or_none
from rip_cli.identify.windows import ANGLES, REFINE_MAX_DELAY
from rip_cli.plant.model import RHO_NAMES, consistency_problems

#: A refined delay this close to 0 or REFINE_MAX_DELAY [samples] is at its bound (warned).
DELAY_AT_BOUND = 1e-3


def fit_warnings(refiner, q, damping_floor: float) -> list[str]:
    """The warnings of a fitted :class:`~rip_cli.identify.refine.OutputErrorRefiner` at its globals
    ``q``; ``damping_floor`` [1/s] is its dampings' floor."""
    out: list[str] = []
    if refiner.fit_delay and refiner.delay_ is not None and (
            refiner.delay_ <= DELAY_AT_BOUND or refiner.delay_ >= REFINE_MAX_DELAY - DELAY_AT_BOUND):
        # A delay held at its bound is not an estimate: the misfit pushed it there (a model
        # lacking what acts on the motor uses the delay as a knob), and its standard error,
        # from the curvature at a constrained point, says nothing.
        low = refiner.delay_ <= DELAY_AT_BOUND
        out.append(
            f"the input delay stopped at its bound, {refiner.delay_:g} samples beyond --delay (the search spans 0 to "
            f"{REFINE_MAX_DELAY:g}), where its standard error means nothing: "
            + ("if the motor sees the command at once, drop --refine-delay; otherwise " if low else
               "raise the controller file's delay; or " if refiner.law is not None else "raise --delay; or ")
            + ("the model lacks what acts on the motor (a controller: --estimate-feedback or --feedback) and the "
               if not refiner.controlled else
               "the model lacks something that acts on the motor (friction, the amplifier) and the ")
            + "delay is no estimate of the rig's"
        )
    for i in refiner._floored(q):
        out.append(
            f"{RHO_NAMES[i]} ({'arm' if i == 3 else 'pendulum'} damping) fell to its floor {damping_floor:g}: the "
            "logs prefer no damping there, so the model lacks something that acts like negative damping "
            + "(" + ("an input delay: --refine-delay; " if not refiner.fit_delay else "") + "friction"
            # (A filter the refinement estimated is no filter "other than the one given".)
            + ("" if refiner.fit_feedback else "; a controller filter other than the one given") + ")"
            + "; it has no standard error")
    if not refiner.converged_:
        out.append(
            f"the refinement {refiner.verdict_}; raise --refine-max-nfev (now {refiner.max_nfev}) or start from a "
            "better rho (--start RIG.yaml)"
        )
    worst = max((value if value is not None else math.inf) for key, value in refiner.fit_after_.items()
                if key.endswith("_nrmse"))
    if worst > 0.2:
        nrmse = [refiner.fit_after_[f"{a}_nrmse"] or math.inf for a in ANGLES]
        hint = "a controller acting on the motor, " if not refiner.controlled else ""
        out.append(
            "the refined model still misses the data (NRMSE alpha {:.3g}, beta {:.3g}): check the input "
            "delay, the sign of the voltage and the angle conventions, {}or use a shorter window".format(
                nrmse[0], nrmse[1], hint)
        )
    return out


def refinement_dict(refiner) -> dict:
    """A fitted refinement as JSON-ready data (the ``refine`` object of ``identify --json``)."""
    names = RHO_NAMES
    return {
        "method": "output-error, multiple shooting",
        "rho": {k: float(v) for k, v in zip(names, refiner.rho_)},
        "std": {k: finite_or_none(v) for k, v in zip(names, refiner.std_)},
        "ci95": {k: [finite_or_none(lo), finite_or_none(hi)] for k, (lo, hi) in zip(names, refiner.ci95_)},
        "rho0": {k: float(v) for k, v in zip(names, refiner.rho0_)},
        "start": refiner.start_,
        "starts": list(refiner.starts_),
        "fit_before": dict(refiner.fit_before_),
        "fit_after": dict(refiner.fit_after_),
        "windows": int(refiner.windows_),
        "window_s": float(refiner.window_s_),
        "samples": int(refiner.samples_),
        "nfev": int(refiner.nfev_),
        "njev": int(refiner.njev_),
        "converged": bool(refiner.converged_),
        "verdict": refiner.verdict_,
        "loss": refiner.loss,
        "f_scale": refiner.f_scale_,
        "delay": finite_or_none(refiner.delay_),
        "delay_std": finite_or_none(refiner.delay_std_),
        "delay_fitted": bool(refiner.fit_delay),
        "beta_offset": finite_or_none(refiner.beta_offset_),
        "beta_offset_std": finite_or_none(refiner.beta_offset_std_),
        "feedback": None if refiner.feedback is None else refiner.hidden_ if refiner.fit_feedback else {
            "K": [float(k) for k in refiner.feedback.K], "about": refiner.feedback.about, "v0": float(refiner.feedback.v0)},
        "trimmed_windows": list(refiner.trimmed_),
        "condition": finite_or_none(refiner.condition_),
        "consistent": not consistency_problems(refiner.rho_),
        "warnings": list(refiner.warnings_),
    }

"""What the seed's least squares reports: its advice to the user (:func:`least_squares_advice`)
and its JSON (:func:`least_squares_dict`), with the thresholds they apply."""

from __future__ import annotations

import math

from rip_cli.core.errors import EstimationError
from rip_cli.identify.regression import name_list
from rip_cli.plant.model import RHO_NAMES

#: Relative standard error above which a parameter is reported as poorly determined
#: (rho5, the pendulum's small damping, is allowed more, as the known-answer tests allow it more error).
REL_STD_WARN = {"rho5": 0.10}
REL_STD_WARN_DEFAULT = 0.02
#: Below this R² an equation is reported as not explaining the data.
R2_WARN = 0.95


def least_squares_advice(ls) -> list[str]:
    """What a fitted :class:`~rip_cli.identify.leastsquares.LeastSquaresIdentifier` ``ls`` tells its
    user to check: signs and zeros, equations that explain too little, poorly determined rho
    (each percentage as the rho table prints it), an estimate that is not a pendulum."""
    assert ls.std_ is not None  # advice follows a fit with its covariance
    rho = dict(zip(RHO_NAMES, ls.rho_))
    rel = {name: (s / abs(r) if r != 0 else math.inf) for name, r, s in zip(RHO_NAMES, ls.rho_, ls.std_)}
    out: list[str] = []
    # Sign conventions: a pendulum zeroed hanging flips rho2 and rho7; one encoder
    # counting the other way flips rho2; a reversed arm flips rho2 and rho6; a
    # reversed voltage flips rho6 (substitute into (9-6)/(9-7) to see it).
    if rho["rho7"] < 0:
        out.append(
            "rho7 < 0: gravity points the wrong way in this beta, so the pendulum angle is probably zeroed "
            "hanging down; pass --beta-offset pi (beta must be 0 upright, pi hanging)"
        )
    elif rho["rho2"] < 0 and rho["rho6"] < 0:
        out.append(
            "rho2 < 0 and rho6 < 0: the arm angle probably counts the other way round; pass --alpha-sign -1"
        )
    elif rho["rho2"] < 0:
        out.append(
            "rho2 < 0: the pendulum angle probably counts the other way round relative to the arm; "
            "pass --beta-sign -1"
        )
    elif rho["rho6"] < 0:
        out.append("rho6 < 0: the voltage is probably logged with the opposite sign; pass --v-sign -1")
    for eq, what in (("E", "pendulum equation (9-10)"), ("F", "arm equation (9-11)")):
        if ls.r2_[eq] < R2_WARN:
            out.append(
                f"the {what} explains "
                + (f"only {ls.r2_[eq]:.1%} of" if ls.r2_[eq] >= 0 else "none of")
                + f" its filtered target (R² {ls.r2_[eq]:.3f}): "
                "check the column mapping, beta's zero and sign (beta = 0 upright), the voltage column and "
                "the input delay (--delay)"
            )
    poor = [name for name in RHO_NAMES if rel[name] > REL_STD_WARN.get(name, REL_STD_WARN_DEFAULT)]
    # Small swings about hanging: beta'' = -rho7 (beta - pi), so f = sqrt(rho7) / 2 pi.
    natural = f" (about {math.sqrt(rho['rho7']) / (2 * math.pi):.2g} Hz)" if rho["rho7"] > 0 else ""
    if "rho3" in poor:
        if ls.swing_ < 1.0:
            out.append(
                f"rho3 is poorly determined (std {_pct(rel['rho3'])} of its value): the pendulum stayed within "
                f"{ls.swing_:.2f} rad of hanging or upright, and rho3 (the sin² beta term) only shows in wide "
                "swings; swing it wider (at least ±1 rad), e.g. a multisine of 5 V over 0.5–3 Hz, around the "
                f"pendulum's natural frequency{natural}"
            )
        else:
            out.append(
                f"rho3 is poorly determined (std {_pct(rel['rho3'])} of its value) although the pendulum swung "
                f"{ls.swing_:.2f} rad from rest; log a longer experiment, or several"
            )
    for group, what in (
        (("rho1", "rho4", "rho6"), "the arm's motion does not separate its inertia, damping and motor gain; "
         "excite the arm over a wider band of frequencies (0.5–5 Hz or more) and a larger amplitude"),
        (("rho2", "rho5", "rho7"), f"the pendulum did not swing enough; excite it at its natural frequency{natural} "
         "and include some free swinging (the voltage at 0 for a few seconds)"),
    ):
        names = [n for n in group if n in poor]
        if names:
            verb = "is" if len(names) == 1 else "are"
            out.append(
                f"{name_list(names, [True] * len(names))} {verb} poorly determined (std "
                f"{', '.join(_pct(rel[n]) for n in names)} of the value{'s' if len(names) > 1 else ''}): {what}"
            )
    if not ls.consistent_:
        out.append(
            "the estimate is not a physical pendulum (" + "; ".join(ls.problems_) + "); do not design on it"
        )
    return out


def least_squares_dict(ls) -> dict:
    """The ``--json`` object of ``rip identify`` for the fitted least squares ``ls``.

    Keys of docs/contract.md: ``rho`` and ``std`` (``rho1``…``rho7``), ``samples``, ``fit``,
    ``consistent``, ``warnings``. Extras: ``method``, ``ci95`` (``[low, high]`` per
    parameter), ``rho_cov`` (7 x 7), ``segments`` (names used), ``problems``
    (what breaks consistency) and, in ``fit``: ``r2_E``/``r2_F`` (R² of (9-10) and
    (9-11)), ``rms_E``/``rms_F`` (their residual RMS, rad/s^2 and the units of F),
    ``cond_G``/``cond_H`` (unit-RMS columns) and ``*_raw``, ``swing`` (largest
    distance of beta from hanging or upright [rad]), ``differentiator``,
    ``filter``, ``hac_lag_s`` (Newey–West window [s]).
    """
    named = lambda values: {name: float(v) for name, v in zip(RHO_NAMES, values)}  # noqa: E731
    if ls.rho_cov_ is None or ls.std_ is None or ls.ci95_ is None:
        raise EstimationError("a trial fit (covariance=False) has no covariance to report")
    return {
        "method": "least-squares",
        "rho": named(ls.rho_),
        "std": named(ls.std_),
        "ci95": {name: [float(lo), float(hi)] for name, (lo, hi) in zip(RHO_NAMES, ls.ci95_)},
        "rho_cov": ls.rho_cov_.tolist(),
        "samples": ls.samples_,
        "segments": list(ls.segments_),
        "fit": {
            "r2_E": ls.r2_["E"],
            "r2_F": ls.r2_["F"],
            "rms_E": ls.rms_["E"],
            "rms_F": ls.rms_["F"],
            "cond_G": ls.cond_["G"],
            "cond_H": ls.cond_["H"],
            "cond_G_raw": ls.cond_raw_["G"],
            "cond_H_raw": ls.cond_raw_["H"],
            "swing": ls.swing_,
            "differentiator": _unique(ls.differentiators_),
            "filter": {"name": "butterworth-zero-phase", "cutoff_hz": float(ls.cutoff_hz),
                       "order": int(ls.filter_order)},
            "hac_lag_s": float(ls.hac_lag_s_),
        },
        "consistent": bool(ls.consistent_),
        "problems": list(ls.problems_),
        "warnings": list(ls.warnings_),
        "beta_offset": None if ls.beta_offset_ is None else {
            "value": ls.beta_offset_, "std": ls.beta_offset_std_, "source": "least-squares",
            "corrected": bool(ls.beta_offset_corrected_)},
    }


def _unique(settings: list[dict]):
    distinct = []
    for item in settings:
        if item not in distinct:
            distinct.append(item)
    return distinct[0] if len(distinct) == 1 else distinct


def _pct(x: float) -> str:
    # As the rho table prints its "rel." column, so a warning quotes the figure beside it.
    return "inf" if not math.isfinite(x) else f"{x:.2%}"

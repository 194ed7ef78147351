"""``rip identify``'s pipeline: its settings, the whole identification, and what it found.

:func:`identify` reads nothing: it takes segments and runs the least squares
(:mod:`rip_cli.identify.leastsquares`), the advice on how the logs were read
(:mod:`rip_cli.identify.advice`, :mod:`rip_cli.identify.delays`), the refinement (:mod:`rip_cli.identify.refine`)
and the validation, under one :class:`IdentifySettings`; :class:`Identification` is its
result. Reading the log files is :mod:`rip_cli.identify.files`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from typing import cast

import numpy as np

from rip_cli.core.defaults import (
    CLOSED_LOOP_CUTOFF_HZ,
    DIFFERENTIATOR,
    FILTER_CUTOFF_HZ,
    REFINE_LOSS,
    REFINE_MAX_NFEV,
    REFINE_WINDOW_S,
    VALIDATE_WINDOW_S,
    VELOCITY_CUTOFF_HZ,
)
from rip_cli.core.errors import EstimationError, InputError, RipError
from rip_cli.core.params import json_params
from rip_cli.core.validation import check_window, spans_window, window_steps
from rip_cli.identify.advice import (
    POLE_SEARCH,
    RHO3_PRIOR_SPREAD,
    counts_advice,
    delay_options,
    drop_arm_side_warnings,
    estimate_law_pole,
    estimate_velocity_cutoff,
    feedback_advice,
    first_row_advice,
    given_refine,
    junk_advice,
    poorly_determined,
    rho3_prior,
    rho3_prior_note,
    smooth_step,
    to_controller_file,
    velocity_advice,
)
from rip_cli.identify.delays import delay_advice, delay_search, with_voltage
from rip_cli.identify.differentiate import DIFFERENTIATORS, Differentiator, make_differentiator
from rip_cli.identify.findings import judge
from rip_cli.identify.instruments import closed_loop_least_squares
from rip_cli.identify.leastsquares import R2_WARN, LeastSquaresIdentifier
from rip_cli.identify.logs import UPRIGHT_TILT, dropout_warning, max_tilt, split_at_dropouts
from rip_cli.identify.prediction import Validation, judge_held_out
from rip_cli.identify.refine import OutputErrorRefiner
from rip_cli.identify.replay import ReplayFit
from rip_cli.loop.feedback import Feedback
from rip_cli.plant.model import RHO_NAMES, UNIFORM_ROD_RHO3, consistency_problems
from rip_cli.plant.physical import physical_start

#: The refinement's relative cost decrease that counts as converged under a controller file.
CLOSED_LOOP_FTOL = 1e-6
#: The datasheet prior of the refinement under a controller file: each rho's standard
#: deviation relative to it (0.5: a factor of about 1.6, far wider than a datasheet's error).
PRIOR_SPREAD = 0.5
#: A prior's relative spread that says nothing (the refinement's prior on rho3 alone).
UNINFORMATIVE = 1e3
#: A pendulum zero further off than this (and than 3 standard errors) is worth a warning [rad].
BETA_OFFSET_NOTE = 2e-3


#: Options that set up the refinement, refused without it.
NEEDS_REFINE = "--start, --refine-delay and --refine-offset set up the refinement: add --refine"


@dataclasses.dataclass(frozen=True)
class IdentifySettings:
    """How ``rip identify`` fits, besides how the logs are read (docs/contract.md, identify).

    Each field is the option of the same name (``refine_window`` is ``--refine-window``)
    and holds its default. The fields are checked once, when the settings are made: a bad
    one raises :class:`~rip_cli.core.errors.InputError` naming its option. (``refine_loss`` is
    the refinement's, checked when it runs.)

    Attributes
    ----------
    differentiator : str
        A name in :data:`~rip_cli.identify.differentiate.DIFFERENTIATORS`.
    window : int, optional
        Savitzky–Golay window [samples]; default: each experiment's, from its sample time
        and encoder step.
    filter_cutoff : float, optional
        Cut-off of the low-pass on every regressor and target [Hz]; default
        :meth:`cutoff`'s.
    refine : bool
        Refine by the output-error fit (:class:`~rip_cli.identify.refine.OutputErrorRefiner`),
        started from the least squares, with windows of ``refine_window`` [s].
    refine_delay, refine_offset : bool
        The refinement also estimates a fractional input delay beyond the logs' ``--delay``,
        the pendulum's zero offset.
    refine_loss : str
        The refinement's loss (``linear`` or ``soft_l1``).
    refine_max_nfev : int
        The refinement's most cost evaluations per start.
    validate_window : float
        Prediction window of the validation [s].
    feedback_about : str
        Reference state of a known or estimated feedback (``upright`` or ``hanging``).
    estimate_feedback : bool
        Estimate a hidden linear feedback (and a voltage offset) with rho.
    feedback_velocity_cutoff : float, optional
        Cut-off of the logging controller's velocity filter [Hz]; default
        ``VELOCITY_CUTOFF_HZ``, or estimated with ``estimate_feedback``.
    v_max : float, optional
        The amplifier's clamp [V]: the motor saw the feedback's voltage clamped to it.
    """

    differentiator: str = DIFFERENTIATOR
    window: int | None = None
    filter_cutoff: float | None = None
    refine: bool = False
    refine_window: float = REFINE_WINDOW_S
    refine_delay: bool = False
    refine_offset: bool = False
    refine_loss: str = REFINE_LOSS
    refine_max_nfev: int = REFINE_MAX_NFEV
    validate_window: float = VALIDATE_WINDOW_S
    feedback_about: str = "upright"
    estimate_feedback: bool = False
    feedback_velocity_cutoff: float | None = None
    v_max: float | None = None

    def __post_init__(self):
        # Seconds as floats, as the refinement and the validation record them.
        object.__setattr__(self, "refine_window", check_window(self.refine_window, "--refine-window"))
        object.__setattr__(self, "validate_window", check_window(self.validate_window, "--validate-window"))
        nfev = self.refine_max_nfev
        if isinstance(nfev, bool) or not isinstance(nfev, numbers.Integral) or nfev < 1:
            # Named here, as the option: the refinement itself would call it max_nfev.
            raise InputError(f"--refine-max-nfev must be a whole number of evaluations >= 1, got {nfev!r}")
        if self.differentiator not in DIFFERENTIATORS:
            make_differentiator(self.differentiator)  # the error naming the choices
        # The identifier's own checks, on what it will be given.
        LeastSquaresIdentifier(
            cutoff_hz=FILTER_CUTOFF_HZ if self.filter_cutoff is None else self.filter_cutoff,
            estimate_feedback=self.estimate_feedback, feedback_about=self.feedback_about,
            velocity_cutoff=VELOCITY_CUTOFF_HZ if self.feedback_velocity_cutoff is None
            else self.feedback_velocity_cutoff,
            v_max=self.v_max,
        ).check()
        self.make_differentiator(FILTER_CUTOFF_HZ if self.filter_cutoff is None else self.filter_cutoff)
        if not self.refine and (self.refine_delay or self.refine_offset):
            raise InputError(NEEDS_REFINE)

    def cutoff(self, segments, law=None) -> float:
        """The filter cut-off [Hz]: ``filter_cutoff``, else ``FILTER_CUTOFF_HZ``; under a controller
        (``law``) ``CLOSED_LOOP_CUTOFF_HZ`` for logs that stay within 0.3 rad of the top, going
        smoothly (:func:`smooth_step`) to ``FILTER_CUTOFF_HZ`` as their largest tilt reaches pi / 2."""
        if self.filter_cutoff is not None:
            return self.filter_cutoff
        # A balancing loop's motion lies above the 3 Hz that suits swinging logs: filtered
        # at 3 Hz, what tells the arm equation apart is gone (docs/contract.md, identify).
        if law is None:
            return FILTER_CUTOFF_HZ
        # A balancing loop's motion lies above the 3 Hz that suits swinging logs. A threshold
        # on the tilt was a cliff (one encoder count switched 10 to 3 Hz), and the
        # instrumental-variable estimate moves with the cut-off even by parts in 1e5; so the
        # cut-off goes from 10 Hz at the top to 3 Hz with the pendulum horizontal along a
        # smooth step whose every derivative is 0 at both ends: a count past 0.3 rad moves it
        # by less than a double's precision (docs/contract.md, identify).
        reach = smooth_step((max_tilt(segments) - UPRIGHT_TILT) / (0.5 * math.pi - UPRIGHT_TILT))
        return CLOSED_LOOP_CUTOFF_HZ * (FILTER_CUTOFF_HZ / CLOSED_LOOP_CUTOFF_HZ) ** reach

    def make_differentiator(self, cutoff: float) -> Differentiator | None:
        """The differentiator before a low-pass at ``cutoff`` [Hz]; None: each experiment's own."""
        return DIFFERENTIATORS[self.differentiator].for_identification(cutoff, self.window)


def relative_difference(rho, nominal) -> np.ndarray:
    """``(rho - nominal) / |nominal|`` elementwise, shape (7,)."""
    rho = np.asarray(rho, dtype=float)
    nominal = np.asarray(nominal, dtype=float)
    return (rho - nominal) / np.abs(nominal)


class Identification:
    """What ``rip identify`` found: least squares, optionally refined and validated.

    Built by :func:`identify`; :meth:`to_dict` is the ``--json`` output and
    :meth:`arrays` the ``rip.rho/1`` artefact's arrays.

    Attributes
    ----------
    least_squares : LeastSquaresIdentifier
        The fitted least squares.
    refiner : OutputErrorRefiner or None
        The fitted refinement (``refine=True``); its rho supersedes the least squares'.
    validation : Validation or None
        The prediction fit on the validation logs.
    nominal : dict or None
        ``{"rig", "file", "rho"}`` of a rig to compare with.
    logs : list of dict
        What was read: path, sha256, segments, samples of each log.
    advice : list of str
        Warnings about how the logs were read (junk samples, input delay).
    """

    def __init__(self, least_squares, refiner=None, validation=None, nominal=None, logs=(), advice=(),
                 read_delay: int = 0):
        self.least_squares = least_squares
        self.read_delay = int(read_delay)
        #: The held-out judgement's window [s] (``--validate-window``), recorded in the meta.
        self.validate_window: float | None = None
        self.advice = list(advice)
        self.refiner = refiner
        self.validation = validation
        self.nominal = nominal
        #: The nominal model's prediction fit on the validation logs (``--compare`` with ``--validate``).
        self.nominal_validation: ReplayFit | Validation | None = None
        #: The refinement's start on the validation logs (``--refine`` with held-out logs).
        self.start_validation: ReplayFit | Validation | None = None
        #: Under a controller: the spectral radius of its loop on the model's and on the
        #: nominal model's sampled linear model about the upright (LinearLaw.spectral_radius).
        self.loop_radius: float | None = None
        self.nominal_loop_radius: float | None = None
        #: ``{"rule", "held_out", "fitted"}`` of ``--hold-out`` (experiments of the fitted logs held out).
        self.hold_out: dict | None = None
        self.logs = list(logs)
        #: How the logs were read (``logs.LogOptions``), when known; recorded in the meta.
        self.log_options = None
        #: The controller that ran (``law.LinearLaw``, from ``--controller``) and the plain
        #: least squares its instruments replaced.
        self.law = None
        self.plain_least_squares = None

    def settings(self) -> dict:
        """The estimators' settings, JSON-safe: ``least_squares`` and ``refine`` (or None).

        :meth:`LeastSquaresIdentifier.from_params` rebuilds the identifier from them.
        """
        return {
            "least_squares": json_params(self.least_squares),
            "refine": None if self.refiner is None else json_params(self.refiner),
        }

    def meta(self) -> dict:
        """What the ``rip.rho/1`` artefact's meta records of this identification."""
        result = self.to_dict()
        meta = {key: result[key] for key in ("method", "samples", "fit", "consistent", "problems", "warnings")}
        if self.log_options is not None:
            meta["log_options"] = dataclasses.asdict(self.log_options)
        meta["identifier"] = self.settings()
        meta["feedback"] = result.get("feedback")
        meta["beta_offset"] = result.get("beta_offset")
        meta["controller"] = result.get("controller")
        if self.validate_window is not None:
            # The held-out judgement's window: rip report judges held-out logs with it.
            meta["validate_window"] = float(self.validate_window)
        if self.hold_out is not None:
            meta["hold_out"] = dict(self.hold_out)
        return meta

    def inconsistency(self, written: bool) -> str:
        """The message of the error an unphysical estimate ends ``rip identify`` with."""
        return (
            "the estimate is not a physical pendulum (" + "; ".join(self.problems) + "); "
            + ("nothing was written; " if written else "")
            + "see the warnings for what to change, or pass --allow-inconsistent to write it anyway"
        )

    @property
    def _final(self):
        return self.refiner if self.refiner is not None else self.least_squares

    @property
    def rho(self) -> np.ndarray:
        return self._final.rho_

    @property
    def rho_cov(self) -> np.ndarray:
        return self._final.rho_cov_

    @property
    def std(self) -> np.ndarray:
        return self._final.std_

    @property
    def ci95(self) -> np.ndarray:
        return self._final.ci95_

    @property
    def problems(self) -> list[str]:
        return consistency_problems(self.rho)

    @property
    def consistent(self) -> bool:
        return not self.problems

    @property
    def model_options(self) -> dict:
        """What the final model runs with besides rho (refined delay, pendulum offset), for :func:`validate`."""
        ref, ls = self.refiner, self.least_squares
        if ref is None:
            # The least squares' own inner loop and clamp still shape what the model predicts.
            return {"feedback": self.feedback, "v_max": getattr(ls, "v_max", None)}
        # The refined delay and zero, or those the refinement was given and held.
        delay, offset = getattr(ref, "delay_", None), getattr(ref, "beta_offset_", None)
        return {"delay": float(ref.delay if delay is None else delay),
                "beta_offset": float(ref.beta_offset if offset is None else offset),
                "feedback": self.feedback, "v_max": getattr(ref, "v_max", None)}

    @property
    def nominal_options(self) -> dict:
        """What a compared rig's nominal model runs with in :func:`validate`: a known feedback
        (and its clamp) as given; no estimated inner loop, delay or offset."""
        fb = self.feedback
        if fb is None or fb.estimated:
            return {}
        return {"feedback": fb, "v_max": getattr(self.least_squares, "v_max", None)}

    @property
    def method(self) -> str:
        return "least-squares + output-error" if self.refiner is not None else "least-squares"

    @property
    def warnings(self) -> list[str]:
        # Causes (junk, a wrong delay) first: they explain the symptoms that follow.
        warnings = self.advice + list(self.least_squares.warnings_)
        offset = self.beta_offset
        if offset is not None and offset["std"] is not None and abs(offset["value"]) > max(
                BETA_OFFSET_NOTE, 3.0 * offset["std"]):
            value = offset["value"]
            where = ("the controller file's angles.beta_offset (rip reads the logs with it)" if self.law is not None
                     else "--beta-offset")
            warnings.append(
                f"the pendulum's zero is off by {value:+.4f} ± {offset['std']:.2g} rad (true beta = logged "
                f"{'+' if value >= 0 else '-'} {abs(value):.4f}); {'this fit corrected it, ' if offset['corrected'] else ''}"
                f"add it to {where} so every tool sees the right upright"
            )
        if self.refiner is not None:
            # The least squares' notes on its consistency, signs and standard errors are about a
            # model the refinement replaced: kept only where the final model says the same, and
            # the standard errors quoted are the final ones, the table's.
            warnings = [w for w in warnings if not (w.startswith("the estimate is not a physical pendulum")
                                                    or " poorly determined (std " in w or self._refuted(w))]
            # (rho3 under a controller file has its prior and its own note.)
            warnings += poorly_determined(self.rho, self.std, self.refiner.held_ + ([2] if self.law is not None else []))
            warnings += [f"refine: {w}" for w in self.refiner.warnings_]
        if self.law is not None:
            # Under a controller file the angles are its (an option given otherwise is refused).
            warnings = [to_controller_file(w) for w in warnings]
        return warnings + self._judgement()[1]

    def _refuted(self, warning: str) -> bool:
        """A least-squares sign advice (``rho6 < 0: …``) that the final rho does not bear out."""
        rho = dict(zip(RHO_NAMES, self.rho))
        signs = [name for name in ("rho2", "rho6", "rho7") if f"{name} < 0" in warning.split(":", 1)[0]]
        return bool(signs) and any(rho[name] >= 0 for name in signs)

    def _judgement(self) -> tuple[dict, list[str]]:
        return judge(self.validation, self.nominal_validation, self.start_validation, self.refiner,
                     nominal_name=None if self.nominal is None else self.nominal["rig"],
                     start_name=getattr(self.refiner, "start_", None))

    @property
    def findings(self) -> dict:
        """What the validation decided (:func:`rip_cli.identify.findings.judge`): the ``findings`` of ``--json``."""
        return self._judgement()[0]

    def to_dict(self) -> dict:
        """The identify keys of docs/contract.md (``rho``, ``std``, ``samples``, ``fit``, ``consistent``,
        ``warnings``) for the final model, plus ``least_squares``/``refine``,
        ``validation``, ``compare`` and ``logs`` when present."""
        named = lambda values: {name: float(v) for name, v in zip(RHO_NAMES, values)}  # noqa: E731
        result = self.least_squares.to_dict()
        result["logs"] = self.logs
        if self.refiner is not None:
            result["least_squares"] = {key: result[key] for key in ("rho", "std", "ci95", "consistent", "problems")}
            result["refine"] = self.refiner.to_dict()
        result.update(
            method=self.method,
            rho=named(self.rho),
            std=named(self.std),
            ci95={n: [float(lo), float(hi)] for n, (lo, hi) in zip(RHO_NAMES, self.ci95)},
            rho_cov=np.asarray(self.rho_cov).tolist(),
            problems=self.problems,
            consistent=self.consistent,
            warnings=self.warnings,
            findings=self.findings,
        )
        if self.validation is not None:
            result["validation"] = self.validation.to_dict()
            if self.loop_radius is not None:
                result["validation"]["loop_spectral_radius"] = self.loop_radius
        if self.hold_out is not None:
            result["hold_out"] = dict(self.hold_out)
        if self.law is not None:
            result["controller"] = self.law.to_dict()
            plain = self.plain_least_squares
            result["least_squares_estimator"] = getattr(self.least_squares, "estimator_", None)
            if plain is not None:
                result["plain_least_squares"] = {"rho": named(plain.rho_), "consistent": plain.consistent_,
                                                 "problems": plain.problems_}
        feedback = self.feedback_dict()
        if feedback is not None:
            result["feedback"] = feedback
        offset = self.beta_offset
        if offset is not None:
            result["beta_offset"] = offset
        delay = self.delay
        if delay is not None:
            result["delay"] = {"samples": delay["value"], "std": delay["std"], "source": "refine",
                               "read_delay": self.read_delay}
        if self.nominal is not None:
            result["compare"] = {
                "rig": self.nominal["rig"],
                "file": self.nominal["file"],
                "nominal": named(self.nominal["rho"]),
                "relative_difference": named(relative_difference(self.rho, self.nominal["rho"])),
            }
            if self.nominal_validation is not None:
                result["compare"]["validation"] = self.nominal_validation.to_dict()
                if self.nominal_loop_radius is not None:
                    result["compare"]["validation"]["loop_spectral_radius"] = self.nominal_loop_radius
        return result

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays of the ``rip.rho/1`` artefact: SPEC's ``rho`` and ``rho_cov``, and more.

        ``rho`` and ``rho_cov`` (docs/contract.md); optional: ``feedback_K`` (4,), ``feedback_about``
        (str), ``feedback_v0`` (), ``feedback_estimated`` (bool), ``feedback_cov`` (5, 5)
        of ``[k1, k2, k3, k4, v0]`` (zeros for a known feedback), ``feedback_velocity_cutoff``
        [Hz]; ``beta_offset``/``beta_offset_std`` [rad]; ``delay``/``delay_std`` [samples].
        """
        arrays = {
            "rho": np.asarray(self.rho, float),
            "rho_cov": np.asarray(self.rho_cov, float),
            "std": np.asarray(self.std, float),
            "ci95": np.asarray(self.ci95, float),
            "names": np.array(RHO_NAMES),
            "rho_ls": self.least_squares.rho_,
            "rho_cov_ls": self.least_squares.rho_cov_,
        }
        fb = self.feedback
        if fb is not None:
            arrays.update(
                feedback_K=np.asarray(fb.K, float),
                feedback_about=np.array(fb.about),
                feedback_v0=np.array(fb.v0),
                feedback_estimated=np.array(fb.estimated),
                feedback_cov=np.asarray(fb.cov if fb.cov is not None else np.zeros((5, 5)), float),
                feedback_velocity_cutoff=np.array(float(self.velocity_cutoff)),
            )
        offset = self.beta_offset
        if offset is not None:
            arrays.update(beta_offset=np.array(offset["value"]), beta_offset_std=np.array(offset["std"]))
        delay = self.delay
        if delay is not None:
            arrays.update(delay=np.array(delay["value"]), delay_std=np.array(delay["std"]))
        return arrays

    @property
    def _whole(self) -> bool:
        """The refinement estimated the hidden controller whole (gains, offset, filter) with rho."""
        return getattr(self.refiner, "feedback_", None) is not None

    @property
    def feedback(self) -> Feedback | None:
        """The feedback the model's inner loop is: known, or estimated by the least squares, or by
        the refinement with rho (then its ``k3`` is estimated too)."""
        if self._whole:
            return self.refiner.feedback_
        return getattr(self.least_squares, "feedback_", None)

    @property
    def velocity_cutoff(self) -> float:
        """The inner loop's rates' cut-off [Hz]: the refinement's estimate, else the least squares'."""
        return float(self.refiner.velocity_cutoff_ if self._whole else self.least_squares.velocity_cutoff)

    def feedback_dict(self) -> dict | None:
        """The ``feedback`` object of ``--json`` (None without a feedback option)."""
        fb = self.feedback
        if fb is None:
            return None
        ls = self.least_squares
        out = {
            "mode": ls.feedback_mode_,
            "about": fb.about,
            # An estimated k3 is not identifiable: null here, never a number that looks known.
            "K": [None if fb.estimated and j == 2 else float(k) for j, k in enumerate(fb.K)],
            "K_loop": [float(k) for k in fb.K],
            "v0": float(fb.v0),
            "law": "v_applied = v - K (x_hat - x_ref) - v0",
            "velocity_cutoff_hz": float(ls.velocity_cutoff),
            "velocity_cutoff_estimated": bool(getattr(ls, "velocity_cutoff_estimated_", False)),
            "v_max": None if ls.v_max is None else float(ls.v_max),
        }
        if self._whole:
            return dict(out, **_whole_feedback(self.refiner.hidden_, self.rho[3], self.std[3]))
        if fb.estimated:
            std = np.sqrt(np.clip(np.diag(cast(np.ndarray, fb.cov)), 0.0, None))
            out["std"] = {"k1": float(std[0]), "k2": float(std[1]), "k4": float(std[3]), "v0": float(std[4])}
            out["identifiable"] = {
                "rho4_eff": {"value": float(self.rho[3]), "std": float(self.std[3]),
                             "meaning": "rho4 + rho6 k3: arm damping incl. the feedback's alpha_dot gain"},
                "k1": float(fb.K[0]), "k2": float(fb.K[1]), "k4": float(fb.K[3]), "v0": float(fb.v0),
            }
            out["arbitrary"] = ("how rho4_eff splits into arm damping rho4 and the feedback's alpha_dot gain k3 is not "
                                "determined by closed-loop data; rho4 holds rho4_eff and k3 = 0 by convention, "
                                "which gives the same closed loop")
        return out

    @property
    def beta_offset(self) -> dict | None:
        """``{"value", "std", "source"}`` of the residual pendulum zero [rad]: true beta = logged + value."""
        source = self.refiner if getattr(self.refiner, "beta_offset_", None) is not None else self.least_squares
        value = getattr(source, "beta_offset_", None)
        if value is None:
            return None
        std = getattr(source, "beta_offset_std_", None)
        return {"value": float(value), "std": None if std is None else float(std),
                "source": "refine" if source is self.refiner else "least-squares",
                "corrected": source is self.least_squares and bool(self.least_squares.beta_offset_corrected_)}

    @property
    def delay(self) -> dict | None:
        """``{"value", "std"}`` of the input delay [samples] when the refinement estimated one:
        the total, the logs' ``--delay`` plus the refined part."""
        std = getattr(self.refiner, "delay_std_", None)
        if std is None:
            return None
        return {"value": float(self.read_delay + self.refiner.delay_), "std": float(std)}


def _whole_feedback(hidden: dict, rho4: float, rho4_std: float) -> dict:
    """The ``feedback`` keys of a hidden controller the refinement estimated with rho
    (docs/contract.md, "closed-loop logs"): every gain a number, the pole, the joint covariance."""
    std = dict(hidden["std"])
    return {
        "K": list(hidden["K"]), "K_loop": list(hidden["K"]), "v0": hidden["v0"], "source": "refine",
        "velocity_cutoff_hz": hidden["velocity_cutoff_hz"], "velocity_cutoff_estimated": True,
        "velocity_cutoff_std_hz": std.pop("velocity_cutoff_hz"), "pole": hidden["pole"], "std": std,
        "cov_names": list(hidden["cov_names"]), "cov": [list(row) for row in hidden["cov"]],
        "identifiable": {
            "rho4": {"value": float(rho4), "std": float(rho4_std),
                     "meaning": "arm damping alone: the alpha_dot gain k3 estimated apart, through the filter's lag"},
            **{name: hidden["K"][j] for j, name in enumerate(("k1", "k2", "k3", "k4"))}, "v0": hidden["v0"],
        },
    }


def _numeric_failures(function):
    """Report NumPy/SciPy numeric failures of ``function`` as one :class:`EstimationError`."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        try:
            return function(*args, **kwargs)
        except RipError:
            raise  # already one clear message (InputError is a ValueError too)
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError, ValueError) as exc:
            detail = " ".join(str(exc).split()) or type(exc).__name__
            raise EstimationError(
                f"the identification failed numerically ({type(exc).__name__}: {detail}); the logs and options "
                "leave the model undetermined there: check the angle columns and units (--counts), the filter "
                "(--filter-cutoff) and the excitation; nothing was written"
            ) from None

    return wrapper


@_numeric_failures
def identify(
    segments,
    settings: IdentifySettings | None = None,
    *,
    validation_segments=(),
    nominal: dict | None = None,
    logs=(),
    delay: int = 0,
    skip: int = 0,
    feedback: Feedback | None = None,
    refine_starts=(),
    law=None,
    validation_law=None,
    progress=None,
) -> Identification:
    """The whole identification of ``rip identify``: least squares, refinement, validation.

    Parameters
    ----------
    segments : list of Segment
        The experiments to fit, pooled.
    settings : IdentifySettings, optional
        How to fit (default: the command's defaults).
    validation_segments : list of Segment
        Experiments not fitted, on which the final model's predictions are scored over
        windows of ``settings.validate_window`` s.
    nominal : dict, optional
        ``{"rig", "file", "rho"}``: a rig's nominal rho to compare with.
    logs : list of dict
        Descriptions of the logs read, carried into :meth:`Identification.to_dict`.
    delay, skip : int
        The input delay and junk samples the logs were read with, so the advice on a
        wrong delay (:func:`~rip_cli.identify.delays.delay_advice`) or junk at the start
        (:func:`~rip_cli.identify.advice.junk_advice`) can name the option values to use instead.
    feedback : Feedback, optional
        A known controller acting on the motor during the logs (see
        :class:`~rip_cli.identify.leastsquares.LeastSquaresIdentifier` and docs/contract.md,
        "closed-loop logs"); ``settings.estimate_feedback`` estimates one instead.
    refine_starts : sequence of (name, rho)
        Starts tried besides the least squares (e.g. ``--start RIG.yaml``); the best fit is kept.
    law : rip_cli.loop.law.LinearLaw, optional
        The controller that ran, from a controller file (docs/contract.md, "Identifying
        under the lab's controller"): the least squares regresses on the voltage the
        motor saw, with instruments from the closed loop replayed on an auxiliary model
        (:mod:`rip_cli.identify.instruments`); the refinement replays the closed loop in each
        window; validation scores the closed-loop replay (:func:`rip_cli.identify.replay.replay_fit`).
    validation_law : rip_cli.loop.law.LinearLaw, optional
        The controller of the validation logs when it is another one (default ``law``): a
        model identified under one controller scored on logs of another.
    progress : callable, optional
        Given to the refinement's ``fit``.

    Every experiment (fitted or validated) is first split where samples were dropped
    (:func:`split_logs`). Numeric failures anywhere are reported as
    :class:`EstimationError`, never as a NumPy or SciPy exception.
    """
    settings = IdentifySettings() if settings is None else settings
    if refine_starts and not settings.refine:
        raise InputError(NEEDS_REFINE)
    refine_window, validate_window = settings.refine_window, settings.validate_window
    filter_cutoff = settings.cutoff(segments, law)
    differentiator = settings.make_differentiator(filter_cutoff)
    counts = counts_advice(segments)
    advice = first_row_advice(segments, skip, delay) + junk_advice(segments, skip, delay)
    segments, notes = split_logs(segments)
    advice += notes
    if validation_segments:
        validation_segments, notes = split_logs(validation_segments, validate_window)
        advice += notes
    if law is not None and law.pole_estimated:
        # The controller file gave no rates' filter: its pole is estimated with its gains.
        law = estimate_law_pole(segments, law, lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=filter_cutoff))
        advice.append(f"the controller's rates' filter was not given: its pole is estimated, {law.pole:.5g} per sample "
                      f"(rip's matched filter at {-math.log(law.pole) / (2 * math.pi * law.dt):.4g} Hz)")
    if law is not None:
        if law.voltage == "excitation":
            # The least squares needs the voltage the motor saw: the law rebuilds it.
            segments = [with_voltage(seg, law.commanded(seg)) for seg in segments]
    plain = None
    try:
        if law is not None:
            aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
            # rho3 acts through sin(beta)^2 alone, which a balancing loop hardly moves: its prior
            # (the rig's, else a uniform rod's) weighs against what the logs say, whatever
            # they say; no threshold on the tilt decides (docs/contract.md, "At the top").
            prior = rho3_prior(aux)
            ls, plain, notes = closed_loop_least_squares(
                lambda: LeastSquaresIdentifier(differentiator, cutoff_hz=filter_cutoff, rho3_prior=prior),
                segments, law, aux)
            advice += notes
            if not settings.refine:  # (the refinement says it of its own)
                advice += rho3_prior_note(ls.rho_[2], ls.std_[2], prior, aux is not None)
        else:
            given = settings.feedback_velocity_cutoff
            estimate_pole = settings.estimate_feedback and given is None
            velocity_cutoff = VELOCITY_CUTOFF_HZ if given is None else given
            make = lambda cutoff: LeastSquaresIdentifier(  # noqa: E731
                differentiator, cutoff_hz=filter_cutoff, feedback=feedback, estimate_feedback=settings.estimate_feedback,
                feedback_about=settings.feedback_about, velocity_cutoff=cutoff, v_max=settings.v_max,
                feedback_delay=delay,
            )
            ls = make(velocity_cutoff).fit(segments)
            if estimate_pole:
                # The hidden controller's velocity filter is estimated with its gains.
                found = estimate_velocity_cutoff(segments, ls)
                if found is None:
                    advice.append(
                        f"the hidden controller's velocity filter could not be estimated: the arm equation asks for a "
                        f"cut-off beyond {POLE_SEARCH:g} times {velocity_cutoff:g} Hz either way, which looks "
                        "like an input delay or friction the model lacks, not a filter; it was taken at "
                        f"{velocity_cutoff:g} Hz (--feedback-velocity-cutoff HZ gives it; {delay_options(settings, delay)})")
                else:
                    ls = make(found).fit(segments)
                    ls.velocity_cutoff_estimated_ = True
    except EstimationError as exc:
        if advice or counts:
            # What is wrong with the logs explains the failure: say it in the one message.
            raise EstimationError(f"{exc}; note: " + "; ".join(counts + advice)) from None
        raise
    if counts and (ls.r2_["E"] < R2_WARN or not ls.consistent_):
        # Counts read as radians: the cause of everything else, so first.
        advice = counts + advice
    # A delay that makes the arm equation fit outright is the cause of its misfit, not a
    # controller; otherwise a controller explains the misfit, and the delay is not named.
    if law is None:
        # (With the controller given, the advice on a hidden one or on a delay is moot.)
        search = delay_search(segments, ls, delay)
        late = search is not None and search.fits
        if late:
            drop_arm_side_warnings(ls)
        controller = [] if late else feedback_advice(segments, ls)
        # A filter estimated, or searched for without success (which said so, and what it
        # took), is not second-guessed by the coarse refits of velocity_advice.
        estimated_pole = settings.estimate_feedback and settings.feedback_velocity_cutoff is None
        advice += controller + ([] if estimated_pole else velocity_advice(segments, ls))
        if not controller:
            advice += [given_refine(a, settings) for a in delay_advice(segments, ls, delay, search)]
    refiner = None
    if settings.refine:
        # Refine on what the least squares used, less experiments shorter than a window
        # (under a law the least squares used pieces of every log).
        used = segments if law is not None else [seg for seg in segments if seg.name in set(ls.segments_)]
        # Counted as the refinement counts them (validation.spans_window), so an experiment
        # exactly one window long is refined and one a sample shorter is skipped, not refused.
        long_enough = [seg for seg in used if spans_window(len(seg), refine_window, seg.dt)]
        for seg in used:
            if seg not in long_enough:
                advice.append(f"{seg.name}: {len(seg)} samples ({(len(seg) - 1) * seg.dt:.3g} s) do not span one "
                              f"refinement window of {refine_window:g} s "
                              f"({window_steps(refine_window, seg.dt) + 1} samples); refined without it")
        if not long_enough:
            raise InputError(f"no experiment is as long as one refinement window of {refine_window:g} s; "
                             "give a shorter --refine-window")
        options = {
            "fit_delay": settings.refine_delay, "fit_beta_offset": settings.refine_offset,
            "loss": settings.refine_loss, "max_nfev": settings.refine_max_nfev, "feedback": ls.feedback_,
            # The refinement starts from the zero the least squares corrected (true = logged + offset).
            "beta_offset": (ls.beta_offset_ or 0.0) if ls.beta_offset_corrected_ else 0.0,
            "v_max": ls.v_max, "velocity_cutoff": ls.velocity_cutoff,
        }
        if settings.estimate_feedback and law is None:
            # The hidden controller whole, with rho and the delay: the least squares' start, its
            # alpha-rate gain folded into rho4 (docs/contract.md, "closed-loop logs").
            options["fit_feedback"] = True
        if law is not None:
            options.update(law=law, delay=float(law.delay))
            aux = refine_starts[0][1] if refine_starts else (nominal["rho"] if nominal is not None else None)
            if aux is not None:
                # The replayed loop barely sees the arm's reaction to the pendulum: its inertia
                # and motor gain can grow together along a valley, hundreds of times over. The
                # rig's datasheet, within a factor of about 1.6 (PRIOR_SPREAD in log terms), is
                # the refinement's prior there; where the logs speak they outweigh it. The
                # datasheet is a start too (the IV estimate can be far off on weak excitation).
                aux = np.asarray(aux, dtype=float)
                spread = np.full(7, PRIOR_SPREAD)
                spread[2] = RHO3_PRIOR_SPREAD
                options["prior"] = (aux, np.diag((spread * aux) ** 2))
                if not refine_starts:
                    refine_starts = [(f"{cast(dict, nominal)['rig']} (--compare)", aux)]
            else:
                # No rig: the prior is on rho3 alone (a uniform rod's); the rest is the logs'.
                mean = physical_start(np.concatenate([ls.rho_[:2], [UNIFORM_ROD_RHO3], ls.rho_[3:]]))[0]
                variance = (UNINFORMATIVE * mean) ** 2
                variance[2] = (RHO3_PRIOR_SPREAD * mean[2]) ** 2
                options["prior"] = (mean, np.diag(variance))
            # Along that valley the cost falls by parts in 1e8 per step for hundreds of
            # steps while the prediction no longer changes: a part in 1e6 is converged.
            options["ftol"] = CLOSED_LOOP_FTOL
        refiner = OutputErrorRefiner(window=refine_window, **options).fit(
            long_enough, ls.rho_, starts=refine_starts, progress=progress)
        if law is not None:
            mean, variance = options["prior"][0][2], options["prior"][1][2, 2]
            advice += rho3_prior_note(refiner.rho_[2], refiner.std_[2], (float(mean), math.sqrt(variance)),
                                      aux is not None)
    result = Identification(ls, refiner, nominal=nominal, logs=logs, advice=advice, read_delay=delay)
    result.law = law
    result.plain_least_squares = plain
    validation_law = validation_law or law
    result.validate_window = validate_window
    if validation_segments:
        # The one judgement of held-out logs (judge_held_out): under a controller the model
        # is judged in closed loop, the held-out logs' own controller replayed on it
        # (docs/contract.md, "Closed-loop validation"); the report judges them the same way.
        result.validation = judge_held_out(result.rho, validation_segments, validate_window, validation_law,
                                           **result.model_options)
        if nominal is not None:
            # The rig file's model on the same windows, with what the user told (a known
            # controller and its clamp) and nothing estimated: the baseline to beat.
            nominal_options = ({"delay": float(validation_law.delay)} if validation_law is not None
                               else result.nominal_options)
            result.nominal_validation = judge_held_out(nominal["rho"], validation_segments, validate_window,
                                                       validation_law, **nominal_options)
        if refiner is not None:
            # The refinement's start on the same windows: a refinement that predicts them
            # worse than where it began says so (docs/contract.md, "The validation decides").
            start = dict(result.model_options, delay=float(refiner.delay), beta_offset=float(refiner.beta_offset))
            result.start_validation = judge_held_out(refiner.rho0_, validation_segments, validate_window,
                                                     validation_law, **start)
        if validation_law is not None and max_tilt(validation_segments) < 0.5 * math.pi:
            # What a replay far below 0 % cannot tell: whether the loop itself is unstable on
            # that model, or stable and drifting from the logged motion. The held-out logs stay
            # above the horizontal, where the upright's linear model describes them.
            result.loop_radius = _loop_radius(validation_law, result.rho, result.model_options.get("delay") or 0.0)
            if nominal is not None:
                result.nominal_loop_radius = _loop_radius(validation_law, nominal["rho"], float(validation_law.delay))
    return result


def _loop_radius(law, rho, delay: float) -> float | None:
    """:meth:`LinearLaw.spectral_radius`, or None for a model with no linear model (rho1 = rho2²)."""
    try:
        return law.spectral_radius(rho, delay=delay)
    except InputError:
        return None


def split_logs(segments, validate_window: float | None = None) -> tuple[list, list[str]]:
    """Experiments split where samples were dropped, as ``identify`` and ``report`` read them.

    Parameters
    ----------
    segments : list of Segment
    validate_window : s, optional
        Given for validation logs: pieces shorter than one prediction window cannot be
        scored and are left out, named.

    Returns
    -------
    pieces : list of Segment
    warnings : list of str
        The dropouts found (:func:`rip_cli.identify.logs.dropout_warning`) and the pieces left out.

    Raises
    ------
    InputError
        No validation piece is as long as one window.
    """
    pieces, dropped = split_at_dropouts(segments)
    warnings = dropout_warning(dropped, "the fitted logs" if validate_window is None else "the validation logs")
    if validate_window is None or not dropped:
        return pieces, warnings
    short = [seg for seg in pieces if (len(seg) - 1) * seg.dt < validate_window]
    pieces = [seg for seg in pieces if seg not in short]
    if short:
        warnings.append(f"{len(short)} validation piece(s) shorter than one --validate-window of "
                        f"{validate_window:g} s were not scored: " + ", ".join(seg.name for seg in short[:6])
                        + (" …" if len(short) > 6 else ""))
    if not pieces:
        raise InputError("after splitting at dropped samples no validation piece is as long as one "
                         f"--validate-window of {validate_window:g} s; give a shorter window")
    return pieces, warnings


"""What ``rip identify`` found: :class:`Identification`, its JSON, its artefact's arrays and meta.

:func:`rip_cli.identify.pipeline.identify` builds it: the least squares, optionally refined
(:mod:`rip_cli.identify.refine`) and validated (:mod:`rip_cli.identify.prediction`); here is
how those parts make one model, with its inner loop (known, estimated by the least squares,
or estimated whole by the refinement: docs/contract.md, "closed-loop logs"), and what it says.
"""

from __future__ import annotations

import dataclasses
from typing import cast

import numpy as np

from rip_cli.core.params import json_params
from rip_cli.identify.advice import poorly_determined, to_controller_file
from rip_cli.identify.findings import judge
from rip_cli.identify.prediction import HeldOutModel, Validation
from rip_cli.identify.replay import ReplayFit
from rip_cli.loop.law import LinearLaw
from rip_cli.plant.model import RHO_NAMES, consistency_problems

#: A pendulum zero further off than this (and than 3 standard errors) is worth a warning [rad].
BETA_OFFSET_NOTE = 2e-3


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
                 known_delay: int = 0):
        self.least_squares = least_squares
        self.known_delay = int(known_delay)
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
        self.law: LinearLaw | None = None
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
    def model_options(self) -> HeldOutModel:
        """What the final model runs with besides rho (refined delay, pendulum offset), for :func:`judge_held_out`."""
        ref, ls = self.refiner, self.least_squares
        if ref is None:
            # The least squares' own inner loop and clamp still shape what the model predicts.
            return HeldOutModel(feedback=self.feedback, v_max=getattr(ls, "v_max", None))
        # The refined delay and zero, or those the refinement was given and held.
        delay, offset = getattr(ref, "delay_", None), getattr(ref, "beta_offset_", None)
        return HeldOutModel(delay=float(ref.delay if delay is None else delay),
                            beta_offset=float(ref.beta_offset if offset is None else offset),
                            feedback=self.feedback, v_max=getattr(ref, "v_max", None))

    @property
    def nominal_options(self) -> HeldOutModel:
        """What a compared rig's nominal model runs with in :func:`judge_held_out`: a known feedback
        (and its clamp) as given; no estimated inner loop, delay or offset."""
        fb = self.feedback
        if fb is None or fb.estimated:
            return HeldOutModel()
        return HeldOutModel(feedback=fb, v_max=getattr(self.least_squares, "v_max", None))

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
                               "read_delay": self.known_delay}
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
    def feedback(self) -> LinearLaw | None:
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
        return {"value": float(self.known_delay + self.refiner.delay_), "std": float(std)}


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

"""A linear state feedback acting on the motor while a log was recorded.

Real logs are often taken under a controller: a stabilising LQR on the arm about the
hanging rest, a safety loop, a balance controller. The logger then records the
excitation ``v`` only, while the motor sees::

    v_applied = v - K (x - x_ref) - v0

with ``x = [alpha, beta, alpha_dot, beta_dot]``, ``x_ref`` the upright (``beta = 0``) or
the hanging rest (``beta = pi``), and ``v0`` a constant voltage offset [V]. The
identification and every simulation of an identified plant with its inner loop use this
one definition (see docs/contract.md, "closed-loop logs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rip_cli.artefacts.rho import RhoArtefact, inner_loop_record
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ  # a logging controller's filter: the loop's own default
from rip_cli.core.errors import InputError
from rip_cli.core.frame import wrap
from rip_cli.core.velocity_filter import VelocityFilter

#: Where the feedback's reference state sits, by name.
REFERENCES = ("upright", "hanging")


def reference_state(about: str) -> np.ndarray:
    """``x_ref`` (4,) of a feedback about ``"upright"`` (beta = 0) or ``"hanging"`` (beta = pi)."""
    if about not in REFERENCES:
        raise InputError(f"--feedback-about must be one of {', '.join(REFERENCES)}, got {about!r}")
    return np.array([0.0, 0.0 if about == "upright" else math.pi, 0.0, 0.0])


@dataclass(frozen=True)
class Feedback:
    """``v_applied = v - K (x - x_ref) - v0``.

    Attributes
    ----------
    K : ndarray, shape (4,)
        Gains on ``alpha`` [V/rad], ``beta`` [V/rad], ``alpha_dot``, ``beta_dot`` [V s/rad].
    about : str
        ``"upright"`` or ``"hanging"``: the reference state ``x_ref``.
    v0 : float
        Constant voltage offset [V].
    cov : ndarray, shape (5, 5) or None
        Covariance of ``[K, v0]`` when the feedback was estimated, else None (known).
    """

    K: np.ndarray
    about: str = "upright"
    v0: float = 0.0
    cov: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float).reshape(-1)
        if K.shape != (4,):
            raise InputError(f"feedback gains K have {K.size} entries; expected 4 (k1,k2,k3,k4)")
        if not np.all(np.isfinite(K)) or not math.isfinite(self.v0):
            raise InputError("feedback gains and offset must be finite numbers")
        reference_state(self.about)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "v0", float(self.v0))

    @property
    def x_ref(self) -> np.ndarray:
        """Reference state (4,)."""
        return reference_state(self.about)

    @property
    def estimated(self) -> bool:
        return self.cov is not None

    def error(self, x) -> np.ndarray:
        """``x - x_ref`` with the pendulum difference wrapped to [-pi, pi); shape of ``x`` (..., 4)."""
        e = np.asarray(x, dtype=float) - self.x_ref
        e[..., 1] = wrap(e[..., 1])
        return e

    def to_dict(self) -> dict:
        """JSON-ready: ``K``, ``about``, ``v0`` and whether it was estimated."""
        return {"K": [float(k) for k in self.K], "about": self.about, "v0": self.v0, "estimated": self.estimated}

    def applied(self, v, x) -> np.ndarray:
        """Voltage the motor saw: ``v - K (x - x_ref) - v0``.

        Parameters
        ----------
        v : array_like, shape (...)
            Logged excitation [V].
        x : array_like, shape (..., 4)
            State at the same samples.
        """
        return np.asarray(v, dtype=float) - self.error(x) @ self.K - self.v0


def controller_estimate(alpha, beta, dt: float, velocity_cutoff: float = VELOCITY_CUTOFF_HZ) -> np.ndarray:
    """The state a digital controller computed from logged encoder readings.

    Angles as read; velocities by first differences through the first-order low-pass of
    the closed loop (pole ``exp(-2 pi cutoff dt)``), so for a log written by that loop the
    estimate is exactly what its controller saw. The filter starts from the first
    difference (a log rarely starts with the controller; its transient decays within
    :meth:`~rip_cli.core.velocity_filter.VelocityFilter.settle_samples`):
    :meth:`~rip_cli.core.velocity_filter.VelocityFilter.run_from_difference`.

    Parameters
    ----------
    alpha, beta : array_like, shape (n,)
        Angles [rad].
    dt : float
        Sample time [s].
    velocity_cutoff : float
        Cut-off of the controller's velocity filter [Hz].

    Returns
    -------
    ndarray, shape (n, 4)
        ``[alpha, beta, alpha_dot, beta_dot]``.
    """
    angles = np.stack([np.asarray(alpha, float), np.asarray(beta, float)], axis=-1)
    out = np.empty((angles.shape[0], 4))
    out[:, :2] = angles
    out[:, 2:] = VelocityFilter.from_cutoff(velocity_cutoff, dt).run_from_difference(angles)
    return out




class ExcitedFeedback:
    """A controller acting on the motor while only its excitation is logged.

    The loop protocol (one mode): ``command(k, x_hat, mode)`` returns
    ``v[k] - K (x_hat - x_ref) - v0`` for every plant, ``x_hat`` (n_plants, 4) being the
    controller's estimate (beta wrapped to [-pi, pi)).

    Parameters
    ----------
    v : array_like, shape (n,) or (n, n_plants)
        The excitation added to the feedback [V]; the last value holds beyond its end.
    feedback : Feedback
    reads : str
        ``"estimate"``: the feedback acts on the controller's estimate, as on a rig;
        ``"state"``: on the true state (the refinement's windows; see
        :class:`rip_cli.loop.controllers.Controller`).
    """

    n_modes = 1

    def __init__(self, v, feedback: Feedback, reads: str = "estimate"):
        self.v = np.asarray(v, dtype=float)
        self.feedback = feedback
        self.reads = reads

    def initial_mode(self, x_hat) -> np.ndarray:
        return np.zeros(np.atleast_2d(x_hat).shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        v = self.v[min(k, self.v.shape[0] - 1)] if self.v.size else 0.0
        return self.feedback.applied(v, x_hat), mode


def from_artefact(artefact) -> Feedback | None:
    """The inner loop a ``rip.rho/1`` artefact holds, or None.

    ``artefact`` is a :class:`~rip_cli.artefacts.rho.RhoArtefact` (its checked
    ``inner_loop``) or a loaded :class:`~rip_cli.artefacts.store.Artefact` (read through
    :func:`~rip_cli.artefacts.rho.inner_loop_record`). Raises :class:`InputError` naming
    the array when one is malformed.
    """
    record = artefact.inner_loop if isinstance(artefact, RhoArtefact) else inner_loop_record(artefact)
    if record is None:
        return None
    if record.about not in REFERENCES:
        raise InputError(f"artefact {artefact.path if not isinstance(artefact, RhoArtefact) else artefact.source}: "
                         f"'feedback_about' must be one of {', '.join(REFERENCES)}, got {record.about!r}")
    return Feedback(record.K, about=record.about, v0=record.v0, cov=record.cov)


def close_inner_loop(model, feedback: Feedback):
    """The linear model with the inner loop closed: ``A - B K`` (and ``Ad - Bd K`` when sampled).

    The outer controller designed on it acts on top of the inner loop, as on the rig.
    The inner loop's constant part, ``K x_ref - v0`` at the upright, is an input offset
    the linear model cannot hold; :func:`inner_loop_notes` names it.

    Raises :class:`InputError` for a sampled model with an input delay (the delayed
    inner loop needs the delay states in its loop; not supported).
    """
    K = feedback.K[None, :]
    if model.delay:
        raise InputError("--inner-loop with an input delay in the sampled model is not supported: give --delay 0")
    Ad = None if model.Ad is None else model.Ad - model.Bd @ K
    closed = type(model)(A=model.A - model.B @ K, B=model.B, rho=model.rho, dt=model.dt, delay=model.delay,
                         Ad=Ad, Bd=model.Bd, notes=list(model.notes) + inner_loop_notes(feedback))
    closed.inner_loop = feedback.to_dict()  # recorded in the linear artefact's meta
    return closed


def inner_loop_notes(feedback: Feedback) -> list[str]:
    """What a user must know about an inner loop closed around the upright model."""
    notes = [f"inner loop closed: A - B K_inner with K_inner = {np.array2string(feedback.K, precision=4)} "
             f"({'estimated' if feedback.estimated else 'known'}, about {feedback.about}); "
             "design the outer controller on this model and verify with --inner-loop"]
    offset = float(feedback.K @ feedback.x_ref) - feedback.v0
    if abs(offset) > 1e-12:
        notes.append(f"the inner loop also adds a constant {offset:+.4g} V at the upright (K x_ref - v0), which a "
                     "linear model about the upright cannot hold"
                     + ("; a loop about the hanging position works against balancing" if feedback.about == "hanging"
                        else ""))
    return notes


class InnerLoop:
    """An outer state feedback ``-K x_hat`` on top of an inner loop: one controller (loop protocol)."""

    n_modes = 1

    def __init__(self, K, feedback: Feedback):
        self.K = np.asarray(K, dtype=float).reshape(-1, 4)
        self.feedback = feedback

    def initial_mode(self, x_hat) -> np.ndarray:
        return np.zeros(np.atleast_2d(x_hat).shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        x_hat = np.asarray(x_hat, dtype=float)
        outer = -np.sum(self.K * x_hat, axis=-1)
        return self.feedback.applied(outer, x_hat), mode

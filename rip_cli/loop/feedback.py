"""A linear state feedback acting on the motor while a log was recorded: its uses in the loop.

Real logs are often taken under a controller: a stabilising LQR on the arm about the
hanging rest, a safety loop, a balance controller. The logger then records the
excitation ``v`` only, while the motor sees::

    v_applied = v - K (x - x_ref) - v0

with ``x = [alpha, beta, alpha_dot, beta_dot]``, ``x_ref`` the upright (``beta = 0``) or
the hanging rest (``beta = pi``), and ``v0`` a constant voltage offset [V]. The
identification and every simulation of an identified plant with its inner loop use this
one definition (see docs/contract.md, "closed-loop logs"). Such a feedback is a
:class:`~rip_cli.loop.law.LinearLaw` (:meth:`~rip_cli.loop.law.LinearLaw.from_feedback`),
the one type of a controller that ran; here are the loop's controllers built on it, the
estimate a logging controller computed, and the inner loop of a model.
"""

from __future__ import annotations

import numpy as np

from rip_cli.artefacts.rho import RhoArtefact, inner_loop_record
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ  # a logging controller's filter: the loop's own default
from rip_cli.core.errors import InputError
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.law import REFERENCES, LinearLaw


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
    feedback : LinearLaw
        A feedback (:meth:`~rip_cli.loop.law.LinearLaw.from_feedback`).
    reads : str
        ``"estimate"``: the feedback acts on the controller's estimate, as on a rig;
        ``"state"``: on the true state (the refinement's windows; see
        :class:`rip_cli.loop.controllers.Controller`).
    """

    n_modes = 1

    def __init__(self, v, feedback: LinearLaw, reads: str = "estimate"):
        self.v = np.asarray(v, dtype=float)
        self.feedback = feedback
        self.reads = reads

    def initial_mode(self, x_hat) -> np.ndarray:
        return np.zeros(np.atleast_2d(x_hat).shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        v = self.v[min(k, self.v.shape[0] - 1)] if self.v.size else 0.0
        return self.feedback.applied(v, x_hat), mode


def from_artefact(artefact) -> LinearLaw | None:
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
    return LinearLaw.from_feedback(record.K, about=record.about, v0=record.v0, cov=record.cov,
                                   source="the model's inner loop")


def close_inner_loop(model, feedback: LinearLaw):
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
    closed.inner_loop = feedback.feedback_dict()  # recorded in the linear artefact's meta
    return closed


def inner_loop_notes(feedback: LinearLaw) -> list[str]:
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

    def __init__(self, K, feedback: LinearLaw):
        self.K = np.asarray(K, dtype=float).reshape(-1, 4)
        self.feedback = feedback

    def initial_mode(self, x_hat) -> np.ndarray:
        return np.zeros(np.atleast_2d(x_hat).shape[0], dtype=np.int8)

    def command(self, k: int, x_hat, mode):
        x_hat = np.asarray(x_hat, dtype=float)
        outer = -np.sum(self.K * x_hat, axis=-1)
        return self.feedback.applied(outer, x_hat), mode

"""Where every controller the loop runs comes from: one registry.

A run's controller (:class:`rip_cli.loop.closed_loop.Controller`) is one of a few kinds, each made
here and nowhere else:

==================  ====================================================================
kind                made from
==================  ====================================================================
``gains``           a ``rip.gains/1`` artefact: ``u = -K x_hat``
                    (:class:`~rip_cli.loop.closed_loop.StateFeedback`)
``swing-up``        a gains artefact from ``design --swing-up``: swing, catch and
                    balance (:class:`~rip_cli.loop.swingup_law.SwingUpController`)
``controller file`` the lab's controller file (docs/contract.md, "Controller file"):
                    its law with its own rates' filter and clamp
                    (:class:`~rip_cli.loop.law.LawController`)
``inner loop``      gains on top of an identified (known or estimated) inner loop
                    (:class:`~rip_cli.loop.feedback.InnerLoop`)
``feedback``        a known or estimated feedback adding an excitation
                    (:class:`~rip_cli.loop.feedback.ExcitedFeedback`)
``replay``          open loop: the commands replayed (:class:`~rip_cli.loop.closed_loop.Replay`)
==================  ====================================================================

:func:`load_controller_source` picks the kind of a file by what it holds (the
:data:`FILE_KINDS` entries, tried in order); the commands never branch on it. What a
kind brings besides its controller (the gains the linear checks see, the timing it was
designed for, its own velocity filter) travels in one :class:`LoopController`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, cast

import numpy as np

from rip_cli.artefacts.store import load_gains
from rip_cli.core.errors import InputError
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.closed_loop import Controller, Replay, StateFeedback, gains_timing
from rip_cli.loop.controller_file import is_controller_file, load_controller
from rip_cli.loop.feedback import ExcitedFeedback, Feedback, InnerLoop, inner_loop_notes
from rip_cli.loop.law import LawController, LinearLaw
from rip_cli.loop.swingup_law import SwingUpController, load_swingup


@dataclass(frozen=True, eq=False)
class LoopController:
    """A controller for :class:`rip_cli.loop.closed_loop.ClosedLoop`, with what its checks need.

    Attributes
    ----------
    kind : {"gains", "swing-up", "controller file", "inner loop", "feedback", "replay"}
    controller : Controller
        What the loop runs.
    K : ndarray (1, 4) or None
        The state feedback the linear checks see (for an inner loop, the sum of both).
    gains_dt, gains_delay
        The sample time [s] and input delay [samples] it was designed for (0 / None:
        unknown, nothing to compare).
    source : str
        The file it came from ("" for one made in memory).
    law : LinearLaw or None
        A controller file's law (it carries its own rates' filter).
    artefact : object or None
        The gains artefact (its lineage, its swing-up).
    feedback : Feedback or None
        The feedback on the motor of an ``inner loop`` or a ``feedback``.
    notes : tuple of str
        What a user must know about it (e.g. an inner loop's constant offset).
    """

    kind: str
    controller: Controller
    K: np.ndarray | None = None
    gains_dt: float | None = None
    gains_delay: int | float | None = None
    source: str = ""
    law: LinearLaw | None = None
    artefact: object | None = None
    feedback: Feedback | None = None
    notes: tuple[str, ...] = field(default=())

    def velocity_cutoff(self, dt: float, default: float) -> float:
        """The loop's velocity filter [Hz] at sample time ``dt``: a controller file's own
        (the equivalent matched cut-off of its pole), else ``default`` (the option's)."""
        return default if self.law is None else VelocityFilter.from_pole(self.law.pole, dt).cutoff

    def balancing(self) -> "LoopController":
        """What balances: a swing-up's balance gains as ``u = -K x_hat``; any other kind itself."""
        if self.kind != "swing-up":
            return self
        return replace(self, kind="gains", controller=StateFeedback(cast(np.ndarray, self.K)))  # a swing-up has K

    @property
    def own_filter(self) -> bool:
        """Whether it brings its own rates' filter (options that set the loop's do not apply)."""
        return self.law is not None


# --------------------------------------------------------------------------------------
# The kinds


def from_gains_file(path, *, feedback: Feedback | None = None) -> LoopController:
    """A gains artefact's controller: its swing-up when it has one, else ``u = -K x_hat``;
    with ``feedback`` (an identified inner loop) the gains act on top of it, a swing-up
    artefact's balance gains too (the swing-up itself runs on the rig alone: ``rip verify
    --x0 hanging`` refuses ``--inner-loop``)."""
    K, _, artefact = load_gains(path)
    gains_dt, gains_delay = gains_timing(artefact)
    swingup = load_swingup(artefact)
    if swingup is None or feedback is not None:
        return gains_controller(K, gains_dt, gains_delay, feedback=feedback, source=str(path), artefact=artefact)
    return LoopController("swing-up", SwingUpController(K, *swingup), K=K, gains_dt=gains_dt,
                          gains_delay=gains_delay, source=str(path), artefact=artefact)


def gains_controller(K, gains_dt: float | None = None, gains_delay: int | float | None = None, *,
                     feedback: Feedback | None = None, source: str = "", artefact=None) -> LoopController:
    """Gains ``K`` (1, 4) as ``u = -K x_hat``, designed for ``gains_dt`` and ``gains_delay``;
    with ``feedback`` on top of that inner loop (the linear checks see ``K + K_inner``)."""
    K = np.asarray(K, dtype=float).reshape(1, 4)
    common = dict(gains_dt=gains_dt, gains_delay=gains_delay, source=source, artefact=artefact)
    if feedback is None:
        return LoopController("gains", StateFeedback(K), K=K, **common)
    return LoopController("inner loop", InnerLoop(K, feedback), K=K + feedback.K[None, :], feedback=feedback,
                          notes=tuple(inner_loop_notes(feedback)[1:]), **common)


def from_controller_file(path, *, feedback: Feedback | None = None) -> LoopController:
    """The lab's controller file: its law in rip's loop (references and feedforward 0)."""
    if feedback is not None:
        raise InputError(f"--inner-loop with a controller file ({path}): the file describes the whole controller")
    spec = load_controller(path)
    law = LinearLaw.from_spec(spec)
    delay = int(spec.delay) if float(spec.delay).is_integer() else spec.delay
    return LoopController("controller file", LawController(law), K=law.K.reshape(1, 4), gains_dt=spec.sample_time,
                          gains_delay=delay, source=str(path), law=law)


#: The kinds a file can hold, tried in order: ``(kind, holds(path), load(path, feedback=))``.
FILE_KINDS: tuple[tuple[str, Callable, Callable], ...] = (
    ("controller file", is_controller_file, from_controller_file),
    ("gains", lambda path: True, from_gains_file),
)


def file_kind(path) -> str:
    """The kind of controller a file holds (the first of :data:`FILE_KINDS` that holds it),
    without loading it: what a command needs to know which of its modes applies."""
    return next(kind for kind, holds, _ in FILE_KINDS if holds(path))


def load_controller_source(path, *, feedback: Feedback | None = None) -> LoopController:
    """The controller a file holds: a controller file, or a gains artefact (with a swing-up).

    Parameters
    ----------
    path : path
        The file (its kind is found from what it holds, :data:`FILE_KINDS`).
    feedback : Feedback, optional
        An identified inner loop the controller acts on top of (``--inner-loop``).

    Raises
    ------
    InputError
        An unreadable or malformed file (named), or a kind that cannot take ``feedback``.
    """
    for _, holds, load in FILE_KINDS:
        if holds(path):
            return load(path, feedback=feedback)
    raise InputError(f"{path}: neither a controller file nor a gains artefact")  # pragma: no cover - gains last


def feedback_controller(feedback: Feedback, v) -> LoopController:
    """A known or estimated feedback on the motor adding the excitation ``v`` (n,) [V]
    (under outer gains it is an inner loop: :func:`gains_controller`)."""
    return LoopController("feedback", ExcitedFeedback(v, feedback), feedback=feedback)


def replay_controller(v) -> LoopController:
    """Open loop: the commands ``v`` (n,) or (n, n_plants) [V] replayed."""
    return LoopController("replay", Replay(v))



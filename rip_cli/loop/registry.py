"""Where every controller the loop runs comes from: one registry.

A run's controller (:class:`rip_cli.loop.controllers.Controller`) is one of a few kinds, each made
here and nowhere else:

==================  ====================================================================
kind                made from
==================  ====================================================================
``gains``           a ``rip.gains/1`` artefact: ``u = -K x_hat``
                    (:class:`~rip_cli.loop.controllers.StateFeedback`)
``swing-up``        a gains artefact from ``design --swing-up``: swing, catch and
                    balance (:class:`~rip_cli.loop.swingup_law.SwingUpController`)
``controller file`` the lab's controller file (docs/contract.md, "Controller file"):
                    its law with its own rates' filter and clamp
                    (:class:`~rip_cli.loop.law.LawController`)
``inner loop``      gains on top of an identified (known or estimated) inner loop
                    (:class:`~rip_cli.loop.feedback.InnerLoop`)
``feedback``        a known or estimated feedback adding an excitation
                    (:class:`~rip_cli.loop.feedback.ExcitedFeedback`)
``known input``     open loop: the commands known in advance (:class:`~rip_cli.loop.controllers.KnownInput`)
==================  ====================================================================

:func:`read_controller_input` reads a file once and picks the kind it holds (the
:data:`FILE_KINDS` entries, tried in order); :func:`load_controller_source` builds its
controller from those bytes, so a command that must know the kind first (which of its
modes applies) still reads the file once. The commands never branch on the kind. What a
kind brings besides its controller (the gains the linear checks see, the timing it was
designed for, its own velocity filter) travels in one :class:`LoopController`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Callable, cast

import numpy as np

from rip_cli.artefacts.gains import GainsArtefact, load_gains
from rip_cli.core.checks import check_gains
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import read_input_bytes
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.controller_file import holds_controller, load_controller
from rip_cli.loop.controllers import Controller, KnownInput, StateFeedback
from rip_cli.loop.feedback import ExcitedFeedback, InnerLoop, inner_loop_notes
from rip_cli.loop.law import LawController, LinearLaw, law_or_feedback
from rip_cli.loop.swingup_law import SwingUpController, catch_timing, load_swingup

if TYPE_CHECKING:
    from rip_cli.plant.rig import Rig


@dataclass(frozen=True, eq=False)
class LoopController:
    """A controller for :class:`rip_cli.loop.closed_loop.ClosedLoop`, with what its checks need.

    Attributes
    ----------
    kind : {"gains", "swing-up", "controller file", "inner loop", "feedback", "known input"}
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
        The controller that ran, as the loop runs it: a controller file's law (with its own
        rates' filter, :attr:`~rip_cli.loop.law.LinearLaw.own_filter`), or the feedback on
        the motor of an ``inner loop`` or a ``feedback`` (on the loop's estimate).
    artefact : GainsArtefact or None
        The gains artefact (its lineage, its swing-up).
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
    artefact: GainsArtefact | None = None
    notes: tuple[str, ...] = field(default=())

    def velocity_cutoff(self, dt: float, default: float) -> float:
        """The loop's velocity filter [Hz] at sample time ``dt``: a controller file's own
        (the equivalent matched cut-off of its pole), else ``default`` (the option's)."""
        law, _ = law_or_feedback(self.law)
        return default if law is None else VelocityFilter.from_pole(law.velocity_filter.pole, dt).cutoff

    def balancing(self) -> "LoopController":
        """What balances: a swing-up's balance gains as ``u = -K x_hat``; any other kind itself."""
        if self.kind != "swing-up":
            return self
        return replace(self, kind="gains", controller=StateFeedback(cast(np.ndarray, self.K)))  # a swing-up has K

    @property
    def own_filter(self) -> bool:
        """Whether it brings its own rates' filter (options that set the loop's do not apply)."""
        return law_or_feedback(self.law)[0] is not None

    @property
    def feedback(self) -> LinearLaw | None:
        """The feedback acting on the motor beside the excitation or under the gains (an
        ``inner loop`` or a ``feedback``): the law when it acts on the loop's estimate."""
        return law_or_feedback(self.law)[1]


# --------------------------------------------------------------------------------------
# The kinds


def from_gains_file(file: ControllerInput, *, feedback: LinearLaw | None = None, rig: Rig | None = None) -> LoopController:
    """A gains artefact's controller: its swing-up when it has one, else ``u = -K x_hat``;
    with ``feedback`` (an identified inner loop) the gains act on top of it, a swing-up
    artefact's balance gains too (the swing-up itself runs on the rig alone: ``rip verify
    --x0 hanging`` refuses ``--inner-loop``). A swing-up's catch test predicts the balance
    loop sampled as on ``rig`` (:func:`rip_cli.loop.swingup_law.catch_timing`), so it needs it."""
    gains = load_gains(file.path, data=file.data)
    swingup = load_swingup(gains)
    if swingup is None or feedback is not None:
        return from_gains(gains, feedback=feedback)
    if rig is None:
        raise InputError(f"gains {gains.source} hold a swing-up: its catch test needs the rig "
                         "(the loop's sample time and input delay)")
    dt, delay = catch_timing(rig)
    return swingup_controller(gains.K, *swingup, dt=dt, delay=delay, gains_dt=gains.dt, gains_delay=gains.delay,
                              source=gains.source, artefact=gains)


def swingup_controller(K, params, design_rho, *, dt: float, delay: float, gains_dt: float | None = None,
                       gains_delay: int | float | None = None, source: str = "",
                       artefact: GainsArtefact | None = None) -> LoopController:
    """The swing-up, catch and balance controller of balance gains ``K`` (1, 4), its parameters
    (:class:`~rip_cli.loop.swingup_law.SwingUpParams`, a batch of them for a screen) and the
    model it inverts, ``design_rho`` (7,); its catch test predicts the balance loop sampled at
    ``dt`` [s] with ``delay`` [samples] (:func:`~rip_cli.loop.swingup_law.arm_prediction`)."""
    return LoopController("swing-up", SwingUpController(K, params, design_rho, dt=dt, delay=delay), K=K,
                          gains_dt=gains_dt, gains_delay=gains_delay, source=source, artefact=artefact)


def from_gains(gains: GainsArtefact, *, feedback: LinearLaw | None = None) -> LoopController:
    """Loaded gains as ``u = -K x_hat`` (their swing-up not run), designed for their ``dt`` and
    ``delay``; with ``feedback`` on top of that inner loop (:func:`gains_controller`)."""
    return gains_controller(gains.K, gains.dt, gains.delay, feedback=feedback, source=gains.source, artefact=gains)


def gains_controller(K, gains_dt: float | None = None, gains_delay: int | float | None = None, *,
                     feedback: LinearLaw | None = None, source: str = "",
                     artefact: GainsArtefact | None = None) -> LoopController:
    """Gains ``K`` (1, 4), or (n_plants, 4) one row a plant, as ``u = -K x_hat``, designed for
    ``gains_dt`` and ``gains_delay``; with ``feedback`` on top of that inner loop (the linear
    checks see ``K + K_inner``)."""
    K = check_gains(K, batch=True)
    if feedback is None:
        return LoopController("gains", StateFeedback(K), K=K, gains_dt=gains_dt, gains_delay=gains_delay,
                              source=source, artefact=artefact)
    return LoopController("inner loop", InnerLoop(K, feedback), K=K + feedback.K[None, :], law=feedback,
                          notes=tuple(inner_loop_notes(feedback)[1:]), gains_dt=gains_dt, gains_delay=gains_delay,
                          source=source, artefact=artefact)


def from_controller_file(file: ControllerInput, *, feedback: LinearLaw | None = None, rig: Rig | None = None) -> LoopController:
    """The lab's controller file: its law in rip's loop (references and feedforward 0;
    ``rig`` is not needed: the file says its own timing)."""
    if feedback is not None:
        raise InputError(f"--inner-loop with a controller file ({file.path}): the file describes the whole controller")
    spec = load_controller(file.path, data=file.data)
    law = LinearLaw.from_spec(spec)
    delay = int(spec.delay) if float(spec.delay).is_integer() else spec.delay
    return LoopController("controller file", LawController(law), K=law.K.reshape(1, 4), gains_dt=spec.sample_time,
                          gains_delay=delay, source=file.path, law=law)


#: The kinds a file can hold, tried in order: ``(kind, holds(data, path), load(file, feedback=))``.
FILE_KINDS: tuple[tuple[str, Callable, Callable], ...] = (
    ("controller file", holds_controller, from_controller_file),
    ("gains", lambda data, path: True, from_gains_file),
)


@dataclass(frozen=True)
class ControllerInput:
    """A controller's file, read once: its path, its bytes and the kind they hold.

    Attributes
    ----------
    path : str
        As given (``-``: standard input).
    data : bytes or None
        The file's bytes, read within the run's input limits; None when it could not be
        read (the loader reads it then, and names what is wrong, where the command loads it).
    kind : str
        The first of :data:`FILE_KINDS` that holds them (``gains`` for a file not read).
    """

    path: str
    data: bytes | None
    kind: str


def read_controller_input(path) -> ControllerInput:
    """Read a controller's file once and find the kind it holds (a controller file or a gains
    artefact): what a command needs to know which of its modes applies, then what
    :func:`load_controller_source` builds the controller from.

    A file that cannot be read is not refused here: it is taken for gains, whose loader
    refuses it, naming why, when the command loads it (after the checks of its other
    options and files, as when the kind was found without reading it).
    """
    try:
        data = read_input_bytes(path, "artefact")
    except InputError:
        if str(path) == "-":
            raise  # standard input can be read once: its error now
        return ControllerInput(str(path), None, "gains")
    kind = next(kind for kind, holds, _ in FILE_KINDS if holds(data, path))
    return ControllerInput(str(path), data, kind)


def load_controller_source(source, *, feedback: LinearLaw | None = None, rig: Rig | None = None) -> LoopController:
    """The controller a file holds: a controller file, or a gains artefact (with a swing-up).

    Parameters
    ----------
    source : ControllerInput or path
        The file, read (:func:`read_controller_input`), or its path (read here, once).
    feedback : LinearLaw, optional
        An identified inner loop the controller acts on top of (``--inner-loop``).
    rig : Rig, optional
        The rig it runs on: a swing-up's catch test needs its sample time and input delay
        (:func:`rip_cli.loop.swingup_law.catch_timing`).

    Raises
    ------
    InputError
        An unreadable or malformed file (named), a kind that cannot take ``feedback``, or a
        swing-up without ``rig``.
    """
    file = source if isinstance(source, ControllerInput) else read_controller_input(source)
    load = next(load for kind, _, load in FILE_KINDS if kind == file.kind)
    return load(file, feedback=feedback, rig=rig)


def feedback_controller(feedback: LinearLaw, v, reads: str = "estimate") -> LoopController:
    """A known or estimated feedback on the motor adding the excitation ``v`` (n,) or (n, n_plants) [V]
    (under outer gains it is an inner loop: :func:`gains_controller`); ``reads`` as
    :class:`~rip_cli.loop.feedback.ExcitedFeedback` (``"state"``: the refinement's windows)."""
    return LoopController("feedback", ExcitedFeedback(v, feedback, reads=reads), law=feedback)


def known_input_controller(v) -> LoopController:
    """Open loop: the commands ``v`` (n,) or (n, n_plants) [V] replayed."""
    return LoopController("known input", KnownInput(v))



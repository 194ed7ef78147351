"""``rip linearize``'s one core call: the linear model from a rho artefact or a rig file."""

from __future__ import annotations

import math

from rip_cli.artefacts.rho import load_rho_artefact
from rip_cli.artefacts.store import Provenance
from rip_cli.core.checks import check_sample_time
from rip_cli.core.errors import InputError
from rip_cli.loop.feedback import close_inner_loop, from_artefact
from rip_cli.plant.linearize import check_delay, linearize
from rip_cli.plant.rig import load_rig


def linearize_source(source: str, dt: float | None = None, delay: float | None = None, inner_loop: bool = False):
    """The linear model ``rip linearize`` builds from a rho artefact or a rig file: its one core call.

    A rig file gives its plant's rho and, unless overridden, its sample time and delay; a
    rho artefact with an identified (fractional) ``delay`` gives that delay when ``dt`` is given.
    ``inner_loop``: close the rho artefact's identified inner loop
    (:func:`rip_cli.loop.feedback.close_inner_loop`).

    Returns
    -------
    linear_model : LinearModel
    provenance : artefacts.Provenance
    origin : str
        What the linear model was made from, for the table's title.
    notes : list of str
        The defaults taken from the rig file.
    warnings : list of str
        What the user should hear on stderr (an identified delay replaced by ``--delay``).

    Raises
    ------
    InputError
        An unreadable source, ``--delay`` without a sample time, a bad ``--dt``.
    """
    provenance = Provenance()
    notes: list[str] = []
    warnings: list[str] = []
    if source.lower().endswith((".yaml", ".yml")):
        rig = load_rig(source)
        provenance.add_digest(source, rig.sha256)
        rho = rig.plant.rho()
        origin = f"rig {rig.name} ({source}), through phi and rho"
        if dt is None and rig.sensors is not None:
            dt = rig.sensors.sample_time
            notes.append(f"dt = {dt:g} s is the rig's sensors.sample_time (override with --dt)")
        if delay is None and rig.actuator is not None and dt is not None:
            delay = rig.actuator.delay
            notes.append(f"delay = {delay} sample(s) is the rig's actuator.delay (override with --delay)")
    else:
        artefact = load_rho_artefact(source)
        rho = artefact.rho
        provenance.add_artefact(artefact.artefact)
        origin = f"identified model {source}"
        if dt is not None and artefact.delay is not None:
            identified = check_delay(artefact.delay, fractional=True)
            if delay is None:
                delay = identified
                notes.append(f"delay = {delay:.4g} sample(s) is the identified input delay in {source} "
                             "(override with --delay)")
            elif not math.isclose(delay, identified, abs_tol=1e-9):
                # Said on stderr: the linear model then differs from the rig identify measured.
                warnings.append(f"--delay {delay:g} replaces the identified input delay of {identified:.4g} "
                                f"sample(s) in {source}: the linear model {'drops it' if not delay else 'differs'}")
    inner = None
    if inner_loop:
        inner = None if source.lower().endswith((".yaml", ".yml")) else from_artefact(artefact)
        if inner is None:
            raise InputError(f"--inner-loop: {source} holds no inner loop (identify with --feedback or "
                             "--estimate-feedback to get one)")
        origin += ", inner loop closed"
    if delay and dt is None:
        raise InputError(f"--delay {delay:g} needs a sample time to count samples in: give --dt")
    if dt is not None:
        dt = check_sample_time(dt)
    linear_model = linearize(rho, dt=dt, delay=delay or 0, notes=notes)
    if inner is not None:
        linear_model = close_inner_loop(linear_model, inner)
        notes[:] = linear_model.notes
    return linear_model, provenance, origin, notes, warnings

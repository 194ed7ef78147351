"""``rip design``'s one core call: a design on a linear artefact, with what it was made from."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rip_cli.artefacts.linear import LinearArtefact, load_linear
from rip_cli.artefacts.store import Provenance
from rip_cli.control.design import Design, compare_controller, design_for
from rip_cli.control.export import c_header, export_requirements
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.core.errors import InputError
from rip_cli.core.inputs import read_input_bytes
from rip_cli.loop.controller_file import load_controller
from rip_cli.plant.linearize import LinearModel
from rip_cli.plant.rig import Rig, load_rig


@dataclass(frozen=True, kw_only=True)
class DesignOptions(Checked):
    """What ``rip design`` designs and what it writes beside the gains.

    Attributes
    ----------
    q, r, poles, discrete
        As in :func:`rip_cli.control.design.design_for`: LQR weights (4 floats, 1 float) or
        4 closed-loop poles [1/s], and whether to design on the sampled linear model.
    dt : float, optional
        Sample time of the sampled linear model [s] (default: the linear artefact's).
    lqr : bool
        ``--lqr`` was given (it contradicts ``poles``).
    rig_file : path, optional
        Rig file for the header and the swing-up (recorded in the provenance).
    export_c : path, optional
        Where the header will go: checked before any work is done.
    velocity_cutoff : float, optional
        The controller's velocity filter for the header [Hz] (default: verify's).
    compare : path, optional
        A controller file (the lab's controller) analysed beside the design (role ``compare``).
    """

    q: Sequence[float] | None = None
    r: float | None = None
    poles: Sequence[complex] | None = None
    discrete: bool = False
    dt: float | None = checked(options.SAMPLE_TIME)
    lqr: bool = False
    rig_file: Path | None = None
    export_c: Path | None = None
    velocity_cutoff: float | None = None
    compare: Path | None = None


@dataclass
class DesignMade:
    """A design made from a linear artefact, with what it was made from.

    Attributes
    ----------
    design : Design
    linear : LinearArtefact
        The ``rip.linear/1`` artefact designed on.
    provenance : artefacts.Provenance
    rig : Rig or None
        The rig file given (``--rig``), for the C header.
    """

    design: Design
    linear: LinearArtefact
    provenance: Provenance
    rig: Rig | None = None
    velocity_cutoff: float | None = None
    #: ``design --compare CTRL.yaml``: the lab's controller on the same loop (:func:`rip_cli.control.design.compare_controller`).
    compare: dict | None = None

    def meta(self) -> dict:
        """The meta of the ``rip.gains/1`` artefact."""
        d = self.design
        return self.provenance.meta(method=d.method, settings=d.settings, dt=d.dt, delay=d.run_loop.delay)

    def header(self, gains_sha256: str | None, modes=None, initial_mode: str = "") -> tuple[str, list[str]]:
        """The C controller of the gains (see :func:`rip_cli.control.export.c_header`).

        ``modes`` and ``initial_mode`` add controller modes (e.g. a swing-up) to the
        balance mode; by default the controller is the balance mode alone.
        """
        return c_header(self.design, self.rig, gains_sha256, self.linear, velocity_cutoff=self.velocity_cutoff,
                        modes=modes, initial_mode=initial_mode)


def design_from_file(linear_file, run: DesignOptions) -> DesignMade:
    """Load a linear artefact and design on it as ``rip design`` does: its one core call.

    Parameters
    ----------
    linear_file : path
        ``rip.linear/1`` artefact (``-`` = standard input).
    run : DesignOptions
        What to design, checked when it was made.

    Raises
    ------
    InputError, DesignError
    """
    q, r, poles, dt, rig_file, export_c, compare = run.q, run.r, run.poles, run.dt, run.rig_file, run.export_c, run.compare
    if run.lqr and poles is not None:
        raise InputError("--lqr and --poles ask for different designs; give one of them")
    rig = None
    if export_c is not None:
        export_c = Path(export_c)
        if rig_file is None:
            raise InputError(
                "--export-c needs --rig RIG.yaml: the header carries the encoder counts-to-radian "
                "scales and v_max of the rig"
            )
        if not export_c.parent.is_dir():
            raise InputError(f"--export-c {export_c}: directory {export_c.parent} does not exist")
    if rig_file is not None:
        rig = load_rig(rig_file)
        if export_c is not None:
            export_requirements(rig)
    spec = compared_data = None
    if compare is not None:
        compared_data = read_input_bytes(compare, "controller file")  # read once: its law and its sha256
        spec = load_controller(compare, data=compared_data)
    linear = load_linear(linear_file)
    linear_model = LinearModel.from_artefact(linear)
    result = design_for(linear_model, q=q, r=r, poles=poles, discrete=run.discrete, dt=dt)
    provenance = Provenance()
    provenance.add_artefact(linear.artefact)
    if rig is not None and rig_file is not None:
        provenance.add_digest(rig_file, rig.sha256)
    compared = None
    if spec is not None and compared_data is not None and compare is not None:
        provenance.add_file(compare, compared_data, role="compare")
        compared = compare_controller(linear_model, result, spec)
        run_dt = result.run_loop.dt
        if run_dt and abs(spec.sample_time - run_dt) > 1e-9 * run_dt:
            result.notes.append(f"the compared controller runs at {spec.sample_time:g} s, the design at {run_dt:g} s: "
                                "it is analysed at the design's")
    return DesignMade(result, linear, provenance, rig, run.velocity_cutoff, compared)

"""``rip design``: state feedback on a linear model, written as a ``rip.gains/1`` artefact.

The design reaches the core as one bundle (:class:`rip_cli.chain.design.DesignOptions`), the
swing-up's shape as another (:class:`rip_cli.swingup.design.SwingUpOptions`). The core is imported
inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import (
    JSON_OPTION,
    QUIET_OPTION,
    VELOCITY_CUTOFF_OPTION,
    Flags,
    command,
    flag,
    numbers,
    spec_option,
)
from rip_cli.cli.output import Output, claim_outputs, run
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.checks import parse_floats


@dataclass(frozen=True, kw_only=True)
class DesignFlags(Flags):
    """``rip design``'s options, as ``--help`` lists them."""

    linear_file: str = flag(typer.Argument(..., metavar="linear.npz", help="Linear model (rip.linear/1 artefact from rip linearize; '-' = stdin)."))
    output: str = flag(typer.Option(..., "-o", "--output", metavar="gains.npz", help="rip.gains/1 artefact to write ('-' = stdout)."))
    lqr: bool = flag(typer.Option(False, "--lqr", help="LQR (the default unless --poles is given)."))
    q: Optional[str] = flag(typer.Option(
        None, "--q", metavar="q1,q2,q3,q4",
        help=f"LQR: diagonal of Q on alpha, beta, alpha_dot, beta_dot (default {numbers(D.LQR_Q)}).",
    ))
    r: Optional[str] = flag(typer.Option(None, "--r", metavar="R", help=f"LQR: weight on the voltage, > 0 (default {D.LQR_R:g})."))
    poles: Optional[str] = flag(typer.Option(
        None, "--poles", metavar="p1,p2,p3,p4",
        help="Place the closed-loop poles instead (1/s): complex as -3+2j, in conjugate pairs; repeats allowed.",
    ))
    discrete: bool = flag(typer.Option(
        False, "--discrete",
        help="Design on the zero-order-hold model at its sample time: DLQR, or --poles placed at z = exp(p dt).",
    ))
    dt: Optional[float] = flag(spec_option(options.SAMPLE_TIME, "Sample time of the sampled model (s); default: the linear artefact's.",
                                      metavar="S"))
    export_c: Optional[Path] = flag(typer.Option(
        None, "--export-c", metavar="gains.h",
        help="Also write the controller as one C99 file for the firmware: counts to radians, velocity filter, "
        "u = -K x, clamp, one rip_update() (needs --rig).",
    ))
    rig_file: Optional[Path] = flag(typer.Option(None, "--rig", metavar="RIG.yaml", help="Rig file, for --export-c and --swing-up: encoder scales, sample time and v_max."))
    swing_up: bool = flag(typer.Option(
        False, "--swing-up", help="Add an energy swing-up and catch (from the hanging rest) to the gains; needs --rig.",
    ))
    arm_limit: Optional[float] = flag(typer.Option(None, "--arm-limit", metavar="RAD", help="Swing-up: the arm's travel limit (default: the rig's actuator.arm_limit, else pi/2)."))
    energy_gain: Optional[float] = flag(typer.Option(None, "--energy-gain", metavar="K", help="Swing-up: arm acceleration per unit of energy error (default from rho)."))
    catch_angle: Optional[float] = flag(typer.Option(
        None, "--catch-angle", metavar="RAD",
        help="Swing-up: |beta| below which the balance loop takes over (default: at most 0.6, shrunk until the balance loop holds the catch region).",
    ))
    model: Optional[Path] = flag(typer.Option(None, "--model", metavar="rho.npz", help="Swing-up: the model (rip.rho/1) to take rho from when linear.npz carries none."))
    velocity_cutoff: float = flag(VELOCITY_CUTOFF_OPTION)
    compare: Optional[Path] = flag(typer.Option(
        None, "--compare", metavar="CTRL.yaml",
        help="Show a controller file's law (the lab's own controller) on the same loop, beside the design.",
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)


    def swingup_options(self):
        """The swing-up's shape (:class:`rip_cli.swingup.design.SwingUpOptions`)."""
        from rip_cli.swingup.design import SwingUpOptions

        return SwingUpOptions(arm_limit=self.arm_limit, energy_gain=self.energy_gain, catch_angle=self.catch_angle,
                              model=self.model)

    def design_options(self):
        """What to design (:class:`rip_cli.chain.design.DesignOptions`), the weights and poles parsed."""
        from rip_cli.chain.design import DesignOptions

        return DesignOptions(
            lqr=self.lqr, discrete=self.discrete, dt=self.dt, rig_file=self.rig_file, export_c=self.export_c,
            velocity_cutoff=self.velocity_cutoff, compare=self.compare,
            q=parse_floats(self.q, "--q", count=4) if self.q is not None else None,
            r=parse_floats(self.r, "--r", count=1)[0] if self.r is not None else None,
            poles=parse_floats(self.poles, "--poles", count=4, complex_ok=True) if self.poles is not None else None,
        )


@run
@command(DesignFlags)
def design(flags: DesignFlags) -> None:
    """Design state feedback u = -K x: K, closed-loop poles and margins at the plant input.

    Example:  rip design linear.npz -o gains.npz --q 5,50,0.1,0.5 --r 1

    Poles, sampled:  rip design linear.npz -o gains.npz --poles -3+2j,-3-2j,-12,-20 --discrete

    For the firmware:  rip design linear.npz -o gains.npz --export-c gains.h --rig configs/qube_servo2.yaml

    Swing-up and catch:  rip design linear.npz -o gains.npz --swing-up --rig configs/qube_servo2.yaml --arm-limit 1.5

    Beside the lab's controller:  rip design linear.npz -o gains.npz --discrete --compare configs/controllers/qube_decar_pd.yaml
    """
    from rip_cli.artefacts.store import save_artefact
    from rip_cli.chain.design import design_from_file
    from rip_cli.core.transaction import atomic_write

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    claim_outputs(("-o", f.output), ("--export-c", f.export_c), inputs=(f.linear_file, f.rig_file, f.compare))
    shape = f.swingup_options()
    shape.check(f.swing_up, f.rig_file)
    job = design_from_file(f.linear_file, f.design_options())
    arrays, meta = job.design.arrays(), job.meta()
    swingup = None
    if f.swing_up:
        swingup = shape.design(job, progress=out.progress("designing the swing-up"))
        arrays.update(swingup.arrays())
        meta = {**job.meta(), "swingup": swingup.params.to_dict()}
    gains_sha256 = save_artefact(f.output, "rip.gains/1", arrays, meta)
    summary = job.design.to_dict()
    summary.update(source=f.linear_file, output=f.output, gains_sha256=gains_sha256, header=None,
                   swingup=None if swingup is None else swingup.to_dict(), compare=job.compare)
    if f.export_c is not None:
        text, warnings = job.header(gains_sha256, **({} if swingup is None else swingup.header_modes(job.design.K)))
        atomic_write(f.export_c, text)
        summary["header"] = str(f.export_c)
        for warning in warnings:
            out.warn(warning)
    out.emit(summary)
    if out.human:
        out.show(*render.design_tables(summary))

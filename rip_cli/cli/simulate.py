"""``rip simulate``: an experiment on a rig, written as its encoder log.

The core (NumPy, SciPy) is imported inside the command, so ``rip --help`` stays fast.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import typer

from rip_cli.cli import render
from rip_cli.cli.options import (
    JSON_OPTION,
    NO_QUANTIZE_OPTION,
    NOISE_STD_OPTION,
    QUIET_OPTION,
    SEED_OPTION,
    SUBSTEPS_OPTION,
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
from rip_cli.core.checks import parse_floats, parse_state


@dataclass(frozen=True, kw_only=True)
class SimulateFlags(Flags):
    """``rip simulate``'s options, as ``--help`` lists them."""

    rig_file: Path = flag(typer.Argument(..., metavar="RIG.yaml", help="Rig file (YAML)."))
    output: str = flag(typer.Option(..., "-o", "--output", metavar="LOG.csv", help="Encoder log to write ('-' = stdout)."))
    duration: float = flag(spec_option(options.DURATION, "Length of the run (s)."))
    excitation: str = flag(typer.Option(
        D.EXCITATION, metavar="KIND|FILE.csv",
        help="multisine, chirp, prbs, step, square, zero, or a CSV of t,v applied as the voltage.",
    ))
    amplitude: float = flag(spec_option(options.AMPLITUDE, "Peak excitation voltage (V)."))
    band: str = flag(typer.Option(
        numbers(D.BAND_HZ), metavar="LO,HI",
        help="Frequency band of multisine/chirp/prbs (Hz). The default multisine swings both shipped pendulums ±1.4 rad or more.",
    ))
    frequency: float = flag(spec_option(options.SQUARE_FREQUENCY, "Square-wave frequency (Hz)."))
    seed: int = flag(SEED_OPTION)
    x0: str = flag(typer.Option(",".join(map(repr, D.HANGING_REST)), metavar="A,B,AD,BD|random",
                                show_default="the hanging rest 0,π,0,0",
                                help="Initial state (rad, rad/s); 'random': mid-swing, from --seed."))
    substeps: Optional[int] = flag(SUBSTEPS_OPTION)
    gains: Optional[Path] = flag(typer.Option(None, metavar="gains.npz|CTRL.yaml", help="Close the loop u = -K x with these gains (gains from design --swing-up: the whole swing-up, catch and balance, with a mode column), or run a controller file (the lab's own, with its filter and clamp)."))
    velocity_cutoff: float = flag(VELOCITY_CUTOFF_OPTION)
    no_quantize: bool = flag(NO_QUANTIZE_OPTION)
    noise_std: float = flag(NOISE_STD_OPTION)
    input_delay: Optional[float] = flag(spec_option(
        options.INPUT_DELAY, metavar="SAMPLES",
        help="Input delay in samples, fractional (e.g. 1.5); replaces the rig's actuator.delay.",
    ))
    feedback: Optional[str] = flag(typer.Option(
        None, "--feedback", "--hidden-gains", metavar="GAINS.npz|k1,k2,k3,k4",
        help="A controller on the motor adds the excitation: the motor sees v - K (x - x_ref) - v0; only v is logged (as identify --feedback reads it).",
    ))
    feedback_about: str = flag(typer.Option(D.SIMULATED_FEEDBACK_ABOUT, "--feedback-about", "--hidden-about", metavar="upright|hanging", help="x_ref of --feedback."))
    feedback_v0: float = flag(typer.Option(D.FEEDBACK_V0_V, "--feedback-v0", "--hidden-v0", metavar="V", help="Voltage offset v0 of --feedback."))
    coulomb: float = flag(spec_option(options.COULOMB, "Coulomb friction torque on the arm (N m), smoothed.", metavar="NM"))
    dropouts: int = flag(spec_option(options.DROPOUTS, "Lose N runs of 5-12 samples; the time column stays regular.",
                                     metavar="N"))
    model: Optional[str] = flag(typer.Option(
        None, "--model", metavar="rho.npz", help="Simulate an identified model (rip.rho/1) through the rig's sensors and actuator."
    ))
    inner_loop: bool = flag(typer.Option(
        False, "--inner-loop", help="With --model: its identified inner loop acts too (under --gains, or adding the excitation)."
    ))
    json_out: bool = flag(JSON_OPTION)
    quiet: bool = flag(QUIET_OPTION)

    def simulate_options(self):
        """The run as the core takes it (:class:`rip_cli.chain.simulate.SimulateOptions`), checked once."""
        from rip_cli.chain.simulate import SimulateOptions

        state0 = "random" if self.x0.strip().lower() == "random" else parse_state(self.x0)
        f_lo, f_hi = parse_floats(self.band, "--band", count=2)
        return SimulateOptions(
            duration=self.duration, excitation=self.excitation, amplitude=self.amplitude, band=(f_lo, f_hi),
            frequency=self.frequency, seed=self.seed, x0=state0, substeps=self.substeps, gains=self.gains,
            velocity_cutoff=self.velocity_cutoff, quantized=not self.no_quantize, noise_std=self.noise_std,
            input_delay=self.input_delay, feedback=self.feedback, feedback_about=self.feedback_about,
            feedback_v0=self.feedback_v0, coulomb=self.coulomb, dropouts=self.dropouts, model=self.model,
            inner_loop=self.inner_loop,
        )


@run
@command(SimulateFlags)
def simulate(flags: SimulateFlags) -> None:
    """Simulate an experiment on a rig and write its encoder log.

    Example:  rip simulate configs/qube_servo2.yaml -o log.csv --duration 20 --excitation multisine

    A real lab log (hidden controller, dropped samples, start mid-swing):  rip simulate configs/qube_servo2.yaml -o log.csv --duration 4 --excitation prbs --amplitude 7 --feedback 1,-1.2,0.34,-0.11 --dropouts 2 --x0 random
    """
    from rip_cli.chain.simulate import simulate_run
    from rip_cli.core.csvtable import format_log
    from rip_cli.core.inputs import SIMULATE_BYTES_PER_SAMPLE, check_memory
    from rip_cli.core.transaction import atomic_write
    from rip_cli.loop.simulate import EXCITATIONS, n_samples
    from rip_cli.plant.rig import load_rig

    f = flags
    out = Output(f.json_out, f.quiet, data_on_stdout=(f.output == "-"))
    excitation_file = f.excitation if f.excitation not in EXCITATIONS else None
    claim_outputs(("-o", f.output), inputs=(f.rig_file, f.gains, excitation_file))
    rig = load_rig(f.rig_file)
    n = n_samples(f.duration, rig.require("sensors", "simulate").sample_time)
    check_memory(n * SIMULATE_BYTES_PER_SAMPLE, f"--duration {f.duration:g} s ({n} samples)",
                 "simulate a shorter run, or several runs with different --seed")
    progress = out.progress("simulating")  # before the options' checks, as it always was
    result = simulate_run(rig, f.simulate_options(), progress)
    for message in result.warnings:
        out.warn(message)
    atomic_write(f.output, format_log(result.columns()))
    summary = result.to_dict()
    summary.update(output=f.output, model=f.model, inner_loop=bool(f.inner_loop))
    out.emit(summary)
    out.show(*render.simulate_tables(summary, rig.name))

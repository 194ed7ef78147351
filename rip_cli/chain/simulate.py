"""``rip simulate``'s one core call: an experiment on a rig, from one bundle of options."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.loop.simulate import Simulation, simulate_experiment
from rip_cli.plant.rig import Rig


@dataclass(frozen=True, kw_only=True)
class SimulateOptions(Checked):
    """What ``rip simulate`` runs besides the rig: the excitation, the loop, what the log loses.

    Attributes
    ----------
    duration : float
        Length of the simulation [s].
    excitation : str
        A name in :data:`rip_cli.loop.simulate.EXCITATIONS`, or an excitation file: a CSV of ``t,v``, applied by zero-order hold.
    amplitude, band, frequency
        Peak voltage [V], band of multisine/chirp/prbs [Hz], square-wave frequency [Hz]
        (checked by the core for a square wave only).
    seed : int
    x0 : tuple of 4 floats or "random"
        Initial state ``(alpha, beta, alpha_dot, beta_dot)`` [rad, rad/s].
    substeps, velocity_cutoff, quantized, noise_std, input_delay
        The run's integration, the closed loop's velocity filter [Hz], the encoders, the
        input delay [samples] (``None``: the rig's).
    gains : path, optional
        Gains artefact or controller file closing the loop.
    feedback, feedback_about, feedback_v0
        A controller on the motor while the log is taken (``GAINS.npz`` or ``k1,k2,k3,k4``), its reference, its offset [V].
    coulomb, dropouts
        Coulomb friction on the arm [N m]; runs of lost samples.
    model : path, optional
        An identified plant (``rip.rho/1``) instead of the rig's; ``inner_loop``: its inner loop acts.
    """

    duration: float = checked(options.DURATION)
    excitation: str = D.EXCITATION
    amplitude: float = checked(options.AMPLITUDE)
    band: tuple[float, float] = D.BAND_HZ
    frequency: float = options.SQUARE_FREQUENCY.default
    seed: int = checked(options.SEED)
    x0: tuple[float, ...] | str = D.HANGING_REST
    substeps: int | None = checked(options.SUBSTEPS)
    gains: Path | None = None
    velocity_cutoff: float = checked(options.VELOCITY_CUTOFF)
    quantized: bool = True
    noise_std: float = checked(options.NOISE_STD)
    input_delay: float | None = checked(options.INPUT_DELAY)
    feedback: str | None = None
    feedback_about: str = D.SIMULATED_FEEDBACK_ABOUT
    feedback_v0: float = D.FEEDBACK_V0_V
    coulomb: float = checked(options.COULOMB)
    dropouts: int = checked(options.DROPOUTS)
    model: str | None = None
    inner_loop: bool = False


def simulate_run(rig: Rig, opts: SimulateOptions, progress: Callable[[int, int], None] | None = None) -> Simulation:
    """The experiment ``opts`` describes, simulated on ``rig`` (:func:`rip_cli.loop.simulate.simulate_experiment`)."""
    return simulate_experiment(
        rig, duration=opts.duration, excitation_name=opts.excitation, amplitude=opts.amplitude, band=opts.band,
        frequency=opts.frequency, seed=opts.seed, x0=opts.x0, substeps=opts.substeps, gains=opts.gains,
        velocity_cutoff=opts.velocity_cutoff, quantized=opts.quantized, noise_std=opts.noise_std, progress=progress,
        input_delay=opts.input_delay, feedback=opts.feedback, feedback_about=opts.feedback_about,
        feedback_v0=opts.feedback_v0, coulomb=opts.coulomb, dropouts=opts.dropouts, model=opts.model,
        inner_loop=opts.inner_loop,
    )

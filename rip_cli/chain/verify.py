"""``rip verify``'s one core call, from the balance or from hanging: paths and one bundle in, the result out.

The bundles say what a command is besides its files: the loop as it runs on the rig, the checks'
limits, the Monte Carlo. Each field with an :class:`~rip_cli.core.options.Option` is checked
once, when the bundle is made (:class:`~rip_cli.chain.checked.Checked`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from rip_cli.chain.checked import Checked, checked
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.swingup.checks import SwingUpLimits
from rip_cli.swingup.verify import SwingUpVerification, verify_hanging_files
from rip_cli.verify.balance import Verification, verify_files
from rip_cli.verify.batches import Limits

Progress = Callable[[int, int], None] | None


@dataclass(frozen=True, kw_only=True)
class LoopOptions(Checked):
    """What every verification shares: the loop as it runs on the rig, and the Monte Carlo around it.

    Attributes
    ----------
    velocity_cutoff : float
        The controller's velocity filter [Hz].
    monte_carlo : int
        Plants drawn around the nominal (0: none); ``spread``: their physical spread
        (``None``: :data:`rip_cli.core.defaults.SPREAD` on a rig, the covariance with a model).
    seed : int
        Noise and Monte Carlo draws.
    substeps, quantized, noise_std
        RK4 steps per sample (``None``: steps of at most 1 ms), quantized encoders, angle noise [rad].
    chunk_size : int
        Monte Carlo plants per chunk; never changes the answer.
    """

    velocity_cutoff: float = checked(options.VELOCITY_CUTOFF)
    monte_carlo: int = checked(options.MONTE_CARLO)
    spread: float | None = checked(options.SPREAD)
    seed: int = checked(options.SEED)
    substeps: int | None = checked(options.SUBSTEPS)
    quantized: bool = True
    noise_std: float = checked(options.NOISE_STD)
    chunk_size: int = D.CHUNK_PLANTS


@dataclass(frozen=True, kw_only=True)
class BalanceOptions(Checked):
    """``rip verify`` about the upright: the runs, the checks' limits, the region search.

    Attributes
    ----------
    loop : LoopOptions
    x0 : list of 4-tuples, optional
        Initial states ``(alpha, beta, alpha_dot, beta_dot)`` [rad, rad/s]; ``None``: verify's own.
    duration : float
        Length of each run [s].
    inner_loop : bool
        The model's identified inner loop runs under the gains.
    limits : Limits
    region : bool
        Search the largest initial tilt caught, up to ``region_max`` [rad].
    """

    loop: LoopOptions = field(default_factory=LoopOptions)
    x0: Sequence[tuple[float, ...]] | None = None
    duration: float = checked(options.VERIFY_DURATION)
    inner_loop: bool = False
    limits: Limits = field(default_factory=Limits)
    region: bool = False
    region_max: float = checked(options.REGION_MAX)


@dataclass(frozen=True, kw_only=True)
class HangingOptions(Checked):
    """``rip verify --x0 hanging``: the swing-up and catch from the hanging rest.

    Attributes
    ----------
    loop : LoopOptions
    duration : float, optional
        Length of each run [s]; ``None``: the catch time and
        :data:`rip_cli.core.defaults.SWINGUP_BALANCE_S` of balance.
    limits : SwingUpLimits
    """

    loop: LoopOptions = field(default_factory=LoopOptions)
    duration: float | None = checked(options.VERIFY_DURATION, default=None)
    limits: SwingUpLimits = field(default_factory=SwingUpLimits)


def verify_balance(gains, rig, model, opts: BalanceOptions, progress: Progress = None,
                   executor: Any = None) -> Verification:
    """``opts`` on the controller ``gains`` and the ``rig`` (or ``model``): :func:`rip_cli.verify.balance.verify_files`.

    ``gains`` and ``rig`` are paths, or the controller input and rig already read (each file read once)."""
    loop = opts.loop
    return verify_files(
        gains, rig, model, velocity_cutoff=loop.velocity_cutoff, inner_loop=opts.inner_loop, x0=opts.x0,
        duration=opts.duration, limits=opts.limits, monte_carlo=loop.monte_carlo, spread=loop.spread, seed=loop.seed,
        region=opts.region, region_max=opts.region_max, substeps=loop.substeps, quantized=loop.quantized,
        noise_std=loop.noise_std, progress=progress, chunk_size=loop.chunk_size, executor=executor,
    )


def verify_hanging(gains, rig, model, opts: HangingOptions, progress: Progress = None,
                   executor: Any = None) -> SwingUpVerification:
    """``opts`` from hanging: :func:`rip_cli.swingup.verify.verify_hanging_files`.

    ``gains``, ``rig``: as in :func:`verify_balance`."""
    loop = opts.loop
    return verify_hanging_files(
        gains, rig, model, duration=opts.duration, velocity_cutoff=loop.velocity_cutoff, limits=opts.limits,
        monte_carlo=loop.monte_carlo, spread=loop.spread, seed=loop.seed, substeps=loop.substeps,
        quantized=loop.quantized, noise_std=loop.noise_std, progress=progress, chunk_size=loop.chunk_size,
        executor=executor,
    )

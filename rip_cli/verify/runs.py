"""What a verify run is besides its files, as the bundles the verify core takes.

The loop as it runs on the rig and the Monte Carlo around it (:class:`LoopOptions`, shared
with the swing-up's run from hanging, :class:`rip_cli.swingup.verify.HangingOptions`), and the
run from the upright (:class:`BalanceOptions`). Each field with an
:class:`~rip_cli.core.options.Option` is checked once, when the bundle is made
(:class:`~rip_cli.core.bundles.Checked`); the command line, the chain and the report build
them, and :func:`rip_cli.verify.balance.verify_files` takes one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.verify.batches import Limits


@dataclass(frozen=True, kw_only=True)
class LoopOptions(Checked):
    """What every verify run shares: the loop as it runs on the rig, and the Monte Carlo around it.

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
    x0 : (n, 4) states, optional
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
    x0: Sequence[Sequence[float]] | np.ndarray | None = None
    duration: float = checked(options.VERIFY_DURATION)
    inner_loop: bool = False
    limits: Limits = field(default_factory=Limits)
    region: bool = False
    region_max: float = checked(options.REGION_MAX)

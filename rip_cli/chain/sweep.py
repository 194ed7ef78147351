"""``rip sweep``'s one core call: designs over a grid, each verified under the same Monte Carlo."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.verify.batches import Limits
from rip_cli.verify.sweep import DesignPoint, Sweep, sweep


@dataclass(frozen=True, kw_only=True)
class SweepOptions(Checked):
    """How every design of a sweep is made and verified.

    Attributes
    ----------
    discrete : bool
        DLQR on the sampled model instead of a continuous LQR.
    monte_carlo : int
        Plants per design (at least one; the same plants for every design).
    spread : float, optional
        Physical spread of the plants on a rig (``None``: :data:`rip_cli.core.defaults.SPREAD`);
        checked by the plants' set-up, which ignores it with a model.
    seed : int
    duration : float
        Length of each run [s].
    limits : Limits
    x0 : list of 4-tuples, optional
        Initial states [rad, rad/s]; ``None``: verify's own.
    chunk_size : int
        Monte Carlo plants per chunk; never changes the answer.
    """

    discrete: bool = False
    monte_carlo: int = checked(options.SWEEP_MONTE_CARLO)
    spread: float | None = None
    seed: int = checked(options.SEED)
    duration: float = checked(options.VERIFY_DURATION)
    limits: Limits = field(default_factory=Limits)
    x0: Sequence[tuple[float, ...]] | None = None
    chunk_size: int = D.CHUNK_PLANTS


def sweep_run(points: Sequence[DesignPoint], rig, model, opts: SweepOptions, executor: Any = None,
              progress: Callable[[int, int], None] | None = None) -> Sweep:
    """``opts`` over ``points`` on ``rig`` (or ``model``): :func:`rip_cli.verify.sweep.sweep`."""
    return sweep(points, rig, model, discrete=opts.discrete, monte_carlo=opts.monte_carlo, spread=opts.spread,
                 seed=opts.seed, duration=opts.duration, limits=opts.limits, x0=opts.x0, chunk_size=opts.chunk_size,
                 executor=executor, progress=progress)

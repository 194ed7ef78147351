"""The controllers the one closed loop runs: the protocol it asks of them (:class:`Controller`),
state feedback ``u = -K x_hat`` (:class:`StateFeedback`), a known input in open loop
(:class:`KnownInput`: the commands known in advance), and a controller's own clamp
(:func:`own_clamp`), counted as saturation wherever it acts (docs/contract.md, rip simulate and rip verify)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from rip_cli.core.checks import check_gains

#: A command within this relative distance of its controller's own clamp was clamped by it.
OWN_CLAMP_RTOL = 1e-9


@runtime_checkable
class Controller(Protocol):
    """What :class:`~rip_cli.loop.closed_loop.ClosedLoop` asks of a controller (all arrays over plants).

    Attributes
    ----------
    n_modes : int
        Number of modes (1: a single law; a swing-up controller has more).
    reads : str, optional
        What ``x_hat`` the controller is given: ``"estimate"`` (the default when the
        attribute is absent) is what a digital controller computes from the encoders;
        ``"state"`` is the true state (beta not wrapped), for a replay of a logged
        controller that rebuilds its own rates (:class:`rip_cli.loop.law.LawReplay`), or of a
        feedback acting on the simulated state in the refinement's windows;
        ``"nothing"``: the commands are known in advance (open loop, :class:`KnownInput`),
        and the controller gives them all at once with ``commands(n, n_plants)``.
    v_max : float or ndarray (n_plants,), optional
        The controller's own clamp [V] (none when the attribute is absent): a command it
        returns at ``±v_max`` was clamped by it, and counts as saturated as the
        amplifier's clamps do (docs/contract.md, rip simulate and rip verify).
    """

    @property
    def n_modes(self) -> int: ...  # read-only: a frozen dataclass's field satisfies it

    def initial_mode(self, x_hat: np.ndarray) -> np.ndarray:
        """The mode of each plant at the first sample, shape ``(n_plants,)`` int8."""

    def command(self, k: int, x_hat: np.ndarray, mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The command ``u`` (n_plants,) [V], before the amplifier's clamp, and the next mode.

        Parameters
        ----------
        k : int
            Sample index.
        x_hat : ndarray, shape (n_plants, 4)
            The controller's estimate: quantized angles, beta wrapped to [-pi, pi),
            filtered-difference velocities.
        mode : ndarray, shape (n_plants,) int8
            The mode each plant's controller is in.
        """


@dataclass(frozen=True, eq=False)
class StateFeedback:
    """The balance controller ``u = -K x_hat``: one mode.

    Parameters
    ----------
    K : array_like, shape (1, 4), (4,) or (n_plants, 4)
        Gains [V/rad, V/rad, V s/rad, V s/rad]; one row per plant, or one for all.
    """

    K: np.ndarray
    n_modes: int = field(default=1, init=False)

    def __post_init__(self):
        object.__setattr__(self, "K", check_gains(self.K, batch=True))

    def initial_mode(self, x_hat: np.ndarray) -> np.ndarray:
        return np.zeros(x_hat.shape[0], dtype=np.int8)

    def command(self, k: int, x_hat: np.ndarray, mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        K = self.K
        with np.errstate(over="ignore", invalid="ignore"):
            u = -(K[:, 0] * x_hat[:, 0] + K[:, 1] * x_hat[:, 1] + K[:, 2] * x_hat[:, 2] + K[:, 3] * x_hat[:, 3])
        return u, mode


@dataclass(frozen=True, eq=False)
class KnownInput:
    """Open loop as a controller: a known input, the commands ``v`` applied whatever the loop reads.

    Parameters
    ----------
    v : array_like, shape (n,) or (n, n_plants)
        The command of each sample [V] (one sequence for every plant, or one per plant);
        the last one holds beyond its end.
    """

    v: np.ndarray
    n_modes: int = field(default=1, init=False)
    reads: str = field(default="nothing", init=False)

    def __post_init__(self):
        object.__setattr__(self, "v", np.asarray(self.v, dtype=float))

    def initial_mode(self, x_hat: np.ndarray) -> np.ndarray:
        return np.zeros(x_hat.shape[0], dtype=np.int8)

    def commands(self, n: int, n_plants: int) -> np.ndarray:
        """The commands of ``n`` samples for ``n_plants`` plants, shape (n, n_plants) [V]."""
        v = self.v if self.v.shape[0] else np.zeros(1)
        v = v[:n] if v.shape[0] >= n else v[np.minimum(np.arange(n), v.shape[0] - 1)]
        return np.broadcast_to(v.reshape(n, -1), (n, n_plants))

    def command(self, k: int, x_hat: np.ndarray, mode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.commands(k + 1, x_hat.shape[0])[k], mode


def own_clamp(controller) -> np.ndarray | None:
    """The controller's own clamp [V] (its ``v_max``: () or (n_plants,)), or None when it has none."""
    own = np.asarray(getattr(controller, "v_max", math.inf), dtype=float)
    return own if np.any(np.isfinite(own)) else None

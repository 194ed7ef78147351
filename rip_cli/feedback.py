"""A linear state feedback acting on the motor while a log was recorded.

Real logs are often taken under a controller: a stabilising LQR on the arm about the
hanging rest, a safety loop, a balance controller. The logger then records the
excitation ``v`` only, while the motor sees::

    v_applied = v - K (x - x_ref) - v0

with ``x = [alpha, beta, alpha_dot, beta_dot]``, ``x_ref`` the upright (``beta = 0``) or
the hanging rest (``beta = pi``), and ``v0`` a constant voltage offset [V]. The
identification and every simulation of an identified plant with its inner loop use this
one definition (see docs/contract.md, "closed-loop logs").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

#: Where the feedback's reference state sits, by name.
REFERENCES = ("upright", "hanging")


def reference_state(about: str) -> np.ndarray:
    """``x_ref`` (4,) of a feedback about ``"upright"`` (beta = 0) or ``"hanging"`` (beta = pi)."""
    if about not in REFERENCES:
        raise InputError(f"--feedback-about must be one of {', '.join(REFERENCES)}, got {about!r}")
    return np.array([0.0, 0.0 if about == "upright" else math.pi, 0.0, 0.0])


@dataclass(frozen=True)
class Feedback:
    """``v_applied = v - K (x - x_ref) - v0``.

    Attributes
    ----------
    K : ndarray, shape (4,)
        Gains on ``alpha`` [V/rad], ``beta`` [V/rad], ``alpha_dot``, ``beta_dot`` [V s/rad].
    about : str
        ``"upright"`` or ``"hanging"``: the reference state ``x_ref``.
    v0 : float
        Constant voltage offset [V].
    cov : ndarray, shape (5, 5) or None
        Covariance of ``[K, v0]`` when the feedback was estimated, else None (known).
    """

    K: np.ndarray
    about: str = "upright"
    v0: float = 0.0
    cov: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self):
        K = np.asarray(self.K, dtype=float).reshape(-1)
        if K.shape != (4,):
            raise InputError(f"feedback gains K have {K.size} entries; expected 4 (k1,k2,k3,k4)")
        if not np.all(np.isfinite(K)) or not math.isfinite(self.v0):
            raise InputError("feedback gains and offset must be finite numbers")
        reference_state(self.about)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "v0", float(self.v0))

    @property
    def x_ref(self) -> np.ndarray:
        """Reference state (4,)."""
        return reference_state(self.about)

    @property
    def estimated(self) -> bool:
        return self.cov is not None

    def error(self, x) -> np.ndarray:
        """``x - x_ref`` with the pendulum difference wrapped to (-pi, pi]; shape of ``x`` (..., 4)."""
        e = np.asarray(x, dtype=float) - self.x_ref
        e[..., 1] = np.remainder(e[..., 1] + math.pi, 2 * math.pi) - math.pi
        return e

    def applied(self, v, x) -> np.ndarray:
        """Voltage the motor saw: ``v - K (x - x_ref) - v0``.

        Parameters
        ----------
        v : array_like, shape (...)
            Logged excitation [V].
        x : array_like, shape (..., 4)
            State at the same samples.
        """
        return np.asarray(v, dtype=float) - self.error(x) @ self.K - self.v0

"""rip's angle frame and a log's: signs, the pendulum's offset, the voltage's sign, wrapping.

rip's state is ``x = [alpha, beta, alpha_dot, beta_dot]`` with ``beta = 0`` upright. A
log, a controller file and a rig's encoders may read the angles with other signs and the
pendulum zeroed elsewhere (hanging, say), and the voltage with the other sign. One type,
:class:`AngleFrame`, says how they map onto rip's (docs/contract.md, "Log options" and
"Controller file")::

    alpha = alpha_sign * a
    beta  = beta_offset + beta_sign * b
    v_rip = v_sign * v

with ``a``, ``b``, ``v`` as logged. :func:`wrap` is the one wrapping of an angle to
[-pi, pi) (the pendulum's error of a law, the estimate of a loop, a phase).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from rip_cli.core.errors import InputError

TWO_PI = 2.0 * math.pi
#: The frame's fields, as log options, a controller file's ``angles`` and the artefacts' meta name them.
FRAME_KEYS = ("alpha_sign", "beta_sign", "beta_offset", "v_sign")


def wrap(angle):
    """``angle`` [rad] wrapped to [-pi, pi) (``remainder(angle + pi, 2 pi) - pi``); shape of ``angle``."""
    return np.remainder(np.asarray(angle, dtype=float) + math.pi, TWO_PI) - math.pi


@dataclass(frozen=True)
class AngleFrame:
    """How a log's angles and voltage map onto rip's (see the module).

    Attributes
    ----------
    alpha_sign, beta_sign : {1, -1}
    beta_offset : float
        rad: what rip's ``beta`` is where the log's pendulum reads 0 (``pi``: zeroed hanging).
    v_sign : {1, -1}
    """

    alpha_sign: int = 1
    beta_sign: int = 1
    beta_offset: float = 0.0
    v_sign: int = 1

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], where: str) -> "AngleFrame":
        """The frame a mapping records (a gains' lineage's log options), absent keys rip's own.

        Raises :class:`InputError` naming ``where`` and the key: a sign not 1 or -1, an
        offset that is no finite angle.
        """
        read: dict = {}
        for key in FRAME_KEYS:
            value = values.get(key, 0.0 if key == "beta_offset" else 1)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or (
                key != "beta_offset" and value not in (1, -1)
            ):
                raise InputError(f"{where} '{key}' is {value!r}; expected "
                                 + ("a finite angle" if key == "beta_offset" else "1 or -1"))
            read[key] = float(value) if key == "beta_offset" else int(value)
        return cls(**read)

    def to_dict(self) -> dict:
        """``{alpha_sign, beta_sign, beta_offset, v_sign}`` as plain numbers."""
        return {"alpha_sign": self.alpha_sign, "beta_sign": self.beta_sign,
                "beta_offset": self.beta_offset, "v_sign": self.v_sign}

    def angles(self, a, b) -> tuple[np.ndarray, np.ndarray]:
        """rip's ``(alpha, beta)`` [rad] of the log's ``a``, ``b`` [rad]; shapes of ``a``, ``b``."""
        return self.alpha_sign * np.asarray(a, dtype=float), self.beta_offset + self.beta_sign * np.asarray(b, dtype=float)

    def voltage(self, v) -> np.ndarray:
        """rip's voltage [V] of the logged ``v`` [V]; shape of ``v``."""
        return self.v_sign * np.asarray(v, dtype=float)

    def angle(self, index: int, value: float) -> float:
        """rip's angle ``index`` (0: alpha, 1: beta) of a logged number [rad]."""
        return float(self.reference_map[index, 0] * float(value) + self.reference_map[index, 1])

    @property
    def reference_map(self) -> np.ndarray:
        """``[[alpha_sign, 0], [beta_sign, beta_offset]]`` (2, 2): ``rip = offset + sign * logged``."""
        return np.array([[self.alpha_sign, 0.0], [self.beta_sign, self.beta_offset]], dtype=float)

    @property
    def state_signs(self) -> np.ndarray:
        """``[alpha_sign, beta_sign, alpha_sign, beta_sign]`` (4,): the signs of a state's entries."""
        return np.array([self.alpha_sign, self.beta_sign, self.alpha_sign, self.beta_sign], dtype=float)

"""Rig files: the physical plant, its sensors and its actuator.

A rig file is YAML (read with a safe loader) laid out as in docs/contract.md::

    name: qube-servo-2
    plant:    {J0: ..., J1: ..., m1: ..., L0: ..., l1: ..., C0: ..., C1: ...,
               k: ..., R: ..., J_M: ..., B_M: ..., g: 9.81}
    sensors:  {sample_time: 0.002, alpha_cpr: 2048, beta_cpr: 2048}
    actuator: {v_max: 10.0, delay: 0}

Every value is validated once, here, with a message that names the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .validation import MAX_SAMPLE_TIME

#: Plant parameters in the order of docs/contract.md, with their units.
PLANT_UNITS = {
    "J0": "kg m^2",
    "J1": "kg m^2",
    "m1": "kg",
    "L0": "m",
    "l1": "m",
    "C0": "N m s/rad",
    "C1": "N m s/rad",
    "k": "N m/A",
    "R": "ohm",
    "J_M": "kg m^2",
    "B_M": "N m s/rad",
    "g": "m/s^2",
}
PLANT_KEYS = tuple(PLANT_UNITS)
# Masses, lengths, inertias, resistance and the motor constant must be positive;
# frictions and the rotor inertia may be zero; B_M takes the sign the notes give it.
_POSITIVE = {"J0", "J1", "m1", "L0", "l1", "k", "R", "g"}
_NON_NEGATIVE = {"C0", "C1", "J_M"}
#: Longest input delay [samples] (and, in validation.py, longest sample time): beyond
#: them a value is a typo (ms for s), not a rig.
MIN_SAMPLE_TIME = 1e-6
MAX_DELAY = 100
MAX_CPR = 10**9


@dataclass(frozen=True)
class Plant:
    """Physical parameters of (9-1)…(9-3), SI units.

    Fields may be floats (one plant) or arrays of a common shape (a batch of plants,
    for Monte Carlo); :meth:`phi` and :meth:`rho` broadcast over them.
    """

    J0: Any
    J1: Any
    m1: Any
    L0: Any
    l1: Any
    C0: Any
    C1: Any
    k: Any
    R: Any
    J_M: Any
    B_M: Any
    g: Any = 9.81

    def phi(self) -> np.ndarray:
        """Lumped parameters phi1…phi7 of (9-4), shape ``(..., 7)``."""
        # As float64 arrays, so absurd values overflow to inf (and are then refused)
        # instead of raising from Python float arithmetic.
        J0, J1, m1, L0, l1, C0, C1, k, R, J_M, B_M, g = (
            np.asarray(getattr(self, key), dtype=float) for key in PLANT_KEYS
        )
        with np.errstate(over="ignore", invalid="ignore"):
            return np.stack(
                np.broadcast_arrays(
                    J_M + J0 + m1 * L0**2,
                    m1 * L0 * l1,
                    m1 * l1**2,
                    C0 + k**2 / R - B_M,
                    C1,
                    k / R,
                    m1 * g * l1,
                ),
                axis=-1,
            )

    def rho(self) -> np.ndarray:
        """Normalized parameters ``rho_k = phi_k / (J1 + phi3)``, shape ``(..., 7)``."""
        phi = self.phi()
        with np.errstate(over="ignore", invalid="ignore"):
            return phi / (np.asarray(self.J1, dtype=float) + phi[..., 2])[..., None]

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def scaled(self, factors: dict[str, np.ndarray]) -> "Plant":
        """A plant (or batch) with some parameters multiplied by ``factors[key]``."""
        unknown = set(factors) - set(PLANT_KEYS)
        if unknown:
            raise InputError(f"unknown plant parameter(s) {sorted(unknown)}")
        values = self.as_dict()
        for key, factor in factors.items():
            values[key] = values[key] * np.asarray(factor, dtype=float)
        return Plant(**values)


@dataclass(frozen=True)
class Sensors:
    """Encoders and logging period.

    ``alpha_cpr``/``beta_cpr`` are counts per revolution, ``None`` for an ideal sensor.
    """

    sample_time: float
    alpha_cpr: int | None = None
    beta_cpr: int | None = None

    @property
    def alpha_step(self) -> float | None:
        """One encoder count of the arm, rad (``None`` for an ideal sensor)."""
        return None if self.alpha_cpr is None else 2 * math.pi / self.alpha_cpr

    @property
    def beta_step(self) -> float | None:
        """One encoder count of the pendulum, rad (``None`` for an ideal sensor)."""
        return None if self.beta_cpr is None else 2 * math.pi / self.beta_cpr


@dataclass(frozen=True)
class Actuator:
    """Amplifier: symmetric saturation ``v_max`` [V] and a delay in whole samples."""

    v_max: float = math.inf
    delay: int = 0


@dataclass(frozen=True)
class Rig:
    """A whole rig: plant, sensors, actuator, and where it came from."""

    name: str
    plant: Plant
    sensors: Sensors | None
    actuator: Actuator | None
    source: str = "<rig>"

    def require(self, section: str, purpose: str) -> Any:
        """The ``sensors`` or ``actuator`` section, or an error saying ``purpose`` needs it."""
        value = getattr(self, section)
        if value is None:
            raise InputError(
                f"rig file {self.source}: has no '{section}' section, which {purpose} needs"
            )
        return value


def load_rig(path: str | Path) -> Rig:
    """Read and validate a rig file.

    Raises
    ------
    InputError
        The file is missing or not YAML, or a key is unknown, missing or out of range.
    """
    import yaml

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"rig file {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"rig file {path}: cannot be read ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise InputError(f"rig file {path}: not valid YAML{where}") from None
    return rig_from_dict(data, source=str(path))


def rig_from_dict(data: Any, source: str = "<rig>") -> Rig:
    """Validate a parsed rig document (see :func:`load_rig`)."""
    where = f"rig file {source}"
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping with 'plant', 'sensors', 'actuator'")
    _no_unknown(data, {"name", "plant", "sensors", "actuator"}, where, "")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, (str, int, float)):
        raise InputError(f"{where}: 'name' must be text")

    plant_doc = _section(data, "plant", where, required=True)
    _no_unknown(plant_doc, set(PLANT_KEYS), where, "plant.")
    values = {}
    for key in PLANT_KEYS:
        if key not in plant_doc:
            if key == "g":
                continue
            raise InputError(f"{where}: missing required key 'plant.{key}' [{PLANT_UNITS[key]}]")
        value = _number(plant_doc[key], where, f"plant.{key}")
        if key in _POSITIVE and not value > 0:
            raise InputError(f"{where}: 'plant.{key}' must be positive, got {value:g}")
        if key in _NON_NEGATIVE and value < 0:
            raise InputError(f"{where}: 'plant.{key}' must be zero or positive, got {value:g}")
        values[key] = value
    plant = Plant(**values)
    _check_model(plant, where)

    sensors = None
    sensors_doc = _section(data, "sensors", where, required=False)
    if sensors_doc is not None:
        _no_unknown(sensors_doc, {"sample_time", "alpha_cpr", "beta_cpr"}, where, "sensors.")
        if "sample_time" not in sensors_doc:
            raise InputError(f"{where}: missing required key 'sensors.sample_time' [s]")
        dt = _number(sensors_doc["sample_time"], where, "sensors.sample_time")
        if not MIN_SAMPLE_TIME <= dt <= MAX_SAMPLE_TIME:
            raise InputError(
                f"{where}: 'sensors.sample_time' must be between {MIN_SAMPLE_TIME:g} and {MAX_SAMPLE_TIME:g} s, "
                f"got {dt:g}"
            )
        sensors = Sensors(
            sample_time=dt,
            alpha_cpr=_cpr(sensors_doc.get("alpha_cpr"), where, "sensors.alpha_cpr"),
            beta_cpr=_cpr(sensors_doc.get("beta_cpr"), where, "sensors.beta_cpr"),
        )

    actuator = None
    actuator_doc = _section(data, "actuator", where, required=False)
    if actuator_doc is not None:
        _no_unknown(actuator_doc, {"v_max", "delay"}, where, "actuator.")
        v_max = actuator_doc.get("v_max")
        v_max = math.inf if v_max is None else _number(v_max, where, "actuator.v_max")
        if not v_max > 0:
            raise InputError(f"{where}: 'actuator.v_max' must be positive, got {v_max:g}")
        delay = actuator_doc.get("delay", 0)
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY:
            raise InputError(
                f"{where}: 'actuator.delay' must be a whole number of samples, 0 to {MAX_DELAY}, got {delay!r}"
            )
        actuator = Actuator(v_max=v_max, delay=delay)

    return Rig(name=str(name), plant=plant, sensors=sensors, actuator=actuator, source=source)


def _check_model(plant: Plant, where: str) -> None:
    """Each value can be in range and the whole still not be a pendulum (overflow, B_M)."""
    from .model import consistency_problems

    with np.errstate(all="ignore"):
        rho = plant.rho()
    problems = consistency_problems(rho)
    if problems:
        raise InputError(
            f"{where}: the plant parameters do not describe a physical pendulum: {problems[0]} "
            f"(rho from (9-4): {', '.join(f'{v:.4g}' for v in rho)})"
        )


def _section(data: dict, key: str, where: str, required: bool) -> dict | None:
    if key not in data or data[key] is None:
        if required:
            raise InputError(f"{where}: missing required section '{key}'")
        return None
    if not isinstance(data[key], dict):
        raise InputError(f"{where}: '{key}' must be a mapping of keys to values")
    return data[key]


def _no_unknown(doc: dict, allowed: set[str], where: str, prefix: str) -> None:
    unknown = [str(k) for k in doc if k not in allowed]
    if unknown:
        raise InputError(
            f"{where}: unknown key '{prefix}{unknown[0]}' (expected one of: "
            f"{', '.join(sorted(allowed))})"
        )


def _number(value: Any, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: '{key}' must be a number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:  # a YAML integer with hundreds of digits
        raise InputError(f"{where}: '{key}' is too large, got {repr(value)[:20]}…") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: '{key}' must be finite, got {value}")
    return value


def _cpr(value: Any, where: str, key: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_CPR:
        raise InputError(
            f"{where}: '{key}' must be a positive whole number of counts per revolution "
            f"(at most {MAX_CPR:.0e}) or null, got {repr(value)[:20]}"
        )
    return value

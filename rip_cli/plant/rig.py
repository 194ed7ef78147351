"""Rig files: the physical plant, its sensors and its actuator.

A rig file is YAML (read with a safe loader) laid out as in docs/contract.md::

    name: qube-servo-2
    plant:    {J0: ..., J1: ..., m1: ..., L0: ..., l1: ..., C0: ..., C1: ...,
               k: ..., R: ..., J_M: ..., B_M: ..., g: 9.81}
    sensors:  {sample_time: 0.002, alpha_cpr: 2048, beta_cpr: 2048}
    actuator: {v_max: 10.0, delay: 0}

Every value is checked once, here, with a message that names the file and the key.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np

from rip_cli.core.errors import InputError
from rip_cli.core.inputs import describe_content, read_input_bytes, sha256_bytes
from rip_cli.core.messages import clip, size_text
from rip_cli.core.options import INPUT_DELAY, SAMPLE_TIME
from rip_cli.core.transaction import note_warnings
from rip_cli.core.yamlio import load_yaml
from rip_cli.plant.model import PLANT_KEYS, PLANT_UNITS, Plant, consistency_problems

# Masses, lengths, inertias, resistance and the motor constant must be positive;
# frictions and the rotor inertia may be zero; B_M takes the sign the notes give it.
_POSITIVE = {"J0", "J1", "m1", "L0", "l1", "k", "R", "g"}
_NON_NEGATIVE = {"C0", "C1", "J_M"}
MAX_CPR = 10**9
#: Longest rig name [characters]: it titles tables, plots and the report.
MAX_NAME = 200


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
    """Amplifier: symmetric saturation ``v_max`` [V] and a delay in whole samples; and the
    arm's travel ``arm_limit`` [rad] either side of its zero (None: not given), which the
    swing-up keeps the arm within."""

    v_max: float = math.inf
    delay: int = 0
    arm_limit: float | None = None


@dataclass(frozen=True)
class Rig:
    """A whole rig: plant, sensors, actuator, and where it came from."""

    name: str
    plant: Plant
    sensors: Sensors | None
    actuator: Actuator | None
    source: str = "<rig>"
    #: Values outside the range of lab pendulums (:data:`PLAUSIBLE`), one message each.
    warnings: tuple[str, ...] = ()
    #: sha256 of the file's bytes as read ("" for a rig made in memory): provenance and the
    #: gains' lineage compare it without reading the file again.
    sha256: str = dataclasses.field(default="", compare=False)

    def to_dict(self) -> dict:
        """The rig as read: ``name``, ``plant``, ``sensors``, ``actuator`` (None if absent), ``warnings``."""
        return {
            "name": self.name,
            "plant": {key: float(value) for key, value in self.plant.as_dict().items()},
            "sensors": None if self.sensors is None else dataclasses.asdict(self.sensors),
            "actuator": None if self.actuator is None else {
                "v_max": self.actuator.v_max if math.isfinite(self.actuator.v_max) else None,
                "delay": self.actuator.delay, "arm_limit": self.actuator.arm_limit},
            "warnings": list(self.warnings),
        }

    def require(self, section: str, purpose: str) -> Any:
        """The ``sensors`` or ``actuator`` section, or an error saying ``purpose`` needs it."""
        value = getattr(self, section)
        if value is None:
            raise InputError(
                f"rig file {self.source}: has no '{section}' section, which {purpose} needs"
            )
        return value


def load_rig(path: str | Path, data: bytes | None = None) -> Rig:
    """Read and check a rig file (``data``: its bytes, when the caller has read them already).

    Numbers are read as people type them (``5e-5``, ``1E3``, ``.5``, see
    :mod:`rip_cli.core.yamlio`); every bad key is reported at once; values outside the range
    of lab pendulums are kept but named in :attr:`Rig.warnings`.

    Raises
    ------
    InputError
        The file is missing, not YAML (or another kind of file: an artefact, a log),
        or keys are unknown, missing or out of range (all of them in one message).
    """
    doc, data = read_yaml_file(path, "rig file", "a YAML rig file", data=data)
    rig = dataclasses.replace(rig_from_dict(doc, source=str(path)), sha256=sha256_bytes(data))
    note_warnings(rig.warnings)
    return rig


def read_yaml_file(path: str | Path, what: str, kind: str, max_bytes: int | None = None,
                   data: bytes | None = None) -> tuple[Any, bytes]:
    """The parsed YAML document of ``path`` and its bytes, for a ``what`` (``"rig file"``)
    whose :func:`~rip_cli.core.inputs.describe_content` is ``kind`` (``"a YAML rig file"``);
    ``max_bytes`` is a size limit of its own, below the command's input limit; ``data`` the
    file's bytes when the caller has read them already (each file is read once per run).

    Raises
    ------
    InputError
        The file is missing, too large, not UTF-8 or not YAML, or it is another kind of
        file (an artefact, a log, a rig file for a controller file...), named as such.
    """
    where = f"{what} {path}"
    if data is None:
        data = read_input_bytes(path, what)
    if max_bytes is not None and len(data) > max_bytes:
        raise InputError(f"{where}: is {size_text(len(data))}, above the {size_text(max_bytes)} a {what} may have")
    found = describe_content(data)
    if found is not None and found not in (kind, "CSV text (an encoder log?)"):
        raise InputError(f"{where}: is {found}, not {kind} (arguments swapped?)")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{where}: is not UTF-8 text, so not {kind}") from None
    doc = load_yaml(text, where)
    if not isinstance(doc, dict) and found == "CSV text (an encoder log?)":
        raise InputError(f"{where}: is {found}, not {kind} (arguments swapped?)")
    return doc, data


class Problems:
    """Every problem of one rig file, reported together in one message."""

    def __init__(self, where: str):
        self.where = where
        self.items: list[str] = []

    def add(self, message: str) -> None:
        self.items.append(message)

    def raise_any(self) -> None:
        if len(self.items) == 1:
            raise InputError(f"{self.where}: {self.items[0]}")
        if self.items:
            listed = "; ".join(f"({i}) {item}" for i, item in enumerate(self.items, 1))
            raise InputError(f"{self.where}: {len(self.items)} problems: {listed}")


#: Values found on lab rotary pendulums, from the QUBE to geared SRV02-class rigs with a
#: margin either side; outside them a value is more likely a unit slip (mm for m, g for
#: kg) than a rig, and is warned about (not refused: a new rig may differ).
PLAUSIBLE = {
    "plant.J0": (1e-6, 0.1),
    "plant.J1": (1e-7, 0.1),
    "plant.m1": (1e-3, 5.0),
    "plant.L0": (0.02, 1.0),
    "plant.l1": (0.01, 1.0),
    "plant.C0": (0.0, 0.5),
    "plant.C1": (0.0, 0.5),
    "plant.k": (1e-3, 5.0),
    "plant.R": (0.1, 100.0),
    "plant.J_M": (0.0, 0.1),
    "plant.B_M": (-0.5, 0.5),
    "plant.g": (9.7, 9.9),
    "sensors.sample_time": (5e-5, 0.02),
    "actuator.v_max": (1.0, 60.0),
}


def _plausibility(values: dict[str, float], where: str) -> list[str]:
    warnings = []
    for key, value in values.items():
        low, high = PLAUSIBLE.get(key, (-math.inf, math.inf))
        if not low <= value <= high:
            unit = PLANT_UNITS.get(key.partition(".")[2], "") if key.startswith("plant.") else (
                "s" if key == "sensors.sample_time" else "V")
            warnings.append(
                f"{where}: '{key}' = {value:g} {unit} is outside the range of lab pendulums "
                f"({low:g} to {high:g} {unit}); check its units"
            )
    return warnings


def rig_from_dict(data: Any, source: str = "<rig>") -> Rig:
    """Check a parsed rig document (see :func:`load_rig`)."""
    where = f"rig file {source}"
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping with 'plant', 'sensors', 'actuator'")
    problems = Problems(where)
    no_unknown_keys(data, {"name", "plant", "sensors", "actuator"}, problems, "")
    name = _name(data, source, problems)
    checked: dict[str, float] = {}
    values = _plant_values(data, problems, checked)
    sensors = _sensors(data, problems, checked)
    actuator = _actuator(data, problems, checked)
    problems.raise_any()
    plant = Plant(**values)
    _check_model(plant, where)
    return Rig(name=str(name), plant=plant, sensors=sensors, actuator=actuator, source=source,
               warnings=tuple(_plausibility(checked, where)))


def _name(data: dict, source: str, problems: Problems) -> str | int | float:
    """The rig's ``name`` (the file's stem when it is missing or refused, named in ``problems``)."""
    name = data.get("name", Path(source).stem)
    if not isinstance(name, (str, int, float)) or isinstance(name, bool):
        problems.add("'name' must be text")
        name = Path(source).stem
    elif len(str(name)) > MAX_NAME:
        problems.add(f"'name' is {len(str(name))} characters long; at most {MAX_NAME}")
        name = Path(source).stem
    return name


def _plant_values(data: dict, problems: Problems, checked: dict[str, float]) -> dict[str, float]:
    """The ``plant`` section's accepted values [SI] by key (also into ``checked``, for the plausibility
    warnings); what is missing or refused is named in ``problems``."""
    plant_doc = _section(data, "plant", problems, required=True)
    values = {}
    if plant_doc is not None:
        no_unknown_keys(plant_doc, set(PLANT_KEYS), problems, "plant.")
        for key in PLANT_KEYS:
            if key not in plant_doc:
                if key != "g":
                    problems.add(f"missing required key 'plant.{key}' [{PLANT_UNITS[key]}]")
                continue
            value = read_number(plant_doc[key], problems, f"plant.{key}")
            if value is None:
                continue
            if key in _POSITIVE and not value > 0:
                problems.add(f"'plant.{key}' must be positive, got {value:g}")
            elif key in _POSITIVE and value < sys.float_info.min:
                # A subnormal float: its products underflow to 0 in the model (9-8).
                problems.add(f"'plant.{key}' = {value:g} [{PLANT_UNITS[key]}] is too small to compute with "
                             f"(below {sys.float_info.min:.3g})")
            elif key in _NON_NEGATIVE and value < 0:
                problems.add(f"'plant.{key}' must be zero or positive, got {value:g}")
            else:
                values[key] = value
                checked[f"plant.{key}"] = value
    return values


def _sensors(data: dict, problems: Problems, checked: dict[str, float]) -> Sensors | None:
    """The ``sensors`` section (None without one, or when refused: named in ``problems``)."""
    sensors = None
    sensors_doc = _section(data, "sensors", problems, required=False)
    if sensors_doc is not None:
        no_unknown_keys(sensors_doc, {"sample_time", "alpha_cpr", "beta_cpr"}, problems, "sensors.")
        dt = read_sample_time(sensors_doc, problems, "sensors.")
        cprs = [_cpr(sensors_doc.get(key), problems, f"sensors.{key}") for key in ("alpha_cpr", "beta_cpr")]
        if dt is not None:
            checked["sensors.sample_time"] = dt
            sensors = Sensors(sample_time=dt, alpha_cpr=cprs[0], beta_cpr=cprs[1])
    return sensors


def _actuator(data: dict, problems: Problems, checked: dict[str, float]) -> Actuator | None:
    """The ``actuator`` section (None without one, or when refused: named in ``problems``)."""
    actuator = None
    actuator_doc = _section(data, "actuator", problems, required=False)
    if actuator_doc is not None:
        no_unknown_keys(actuator_doc, {"v_max", "delay", "arm_limit"}, problems, "actuator.")
        v_max = actuator_doc.get("v_max")
        v_max = math.inf if v_max is None else read_number(v_max, problems, "actuator.v_max")
        if v_max is not None and not v_max > 0:
            problems.add(f"'actuator.v_max' must be positive, got {v_max:g}")
            v_max = None
        elif v_max is not None and math.isfinite(v_max):
            checked["actuator.v_max"] = v_max
        delay = actuator_doc.get("delay", 0)
        if isinstance(delay, bool) or not isinstance(delay, int) or not INPUT_DELAY.accepts(delay):
            problems.add(f"'actuator.delay' must be a whole number of samples, 0 to {INPUT_DELAY.high:g}, "
                         f"got {clipped(delay)}")
            delay = None
        arm_limit = actuator_doc.get("arm_limit")
        if arm_limit is not None:
            arm_limit = read_number(arm_limit, problems, "actuator.arm_limit")
            if arm_limit is not None and not (math.isfinite(arm_limit) and 0 < arm_limit <= 2 * math.pi):
                problems.add(f"'actuator.arm_limit' must be an angle in (0, 2 pi] rad, got {arm_limit:g}")
                arm_limit = None
            bad_arm = arm_limit is None
        else:
            bad_arm = False
        if v_max is not None and delay is not None and not bad_arm:
            actuator = Actuator(v_max=v_max, delay=delay, arm_limit=arm_limit)
    return actuator


def _check_model(plant: Plant, where: str) -> None:
    """Each value can be in range and the whole still not be a pendulum (overflow, B_M)."""
    with np.errstate(all="ignore"):
        rho = plant.rho()
    problems = consistency_problems(rho)
    if problems:
        raise InputError(
            f"{where}: the plant parameters do not describe a physical pendulum: {problems[0]} "
            f"(rho from (9-4): {', '.join(f'{v:.4g}' for v in rho)})"
        )


def clipped(value: Any) -> str:
    """``value`` quoted for a message, cut to 40 characters."""
    return clip(value, 40)


def _section(data: dict, key: str, problems: Problems, required: bool) -> dict | None:
    if key not in data or data[key] is None:
        if required:
            problems.add(f"missing required section '{key}'")
        return None
    if not isinstance(data[key], dict):
        problems.add(f"'{key}' must be a mapping of keys to values")
        return None
    return data[key]


def no_unknown_keys(doc: dict, allowed: set[str], problems: Problems, prefix: str) -> None:
    """Add to ``problems`` every key of ``doc`` not in ``allowed`` (named with ``prefix``)."""
    for key in doc:
        if key not in allowed:
            problems.add(f"unknown key '{prefix}{clipped(str(key)).strip(chr(39))}' (expected one of: "
                         f"{', '.join(sorted(allowed))})")


def read_sample_time(doc: dict, problems: Problems, prefix: str = "") -> float | None:
    """``doc["sample_time"]`` [s] within the contract's sample-time range (docs/contract.md,
    Every command), or None with the problem added; ``prefix`` places the key (``sensors.``)."""
    key = f"{prefix}sample_time"
    if "sample_time" not in doc:
        problems.add(f"missing required key '{key}' [s]")
        return None
    dt = read_number(doc["sample_time"], problems, key)
    if dt is not None and not SAMPLE_TIME.accepts(dt):
        problems.add(cast(str, SAMPLE_TIME.refusal(dt, f"'{key}'")))
        return None
    return dt


def read_number(value: Any, problems: Problems, key: str) -> float | None:
    """``value`` as a finite float, or None with the problem named under ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = ""
        if isinstance(value, str):
            try:
                float(value.strip())
                hint = " (it is quoted: remove the quotes)"
            except ValueError:
                pass
        problems.add(f"'{key}' must be a number, got {clipped(value)}{hint}")
        return None
    try:
        value = float(value)
    except OverflowError:  # a YAML integer with hundreds of digits
        problems.add(f"'{key}' is too large, got {clipped(value)}")
        return None
    if not math.isfinite(value):
        problems.add(f"'{key}' must be finite, got {value}")
        return None
    return value


def _cpr(value: Any, problems: Problems, key: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 < value <= MAX_CPR:
        problems.add(
            f"'{key}' must be a positive whole number of counts per revolution "
            f"(at most {MAX_CPR:.0e}) or null, got {clipped(value)}"
        )
        return None
    return value

"""Controller files: the controller that ran on the rig while a log was taken.

A controller file is YAML (read through :mod:`rip_cli.core.yamlio`) laid out as in
docs/contract.md ("Controller file")::

    sample_time: 0.002
    angles: {alpha_sign: 1, beta_sign: -1, beta_offset: 0}
    law: pd                       # or state-feedback with K: [k1, k2, k3, k4]
    kp: {alpha: 2.0, beta: 35.0}
    kd: {alpha: 2.0, beta: 3.0}
    velocity: {filter: backward-euler, tau: 50.0}
    reference: {alpha: target_theta, beta: target_alpha}
    feedforward: feedforward
    v_max: 10.0
    delay: 0
    voltage: applied

The law is written in the log's own angles (the readings as that controller saw them);
``angles`` says how those map to rip's, as ``identify --alpha-sign`` etc. do. Every value
is checked once, here, with one message naming the file and every bad key, as
:mod:`rip_cli.plant.rig` does for rig files (whose helpers it reuses).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence, cast

import numpy as np

from rip_cli.core.checks import parse_angle
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ
from rip_cli.core.errors import InputError
from rip_cli.core.frame import FRAME_KEYS, AngleFrame
from rip_cli.core.inputs import describe_content
from rip_cli.core.options import INPUT_DELAY
from rip_cli.core.transaction import note_warnings
from rip_cli.core.velocity_filter import DISCRETISATIONS, VelocityFilter, tau_pole
from rip_cli.core.yamlio import load_yaml
from rip_cli.plant.rig import PLAUSIBLE, Problems, clipped, no_unknown_keys, read_number, read_sample_time, read_yaml_file

LAWS = ("pd", "state-feedback")
VOLTAGES = ("applied", "excitation")
#: The two angles of the log, in the order of the gains' entries.
ANGLES = ("alpha", "beta")
#: The velocity filter's corner when the file gives none [rad/s]: rip's own 8 Hz.
DEFAULT_TAU = 2.0 * math.pi * VELOCITY_CUTOFF_HZ
_TOP_KEYS = {"sample_time", "angles", "law", "kp", "kd", "K", "velocity", "reference", "feedforward", "v_max",
             "delay", "voltage"}
_ANGLE_KEYS = set(FRAME_KEYS)


@dataclass(frozen=True, kw_only=True, eq=False)
class ControllerSpec:
    """A controller as it ran: ``u = -(G . [e, d]) + ff`` with ``e = reference - reading``.

    Everything is in the log's frame: ``e = [e_alpha, e_beta]`` are the errors of the
    logged arm and pendulum readings [rad], ``d`` their rates through the velocity filter
    [rad/s], ``u`` the controller's voltage [V] before the clamp ``v_max``.

    Attributes
    ----------
    sample_time : float
        Control period [s], within the rig file's bounds (1e-6 to 1 s).
    alpha_sign, beta_sign : {1, -1}
        rip's ``alpha = alpha_sign * a`` and ``beta = beta_offset + beta_sign * b``, with
        ``a``, ``b`` the log's arm and pendulum columns (as ``identify --alpha-sign``).
    beta_offset : float
        rad (``pi`` accepted as text, as ``identify --beta-offset``).
    v_sign : {1, -1}
        rip's voltage is ``v_sign`` times the controller's output.
    law : {"pd", "state-feedback"}
    gains : ndarray, shape (4,)
        ``G`` on ``[e_alpha, e_beta, d_alpha, d_beta]`` [V/rad, V s/rad]: for ``pd``
        ``[kp.alpha, kp.beta, kd.alpha, kd.beta]``; for ``state-feedback`` ``-K``
        (``u = -K (x_hat - ref) = K e``).
    K : ndarray, shape (4,), or None
        The state feedback as written (``state-feedback`` only).
    velocity_filter : {"backward-euler", "matched", "tustin"}
        How the rates' filter ``tau s / (s + tau)`` was discretized (:meth:`pole`).
        Without a ``velocity`` key rip's own (matched, 8 Hz) is assumed, and ``rip
        identify`` estimates the pole instead (``velocity_given`` False).
    tau : float
        The filter's corner [rad/s].
    reference : dict
        ``{"alpha": ..., "beta": ...}``: a log column name (str) or a number [rad].
    feedforward : str or float
        A log column name or a number [V], added after the law.
    v_max : float
        The clamp [V] (inf: none).
    delay : float
        Samples from a reading to its voltage reaching the motor, fractional allowed.
    voltage : {"applied", "excitation"}
        What the log's voltage column holds: what the motor saw, or only the added part.
    source : str or None
        The file it was read from.
    warnings : tuple of str
        Values kept but unusual (a filter that rings, a clamp outside lab amplifiers).
    """

    sample_time: float
    alpha_sign: int = 1
    beta_sign: int = 1
    beta_offset: float = 0.0
    v_sign: int = 1
    law: str = "pd"
    gains: np.ndarray
    K: np.ndarray | None = None
    velocity_filter: str = "matched"
    tau: float = DEFAULT_TAU
    reference: dict = field(default_factory=lambda: {"alpha": 0.0, "beta": 0.0})
    feedforward: str | float = 0.0
    v_max: float = math.inf
    delay: float = 0.0
    voltage: str = "applied"
    source: str | None = None
    warnings: tuple[str, ...] = ()
    #: Whether the file gave ``velocity``; without it identify estimates the filter's pole.
    velocity_given: bool = True

    def __post_init__(self):
        gains = np.array(self.gains, dtype=float).reshape(4)
        gains.setflags(write=False)
        object.__setattr__(self, "gains", gains)
        if self.K is not None:
            K = np.array(self.K, dtype=float).reshape(4)
            K.setflags(write=False)
            object.__setattr__(self, "K", K)

    @property
    def frame(self) -> AngleFrame:
        """How the log's angles and voltage map onto rip's (the file's ``angles``)."""
        return AngleFrame(self.alpha_sign, self.beta_sign, self.beta_offset, self.v_sign)

    def velocity(self, dt: float | None = None) -> VelocityFilter:
        """The rates' filter ``tau s / (s + tau)`` discretized at ``T`` (``dt``, else ``sample_time``)
        as the file says (:func:`rip_cli.core.velocity_filter.tau_pole`)."""
        return VelocityFilter.from_tau(self.tau, self.sample_time if dt is None else float(dt), self.velocity_filter)

    def pole(self, dt: float | None = None) -> float:
        """The pole ``p`` of :meth:`velocity` at ``dt`` (else ``sample_time``)."""
        return self.velocity(dt).pole

    def columns(self) -> list[str]:
        """The log columns the controller reads (references, then feedforward), each once."""
        named = [self.reference.get(angle) for angle in ANGLES] + [self.feedforward]
        out: list[str] = []
        for value in named:
            if isinstance(value, str) and value not in out:
                out.append(value)
        return out

    def rip_gains(self) -> np.ndarray:
        """``K_rip`` (4,): the same law as a state feedback in rip's frame.

        With the log-frame readings ``y_a = alpha_sign * alpha`` and
        ``y_b = beta_sign * (beta - beta_offset)`` of rip's state
        ``x = [alpha, beta, alpha_dot, beta_dot]``, the law
        ``u = -(G . [r - y, d(r - y)]) + ff`` becomes, in rip's voltage
        (``u_rip = v_sign * u``)::

            u_rip = -K_rip x_tilde + v_sign * (ff - G . [r, d r])
            x_tilde = [alpha, beta - beta_offset, alpha_dot, beta_dot]
            K_rip = -v_sign * G * [alpha_sign, beta_sign, alpha_sign, beta_sign]

        where ``d`` is the velocity filter (linear, so the rates of ``y`` are the signed
        rates of rip's angles). Units: V/rad on the angles, V s/rad on the rates.
        """
        return -self.v_sign * self.gains * self.frame.state_signs

    def to_dict(self) -> dict:
        """Plain JSON values, as ``rip show CTRL.yaml --json`` prints them (docs/contract.md, rip show)."""
        named = dict(zip(ANGLES, self.gains[:2].tolist())), dict(zip(ANGLES, self.gains[2:].tolist()))
        return {
            "sample_time": self.sample_time,
            "angles": self.frame.to_dict(),
            "law": self.law,
            "kp": named[0] if self.law == "pd" else None,
            "kd": named[1] if self.law == "pd" else None,
            "K": None if self.K is None else self.K.tolist(),
            "gains": self.gains.tolist(),
            "rip_gains": self.rip_gains().tolist(),
            "velocity": {"filter": self.velocity_filter, "tau": self.tau, "pole": self.pole()},
            "reference": dict(self.reference),
            "feedforward": self.feedforward,
            "v_max": self.v_max if math.isfinite(self.v_max) else None,
            "delay": self.delay,
            "voltage": self.voltage,
            "columns": self.columns(),
            "source": self.source,
            "warnings": list(self.warnings),
        }


# --------------------------------------------------------------------------------------
# Reading


def looks_like_controller(doc: Any) -> bool:
    """Whether a parsed YAML document is a controller file (``law`` or ``sample_time`` at
    top level) rather than a rig file (``plant``)."""
    return isinstance(doc, dict) and "plant" not in doc and ("law" in doc or "sample_time" in doc)


def holds_controller(data: bytes, path: str | Path = "<controller>") -> bool:
    """Whether the bytes of a file hold a controller file (not a rig file, an artefact or a
    log); bytes that are not YAML answer ``False``, and the loader the caller then uses names
    what is wrong with them."""
    try:
        kind = describe_content(data)
        if kind == "a YAML controller file":
            return True
        if kind is not None:
            return False
        return looks_like_controller(load_yaml(data.decode("utf-8-sig"), str(path)))
    except (InputError, UnicodeDecodeError):
        return False


def load_controller(path: str | Path, *, max_bytes: int | None = None, data: bytes | None = None) -> ControllerSpec:
    """Read and check a controller file.

    Parameters
    ----------
    path : str or Path
        The YAML file.
    max_bytes : int, optional
        A size limit of its own [bytes]; the command's input limit (``--max-input-mb``)
        applies in any case.
    data : bytes, optional
        The file's bytes when the caller has read them already (each file is read once).

    Raises
    ------
    InputError
        The file is missing, too large, not YAML, another kind of file (a rig file, an
        artefact, a log: named as such), or keys are unknown, missing or out of range
        (all of them in one message).
    """
    doc, _ = read_yaml_file(path, "controller file", "a YAML controller file", max_bytes, data)
    spec = controller_from_dict(doc, source=str(path))
    note_warnings(spec.warnings)
    return spec


def pole_refusal(velocity_filter: str, tau: float, dt: float) -> str | None:
    """Why ``velocity.tau`` makes no filter at ``dt``, or None (docs/contract.md, Controller file).

    The one rule, at load time for every command: the pole must lie strictly between -1
    and 1 as computed. A pole of 1 (``tau`` so small that ``tau dt`` vanishes beside 1)
    passes no rate at all; -1 or below (tustin with a huge ``tau``) rings without decaying.
    A pole in (-1, 0) rings but decays: kept, with a warning (:func:`_with_warnings`).
    """
    p = tau_pole(velocity_filter, tau, dt)
    if -1.0 < p < 1.0:
        return None
    what = "passes no rate at all" if p >= 1.0 else "rings without decaying"
    return (f"'velocity.tau' = {tau:g} rad/s gives the {velocity_filter} filter a pole of {p:.6g} at sample_time "
            f"{dt:g} s: it {what} (the pole must lie strictly between -1 and 1)")


def controller_from_dict(data: Any, source: str = "<controller>") -> ControllerSpec:
    """Check a parsed controller document (see :func:`load_controller`)."""
    where = f"controller file {source}"
    if isinstance(data, dict) and "plant" in data and not looks_like_controller(data):
        raise InputError(f"{where}: is a YAML rig file (it has 'plant'), not a YAML controller file "
                         "(arguments swapped?)")
    if not isinstance(data, dict):
        raise InputError(f"{where}: expected a mapping with 'sample_time', 'law' and its gains")
    problems = Problems(where)
    no_unknown_keys(data, _TOP_KEYS, problems, "")

    dt = read_sample_time(data, problems)

    angles = _mapping(data, "angles", problems) or {}
    no_unknown_keys(angles, _ANGLE_KEYS, problems, "angles.")
    signs = {key: _sign(angles.get(key, 1), problems, f"angles.{key}") for key in ("alpha_sign", "beta_sign", "v_sign")}
    beta_offset = _angle(angles.get("beta_offset", 0.0), problems, "angles.beta_offset")

    law, gains, K = _law(data, problems)
    velocity_filter, tau = _velocity(data, dt, problems)

    reference_doc = _mapping(data, "reference", problems) or {}
    no_unknown_keys(reference_doc, set(ANGLES), problems, "reference.")
    reference = {angle: _signal(reference_doc.get(angle, 0.0), problems, f"reference.{angle}", "rad")
                 for angle in ANGLES}
    feedforward = _signal(data.get("feedforward", 0.0), problems, "feedforward", "V")

    v_max: float | None = math.inf
    if data.get("v_max") is not None:
        v_max = read_number(data["v_max"], problems, "v_max")
        if v_max is not None and not v_max > 0:
            problems.add(f"'v_max' must be a positive clamp in V (or null: none), got {v_max:g}")
            v_max = None
    delay = data.get("delay", 0)
    if not INPUT_DELAY.accepts(delay):
        problems.add(cast(str, INPUT_DELAY.refusal(delay, "'delay'")))
        delay = None
    voltage = data.get("voltage", "applied")
    if voltage not in VOLTAGES:
        problems.add(f"'voltage' must be one of {', '.join(VOLTAGES)} (what the log's voltage column holds), "
                     f"got {clipped(voltage)}")

    problems.raise_any()
    assert dt is not None and gains is not None and tau is not None and v_max is not None  # else a problem above
    spec = ControllerSpec(
        sample_time=dt, alpha_sign=signs["alpha_sign"], beta_sign=signs["beta_sign"], beta_offset=beta_offset,
        v_sign=signs["v_sign"], law=law, gains=gains, K=K, velocity_filter=velocity_filter, tau=tau,
        reference=reference, feedforward=feedforward, v_max=v_max, delay=float(delay), voltage=voltage,
        source=source, velocity_given="velocity" in data,
    )
    return _with_warnings(spec, where)


def _law(data: dict, problems: Problems):
    """The document's ``law`` and its gains: ``(law, gains (4,) of the PD form, K (4,) or None)``,
    None for what is refused (named in ``problems``)."""
    law = data.get("law", "pd")
    if law not in LAWS:
        problems.add(f"'law' must be one of {', '.join(LAWS)}, got {clipped(law)}")
        law = None
    gains = K = None
    if law == "pd":
        if data.get("K") is not None:
            problems.add("'K' is the gains of law state-feedback; law pd takes 'kp' and 'kd' ({alpha, beta})")
        pair = [_pair(data, key, problems) for key in ("kp", "kd")]
        if pair[0] is not None and pair[1] is not None:
            gains = np.array(pair[0] + pair[1])
    elif law == "state-feedback":
        for key in ("kp", "kd"):
            if data.get(key) is not None:
                problems.add(f"'{key}' is a gain of law pd; law state-feedback takes 'K' (4 numbers)")
        K = _four(data, problems)
        if K is not None:
            gains = -K
    return law, gains, K


def _velocity(data: dict, dt: float | None, problems: Problems) -> tuple[Any, float | None]:
    """The document's ``velocity`` section: ``(filter, tau [rad/s])``, None for what is refused (named in
    ``problems``, with a pole the sample time ``dt`` [s] cannot hold)."""
    velocity = _mapping(data, "velocity", problems) or {}
    no_unknown_keys(velocity, {"filter", "tau"}, problems, "velocity.")
    velocity_filter = velocity.get("filter", "matched")
    if velocity_filter not in DISCRETISATIONS:
        problems.add(f"'velocity.filter' must be one of {', '.join(DISCRETISATIONS)}, got {clipped(velocity_filter)}")
        velocity_filter = None
    tau: float | None = DEFAULT_TAU
    if "tau" in velocity:
        tau = read_number(velocity["tau"], problems, "velocity.tau")
        if tau is not None and not tau > 0:
            problems.add(f"'velocity.tau' must be a positive corner in rad/s, got {tau:g}")
            tau = None
    if tau is not None and dt is not None and velocity_filter is not None:
        refusal = pole_refusal(velocity_filter, tau, dt)
        if refusal:
            problems.add(refusal)
    return velocity_filter, tau


def _with_warnings(spec: ControllerSpec, where: str) -> ControllerSpec:
    """Values kept but named: outside lab rigs' ranges, or a filter that is no low-pass."""
    warnings = []
    for key, value, unit, plausible in (("sample_time", spec.sample_time, "s", "sensors.sample_time"),
                                        ("v_max", spec.v_max, "V", "actuator.v_max")):
        low, high = PLAUSIBLE[plausible]
        if math.isfinite(value) and not low <= value <= high:
            warnings.append(f"{where}: '{key}' = {value:g} {unit} is outside the range of lab pendulums "
                            f"({low:g} to {high:g} {unit}); check its units")
    if spec.tau * spec.sample_time > math.pi:
        warnings.append(f"{where}: 'velocity.tau' = {spec.tau:g} rad/s is above the Nyquist frequency "
                        f"(pi / sample_time = {math.pi / spec.sample_time:.4g} rad/s): the rates are barely filtered")
    if spec.pole() < 0:
        warnings.append(f"{where}: the {spec.velocity_filter} velocity filter has a negative pole "
                        f"({spec.pole():.3g}) at tau sample_time = {spec.tau * spec.sample_time:.3g}: its rates ring "
                        "from sample to sample")
    return dataclasses.replace(spec, warnings=tuple(warnings)) if warnings else spec


def _mapping(data: dict, key: str, problems: Problems) -> dict | None:
    value = data.get(key)
    if value is None:
        return None
    if not isinstance(value, dict):
        problems.add(f"'{key}' must be a mapping of keys to values, got {clipped(value)}")
        return None
    return value


def _sign(value: Any, problems: Problems, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value not in (1, -1):
        problems.add(f"'{key}' must be 1 or -1, got {clipped(value)}")
        return 1
    return int(value)


def _angle(value: Any, problems: Problems, key: str) -> float:
    if isinstance(value, str):
        try:
            return parse_angle(value, key)
        except InputError as exc:
            problems.add(f"'{key}' must be an angle in rad (or pi): {str(exc).partition(': ')[2]}")
            return 0.0
    number = read_number(value, problems, key)
    return 0.0 if number is None else number


def _pair(data: dict, key: str, problems: Problems) -> list[float] | None:
    """``[alpha, beta]`` of the pd gain ``key``, or None (with the problems added)."""
    if key not in data or data[key] is None:
        problems.add(f"missing required key '{key}' (law pd: {{alpha: ..., beta: ...}} in V/rad"
                     f"{', V s/rad' if key == 'kd' else ''})")
        return None
    doc = data[key]
    if not isinstance(doc, dict):
        problems.add(f"'{key}' must be a mapping {{alpha: ..., beta: ...}}, got {clipped(doc)}")
        return None
    no_unknown_keys(doc, set(ANGLES), problems, f"{key}.")
    values: list[float | None] = []
    for angle in ANGLES:
        if angle not in doc:
            problems.add(f"missing required key '{key}.{angle}'")
            values.append(None)
        else:
            values.append(read_number(doc[angle], problems, f"{key}.{angle}"))
    return None if None in values else cast(list[float], values)


def _four(data: dict, problems: Problems) -> np.ndarray | None:
    if "K" not in data or data["K"] is None:
        problems.add("missing required key 'K' (law state-feedback: [k1, k2, k3, k4] for u = -K (x_hat - reference))")
        return None
    value = data["K"]
    if not isinstance(value, list) or len(value) != 4:
        problems.add(f"'K' must be a list of 4 numbers [k1, k2, k3, k4], got {clipped(value)}")
        return None
    numbers = [read_number(item, problems, f"K.{i}") for i, item in enumerate(value)]
    return None if None in numbers else np.array(numbers)


def _signal(value: Any, problems: Problems, key: str, unit: str) -> str | float:
    """A log column (non-empty text) or a constant [``unit``]."""
    if isinstance(value, str):
        if not value.strip():
            problems.add(f"'{key}' must name a log column or be a number [{unit}], got an empty text")
            return 0.0
        return value.strip()
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        problems.add(f"'{key}' must name a log column (text) or be a number [{unit}], got {clipped(value)}")
        return 0.0
    number = read_number(value, problems, key)
    return 0.0 if number is None else number


# --------------------------------------------------------------------------------------
# Against a log


def check_columns(spec: ControllerSpec, columns: Sequence[str], where: str) -> None:
    """Every log column ``spec`` references is among ``columns``, or one error naming each.

    ``where`` names the log (``"log run1.csv"``).

    Raises
    ------
    InputError
        ``"controller file c.yaml: reference.alpha: column 'target_theta' not in log
        run1.csv (columns: t, theta, ...)"``, every missing column and its key at once.
    """
    have = [str(c) for c in columns]
    keyed = [(f"reference.{angle}", spec.reference.get(angle)) for angle in ANGLES]
    keyed.append(("feedforward", spec.feedforward))
    missing = [(key, value) for key, value in keyed if isinstance(value, str) and value not in have]
    if not missing:
        return
    shown = ", ".join(c[:30] for c in have[:12]) + (f" and {len(have) - 12} more" if len(have) > 12 else "")
    listed = "; ".join(f"{key}: column {clipped(value)} not in {where}" for key, value in missing)
    raise InputError(f"controller file {spec.source}: {listed} (columns: {shown or 'none'})")


def check_log_timing(spec: ControllerSpec, dt: float, where: str, rtol: float = 0.01) -> None:
    """The log's sample time ``dt`` [s] agrees with the controller's within ``rtol``.

    Raises
    ------
    InputError
        Naming both: the log's step and the file's ``sample_time``.
    """
    if not (math.isfinite(dt) and abs(dt - spec.sample_time) <= rtol * spec.sample_time):
        raise InputError(
            f"{where}: its sample time {dt:g} s is not the controller's: controller file {spec.source} has "
            f"sample_time {spec.sample_time:g} s (they must agree within {rtol:.0%}): is it the controller "
            "of this log?"
        )

"""The firmware controller: the verified loop as one C99 file (``rip design --export-c``).

The exported file is the whole digital controller ``verify`` checked, in the order the
closed loop (:mod:`rip_cli.loop.closed_loop`) runs it at every sample:

1. encoder counts to radians with the signs and offset the identification read the
   log with (``alpha = alpha_sign * scale * counts``,
   ``beta = beta_offset + beta_sign * scale * counts``, ``scale = 2 pi / cpr`` from the
   rig file's ``sensors``);
2. velocities from the differences of those angles through the first-order low-pass
   ``v_k = p v_(k-1) + (1 - p) (y_k - y_(k-1)) / dt``, ``p = exp(-2 pi f_c dt)`` at the
   rig's sample time (the first sample gives zero velocity);
3. beta wrapped to [-pi, pi), the estimate ``x_hat = [alpha, beta, alpha_dot, beta_dot]``;
4. the command of the current mode (the balance mode: ``u = -K x_hat``); an undefined
   (NaN) command is 0 V;
5. the amplifier's clamp to ``±v_max``; the voltage handed to the DAC carries the
   log's ``v_sign``.

The actuator's delay is not the controller's: the hardware adds it, as the simulator does.

Modes. A controller is a list of :class:`CMode` — each contributes its constants and a
``static`` command function, and one ``case`` of ``rip_command``'s switch — and the C
body of ``rip_initial_mode``. The balance controller is the one mode
:func:`balance_mode`; a swing-up adds its modes to the same list, so there is still one
``rip_update()``, mirroring the Python controller protocol
(``initial_mode(x_hat)``, ``command(k, x_hat, mode) -> (u, mode)``).

Every function is ``RIP_API``, ``static inline`` unless the including file defines it
(``-DRIP_API=`` builds the file itself into a library with external symbols, as the
tests do through ``ctypes``). The file's names are fixed in docs/contract.md ("The C controller").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rip_cli import __version__
from rip_cli.artefacts.lineage import log_options_of
from rip_cli.artefacts.linear import LinearArtefact
from rip_cli.core.defaults import VELOCITY_CUTOFF_HZ
from rip_cli.core.errors import InputError
from rip_cli.core.frame import AngleFrame
from rip_cli.core.velocity_filter import VelocityFilter
from rip_cli.loop.closed_loop import ClosedLoop


@dataclass(frozen=True)
class CMode:
    """One mode of the exported controller.

    Attributes
    ----------
    name : str
        Upper-case C identifier suffix: the mode is ``RIP_MODE_<name>``.
    function : str
        Name of its command function, ``static double f(long k, const double x[4], int *mode)``;
        it returns ``u`` before the clamp [V] and may set ``*mode`` to switch mode.
    definitions : str
        C text placed before ``rip_command``: the mode's constants and its function.
    """

    name: str
    function: str
    definitions: str


@dataclass(frozen=True)
class Encoders:
    """How counts become the model's angles and the command becomes the DAC voltage.

    ``alpha = alpha_sign * 2 pi / alpha_cpr * counts``,
    ``beta = beta_offset + beta_sign * 2 pi / beta_cpr * counts``,
    DAC voltage ``= v_sign * u``: the log's :class:`~rip_cli.core.frame.AngleFrame`
    (docs/contract.md, log options), on the rig's counts.
    """

    alpha_cpr: int
    beta_cpr: int
    frame: AngleFrame = AngleFrame()
    source: str = "defaults (no identification in the gains' lineage)"

    @property
    def alpha_scale(self) -> float:
        return 2 * math.pi / self.alpha_cpr

    @property
    def beta_scale(self) -> float:
        return 2 * math.pi / self.beta_cpr


def c_double(value: float) -> str:
    """A C double literal that reads back as exactly ``value``."""
    text = repr(float(value))
    if not math.isfinite(float(value)):
        raise InputError(f"--export-c: cannot write the non-finite number {text} into C")
    return text


def c_string(text: str) -> str:
    """``text`` made safe inside a C string literal."""
    return "".join(ch if ch.isalnum() or ch in " -_.:/+" else "_" for ch in str(text))


def c_comment(text: str) -> str:
    """``text`` made safe inside a C comment: printable ASCII on one line, no ``*/`` or ``/*``."""
    flat = "".join(ch if " " <= ch <= "~" else " " for ch in str(text))
    return flat.replace("*/", "* /").replace("/*", "/ *")


def balance_mode(K) -> CMode:
    """The balance mode: ``u = -K x_hat``, in the closed loop's order of terms."""
    K = np.asarray(K, dtype=float).reshape(4)
    definitions = "\n".join([
        "/* Balance gains, V/rad, V/rad, V s/rad, V s/rad, for u = -K x. */",
        "static const double RIP_K[RIP_N_STATES] = {" + ", ".join(c_double(k) for k in K) + "};",
        "",
        "/* Balance mode: u = -K x (the Python loop's order of terms). */",
        "static double rip_command_balance(long k, const double x[RIP_N_STATES], int *mode)",
        "{",
        "    (void)k;",
        "    (void)mode;",
        "    return -(RIP_K[0] * x[0] + RIP_K[1] * x[1] + RIP_K[2] * x[2] + RIP_K[3] * x[3]);",
        "}",
    ])
    return CMode("BALANCE", "rip_command_balance", definitions)


@dataclass(frozen=True)
class CController:
    """A controller to export: settings only; :meth:`render` writes the C text.

    Attributes
    ----------
    modes : tuple of CMode
        The first is the default mode.
    initial_mode : str
        C body of ``int rip_initial_mode(const double x[4])`` (the first sample's estimate).
    encoders : Encoders
    sample_time : s, the rig's (the filter coefficients are for it).
    velocity_cutoff : Hz, the velocity filter verify assumed.
    v_max : V
    delay : samples the hardware adds between command and motor (for the record).
    macros : extra ``(name, C literal)`` pairs recorded in the file (provenance, design).
    comments : extra comment lines at the top.
    """

    modes: tuple[CMode, ...]
    encoders: Encoders
    sample_time: float
    velocity_cutoff: float
    v_max: float
    delay: int = 0
    initial_mode: str = ""
    macros: tuple[tuple[str, str], ...] = ()
    comments: tuple[str, ...] = field(default_factory=tuple)

    @property
    def velocity_pole(self) -> float:
        return VelocityFilter.from_cutoff(self.velocity_cutoff, self.sample_time).pole

    def render(self, version: str) -> str:
        """The C99 file: its constants, the estimator, each mode's law, then the dispatch."""
        if not self.modes:
            raise InputError("--export-c: a controller needs at least one mode")
        lines = [*self._constants(version), *_ESTIMATOR]
        for m in self.modes:
            lines += [m.definitions, ""]
        return "\n".join(lines + self._dispatch())

    def _constants(self, version: str) -> list[str]:
        """The file's head: what it is, the rig's and the loop's constants, the modes."""
        enc = self.encoders
        frame = enc.frame
        pole = self.velocity_pole
        mode_enum = [f"#define RIP_MODE_{m.name} {i}" for i, m in enumerate(self.modes)]
        return [
            f"/* Generated by rip {version} (rip design --export-c); C99. Do not edit: regenerate. */",
            "/* The digital controller rip verify checked, for the firmware: call rip_init() once, then",
            " * rip_update() once per sample with the encoders' running counts; write the voltage it",
            " * returns to the amplifier. State x = [alpha, beta, alpha_dot, beta_dot] [rad, rad/s],",
            " * beta = 0 upright. See docs/contract.md, \"The C controller\". */",
            *[f"/* {c_comment(line)} */" for line in self.comments],
            "#ifndef RIP_GAINS_H",
            "#define RIP_GAINS_H",
            "",
            "#include <math.h>",
            "#include <stdint.h>",
            "",
            "/* Every function is static inline unless the including file says otherwise",
            " * (-DRIP_API= compiles this file into a library with external symbols). */",
            "#ifndef RIP_API",
            "#define RIP_API static inline",
            "#endif",
            "",
            "#define RIP_N_STATES 4",
            f"#define RIP_SAMPLE_TIME_S {c_double(self.sample_time)}",
            f"#define RIP_DELAY_SAMPLES {int(self.delay)} /* added by the hardware, not by this code */",
            f"#define RIP_V_MAX_V {c_double(self.v_max)}",
            "",
            f"/* Encoders: {c_comment(enc.source)}. */",
            f"#define RIP_ALPHA_COUNTS_PER_REV {int(enc.alpha_cpr)}",
            f"#define RIP_BETA_COUNTS_PER_REV {int(enc.beta_cpr)}",
            f"#define RIP_ALPHA_RAD_PER_COUNT {c_double(enc.alpha_scale)}",
            f"#define RIP_BETA_RAD_PER_COUNT {c_double(enc.beta_scale)}",
            f"#define RIP_ALPHA_SIGN {c_double(frame.alpha_sign)} /* alpha = sign * rad_per_count * counts */",
            f"#define RIP_BETA_SIGN {c_double(frame.beta_sign)}",
            f"#define RIP_BETA_OFFSET_RAD {c_double(frame.beta_offset)} /* beta = offset + sign * rad_per_count * counts */",
            f"#define RIP_V_SIGN {c_double(frame.v_sign)} /* DAC voltage = sign * u */",
            "",
            f"/* Velocity filter: v = p v + (1 - p) (angle - last) / dt, cutoff {self.velocity_cutoff:g} Hz at dt. */",
            f"#define RIP_VELOCITY_CUTOFF_HZ {c_double(self.velocity_cutoff)}",
            f"#define RIP_VELOCITY_POLE {c_double(pole)}",
            f"#define RIP_VELOCITY_GAIN {c_double(1.0 - pole)} /* 1 - p */",
            "",
            "#define RIP_PI 3.141592653589793",
            "#define RIP_TWO_PI 6.283185307179586",
            *[f"#define {name} {value}" for name, value in self.macros],
            "",
            "/* Modes: rip_command() dispatches on them. */",
            f"#define RIP_N_MODES {len(self.modes)}",
            *mode_enum,
            "",
        ]

    def _dispatch(self) -> list[str]:
        """The first mode, the dispatch on modes, the clamp and one sample's update."""
        initial = self.initial_mode or f"    (void)x;\n    return RIP_MODE_{self.modes[0].name};"
        cases = []
        for m in self.modes:
            cases += [f"    case RIP_MODE_{m.name}:", f"        return {m.function}(k, x, mode);"]
        return [
            "/* The mode the controller starts in, from the first sample's estimate. */",
            "RIP_API int rip_initial_mode(const double x[RIP_N_STATES])",
            "{",
            initial,
            "}",
            "",
            "/* The current mode's command before the clamp [V]; a mode may switch *mode. */",
            "RIP_API double rip_command(long k, const double x[RIP_N_STATES], int *mode)",
            "{",
            "    switch (*mode) {",
            *cases,
            "    default:",
            "        return 0.0; /* an unknown mode commands nothing */",
            "    }",
            "}",
            "",
            "/* u clamped to +-v_max; NaN (undefined) is 0 V. */",
            "RIP_API double rip_clamp(double u, int *saturated)",
            "{",
            "    double clipped = u != u ? 0.0 : u;",
            "    if (clipped > RIP_V_MAX_V) {",
            "        clipped = RIP_V_MAX_V;",
            "    } else if (clipped < -RIP_V_MAX_V) {",
            "        clipped = -RIP_V_MAX_V;",
            "    }",
            "    *saturated = u == u && clipped != u;",
            "    return clipped;",
            "}",
            "",
            "/* One sample: read, estimate, command, clamp. Returns the DAC voltage (RIP_V_SIGN * u). */",
            "RIP_API double rip_update(rip_state *s, int32_t alpha_counts, int32_t beta_counts)",
            "{",
            "    int mode;",
            "    rip_estimate(s, alpha_counts, beta_counts);",
            "    mode = s->k == 0 ? rip_initial_mode(s->x) : s->mode;",
            "    s->u = rip_clamp(rip_command(s->k, s->x, &mode), &s->saturated);",
            "    s->mode = mode;",
            "    s->k += 1;",
            "    return RIP_V_SIGN * s->u;",
            "}",
            "",
            "/* The balance law alone on an estimate of your own: u = -K x, clamped [V]. */",
            "RIP_API double rip_voltage(const double x[RIP_N_STATES])",
            "{",
            "    int saturated;",
            "    int mode = RIP_MODE_BALANCE;",
            "    return rip_clamp(rip_command_balance(0, x, &mode), &saturated);",
            "}",
            "",
            "#endif /* RIP_GAINS_H */",
            "",
        ]


#: The controller's state, rip_init() and rip_estimate(): the same C for every controller.
_ESTIMATOR = (
    "/* The controller's state: one per rig, zeroed by rip_init(). */",
    "typedef struct {",
    "    double x[RIP_N_STATES]; /* the estimate the last command used */",
    "    double last[2];         /* previous alpha, beta [rad], not wrapped */",
    "    double u;               /* last command after the clamp, model sign [V] */",
    "    long k;                 /* samples since rip_init() */",
    "    int mode;               /* RIP_MODE_... of the last command */",
    "    int saturated;          /* 1 when the last command was clamped */",
    "} rip_state;",
    "",
    "RIP_API void rip_init(rip_state *s)",
    "{",
    "    int i;",
    "    for (i = 0; i < RIP_N_STATES; ++i) {",
    "        s->x[i] = 0.0;",
    "    }",
    "    s->last[0] = s->last[1] = 0.0;",
    "    s->u = 0.0;",
    "    s->k = 0;",
    "    s->mode = 0;",
    "    s->saturated = 0;",
    "}",
    "",
    "/* Counts to radians, filtered-difference velocities, beta wrapped: s->x. */",
    "RIP_API void rip_estimate(rip_state *s, int32_t alpha_counts, int32_t beta_counts)",
    "{",
    "    const double alpha = RIP_ALPHA_SIGN * (RIP_ALPHA_RAD_PER_COUNT * (double)alpha_counts);",
    "    const double beta = RIP_BETA_OFFSET_RAD + RIP_BETA_SIGN * (RIP_BETA_RAD_PER_COUNT * (double)beta_counts);",
    "    double wrapped;",
    "    if (s->k > 0) {",
    "        s->x[2] = RIP_VELOCITY_POLE * s->x[2] + RIP_VELOCITY_GAIN * (alpha - s->last[0]) / RIP_SAMPLE_TIME_S;",
    "        s->x[3] = RIP_VELOCITY_POLE * s->x[3] + RIP_VELOCITY_GAIN * (beta - s->last[1]) / RIP_SAMPLE_TIME_S;",
    "    } else {",
    "        s->x[2] = s->x[3] = 0.0;",
    "    }",
    "    s->last[0] = alpha;",
    "    s->last[1] = beta;",
    "    /* [-pi, pi), as numpy's remainder(beta + pi, 2 pi) - pi */",
    "    wrapped = fmod(beta + RIP_PI, RIP_TWO_PI);",
    "    if (wrapped < 0.0) {",
    "        wrapped += RIP_TWO_PI;",
    "    }",
    "    s->x[0] = alpha;",
    "    s->x[1] = wrapped - RIP_PI;",
    "}",
    "",
)


def encoders_for(sensors, meta: dict, delay: int | None = None) -> tuple[Encoders, list[str]]:
    """Encoder scales from the rig, signs and offset from the identification's log options.

    Returns the :class:`Encoders` and warnings: the log was in counts of another
    resolution than the rig's encoders, or read with another command delay than the
    rig's ``actuator.delay`` (when ``delay`` is given).
    """
    options, where = log_options_of(meta)
    warnings: list[str] = []
    if options is None:
        # Said on stderr, not only in the header: the firmware's mode switch depends on it.
        warnings.append("--export-c: no identification in the gains' lineage, so the header assumes rip's "
                        "encoder conventions: the pendulum encoder reads 0 upright (RIP_BETA_OFFSET_RAD 0, "
                        "signs +1); a rig whose encoder reads 0 hanging needs RIP_BETA_OFFSET_RAD pi (or gains "
                        "designed from an identification of its logs)")
        return Encoders(sensors.alpha_cpr, sensors.beta_cpr), warnings
    frame = AngleFrame.from_mapping(options, "--export-c: the identification's log option")
    for key, cpr in (("alpha_cpr", sensors.alpha_cpr), ("beta_cpr", sensors.beta_cpr)):
        logged = options.get(key)
        if isinstance(logged, (int, float)) and not isinstance(logged, bool) and logged != cpr:
            warnings.append(
                f"the identification read {key.split('_')[0]} as counts of {logged:g} per revolution but the "
                f"rig's sensors.{key} is {cpr}; the header converts with the rig's {cpr}"
            )
    logged_delay = options.get("delay")
    if delay is not None and isinstance(logged_delay, int) and not isinstance(logged_delay, bool) and logged_delay != delay:
        warnings.append(
            f"the identification read the log with a command delay of {logged_delay} sample(s) (--delay) but the "
            f"rig's actuator.delay is {delay}; the controller was checked with the rig's {delay}"
        )
    return Encoders(sensors.alpha_cpr, sensors.beta_cpr, frame, source=f"signs and offset of {where}"), warnings


def export_requirements(rig):
    """The rig's ``sensors`` and ``actuator``, checked to hold what the controller needs.

    Raises
    ------
    InputError
        No sensors or actuator section, an ideal (null) encoder, or no finite ``v_max``.
    """
    sensors = rig.require("sensors", "--export-c (encoder scales)")
    actuator = rig.require("actuator", "--export-c (v_max)")
    for key, cpr in (("alpha_cpr", sensors.alpha_cpr), ("beta_cpr", sensors.beta_cpr)):
        if cpr is None:
            raise InputError(
                f"rig file {rig.source}: 'sensors.{key}' is null (ideal sensor); --export-c needs "
                "encoder counts per revolution for the counts-to-radian scale"
            )
    if not math.isfinite(actuator.v_max):
        raise InputError(f"rig file {rig.source}: 'actuator.v_max' is not set; --export-c needs the saturation voltage")
    return sensors, actuator


def c_header(design, rig, gains_sha256: str | None, linear: LinearArtefact, velocity_cutoff: float | None = None,
             modes: tuple[CMode, ...] | None = None, initial_mode: str = "") -> tuple[str, list[str]]:
    """The C99 controller file for a design, for the firmware that runs it.

    Parameters
    ----------
    design : rip_cli.control.design.Design
    rig : Rig
        Encoder scales (counts per revolution), sample time and ``v_max``.
    gains_sha256 : str or None
        sha256 of the gains artefact written alongside.
    linear : LinearArtefact
        The ``rip.linear/1`` artefact designed from: its sha256, and up its lineage the
        identification's log options (signs, pendulum offset, voltage sign).
    velocity_cutoff : Hz, optional
        The velocity filter the loop was verified with (default: verify's).
    modes, initial_mode
        The controller's modes (default: :func:`balance_mode` of ``design.K`` alone)
        and the C body choosing the first one (see :class:`CController`).

    Returns
    -------
    text : str
    warnings : list of str
        A rig that samples at another rate or has another delay than the gains were
        checked for; a log read in counts of another resolution than the rig's.

    Raises
    ------
    InputError
        The rig lacks what the controller needs; a bad velocity cutoff.
    """
    sensors, actuator = export_requirements(rig)
    # The loop the firmware runs: the rig's sensors and amplifier; ClosedLoop checks the
    # gains' sample time and delay against them (the one place rip does) and the cutoff.
    loop_delay = design.run_loop.delay
    loop = ClosedLoop.from_rig(
        rig, design.K, gains_dt=design.dt or (design.sampled.dt if design.sampled else 0.0), gains_delay=loop_delay,
        velocity_cutoff=VELOCITY_CUTOFF_HZ if velocity_cutoff is None else velocity_cutoff, purpose="--export-c",
    )
    warnings = list(loop.warnings)
    encoders, more = encoders_for(sensors, linear.meta, actuator.delay)
    warnings += more
    controller = CController(
        modes=tuple(modes) if modes else (balance_mode(design.K),),
        initial_mode=initial_mode,
        encoders=encoders,
        sample_time=loop.dt,
        velocity_cutoff=loop.velocity_cutoff,
        v_max=actuator.v_max,
        delay=actuator.delay,
        macros=(
            ("RIP_DESIGN_DT_S", c_double(design.dt)),
            ("RIP_CHECKED_DELAY_SAMPLES", str(int(loop_delay))),
            ("RIP_METHOD", f'"{c_string(design.method)}"'),
            ("RIP_GAINS_SHA256", f'"{c_string(gains_sha256 or "")}"'),
            ("RIP_LINEAR_SHA256", f'"{c_string(linear.sha256 or "")}"'),
            ("RIP_RIG_NAME", f'"{c_string(rig.name)}"'),
        ),
        comments=(f"Method: {design.method}; designed for dt = {c_double(design.dt)} s (0 = continuous design).",),
    )
    return controller.render(__version__), warnings

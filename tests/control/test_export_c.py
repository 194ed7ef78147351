"""The exported C controller, compiled by the system C compiler and run in closed loop.

The file from ``rip design --export-c`` is built into a shared library and called through
ctypes once per sample on the simulator's plant: encoder counts in the logger's own
convention (signs, pendulum offset, voltage sign from the identification) go in, the
DAC voltage comes out. Its voltages must be those of the Python closed loop
(:class:`rip_cli.loop.closed_loop.ClosedLoop` with :class:`~rip_cli.loop.controllers.StateFeedback`) to 1e-9 V.
"""

from __future__ import annotations

import ctypes
import math
import shutil
import subprocess

import numpy as np
import pytest

from rip_cli.core.frame import AngleFrame
from tests.conftest import QUBE, SRV02, run_rip

pytestmark = pytest.mark.skipif(shutil.which("cc") is None, reason="no system C compiler (cc)")

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]


class State(ctypes.Structure):
    """``rip_state`` of the exported file."""

    _fields_ = [
        ("x", ctypes.c_double * 4),
        ("last", ctypes.c_double * 2),
        ("u", ctypes.c_double),
        ("k", ctypes.c_long),
        ("mode", ctypes.c_int),
        ("saturated", ctypes.c_int),
    ]


def compile_controller(header, tmp_path):
    """The exported file built on its own into a library with external symbols."""
    lib = tmp_path / f"lib{header.stem}.so"
    subprocess.run(["cc", *CFLAGS, "-shared", "-fPIC", "-DRIP_API=", "-x", "c", str(header), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    c = ctypes.CDLL(str(lib))
    c.rip_init.argtypes = [ctypes.POINTER(State)]
    c.rip_init.restype = None
    c.rip_update.argtypes = [ctypes.POINTER(State), ctypes.c_int32, ctypes.c_int32]
    c.rip_update.restype = ctypes.c_double
    c.rip_estimate.argtypes = [ctypes.POINTER(State), ctypes.c_int32, ctypes.c_int32]
    c.rip_estimate.restype = None
    return c


# The logger's conventions: arm and pendulum counting the other way, pendulum reading 0
# hanging down, the voltage logged with the opposite sign.
FLIPPED = {"alpha_sign": -1, "beta_sign": -1, "beta_offset": math.pi, "v_sign": -1}
PLAIN = {"alpha_sign": 1, "beta_sign": 1, "beta_offset": 0.0, "v_sign": 1}


def raw_log(log, out, cpr, conv):
    """Rewrite a simulated log in radians as a logger's raw counts with ``conv``'s conventions."""
    import pandas as pd

    frame = pd.read_csv(log)
    scale = 2 * math.pi / cpr
    frame["alpha"] = np.round(conv["alpha_sign"] * frame["alpha"] / scale).astype(np.int64)
    frame["beta"] = np.round(conv["beta_sign"] * (frame["beta"] - conv["beta_offset"]) / scale).astype(np.int64)
    frame["v"] = conv["v_sign"] * frame["v"]
    frame.to_csv(out, index=False)


def chain(tmp_path, rig, cpr, conv, delay):
    """simulate -> raw counts -> identify (with the log options) -> linearize -> design --export-c."""
    d = tmp_path
    assert run_rip("simulate", rig, "-o", d / "sim.csv", "--duration", "8", "--seed", "3", "--quiet").exit_code == 0
    raw_log(d / "sim.csv", d / "raw.csv", cpr, conv)
    options = ["--counts", str(cpr), "--alpha-sign", str(conv["alpha_sign"]), "--beta-sign", str(conv["beta_sign"]),
               "--beta-offset", "pi" if conv["beta_offset"] else "0", "--v-sign", str(conv["v_sign"])]
    res = run_rip("identify", d / "raw.csv", "-o", d / "rho.npz", *options, "--delay", str(delay), "--quiet")
    assert res.exit_code == 0, res.stderr
    res = run_rip("linearize", d / "rho.npz", "-o", d / "linear.npz", "--dt", "0.002", "--delay", str(delay), "--quiet")
    assert res.exit_code == 0, res.stderr
    res = run_rip("design", d / "linear.npz", "-o", d / "gains.npz", "--discrete", "--export-c", d / "gains.h",
                  "--rig", rig, "--json")
    assert res.exit_code == 0, res.stderr
    return d / "gains.npz", d / "gains.h"


def c_closed_loop(c, rho, x0, n, rig, conv):
    """The simulator's plant under the compiled controller, sample by sample (the firmware's view)."""
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.loop.integrate import rk4_step

    sensors, actuator = rig.sensors, rig.actuator
    dt = sensors.sample_time
    substeps = ClosedLoop.from_rig(rig, np.zeros(4)).substeps  # the Python loop's integration
    h = dt / substeps
    r = tuple(np.array([value]) for value in rho)
    state = tuple(np.array([value], dtype=float) for value in x0)
    s = State()
    c.rip_init(ctypes.byref(s))
    pending = [0.0] * actuator.delay
    v = np.empty(n)
    for k in range(n):
        alpha, beta = float(state[0][0]), float(state[1][0])
        # What the encoders count, in the logger's convention.
        a_counts = conv["alpha_sign"] * round(alpha / sensors.alpha_step)
        b_counts = conv["beta_sign"] * round((beta - conv["beta_offset"]) / sensors.beta_step)
        dac = c.rip_update(ctypes.byref(s), a_counts, b_counts)
        v[k] = conv["v_sign"] * dac  # the motor's voltage in the model's sign
        pending.append(v[k])
        applied = np.array([pending.pop(0)])
        for _ in range(substeps):
            state = rk4_step(r, *state, applied, h)
    return v, s


@pytest.mark.parametrize("rig_path, cpr, conv, delay, v_max",
                         [(QUBE, 2048, PLAIN, 0, 10.0), (SRV02, 4096, FLIPPED, 1, 4.0)],
                         ids=["qube-plain", "srv02-flipped-delayed"])
@pytest.mark.slow
def test_compiled_controller_matches_the_python_loop(tmp_path, rig_path, cpr, conv, delay, v_max):
    from rip_cli.artefacts.gains import load_gains
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.loop.controllers import StateFeedback
    from rip_cli.plant.rig import load_rig

    # An amplifier limit the second start reaches, so the clamp is exercised.
    rig_file = tmp_path / "rig.yaml"
    rig_file.write_text(rig_path.read_text().replace("v_max: 10.0", f"v_max: {v_max}"))
    gains, header = chain(tmp_path, rig_file, cpr, conv, delay)
    text = header.read_text()
    assert f"#define RIP_BETA_OFFSET_RAD {conv['beta_offset']!r}" in text
    assert f"#define RIP_V_SIGN {float(conv['v_sign'])!r}" in text
    c = compile_controller(header, tmp_path)
    rig = load_rig(rig_file)
    K = load_gains(gains).K
    rho = rig.plant.rho()
    n = 1500
    # From a tilt that saturates the amplifier at first, so the clamp is exercised.
    loop = ClosedLoop.from_rig(rig, StateFeedback(K))
    for x0 in ([0.05, -0.1, 0.0, 1.0], [0.0, 0.3, 0.0, 0.0]):
        python = loop.run(rho, np.array([x0]), n)
        v, s = c_closed_loop(c, rho, x0, n, rig, conv)
        np.testing.assert_allclose(v, python.v[:, 0], rtol=0, atol=1e-9)
        assert np.ptp(v) > 0.5  # the loop did something
        assert s.k == n and s.mode == 0
    # the second start saturates the amplifier at first: the clamp is exercised
    assert np.any(python.saturated) and np.abs(v).max() == rig.actuator.v_max


def test_estimate_wraps_beta_and_filters_like_the_loop(tmp_path):
    gains, header = chain(tmp_path, SRV02, 4096, FLIPPED, 1)
    c = compile_controller(header, tmp_path)
    from rip_cli.core.velocity_filter import VelocityFilter

    scale = 2 * math.pi / 4096
    pole = VelocityFilter.from_cutoff(8.0, 0.002).pole
    s = State()
    c.rip_init(ctypes.byref(s))
    counts = [(0, 0), (10, -3000), (25, -3100), (-40, 1000)]
    last, vel = None, np.zeros(2)
    for a_counts, b_counts in counts:
        c.rip_estimate(ctypes.byref(s), a_counts, b_counts)
        s.k += 1  # rip_estimate alone does not count samples; rip_update does
        reading = np.array([-scale * a_counts, math.pi - scale * b_counts])
        if last is not None:
            vel = pole * vel + (1 - pole) * (reading - last) / 0.002
        last = reading
        wrapped = np.remainder(reading[1] + np.pi, 2 * np.pi) - np.pi
        np.testing.assert_allclose(list(s.x), [reading[0], wrapped, *vel], rtol=1e-13, atol=1e-12)
        assert -math.pi <= s.x[1] < math.pi


def test_a_further_mode_joins_the_same_update(tmp_path):
    """The structure a swing-up extends: another CMode, chosen by rip_initial_mode."""
    from rip_cli.control.export import CController, CMode, Encoders, balance_mode

    hold = CMode("HOLD", "rip_command_hold", "\n".join([
        "static double rip_command_hold(long k, const double x[RIP_N_STATES], int *mode)",
        "{",
        "    (void)x;",
        "    if (k >= 3) {",
        "        *mode = RIP_MODE_BALANCE;",
        "    }",
        "    return 1.5;",
        "}",
    ]))
    controller = CController(
        modes=(balance_mode([1.0, 10.0, 0.5, 1.0]), hold), encoders=Encoders(1000, 1000),
        sample_time=0.002, velocity_cutoff=8.0, v_max=2.0,
        initial_mode="    return fabs(x[1]) > 1.0 ? RIP_MODE_HOLD : RIP_MODE_BALANCE;",
    )
    header = tmp_path / "modes.h"
    header.write_text(controller.render("test"))
    c = compile_controller(header, tmp_path)
    s = State()
    c.rip_init(ctypes.byref(s))
    out = [c.rip_update(ctypes.byref(s), 0, 500) for _ in range(5)]  # beta = pi: hanging
    assert out[:4] == [1.5] * 4 and s.mode == 0  # HOLD until k = 3 switched to BALANCE
    # beta wraps to -pi: u = -10 * (-pi) clamps at +2
    assert out[4] == 2.0 and s.saturated == 1
    s2 = State()
    c.rip_init(ctypes.byref(s2))
    assert c.rip_update(ctypes.byref(s2), 0, 10) == pytest.approx(-10.0 * 2 * math.pi / 1000 * 10)
    assert s2.mode == 0


def test_export_refuses_what_it_cannot_write(tmp_path):
    from rip_cli.control.export import CController, Encoders, balance_mode
    from rip_cli.core.errors import InputError

    with pytest.raises(InputError, match="non-finite"):
        CController(modes=(balance_mode([1, np.inf, 0, 0]),), encoders=Encoders(1000, 1000), sample_time=0.002,
                    velocity_cutoff=8.0, v_max=10.0).render("t")
    with pytest.raises(InputError, match="at least one mode"):
        CController(modes=(), encoders=Encoders(1000, 1000), sample_time=0.002, velocity_cutoff=8.0,
                    v_max=10.0).render("t")


def test_the_identifications_conventions_are_checked_against_the_rig(srv02_rig):
    from rip_cli.control.export import encoders_for
    from rip_cli.core.errors import InputError

    meta = {"lineage": [{"command": ["rip", "identify", "raw.csv"],
                         "log_options": {**FLIPPED, "alpha_cpr": 2048.0, "beta_cpr": 4096.0, "delay": 0}}]}
    encoders, warnings = encoders_for(srv02_rig.sensors, meta, srv02_rig.actuator.delay)
    assert encoders.frame == AngleFrame(-1, -1, math.pi, -1)
    assert encoders.alpha_cpr == 4096 and "rip identify raw.csv" in encoders.source
    assert len(warnings) == 2
    assert "counts of 2048 per revolution but the rig's sensors.alpha_cpr is 4096" in warnings[0]
    assert "command delay of 0 sample(s)" in warnings[1] and "actuator.delay is 1" in warnings[1]
    # no identification up the lineage (a rig file's model): the plain conventions, said once on
    # stderr (docs/contract.md, The C controller)
    plain, said = encoders_for(srv02_rig.sensors, {"lineage": [{}]})
    assert plain == encoders_for(srv02_rig.sensors, {})[0] and plain.frame == AngleFrame()
    assert len(said) == 1 and "the pendulum encoder reads 0 upright" in said[0]
    bad = {"log_options": {**FLIPPED, "beta_sign": 2}}
    with pytest.raises(InputError, match="log option 'beta_sign' is 2; expected 1 or -1"):
        encoders_for(srv02_rig.sensors, bad)


def test_text_from_files_cannot_break_out_of_a_comment(tmp_path):
    from rip_cli.control.export import CController, Encoders, balance_mode

    evil = "log */ int broken = ; /* \n#error x"
    controller = CController(modes=(balance_mode([1, 2, 3, 4]),), encoders=Encoders(1000, 1000, source=evil),
                             sample_time=0.002, velocity_cutoff=8.0, v_max=10.0, comments=(evil,))
    header = tmp_path / "evil.h"
    header.write_text(controller.render("t"))
    assert "*/ int broken" not in header.read_text() and "\n#error" not in header.read_text()
    compile_controller(header, tmp_path)  # -Werror: it still compiles cleanly

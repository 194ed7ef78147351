"""The swing-up in the exported C controller, compiled and run in closed loop on the simulator.

``rip design --swing-up --export-c`` writes the whole controller: swing and balance
modes behind one ``rip_update()``. Built with the system C compiler and called through
ctypes once per sample, from the hanging rest, its voltages and modes must be those of
the Python closed loop (:class:`rip_cli.loop.closed_loop.ClosedLoop` with the swing-up controller)
to 1e-9 V, through the kick, the pumping, the catch and the balance.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from tests.conftest import QUBE, SRV02, run_rip
from tests.control.test_export_c import PLAIN, c_closed_loop, compile_controller

pytestmark = [pytest.mark.skipif(shutil.which("cc") is None, reason="no system C compiler (cc)"), pytest.mark.slow]


@pytest.mark.parametrize("rig_path", [QUBE, SRV02], ids=["qube", "srv02-delayed"])
def test_compiled_swing_up_matches_the_python_loop(tmp_path, rig_path):
    from rip_cli.artefacts.gains import load_gains
    from rip_cli.loop.closed_loop import ClosedLoop
    from rip_cli.loop.swingup_law import BALANCE, SWING, SwingUpController, load_swingup
    from rip_cli.plant.rig import load_rig
    from rip_cli.swingup.checks import HANGING

    assert run_rip("linearize", rig_path, "-o", tmp_path / "linear.npz", "--quiet").exit_code == 0
    res = run_rip("design", tmp_path / "linear.npz", "-o", tmp_path / "gains.npz", "--swing-up", "--rig", rig_path,
                  "--export-c", tmp_path / "gains.h", "--quiet")
    assert res.exit_code == 0, res.stderr
    text = (tmp_path / "gains.h").read_text()
    assert "#define RIP_MODE_SWING 0" in text and "#define RIP_MODE_BALANCE 1" in text
    c = compile_controller(tmp_path / "gains.h", tmp_path)
    rig = load_rig(rig_path)
    gains = load_gains(tmp_path / "gains.npz")
    K = gains.K
    params, design_rho = load_swingup(gains)
    rho = rig.plant.rho()
    n = int(round(8.0 / rig.sensors.sample_time))
    loop = ClosedLoop.from_rig(rig, SwingUpController(K, params, design_rho, dt=rig.sensors.sample_time,
                                                        delay=rig.actuator.delay))
    for x0 in (HANGING, (0.02, math.pi - 0.03, 0.0, 0.05)):
        python = loop.run(rho, np.array([x0]), n)
        v, s = c_closed_loop(c, rho, x0, n, rig, PLAIN)
        np.testing.assert_allclose(v, python.v[:, 0], rtol=0, atol=1e-9)
        # It swung up and caught: both modes were used, and it ends balancing.
        assert python.mode[0, 0] == SWING and python.mode[-1, 0] == BALANCE
        assert s.mode == BALANCE and s.k == n
        assert np.abs(v).max() > 1.0

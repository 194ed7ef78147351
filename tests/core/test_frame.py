"""The one angle frame (rip_cli.core.frame): signs, the pendulum's offset, the voltage's sign, wrap.

docs/contract.md, the log options (--alpha-sign, --beta-sign, --beta-offset, --v-sign) and
"Controller file" (angles).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.core.errors import InputError
from rip_cli.core.frame import AngleFrame, wrap


def test_wrap_is_half_open_at_pi():
    got = wrap([math.pi, -math.pi, 3 * math.pi / 2, 0.0, -7.0])
    np.testing.assert_allclose(got, [-math.pi, -math.pi, -math.pi / 2, 0.0, -7.0 + 2 * math.pi], rtol=0, atol=1e-15)
    assert wrap(np.zeros((2, 3))).shape == (2, 3)


def test_a_frame_maps_the_logs_angles_and_voltage():
    frame = AngleFrame(alpha_sign=-1, beta_sign=-1, beta_offset=math.pi, v_sign=-1)
    alpha, beta = frame.angles([0.1, 0.2], [0.0, 0.5])
    np.testing.assert_array_equal(alpha, [-0.1, -0.2])
    np.testing.assert_array_equal(beta, [math.pi, math.pi - 0.5])
    np.testing.assert_array_equal(frame.voltage([2.0]), [-2.0])
    assert frame.angle(1, 0.5) == math.pi - 0.5 and frame.angle(0, 0.5) == -0.5
    np.testing.assert_array_equal(frame.reference_map, [[-1, 0], [-1, math.pi]])
    np.testing.assert_array_equal(frame.state_signs, [-1, -1, -1, -1])
    assert AngleFrame.from_mapping(frame.to_dict(), "here") == frame
    assert AngleFrame.from_mapping({}, "here") == AngleFrame()


@pytest.mark.parametrize("values, key", [({"alpha_sign": 2}, "alpha_sign"), ({"v_sign": True}, "v_sign"),
                                         ({"beta_offset": math.inf}, "beta_offset"), ({"beta_sign": "1"}, "beta_sign")])
def test_a_bad_recorded_frame_names_its_key(values, key):
    with pytest.raises(InputError, match=f"the log option '{key}'"):
        AngleFrame.from_mapping(values, "--export-c: the log option")


def test_wrap_is_written_once():
    """No module wraps an angle by hand (``remainder(x + pi, 2 pi) - pi`` or ``(x + pi) % (2 pi)``)."""
    import re
    from pathlib import Path

    import rip_cli

    inline = re.compile(r"\+ (np\.|math\.)pi, 2|\+ (np\.|math\.)pi\) % ")
    package = Path(rip_cli.__file__).parent
    copies = [f"{path.relative_to(package)}:{i}" for path in sorted(package.rglob("*.py")) if path.name != "frame.py"
              for i, line in enumerate(path.read_text().splitlines(), 1) if inline.search(line)]
    assert not copies, f"use rip_cli.core.frame.wrap: {copies}"

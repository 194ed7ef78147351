"""The exception hierarchy: library users catch rip's errors as the builtins."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rip_cli.core.errors import DesignError, EstimationError, InputError, NumericalError, RipError, SimulationDiverged


@pytest.mark.parametrize(
    "cls, builtin",
    [(InputError, ValueError), (DesignError, ValueError), (EstimationError, ArithmeticError),
     (NumericalError, ArithmeticError), (SimulationDiverged, ArithmeticError)],
)
def test_every_error_is_a_rip_error_and_its_builtin(cls, builtin):
    assert issubclass(cls, RipError) and issubclass(cls, builtin)


def test_a_diverged_simulation_is_numerical_not_bad_input(qube_rig):
    from rip_cli.loop.simulate import simulate_rig

    # rho1 < rho2^2: no pendulum; the upright is violently unstable and the state overflows.
    rho = np.array([1e-6, 1.0, 0.0, -50.0, -50.0, 1.0, 1.0])
    with pytest.raises(SimulationDiverged) as caught:
        simulate_rig(qube_rig, 40.0, v=np.zeros(20000), x0=[0.0, 0.1, 0.0, 0.0], rho=rho)
    assert isinstance(caught.value, NumericalError) and not isinstance(caught.value, InputError)
    assert math.isfinite(caught.value.t) and "diverged" in str(caught.value)


def test_a_library_user_catches_bad_input_as_value_error(qube_rig):
    from rip_cli.loop.simulate import simulate_rig

    with pytest.raises(ValueError, match="^duration must be a positive number of seconds"):
        simulate_rig(qube_rig, duration=-1.0, v=np.zeros(10))

"""rip_cli.core.options: one spec per option, the core naming the field and the CLI the flag."""

from __future__ import annotations

import dataclasses
import inspect
import math
import pickle

import numpy as np
import pytest
import typer
from hypothesis import given
from hypothesis import strategies as st

from rip_cli.core import options
from rip_cli.core.errors import InputError, OptionError
from rip_cli.core.options import Option

SPECS = {name: value for name, value in vars(options).items() if isinstance(value, Option)}


def test_a_spec_is_frozen_and_names_its_flag():
    with pytest.raises(dataclasses.FrozenInstanceError):
        options.SPREAD.low = -1  # type: ignore[misc]
    for name, spec in SPECS.items():
        assert spec.flag == "--" + spec.field.replace("_", "-") or spec.flag == "--dt", name


@pytest.mark.parametrize("spec, value, message", [
    (options.MONTE_CARLO, -1, "monte_carlo must be a whole number of plants >= 0, got -1"),
    (options.MONTE_CARLO, 2.5, "monte_carlo must be a whole number of plants >= 0, got 2.5"),
    (options.MONTE_CARLO, True, "monte_carlo must be a whole number of plants >= 0, got True"),
    (options.SWEEP_MONTE_CARLO, 0, "monte_carlo must be a whole number of plants >= 1, got 0"),
    (options.SPREAD, 1.0, "spread must be a fraction in [0, 1), got 1"),
    (options.SPREAD, math.nan, "spread must be a fraction in [0, 1), got nan"),
    (options.INPUT_DELAY, -0.5, "input_delay must be a number of samples from 0 to 100, got -0.5"),
    (options.SAMPLE_TIME, 1e-7, "dt must be between 1e-06 and 1 s, got 1e-07"),
    (options.SUBSTEPS, 100000000, "substeps must be at least 1 and at most 1000, got 100000000"),
    (options.VELOCITY_CUTOFF, 0.0, "velocity_cutoff must be a positive frequency (Hz), got 0"),
    (options.NOISE_STD, -math.inf, "noise_std must be zero or positive (rad), got -inf"),
    (options.AMPLITUDE, 1000.5, "amplitude must be a voltage from 0 to 1000 V, got 1000.5"),
    (options.DROPOUTS, 1.5, "dropouts must be a whole number of runs >= 0, got 1.5"),
    (options.COULOMB, math.nan, "coulomb must be a torque >= 0 (N m), got nan"),
    (options.REGION_MAX, math.pi / 2, "region_max must be a tilt between 0 and pi/2 rad, got 1.5708"),
    (options.SQUARE_FREQUENCY, 0.0, "frequency must be a positive frequency (Hz), got 0"),
    (options.DURATION, "ten", "duration must be a positive number of seconds, got 'ten'"),
    (options.SEED, -3, "seed must be a whole number >= 0, got -3"),
])
def test_a_refusal_names_the_field_in_python_and_the_flag_on_the_command_line(spec, value, message):
    with pytest.raises(OptionError) as caught:
        spec.check(value)
    error = caught.value
    assert str(error) == message and isinstance(error, InputError) and isinstance(error, ValueError)
    assert error.command_line_message() == message.replace(spec.field, spec.flag, 1)
    assert (error.field, error.flag) == (spec.field, spec.flag)
    # A Dask worker's error crosses a pickle whole.
    again = pickle.loads(pickle.dumps(error))
    assert (str(again), again.command_line_message()) == (str(error), error.command_line_message())


def test_accepted_values_come_back_typed():
    assert options.MONTE_CARLO.check(np.int64(5)) == 5 and type(options.MONTE_CARLO.check(5.0)) is int
    assert options.SPREAD.check(0) == 0.0 and options.INPUT_DELAY.check(100) == 100.0
    assert options.SAMPLE_TIME.check(1) == 1.0 and options.SAMPLE_TIME.check(np.float32(0.002)) == pytest.approx(0.002)
    assert options.SPREAD.refusal(0.5) is None
    assert options.SAMPLE_TIME.refusal(2, "'sensors.sample_time'") == "'sensors.sample_time' must be between 1e-06 and 1 s, got 2"


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_check_and_accepts_agree(value):
    for spec in (options.SPREAD, options.INPUT_DELAY, options.SAMPLE_TIME, options.NOISE_STD, options.SUBSTEPS):
        if spec.accepts(value):
            assert spec.check(value) == value
        else:
            with pytest.raises(OptionError):
                spec.check(value)


def test_bounds_are_the_specs_bounds():
    """Closed or open as documented (docs/contract.md, rip verify and rip simulate)."""
    assert options.SPREAD.accepts(0.0) and not options.SPREAD.accepts(1.0)
    assert options.INPUT_DELAY.accepts(0.0) and options.INPUT_DELAY.accepts(100.0) and not options.INPUT_DELAY.accepts(100.5)
    assert options.SAMPLE_TIME.accepts(1e-6) and options.SAMPLE_TIME.accepts(1.0) and not options.SAMPLE_TIME.accepts(0.0)
    assert not options.VELOCITY_CUTOFF.accepts(0.0) and options.NOISE_STD.accepts(0.0)
    assert options.SUBSTEPS.accepts(1000) and not options.SUBSTEPS.accepts(1000.5)


def test_the_core_keywords_default_to_the_specs():
    """Each spec's default is the default of the core keyword it names."""
    from rip_cli.loop.simulate import simulate_experiment
    from rip_cli.report.build import report_files
    from rip_cli.verify.balance import verify
    from rip_cli.verify.sweep import sweep

    def default(fn, name):
        return inspect.signature(fn).parameters[name].default

    assert default(verify, "monte_carlo") == options.MONTE_CARLO.default
    assert default(sweep, "monte_carlo") == options.SWEEP_MONTE_CARLO.default
    assert default(report_files, "monte_carlo") == options.REPORT_MONTE_CARLO.default
    assert default(verify, "duration") == options.VERIFY_DURATION.default
    assert default(simulate_experiment, "duration") == options.DURATION.default
    for fn in (verify, sweep):
        assert default(fn, "spread") is options.SPREAD.default is None
        assert default(fn, "seed") == options.SEED.default
    assert default(verify, "substeps") is options.SUBSTEPS.default is None
    assert default(verify, "noise_std") == options.NOISE_STD.default


def test_the_command_line_options_are_built_from_the_specs():
    from rip_cli.cli.app import app

    commands = typer.main.get_command(app).commands
    for command, spec in [("simulate", options.DURATION), ("verify", options.VERIFY_DURATION),
                          ("verify", options.MONTE_CARLO), ("sweep", options.SWEEP_MONTE_CARLO),
                          ("report", options.REPORT_MONTE_CARLO), ("verify", options.SPREAD),
                          ("simulate", options.INPUT_DELAY), ("linearize", options.SAMPLE_TIME),
                          ("identify", options.FEEDBACK_VELOCITY_CUTOFF), ("simulate", options.SEED),
                          ("verify", options.SUBSTEPS), ("verify", options.NOISE_STD),
                          ("report", options.VELOCITY_CUTOFF)]:
        params = {p.opts[0]: p for p in commands[command].params if p.param_type_name == "option"}
        assert params[spec.flag].default == spec.default, (command, spec.flag)
    seed = {p.name: p for p in commands["verify"].params}["seed"]
    assert seed.min == options.SEED.low


def test_the_core_refuses_a_seed_by_its_field(qube_rig):
    """A library caller's bad seed is an OptionError, not NumPy's ValueError or TypeError."""
    from rip_cli.loop.simulate import simulate_experiment
    from rip_cli.verify.balance import verify
    from rip_cli.verify.sweep import sweep

    K = np.array([[-2.23606798, 49.12081648, -1.85403551, 4.29413132]])
    for seed in (-1, 1.5, "0"):
        for call in (lambda: simulate_experiment(qube_rig, duration=1.0, seed=seed),
                     lambda: verify(K, qube_rig, seed=seed, monte_carlo=2),
                     lambda: sweep([{"K": K[0]}], qube_rig, seed=seed, monte_carlo=2)):
            with pytest.raises(OptionError, match="^seed must be a whole number >= 0"):
                call()

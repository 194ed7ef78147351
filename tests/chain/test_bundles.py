"""The commands' option bundles (chain/, verify/runs.py, swingup/verify.py): each field's spec checks it once,
defaults are the core's."""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from rip_cli.chain.design import DesignOptions
from rip_cli.chain.report import ReportVerifyOptions
from rip_cli.chain.simulate import SimulateOptions
from rip_cli.chain.sweep import SweepOptions
from rip_cli.core import defaults as D
from rip_cli.core import options
from rip_cli.core.bundles import Checked, checked
from rip_cli.core.errors import OptionError
from rip_cli.swingup.verify import HangingOptions
from rip_cli.verify.runs import BalanceOptions, LoopOptions


def _defaults(cls) -> dict:
    return {f.name: (f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default)
            for f in dataclasses.fields(cls)}


def test_a_checked_field_takes_its_specs_default_and_refuses_what_the_spec_refuses():
    @dataclasses.dataclass(frozen=True, kw_only=True)
    class Run(Checked):
        seed: int = checked(options.SEED)
        monte_carlo: int = checked(options.MONTE_CARLO, default=7)

    assert Run().seed == D.SEED and Run().monte_carlo == 7
    with pytest.raises(OptionError) as refused:
        Run(monte_carlo=-5)
    assert refused.value.command_line_message() == "--monte-carlo must be a whole number of plants >= 0, got -5"
    with pytest.raises(dataclasses.FrozenInstanceError):
        Run().seed = 3  # type: ignore[misc]


@pytest.mark.parametrize(("cls", "field", "value", "flag"), [
    (SimulateOptions, "duration", -1.0, "--duration"),
    (SimulateOptions, "amplitude", 2000.0, "--amplitude"),
    (SimulateOptions, "dropouts", 1.5, "--dropouts"),
    (SimulateOptions, "input_delay", 200.0, "--input-delay"),
    (BalanceOptions, "region_max", 5.0, "--region-max"),
    (BalanceOptions, "duration", 0.0, "--duration"),
    (HangingOptions, "duration", -1.0, "--duration"),
    (LoopOptions, "spread", 2.0, "--spread"),
    (LoopOptions, "noise_std", -1.0, "--noise-std"),
    (SweepOptions, "monte_carlo", 0, "--monte-carlo"),
    (ReportVerifyOptions, "velocity_cutoff", 0.0, "--velocity-cutoff"),
    (DesignOptions, "dt", 2.0, "--dt"),
])
def test_a_bad_value_is_refused_when_the_bundle_is_made_naming_its_flag(cls, field, value, flag):
    with pytest.raises(OptionError) as refused:
        cls(**{field: value})
    assert refused.value.command_line_message().startswith(f"{flag} must be ")


def test_a_value_the_core_checks_only_where_it_applies_is_not_checked_by_the_bundle():
    # --frequency shapes only the square wave; --spread of a sweep is ignored with a model.
    assert SimulateOptions(frequency=-1.0).frequency == -1.0
    assert SweepOptions(spread=2.0).spread == 2.0


def test_the_bundles_defaults_are_the_cores():
    from rip_cli.loop.simulate import simulate_experiment
    from rip_cli.verify.balance import verify

    core = {name: p.default for name, p in inspect.signature(simulate_experiment).parameters.items()}
    sim = _defaults(SimulateOptions)
    sim["excitation_name"] = sim.pop("excitation")
    for name, value in sim.items():
        assert value == core[name], name
    verified = {name: p.default for name, p in inspect.signature(verify).parameters.items()}
    balance = {**_defaults(BalanceOptions), **_defaults(LoopOptions)}
    for name in ("duration", "velocity_cutoff", "monte_carlo", "seed", "region_max", "noise_std", "substeps"):
        assert balance[name] == verified[name], name
    assert dataclasses.asdict(balance["limits"]) == D.LIMITS
    assert _defaults(HangingOptions)["duration"] is None and _defaults(SweepOptions)["monte_carlo"] == D.SWEEP_MONTE_CARLO
    assert _defaults(ReportVerifyOptions)["monte_carlo"] == D.REPORT_MONTE_CARLO

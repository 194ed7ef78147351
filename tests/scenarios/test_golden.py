"""Behaviour kept: the README's chain and its balancing-log walk-through, run by this
checkout's ``rip``, give every artefact and JSON of the previous main to the bit.

``golden/golden.json`` holds the digest of the scenario (``golden/scenario.py``) as run by
commit 4527697, the last main before the package was moved into layers (how it was made:
``golden/make_golden.py``). The scenario runs here once, in one test (about 2 minutes on an
idle 2-core machine, hence ``slow``), and each step is compared leaf by leaf: exit code,
``--json`` object, each artefact's arrays (dtype, shape, SHA-256 of the bytes) and meta,
each log's SHA-256.

The comparison holds in the environment the golden file was made in (``environment`` in
the file: the numerical libraries, the BLAS build, the processor; ``scenario.py`` says why
bits differ elsewhere); in another one the slow test is skipped and says how to make the
golden file there (``make_golden.py``'s docstring), never passed on looser terms.

An intentional change of output is recorded in :data:`ALLOWED`, one row per change with the
section of docs/contract.md that explains it, not by regenerating the golden file; a row
that allows nothing any more (the golden file was regenerated, or the change undone) fails
the slow test too, so the table stays the list of what changed.
"""

from __future__ import annotations

import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import ROOT
from tests.scenarios.golden import scenario

GOLDEN = Path(__file__).resolve().parent / "golden" / "golden.json"


@dataclass(frozen=True)
class Allowed:
    """Leaves of one step that may differ from the golden file, on purpose.

    ``step``: the name of a step of ``scenario.STEPS`` or a pattern (``*`` for all: a new key
    in a model's meta shows in every later artefact's lineage); ``paths``: patterns of leaf
    paths as printed by a failure (``json.checks[3].value``,
    ``files.out/upright/rho.npz.arrays.rho.sha256``), where ``*`` matches anything (dots and
    brackets included) and nothing else is special; ``contract``: the section of
    docs/contract.md that says what changed and why (its heading, or the heading's start).
    """

    step: str
    paths: tuple[str, ...]
    contract: str

    def allows(self, step: str, path: str) -> bool:
        return bool(_pattern(self.step).fullmatch(step)) and any(_pattern(p).fullmatch(path) for p in self.paths)


def _pattern(glob: str) -> re.Pattern:
    return re.compile(".*".join(re.escape(part) for part in glob.split("*")))


#: The outputs changed on purpose since the golden file's commit, one row per intentional change.
ALLOWED: tuple[Allowed, ...] = (
    # identify records the held-out window it judged with, so the report judges with the same one.
    Allowed("*", ("*.validate_window",), "docs/contract.md, Artefacts"),
    # identify's least squares records rho3's prior (null without a controller file), in every lineage.
    *(Allowed(step, ("*.identifier.least_squares.rho3_prior*",), "docs/contract.md, Identifying under the lab's controller")
      for step in ("identify", "pipe_identify", "pipe_linearize", "pipe_design", "linearize", "design", "show_rho",
                   "show_gains")),
    # The validation decides: findings in the JSON (none in the chain: its model trails the rig
    # its logs were simulated from by less than the 1 point that is a finding).
    Allowed("identify", ("json.findings",), "docs/contract.md, The validation decides"),
    Allowed("pipe_identify", ("json.findings",), "docs/contract.md, The validation decides"),
    # The refinement records whether it estimated a hidden controller with rho (false in the chain).
    Allowed("*", ("*.identifier.refine.fit_feedback",), "docs/contract.md, Closed-loop logs"),
    # Plants from rho_cov through its symmetric square root (the same on every machine): the
    # chain's Monte Carlo on its model draws other plants.
    Allowed("verify", ("*.monte_carlo.*", "*.checks[*].worst_plant"), "docs/contract.md, Monte Carlo in chunks, on Dask"),
    # At the top rho3 has a prior instead of a hold, and the cut-off no threshold: the balancing
    # walk-through's model, and all that is made from it, change.
    *(Allowed(step, ("*",), "docs/contract.md, Identifying under the lab's controller")
      for step in ("up_identify", "up_linearize", "up_design", "up_verify", "up_verify_controller", "up_report")),
)


def _golden() -> dict:
    return json.loads(GOLDEN.read_text())["steps"]


def _rip() -> list[str]:
    """This checkout's ``rip``: the console script beside the running Python, else ``-m``."""
    script = Path(sys.executable).with_name("rip")
    return [str(script)] if script.exists() else [sys.executable, "-m", "rip_cli"]


def _unexplained(step: str, old: dict, new: dict, allowed=ALLOWED) -> list[str]:
    return [f"{step}: {path}: previous main {a}, now {b}"
            for path, a, b in scenario.differences(old, new)
            if not any(row.allows(step, path) for row in allowed)]


# --------------------------------------------------------------------------------------
# The comparison itself (fast): it sees a changed bit, an added or missing key, and only
# what a row allows.


def test_golden_file_is_small_and_names_its_commit():
    golden = json.loads(GOLDEN.read_text())
    assert golden["commit"].startswith("4527697")
    assert GOLDEN.stat().st_size < 200_000
    assert list(golden["steps"]) == [s.name for s in scenario.STEPS]
    # The stored commands are the scenario's: editing STEPS means regenerating the file.
    assert [golden["steps"][s.name]["args"] for s in scenario.STEPS] == [list(s.args) for s in scenario.STEPS]


def test_golden_file_names_the_environment_it_holds_for():
    made_in = json.loads(GOLDEN.read_text())["environment"]
    assert made_in.keys() == scenario.environment().keys()
    assert made_in["numpy"] and made_in["blas"] and made_in["cpu"]


def test_comparison_sees_one_bit_and_a_missing_key():
    old = _golden()["up_verify_controller"]
    new = json.loads(json.dumps(old))
    # (Against no row: the comparison itself is under test, whatever ALLOWED holds.)
    assert _unexplained("up_verify_controller", old, new, allowed=()) == []
    value = new["json"]["discrete_loop"]["spectral_radius"]
    new["json"]["discrete_loop"]["spectral_radius"] = math.nextafter(value, 2.0)  # the last bit only
    del new["json"]["limits"]["settle_time"]
    new["json"]["extra"] = 1
    found = _unexplained("up_verify_controller", old, new, allowed=())
    assert [line.split(": ")[1] for line in found] == [
        "json.discrete_loop.spectral_radius", "json.extra", "json.limits.settle_time"]
    assert f"{scenario.ABSENT}, now 1" in found[1] and f"{scenario.ABSENT}" in found[2]


def test_an_allowed_row_covers_its_paths_only():
    old = _golden()["up_verify_controller"]
    new = json.loads(json.dumps(old))
    new["json"]["checks"][3]["value"] = 0.9
    new["json"]["checks"][3]["passed"] = False
    new["json"]["failed"] = ["saturation"]
    row = Allowed("up_verify_controller", ("json.checks[3].*",), "docs/contract.md, rip verify")
    assert _unexplained("up_verify_controller", old, new, (row,)) == [
        "up_verify_controller: json.failed: previous main [], now <absent>",
        'up_verify_controller: json.failed[0]: previous main <absent>, now "saturation"']
    assert not row.allows("up_verify", "json.checks[3].value")  # another step
    assert not row.allows("up_verify_controller", "json.checks[13].value")  # brackets are literal
    every = Allowed("*", ("*meta.validate_window",), "docs/contract.md, Artefacts")
    assert every.allows("up_design", "files.out/upright/gains.npz.meta.lineage[0].lineage[0].meta.validate_window")
    assert not every.allows("up_design", "files.out/upright/gains.npz.meta.validate_window_s")


def test_every_allowed_row_names_a_step_and_a_contract_section():
    names = {s.name for s in scenario.STEPS}
    contract = (ROOT / "docs" / "contract.md").read_text()
    headings = {line.lstrip("#").strip() for line in contract.splitlines() if line.startswith("#")}
    for row in ALLOWED:
        assert any(_pattern(row.step).fullmatch(name) for name in names), row
        section = row.contract.removeprefix("docs/contract.md, ")
        assert any(h.startswith(section) for h in headings), f"{row}: no section '{section}' in docs/contract.md"


# --------------------------------------------------------------------------------------
# The scenario on this checkout (slow).


@pytest.mark.slow
def test_scenario_gives_the_previous_mains_outputs(tmp_path):
    """One test, so that one run serves every step under pytest-xdist too; a failure lists
    every unexplained leaf, step by step, then any row of ALLOWED that allows nothing."""
    made_in = json.loads(GOLDEN.read_text())["environment"]
    here = scenario.environment()
    if made_in != here:
        changed = ", ".join(f"{k} {made_in.get(k)} there, {here.get(k)} here" for k in sorted(made_in.keys() | here.keys())
                            if made_in.get(k) != here.get(k))
        pytest.skip(f"golden.json was made in another environment ({changed}): its bits are not this one's; "
                    "regenerate it here from its commit (tests/scenarios/golden/make_golden.py)")
    golden = _golden()
    current = scenario.run(_rip(), tmp_path, ROOT)
    problems = []
    for step in golden:
        old, new = golden[step], current[step]
        if new["exit_code"] != old["exit_code"]:
            problems.append(f"{step}: exit code {old['exit_code']} on the previous main, now {new['exit_code']}: "
                            f"{new.get('stderr', '')}")
        unexplained = _unexplained(step, old, new)
        problems += unexplained[:20] + ([f"{step}: ... {len(unexplained)} leaves differ in all"]
                                        if len(unexplained) > 20 else [])
    for row in ALLOWED:
        # A row's step may be a pattern: it is used while it allows a difference of any step it matches.
        used = any(row.allows(step, path) for step in golden if _pattern(row.step).fullmatch(step)
                   for path, _, _ in scenario.differences(golden[step], current[step]))
        if not used:
            problems.append(f"{row} allows what no longer differs: remove the row (or the golden file is stale)")
    assert not problems, "\n".join(problems)

"""Make ``golden.json``: the golden scenario (``scenario.py``) run by a given ``rip``.

``golden.json`` was made from the previous main, commit 4527697 (the last before the
package was moved into layers, 247060b), with this script in a checkout of this branch:

    git worktree add /work/old 4527697
    cd /work/old && python3 -m venv .venv && . .venv/bin/activate && pip install -e '.[test]'
    /work/old/.venv/bin/python tests/scenarios/golden/make_golden.py --rip /work/old/.venv/bin/rip --checkout /work/old --twice

(run by the old checkout's Python, so that the ``environment`` recorded is the one its
``rip`` ran in; the file holds in that environment only: ``scenario.py`` says why).

(``--twice`` runs the scenario a second time and refuses to write unless both runs agree
to the bit: the check that normalisation leaves nothing that varies between runs.)
The commands are ``scenario.STEPS``: the README's "The workflow, step by step" (8 s and 4 s
logs, 20 Monte Carlo plants), its "Shell pipelines", and "Your lab's balancing logs and
controller" on ``data/qube2_decar_upright/`` (20 plants). It takes about 2 minutes on an
idle 2-core machine.

Regenerate only when the whole output changes on purpose; a single intentional change is
recorded in ``test_golden.ALLOWED`` instead (with its contract section).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import scenario  # noqa: E402  (beside this script; imports numpy only)

GOLDEN = Path(__file__).resolve().parent / "golden.json"


def write(path: Path, golden: dict) -> None:
    """One step per line: small, and a change shows as the step's line in a diff."""
    steps = golden["steps"]
    head = {k: v for k, v in golden.items() if k != "steps"}
    lines = [json.dumps(head, sort_keys=True)[:-1] + ', "steps": {']
    for i, name in enumerate(steps):
        comma = "," if i < len(steps) - 1 else ""
        lines.append(f"{json.dumps(name)}: {json.dumps(steps[name], sort_keys=True, separators=(',', ':'))}{comma}")
    lines.append("}}")
    path.write_text("\n".join(lines) + "\n")


def make(rip: list[str], checkout: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="rip-golden-") as work:
        return scenario.run(rip, Path(work), checkout)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rip", required=True, help="the rip executable to run")
    parser.add_argument("--checkout", required=True, type=Path, help="its checkout (configs/, data/)")
    parser.add_argument("--twice", action="store_true", help="run twice and refuse unless identical")
    parser.add_argument("-o", "--output", type=Path, default=GOLDEN)
    args = parser.parse_args(argv)
    checkout = args.checkout.resolve()
    commit = subprocess.run(["git", "-C", str(checkout), "rev-parse", "HEAD"], capture_output=True, text=True,
                            check=True).stdout.strip()
    steps = make([args.rip], checkout)
    if args.twice:
        diffs = scenario.differences(steps, make([args.rip], checkout))
        if diffs:
            for path, old, new in diffs[:50]:
                print(f"varies between runs: {path}: {old} vs {new}", file=sys.stderr)
            return 1
    failed = [name for name, step in steps.items() if step["exit_code"] not in (0, 3)]
    if failed:
        print(f"steps failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    write(args.output, {"commit": commit, "made_by": "tests/scenarios/golden/make_golden.py",
                        "environment": scenario.environment(), "steps": steps})
    print(f"{args.output}: {len(steps)} steps from {commit} ({args.output.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

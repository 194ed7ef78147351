"""The README's shell commands run as written, each block in a fresh copy of the repository's files.

Every ```sh block of README.md is either run here (commands that need only the shipped
files and what the block itself writes) or listed with the reason it is not (the user's own
logs, installing the package). Durations and Monte Carlo counts are shortened where the
block allows it (:data:`SHORTER`); nothing else is changed.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

#: Blocks run, by the heading above them.
RUN = ("The workflow, step by step", "Shell pipelines", "Your lab's balancing logs and controller",
       "Swing-up and catch: from hanging to balanced")
#: Blocks not run, and why.
NOT_RUN = {
    "Quick start": "installs the package and runs make demo (tests/cli/test_makefile.py) and this suite",
    "Bringing in a real rig": "reads the user's own bench_log.csv",
    "Logs taken under a controller, dropped samples, a pendulum off zero": "reads the user's own lab_logs.csv",
    "Does the model predict held-out logs?": "reads the user's own train/ and held/ folders",
}
#: Shorter runs: the same commands, the same files, less time.
SHORTER = (
    (r"--duration (20|10)\b", "--duration 4"),
    (r"--monte-carlo 200\b", "--monte-carlo 10"),
)


def sh_blocks() -> list[tuple[str, str]]:
    """``(heading, commands)`` of every ```sh block, continuation lines joined."""
    blocks, heading, inside, lines = [], None, False, []
    for line in (ROOT / "README.md").read_text().splitlines():
        if not inside and line.startswith("#"):
            heading = line.lstrip("#").strip()
        elif not inside and line.strip() == "```sh":
            inside, lines = True, []
        elif inside and line.strip() == "```":
            inside = False
            blocks.append((heading, "\n".join(lines).replace("\\\n", " ")))
        elif inside:
            lines.append(line.strip())
    return blocks


def test_every_sh_block_is_run_or_says_why_not():
    headings = {heading for heading, _ in sh_blocks()}
    assert headings == set(RUN) | set(NOT_RUN), headings ^ (set(RUN) | set(NOT_RUN))


@pytest.mark.slow
@pytest.mark.parametrize("heading", RUN)
def test_a_readme_block_runs_as_written_on_a_fresh_clone(tmp_path, heading):
    shutil.copytree(ROOT / "configs", tmp_path / "configs")
    shutil.copytree(ROOT / "data", tmp_path / "data")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    env.pop("RIP_STRICT", None)
    (text,) = [text for h, text in sh_blocks() if h == heading]
    for command in filter(None, text.splitlines()):
        command = re.sub(r"\s+#.*$", "", command)  # a trailing comment
        for pattern, shorter in SHORTER:
            command = re.sub(pattern, shorter, command)
        res = subprocess.run(["bash", "-o", "pipefail", "-c", command], cwd=tmp_path, env=env, capture_output=True,
                             text=True, timeout=900)
        assert res.returncode == 0, (command, res.returncode, res.stderr[-2000:])
        assert "Traceback" not in res.stderr, res.stderr
    # Results land in out/ (git ignores it), never loose at the repository's root.
    assert not [p.name for p in tmp_path.iterdir() if p.is_file()], heading

"""The output commit (rip_cli/cli/output.py; docs/contract.md, Outputs and exit codes).

A command's outputs are written together only once its body returned; a failure, a
warning under --strict or an interrupt writes nothing, and prints one error line.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from rip_cli.cli.output import EXIT_CHECK_FAILED, Output, claim_outputs, json_default, run
from rip_cli.core.errors import InputError
from rip_cli.core.transaction import atomic_write


def _app(body):
    app = typer.Typer()

    @app.command()
    @run
    def main(out: str = typer.Option(...), mode: str = "ok", json_out: bool = typer.Option(False, "--json")):
        body(out, mode, Output(json_out, quiet=False))

    return app


def _body(out, mode, o):
    claim_outputs(("-o", out), ("--report", out + ".json"))
    atomic_write(out, "data\n")
    atomic_write(out + ".json", "{}\n")
    if mode == "warn":
        o.warn("a biased estimate")
    if mode == "fail":
        raise InputError("the log has no column 'v'")
    if mode == "interrupt":
        raise KeyboardInterrupt
    o.emit({"value": np.float64(1.5), "array": np.arange(2)})
    if mode == "check":
        raise typer.Exit(EXIT_CHECK_FAILED)


def invoke(tmp_path, *args):
    out = str(tmp_path / "out.txt")
    return CliRunner().invoke(_app(_body), ["--out", out, *args]), tmp_path / "out.txt"


def test_success_writes_every_output_and_one_json_object(tmp_path):
    result, out = invoke(tmp_path, "--json")
    assert result.exit_code == 0
    assert out.read_text() == "data\n" and (tmp_path / "out.txt.json").read_text() == "{}\n"
    assert json.loads(result.stdout) == {"value": 1.5, "array": [0, 1], "warnings": []}


@pytest.mark.parametrize("mode, code, message", [
    ("fail", 1, "rip: error: the log has no column 'v'"),
    ("interrupt", 130, "rip: interrupted; no output written"),
])
def test_a_failed_run_writes_nothing(tmp_path, mode, code, message):
    result, out = invoke(tmp_path, "--mode", mode)
    assert result.exit_code == code
    assert result.stderr.strip().splitlines()[-1] == message
    assert list(tmp_path.iterdir()) == []  # neither output, no temporary file


def test_strict_refuses_a_warning_and_writes_nothing(tmp_path):
    result, _ = invoke(tmp_path, "--mode", "warn", "--strict", "--json")
    assert result.exit_code == 1
    assert "warning: a biased estimate" in result.stderr and "--strict" in result.stderr
    assert list(tmp_path.iterdir()) == []
    result, out = invoke(tmp_path, "--mode", "warn", "--json")
    assert result.exit_code == 0 and out.exists()
    assert json.loads(result.stdout)["warnings"] == ["a biased estimate"]


def test_a_failed_check_still_writes_and_exits_3(tmp_path):
    result, out = invoke(tmp_path, "--mode", "check", "--json")
    assert result.exit_code == EXIT_CHECK_FAILED
    assert out.read_text() == "data\n" and json.loads(result.stdout)["value"] == 1.5


def test_an_output_that_is_also_another_output_is_refused(tmp_path):
    def body(out, mode, o):
        claim_outputs(("-o", out), ("--report", out))

    result = CliRunner().invoke(_app(body), ["--out", str(tmp_path / "same.txt")])
    assert result.exit_code == 1 and result.stderr.startswith("rip: error: ")


def test_json_default_converts_numpy_only():
    assert json.dumps({"a": np.int64(3), "b": np.array([1.0])}, default=json_default) == '{"a": 3, "b": [1.0]}'
    with pytest.raises(TypeError):
        json.dumps({"a": object()}, default=json_default)


def test_json_and_data_on_stdout_conflict():
    # A refused combination of options is exit 1 with one message (docs/contract.md, Exit codes).
    from rip_cli.core.errors import InputError

    with pytest.raises(InputError, match="both want standard output"):
        Output(json_mode=True, quiet=False, data_on_stdout=True)

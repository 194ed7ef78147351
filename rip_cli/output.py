"""Plumbing every ``rip`` command shares: where its output goes, and its errors' exit codes.

:class:`Output` sends tables to the terminal, one JSON object to stdout (``--json``) or
nothing (``--quiet``); :func:`run` wraps a command body so that a :class:`RipError`
becomes one line on stderr and exit 1, and Ctrl-C exit 130. Exit codes:
``docs/contract.md``.
"""

from __future__ import annotations

import functools
import json
import sys
from typing import Any, Callable

import typer

#: ``rip verify`` ran and a check failed (its JSON is still printed).
EXIT_CHECK_FAILED = 3
#: Interrupted (Ctrl-C or SIGTERM); nothing written.
EXIT_INTERRUPTED = 130


class Output:
    """Where a command's human output, JSON and progress go.

    Tables go to stdout, or to stderr when stdout carries data (``-o -``); with
    ``--json`` they are replaced by one JSON object on stdout; ``--quiet`` drops them.
    """

    def __init__(self, json_mode: bool, quiet: bool, data_on_stdout: bool = False):
        if json_mode and data_on_stdout:
            raise typer.BadParameter("--json and '-o -' both want standard output; choose one")
        self.json_mode = json_mode
        self.quiet = quiet
        self.data_on_stdout = data_on_stdout
        self._console = None
        self._err = None

    @property
    def console(self):
        if self._console is None:
            from rich.console import Console

            to_stderr = self.json_mode or self.data_on_stdout
            self._console = Console(stderr=to_stderr, highlight=False, soft_wrap=False)
        return self._console

    @property
    def err(self):
        if self._err is None:
            from rich.console import Console

            # soft_wrap: a warning stays one line, so scripts can grep stderr.
            self._err = Console(stderr=True, highlight=False, soft_wrap=True)
        return self._err

    @property
    def human(self) -> bool:
        return not (self.quiet or self.json_mode)

    def show(self, *renderables) -> None:
        if self.human:
            for item in renderables:
                self.console.print(item)

    def warn(self, message: str) -> None:
        if not self.quiet:
            self.err.print(f"[yellow]warning:[/] {message}", markup=True, highlight=False)

    def emit(self, result: dict) -> None:
        if self.json_mode:
            sys.stdout.write(json.dumps(result, allow_nan=False, default=json_default) + "\n")
            sys.stdout.flush()

    def progress(self, description: str):
        """A ``progress(done, total)`` callback drawing a bar on stderr, or ``None``."""
        if self.quiet or not self.err.is_terminal:
            return None
        from rich.progress import Progress

        bar = Progress(console=self.err, transient=True)
        task = bar.add_task(description, total=None)
        bar.start()

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if done >= total:
                bar.stop()

        return update


def json_default(value: Any):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


def run(body: Callable) -> Callable:
    """Run a command body, mapping rip's errors to one line on stderr and exit 1."""

    @functools.wraps(body)
    def wrapper(*args, **kwargs):
        import warnings

        from .errors import RipError

        try:
            with warnings.catch_warnings():
                # NumPy/SciPy overflow and invalid-value warnings are not for the user:
                # every result the core returns is checked (finite, physical, stable)
                # and a failure is reported as one rip error instead.
                warnings.simplefilter("ignore", RuntimeWarning)
                return body(*args, **kwargs)
        except RipError as exc:
            # One line, whatever a user's value put in the message (newlines, form feeds).
            message = " ".join(str(exc).split())
            typer.echo(f"rip: error: {message}", err=True)
            raise typer.Exit(1) from None
        except KeyboardInterrupt:
            typer.echo("rip: interrupted; no output written", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None

    return wrapper

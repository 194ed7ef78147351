"""Plumbing every ``rip`` command shares: where its output goes, and its errors' exit codes.

:class:`Output` sends tables to the terminal, one JSON object to stdout (``--json``) or
nothing (``--quiet``), warnings always to stderr, progress as a bar or as lines.
:func:`run` wraps a command body in one output transaction
(:class:`rip_cli.core.transaction.Transaction`: outputs committed together once the body
succeeded) and adds ``--strict`` and ``--max-input-mb``; a :class:`RipError` becomes one
line on stderr and exit 1, Ctrl-C or SIGTERM exit 130 with nothing written. Exit codes:
``docs/contract.md``. ``cli.py`` imports this module at its top, so Rich and NumPy are
imported inside the functions that use them: ``rip --help`` loads neither.
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import os
import re
import signal
import sys
import warnings
from typing import Any, Callable, Optional

import typer

from rip_cli.core.environment import check_environment, env_flag
from rip_cli.core.errors import InputError, RipError
from rip_cli.core.transaction import Transaction, current_transaction

#: ``rip verify`` ran and a check failed (its JSON is still printed).
EXIT_CHECK_FAILED = 3
#: Interrupted (Ctrl-C or SIGTERM); nothing written.
EXIT_INTERRUPTED = 130


# C0 controls but tab and newline, DEL, C1 controls, and the bidirectional overrides: what
# a terminal would obey instead of print.
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")


def printable(text: str) -> str:
    """``text`` with every control character written as an escape (``\\x1b``), for a terminal.

    A rig's ``name`` or a file name is the user's text: an escape sequence in it must be
    shown, never obeyed.
    """
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 0x100
                        else f"\\u{ord(m.group()):04x}", text)


class OutputStreamError(RipError):
    """Standard output cannot take what the command prints (closed, full, a closed pipe)."""

    def __init__(self, exc: BaseException | None = None):
        if exc is None:
            super().__init__("standard output is closed")
        else:
            why = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            super().__init__(f"standard output cannot be written ({why})")


class _Guarded:
    """``sys.stdout`` or ``sys.stderr`` as seen when written, with its failures decided once.

    Standard output that is closed or fails (ENOSPC, EPIPE, EFBIG) fails the command with
    :class:`OutputStreamError`. Standard error is best effort: a closed or failing stderr
    drops the message (there is nowhere to report it) and never fails a command by itself.
    """

    def __init__(self, name: str):
        self.name = name

    def _stream(self):
        return sys.stdout if self.name == "stdout" else sys.stderr

    def _call(self, method: str, *args):
        stream = self._stream()
        try:
            if stream is None:
                raise ValueError("closed")
            return getattr(stream, method)(*args)
        except (OSError, ValueError) as exc:
            if self.name == "stdout":
                raise OutputStreamError(None if stream is None or str(exc).startswith(("closed", "I/O operation on closed"))
                                        else exc) from None
            return None

    def write(self, text: str):
        return self._call("write", text)

    def flush(self) -> None:
        self._call("flush")

    def isatty(self) -> bool:
        stream = self._stream()
        try:
            return bool(stream is not None and stream.isatty())
        except (OSError, ValueError):
            return False

    def __getattr__(self, name):
        return getattr(self._stream(), name)


STDOUT, STDERR = _Guarded("stdout"), _Guarded("stderr")


def echo(text: str, err: bool = False) -> None:
    """One line on stdout (checked) or stderr (best effort), its control characters escaped."""
    stream = STDERR if err else STDOUT
    stream.write(printable(text) + "\n")
    stream.flush()


def _console(to_stderr: bool, **kwargs):
    """A rich Console on the guarded stream that escapes control characters in what it prints."""
    from rich.console import Console
    from rich.segment import Segment

    class SafeConsole(Console):
        def _render_buffer(self, buffer):
            # Rich's own escapes are made from styles here; the text segments are the user's.
            return super()._render_buffer(Segment(printable(text), style, control) if not control and text
                                          else Segment(text, style, control) for text, style, control in buffer)

    return SafeConsole(file=STDERR if to_stderr else STDOUT, **kwargs)  # type: ignore[arg-type]  # file-like


class Output:
    """Where a command's human output, JSON and progress go.

    Tables go to stdout, or to stderr when stdout carries data (``-o -``); with
    ``--json`` they are replaced by one JSON object on stdout; ``--quiet`` drops them.
    Warnings always reach stderr (``--quiet`` included: a warning says whether a
    result can be trusted) and the JSON's ``warnings``; with ``--strict`` any warning
    fails the command.
    """

    def __init__(self, json_mode: bool, quiet: bool, data_on_stdout: bool = False, option: str = "-o"):
        if json_mode and data_on_stdout:
            # ``option``: the flag whose value is ``-`` (``-o``, verify's ``--report``).
            raise InputError(f"--json and '{option} -' both want standard output; choose one")
        run = current_transaction()
        if run is not None and json_mode:
            run.stdout_owner = "--json"  # an output that is standard output is then refused
        self.json_mode = json_mode
        self.quiet = quiet
        self.data_on_stdout = data_on_stdout
        self._console = None
        self._err = None

    @property
    def console(self):
        if self._console is None:
            to_stderr = self.json_mode or self.data_on_stdout
            self._console = _console(to_stderr, highlight=False, soft_wrap=False)
        return self._console

    @property
    def err(self):
        if self._err is None:
            # soft_wrap: a warning stays one line, so scripts can grep stderr.
            self._err = _console(True, highlight=False, soft_wrap=True)
        return self._err

    @property
    def human(self) -> bool:
        return not (self.quiet or self.json_mode)

    def _flush(self) -> None:
        """Warnings the core noted so far come first, before anything else this command prints."""

        run = current_transaction()
        if run is not None:
            for message in run.pending_warnings():
                self.warn(message)

    def show(self, *renderables) -> None:
        self._flush()
        if self.human:
            for item in renderables:
                self.console.print(item)

    def warn(self, message: str) -> None:
        from rich.markup import escape


        run = current_transaction()
        if run is not None:
            if message in run.warnings:
                return
            run.warn(message)
            self._flush()
        self.err.print(f"[yellow]warning:[/] {escape(message)}", markup=True, highlight=False)
        if run is not None and run.strict:
            raise _StrictFailure()

    def emit(self, result: dict) -> None:
        """The JSON result, printed once the command's outputs are committed (with every warning)."""
        self._flush()
        if not self.json_mode:
            return

        run = current_transaction()
        if run is None:
            _print_json(result, [])
        else:
            run.result = result

    def progress(self, description: str):
        """A ``progress(done, total)`` callback on stderr, or ``None`` with --quiet.

        On a terminal a bar; elsewhere (a CI log, a file) one line per ~10 %.
        """
        self._flush()
        if self.quiet:
            return None
        if not self.err.is_terminal:
            return _progress_lines(description)
        from rich.progress import Progress

        bar = Progress(console=self.err, transient=True)
        task = bar.add_task(description, total=None)
        bar.start()

        def update(done: int, total: int) -> None:
            bar.update(task, completed=done, total=total)
            if done >= total:
                bar.stop()

        return update


def _progress_lines(description: str):
    state = {"next": 10}

    def update(done: int, total: int) -> None:
        percent = 100 * done / total if total else 100
        if percent >= state["next"]:
            state["next"] = (int(percent) // 10 + 1) * 10
            echo(f"progress: {description} {int(percent)}% ({done} of {total})", err=True)

    return update


def _print_json(result: dict, warnings: list[str]) -> None:
    listed = result.setdefault("warnings", [])
    if isinstance(listed, list):
        listed.extend(w for w in warnings if w not in listed)
    # json.dumps escapes every control character itself.
    STDOUT.write(json.dumps(result, allow_nan=False, default=json_default) + "\n")
    STDOUT.flush()


def json_default(value: Any):
    import numpy as np

    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serializable")


#: What makes each command need less memory, for its out-of-memory message.
MEMORY_ADVICE = {
    "simulate": "simulate a shorter --duration (or several runs with different --seed)",
    "identify": "fit fewer or shorter logs at once (or split a long one)",
    "linearize": "the model file is too large to be a rip artefact",
    "design": "the linear model file is too large to be a rip artefact",
    "show": "print single values with --get KEY instead of the whole artefact",
    "verify": "use a shorter --duration, fewer --monte-carlo plants or a smaller --chunk-size",
    "sweep": "sweep fewer designs (shorter --q1 … --r ranges), fewer --monte-carlo plants or a smaller --chunk-size",
    "report": "use a shorter --duration or fewer --monte-carlo plants (or report a verification with "
              "--verify verify.json), and fewer or shorter --log/--validate logs",
}

STRICT_HELP = "Fail (exit 1, nothing written) on any warning (or RIP_STRICT=1)."
MAX_INPUT_HELP = "Largest input file rip reads (MB, default 512; or RIP_MAX_INPUT_MB=N)."


def run(body: Callable) -> Callable:
    """Run a command body in one output transaction, mapping rip's errors to exit codes.

    Adds ``--strict`` and ``--max-input-mb`` to the command. Outputs are written only
    when the body has returned (or ``verify`` exits 3): a failure, a warning under
    ``--strict``, Ctrl-C or SIGTERM (exit 130) writes nothing.
    """

    @functools.wraps(body)
    def wrapper(*args, strict: bool = False, max_input_mb: Optional[float] = None, **kwargs):
        previous = {}
        transaction = None
        for signum in (signal.SIGTERM, signal.SIGHUP):
            try:
                previous[signum] = signal.signal(signum, _interrupt)
            except ValueError:  # not the main thread: no handler to install
                pass
        try:
            # RIP_STRICT=1 is --strict, read by the one parser of RIP_* variables (a bad
            # value is exit 1 naming it, not click's usage error).
            check_environment()
            strict = strict or env_flag("RIP_STRICT")
            transaction = Transaction(strict=strict, max_input_mb=max_input_mb)
            transaction.result = None
            with transaction:
                code = _run_body(body, args, kwargs)
                _print_pending(transaction)
                if transaction.result is not None:
                    # Printed before the commit (docs/contract.md, Outputs): a stdout that
                    # cannot take it (> /dev/full, a closed pipe) fails the command with nothing
                    # written, so exit 1 keeps meaning "no output file was replaced".
                    result, transaction.result = transaction.result, None
                    try:
                        _print_json(result, transaction.warnings)
                    except OutputStreamError as exc:
                        raise RipError(f"{exc}: the JSON result could not be printed; no output was written") from None
                transaction.commit()
                if code:
                    raise typer.Exit(code)
        except RipError as exc:
            _fail(exc, transaction)
        except KeyboardInterrupt:
            if transaction is not None and transaction.committed:
                echo("rip: interrupted after its outputs were written", err=True)
            else:
                echo("rip: interrupted; no output written", err=True)
            raise typer.Exit(EXIT_INTERRUPTED) from None
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)

    signature = inspect.signature(body)
    extra = [
        inspect.Parameter("strict", inspect.Parameter.KEYWORD_ONLY, annotation=bool,
                          default=typer.Option(False, "--strict", help=STRICT_HELP)),
        inspect.Parameter("max_input_mb", inspect.Parameter.KEYWORD_ONLY, annotation=Optional[float],
                          default=typer.Option(None, "--max-input-mb", metavar="MB", help=MAX_INPUT_HELP)),
    ]
    wrapper.__signature__ = signature.replace(  # type: ignore[attr-defined]  # typer reads it
        parameters=[*signature.parameters.values(), *extra])
    return wrapper


def _run_body(body: Callable, args, kwargs) -> int:
    """Call the command body; its exit code (0, or 3 when verify's check failed), failures as rip errors."""
    try:
        with warnings.catch_warnings():
            # NumPy/SciPy overflow and invalid-value warnings are not for the user:
            # every result the core returns is checked (finite, physical, stable)
            # and a failure is reported as one rip error instead.
            warnings.simplefilter("ignore", RuntimeWarning)
            body(*args, **kwargs)
    except typer.Exit as exc:
        if exc.exit_code != EXIT_CHECK_FAILED:
            raise
        return exc.exit_code
    except RecursionError:
        raise InputError("an input is nested too deeply to be read") from None
    except MemoryError:
        advice = MEMORY_ADVICE.get(body.__name__, "give it smaller inputs")
        raise InputError(f"the command needs more memory than this machine has; {advice}") from None
    except OSError as exc:
        # Every file rip reads or writes names its own failure; one that escapes
        # still gets one line, never a traceback.
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        raise InputError(f"{where}{exc.strerror or exc}") from None
    return 0


def _fail(exc: RipError, transaction) -> None:
    """A rip error as one ``rip: error:`` line and exit 1, after what was computed before it."""
    if transaction is not None and not isinstance(exc, _StrictFailure):
        with contextlib.suppress(RipError):
            _print_pending(transaction)
    # A result computed before the failure (an estimate that is not a pendulum,
    # a warning under --strict) is still printed; no output file is written.
    pending = getattr(transaction, "result", None) if transaction is not None else None
    if pending is not None and transaction is not None and not isinstance(exc, OutputStreamError):
        with contextlib.suppress(RipError):
            _print_json(pending, transaction.warnings)
    # One line, whatever a user's value put in the message (newlines, form feeds,
    # escape sequences).
    message = " ".join(exc.command_line_message().split())
    echo(f"rip: error: {message}", err=True)
    raise typer.Exit(1) from None


def _print_pending(transaction) -> None:
    """Print the warnings the core noted (a rig file's implausible values...); --strict refuses them."""
    pending = transaction.pending_warnings()
    for message in pending:
        transaction.warn(message)
        echo(f"warning: {message}", err=True)
    if pending and transaction.strict:
        raise _StrictFailure()


class _StrictFailure(RipError):
    """A warning under --strict: exit 1, nothing written."""

    def __init__(self):
        super().__init__("--strict: a warning (above) fails the command; nothing was written")


def _interrupt(signum, frame) -> None:
    """SIGTERM and SIGHUP are Ctrl-C: the command stops, temporary files are removed, exit 130."""
    raise KeyboardInterrupt


def finish_streams() -> None:
    """At exit: flush stdout once more, so a closed pipe is not reported by the interpreter.

    What a command printed was flushed and checked already (a failure is its exit 1); this
    only keeps Python's shutdown from printing "Exception ignored … BrokenPipeError".
    """

    for stream in (sys.stdout, sys.stderr):
        if stream is None:
            continue
        try:
            stream.flush()
        except (OSError, ValueError):
            with contextlib.suppress(OSError, ValueError):
                os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())


def claim_outputs(*outputs: tuple[str, Any], inputs: tuple = ()) -> None:
    """Check every output of a command (option, path) before any computation."""

    run = current_transaction()
    if run is None:
        return
    for option, path in outputs:
        run.claim(path, option, inputs=tuple(i for i in inputs if i is not None))

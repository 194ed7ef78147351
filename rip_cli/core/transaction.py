"""Outputs of a command, written together once it has succeeded (docs/contract.md, Outputs).

Every output goes through :func:`atomic_write`. Inside a :class:`Transaction` (every
CLI command runs in one) outputs are staged and committed together once the whole command
has succeeded: a temporary file beside each regular-file target, renamed over it at the
end; devices, FIFOs and standard output are written in place, never replaced; a symlink
is written through. A failed or interrupted command never leaves a half-written file, a
temporary file, or a destroyed previous output.
"""

from __future__ import annotations

import contextlib
import contextvars
import errno
import io
import os
import shutil
import signal
import stat
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, cast

from rip_cli.core.errors import InputError
from rip_cli.core.messages import clip_path, os_error_text


def atomic_write(path: str | Path, data: bytes | str | Callable[[io.IOBase], None]) -> None:
    """Write ``data`` to ``path`` (``-`` = standard output) all at once or not at all.

    ``data`` is bytes, text, or a function that writes to a binary file object. Inside
    a :class:`Transaction` (every CLI command runs in one) the bytes are staged and
    written when the whole run has succeeded; outside, they are written now.
    """
    data = _as_bytes(data)
    run = _CURRENT.get()
    if run is not None:
        run.stage(path, data)
    else:
        Transaction().commit_one(path, data)


def _as_bytes(data) -> bytes:
    if isinstance(data, str):
        return data.encode("utf-8")
    if callable(data):
        buffer = io.BytesIO()
        data(buffer)
        return buffer.getvalue()
    return bytes(data)



#: The signals a command turns into an interruption (cli.output.run), held while files are
#: renamed and put back.
_HELD = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@contextlib.contextmanager
def _signals_held():
    """SIGINT, SIGTERM and SIGHUP noted, not acted on, inside the block; the first one is
    raised again (to the handler it would have met) when the block ends.

    A handler that records, not ``pthread_sigmask``: a signal sent to the process goes to
    any thread that does not block it (NumPy's BLAS threads), whose C handler would still
    run the main thread's Python handler mid-rename. Outside the main thread, where no
    handler can be installed, the block runs unprotected.
    """
    caught: list[int] = []
    previous = {}
    for signum in _HELD:
        try:
            previous[signum] = signal.signal(signum, lambda number, frame: caught.append(number))
        except (ValueError, OSError):  # not the main thread
            break
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        if caught:
            signal.raise_signal(caught[0])
_CURRENT: contextvars.ContextVar["Transaction | None"] = contextvars.ContextVar("rip_transaction", default=None)
#: Longest path the kernel takes, and longest file name (when the file system says nothing).
PATH_MAX = 4096
NAME_MAX = 255


@dataclass
class _Target:
    """Where an output really goes: ``stdout``, ``in_place`` (device, FIFO, /proc fd) or ``replace``."""

    how: str
    path: Path | None  # the file to write or replace (a symlink's target)


def resolve_output(path: str | Path, option: str = "output") -> _Target:
    """How an output is written, checked without touching it (see docs: outputs).

    - ``-``: standard output.
    - a character or block device (``/dev/null``), a FIFO, or a path through
      ``/proc/self/fd`` (``/dev/stdout``): opened and written in place, never replaced.
    - a symlink: written through (its target is replaced, the link stays).
    - anything else: a temporary file beside it, renamed over it at commit.

    Raises
    ------
    InputError
        A path over PATH_MAX or a name over NAME_MAX, a directory, a missing or
        unwritable parent directory, a symlink loop.
    """
    where = f"{option} {clip_path(path)}"
    if str(path) == "-":
        return _Target("stdout", None)
    raw = os.fsencode(str(path))
    if len(raw) >= PATH_MAX:
        raise InputError(f"{where}: the path is {len(raw)} bytes long, beyond the system's limit of {PATH_MAX - 1}")
    if b"\x00" in raw:
        raise InputError(f"{where}: the path holds a NUL character")
    if raw.endswith(b"/") and not os.path.isdir(raw):
        # Path() would drop the slash and write a file of that name.
        raise InputError(f"{where}: names a folder (it ends in /) that does not exist; give a file name")
    path = Path(path)
    longest = max((len(os.fsencode(part)) for part in path.parts), default=0)
    if longest > NAME_MAX:
        raise InputError(f"{where}: a name in the path is {longest} bytes, beyond the file system's limit of "
                         f"{NAME_MAX}")
    hops = 0
    through_proc = False
    while _is_symlink(path, where):
        if str(path).startswith(("/proc/", "/dev/fd/")):
            # /dev/stdout -> /proc/self/fd/1 -> 'pipe:[123]' or a terminal: the descriptor
            # itself is the output; never follow it to a name to rename over.
            through_proc = True
            break
        hops += 1
        if hops > 40:
            raise InputError(f"{where}: too many levels of symbolic links")
        link = Path(os.readlink(path))
        path = link if link.is_absolute() else path.parent / link
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise InputError(f"{where}: cannot be written ({os_error_text(exc)})") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise InputError(f"{where}: is a directory; give a file name")
    if st is not None and (not stat.S_ISREG(st.st_mode) or through_proc):
        if not os.access(path, os.W_OK):
            raise InputError(f"{where}: cannot be written (permission denied)")
        return _Target("in_place", path)
    name_max = _name_max(path.parent)
    if len(os.fsencode(path.name)) > name_max:
        raise InputError(f"{where}: the file name is {len(os.fsencode(path.name))} bytes, beyond the "
                         f"file system's limit of {name_max}")
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise InputError(f"{where}: directory {clip_path(directory)} does not exist")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise InputError(f"{where}: directory {clip_path(directory)} is not writable")
    return _Target("replace", path)


def _is_symlink(path: Path, where: str) -> bool:
    try:
        return stat.S_ISLNK(os.lstat(path).st_mode)
    except FileNotFoundError:
        return False
    except OSError as exc:
        raise InputError(f"{where}: cannot be written ({os_error_text(exc)})") from None


def _is_stdout(path: Path) -> bool:
    """Whether ``path`` is the file standard output (descriptor 1) writes to: same device and inode."""
    try:
        out = os.fstat(1)
        st = os.stat(path)
        null = os.stat(os.devnull)
    except OSError:
        return False
    same = (st.st_dev, st.st_ino) == (out.st_dev, out.st_ino)
    # /dev/null takes any number of writers: `--plot /dev/null --json > /dev/null` is fine.
    return same and (st.st_dev, st.st_ino) != (null.st_dev, null.st_ino)


def _name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory if str(directory) else ".", "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def _identity(path: Path) -> tuple:
    """What makes two paths the same file: device and inode if it exists, else its real path."""
    try:
        st = os.stat(path)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.realpath(path))


class Transaction:
    """The outputs of one command, written together once the command has succeeded.

    ``claim`` checks an output before any computation; ``stage`` holds its bytes;
    ``commit`` writes temporary files beside every regular-file output, writes
    in-place outputs (devices, FIFOs, standard output), then renames the temporary
    files over their targets. ``abort`` (or any error, or SIGTERM, during
    ``commit``) removes the temporary files: a failed run replaces nothing.
    """

    #: The command's JSON result, held by the CLI (rip_cli.cli.output) until the commit.
    result: dict | None

    def __init__(self, strict: bool = False, max_input_mb: float | None = None):
        self.strict = strict
        self.max_input_mb = max_input_mb
        self.warnings: list[str] = []
        self._noted: list[str] = []
        self._claims: dict[tuple, str] = {}
        self._staged: list[tuple[str | Path, bytes]] = []
        self._temps: list[str] = []
        #: Every output is in place (the last rename done), and their paths.
        self.committed = False
        self.written: list[str] = []
        #: The option that prints to standard output (``--json``), if any: an output that
        #: is standard output too (``-``, ``/dev/stdout``, the file stdout is redirected
        #: to) is then refused, never two documents back to back.
        self.stdout_owner: str | None = None
        #: Rows and bytes of the CSV logs this command has read, for their memory estimate.
        self.log_rows = 0
        self.log_bytes = 0
        #: Digests of the logs counted in them: a log read again is not counted again.
        self.logs_counted: set[bytes] = set()

    # -- context --------------------------------------------------------------------
    def __enter__(self) -> "Transaction":
        self._token = _CURRENT.set(self)
        return self

    def __exit__(self, *exc) -> None:
        _CURRENT.reset(self._token)
        self.abort()

    # -- before the command -------------------------------------------------------------
    def claim(self, path: str | Path | None, option: str, inputs: tuple = ()) -> None:
        """Check that ``path`` can be written, is no input and no other output of the command."""
        if path is None:
            return
        target = resolve_output(path, option)
        key = ("stdout",) if target.how == "stdout" else _identity(cast(Path, target.path))
        shown = clip_path(path)
        if self.stdout_owner is not None and (target.how == "stdout" or _is_stdout(cast(Path, target.path))):
            raise InputError(f"{option} {shown}: is standard output, which {self.stdout_owner} prints to; "
                             f"give {option} a file, or drop {self.stdout_owner}")
        if key in self._claims and target.how != "in_place":
            raise InputError(f"{option} {shown}: is also the command's {self._claims[key]}; give each output its own file")
        for item in inputs:
            if item is None or str(item) == "-" or target.how == "stdout":
                continue
            if _identity(Path(item)) == key and target.how != "in_place":
                raise InputError(f"{option} {shown}: is also an input of this command ({clip_path(item)}); "
                                 "writing it would destroy the input")
        self._claims[key] = option

    def check_not_output(self, path: Path, what: str) -> None:
        key = _identity(path)
        if key in self._claims and key[0] == "inode" and stat.S_ISREG(os.stat(path).st_mode):
            raise InputError(f"{what} {clip_path(path)}: is also this command's {self._claims[key]}; "
                             "writing it would destroy the input")

    def warn(self, message: str) -> None:
        """Record a warning the CLI has printed."""
        self.warnings.append(message)

    def pending_warnings(self) -> list[str]:
        """Warnings the core noted (:func:`note_warnings`) that the CLI has not printed yet."""
        pending = [m for m in self._noted if m not in self.warnings]
        self._noted = []
        return pending

    # -- the command --------------------------------------------------------------------
    def stage(self, path: str | Path, data: bytes) -> None:
        resolve_output(path)  # an unclaimed output is still checked now, not at commit
        self._staged.append((path, data))

    # -- after the command --------------------------------------------------------------
    def commit(self) -> None:
        """Write every staged output, all or nothing (docs/contract.md, Outputs).

        Temporary files first, then the in-place outputs (devices, FIFOs, standard
        output), then the renames. Before each rename the previous file is kept (a hard
        link, else a copy) and the rename recorded; a failure before the last rename puts
        every file already replaced back, and the message says what happened. SIGINT,
        SIGTERM and SIGHUP are held during the renames: one that arrives then interrupts
        the command once every output is new, so no signal at any point loses a file.
        """
        staged, self._staged = self._staged, []
        renames, replaced, written = [], [], []
        current, partly, done = None, False, False
        try:
            targets = [(path, resolve_output(path), data) for path, data in staged]
            for _current, target, data in targets:
                if target.how == "replace":
                    renames.append((self._write_temp(cast(Path, target.path), data), cast(Path, target.path)))
            for current, target, data in targets:
                partly = target.how != "replace"
                if target.how == "stdout":
                    write_stdout(data)
                    written.append("- (standard output)")
                elif target.how == "in_place":
                    with open(cast(Path, target.path), "wb") as handle:
                        handle.write(data)
                    written.append(clip_path(current))
            partly = False
            # Signals wait while the files are renamed: one that arrives meanwhile is taken
            # once every output is new (exit 130, "after its outputs were written"). Each
            # rename is also recorded *before* it is made, so any failure between the rename
            # and the next line still finds the previous file to put back.
            with _signals_held():
                for tmp_name, final in renames:
                    current = final
                    backup = self._keep_previous(final)
                    replaced.append((final, backup, tmp_name))
                    os.replace(tmp_name, final)
                    self._temps.remove(tmp_name)
                self.committed = done = True
                self.written += [str(path) for path, _ in staged]
        except BaseException as exc:
            if done:
                raise  # a signal held during the renames: every output is new, none to put back
            # A rename recorded but not made left its temporary file where it was.
            replaced = [entry for entry in replaced if not os.path.lexists(entry[2])]
            restored = self._roll_back(replaced)
            if isinstance(exc, InputError) or not isinstance(exc, (OSError, ValueError)):
                raise  # a temporary file refused (nothing replaced yet), or Ctrl-C, SIGTERM, SIGHUP
            name = "- (standard output)" if str(current) == "-" else clip_path(current)
            story = _commit_story(written, replaced, restored)
            if partly:  # written in place: what reached it before the failure stays
                story += f"; {name} may hold the start of its output"
            raise InputError(f"output {name}: cannot be written ({os_error_text(exc)}); {story}") from None
        finally:
            self.abort()

    def _keep_previous(self, final: Path) -> str | None:
        """A copy of the file ``final`` names (a hard link when the file system allows), or None."""
        if not os.path.lexists(final):
            return None
        directory = final.parent if str(final.parent) else Path(".")
        fd, keep = tempfile.mkstemp(prefix=".rip-previous.", suffix=".tmp", dir=directory)
        os.close(fd)
        self._temps.append(keep)
        try:
            os.unlink(keep)
            os.link(final, keep)
        except OSError:
            shutil.copy2(final, keep)
        return keep

    def _roll_back(self, replaced: list) -> list[str]:
        """Put back every file already replaced (signals held meanwhile); the ones that could not be."""
        failed = []
        with _signals_held():
            for final, keep, _tmp in reversed(replaced):
                try:
                    if keep is None:
                        os.unlink(final)
                    else:
                        os.replace(keep, final)
                        self._temps.remove(keep)
                except OSError as exc:
                    failed.append(f"{clip_path(final)} ({os_error_text(exc)})")
        return failed

    def commit_one(self, path: str | Path, data: bytes) -> None:
        self._staged.append((path, data))
        self.commit()

    def abort(self) -> None:
        """Drop what is staged and remove every temporary file."""
        self._staged = []
        while self._temps:
            name = self._temps.pop()
            with contextlib.suppress(OSError):
                os.unlink(name)

    def _write_temp(self, path: Path, data: bytes) -> str:
        directory = path.parent if str(path.parent) else Path(".")
        # Within NAME_MAX whatever the output's name: '.' + name + '.' + 8 random + '.tmp'.
        room = _name_max(directory) - len(".") - len(".XXXXXXXX.tmp")
        stem = os.fsencode(path.name)[: max(room, 1)].decode("utf-8", "ignore")
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{stem}.", suffix=".tmp", dir=directory)
        except OSError as exc:
            raise InputError(f"output {clip_path(path)}: cannot be written ({os_error_text(exc)})") from None
        self._temps.append(tmp_name)
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        # mkstemp makes the file private (0600); give it the mode a plain open() would.
        os.chmod(tmp_name, _output_mode(path))
        return tmp_name


def _commit_story(written: list[str], replaced: list, failed: list[str]) -> str:
    """What a failed commit left behind, for its message."""
    if failed:
        story = (f"the outputs already replaced were put back except {', '.join(failed)}, "
                 "which now hold this run's output")
    elif replaced:
        story = f"no output was replaced ({len(replaced)} already renamed were put back)"
    else:
        story = "no output was replaced"
    if written:
        story += f"; {', '.join(written)} had already been written (written in place, it cannot be taken back)"
    return story


def write_stdout(data: bytes) -> None:
    """Write ``data`` to standard output, every byte or an OSError (a short write is one).

    Written straight to the descriptor, each ``os.write`` checked: a file-size limit
    (EFBIG under ``ulimit -f``), a full disk or a closed pipe fails the command.
    """
    if sys.stdout is None:  # started with standard output closed
        raise ValueError("standard output is closed")
    sys.stdout.flush()
    try:
        fd = sys.stdout.fileno()
    except (OSError, ValueError, AttributeError):  # not a descriptor (a test's captured stream)
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(errno.EIO, "short write")
        view = view[n:]


def note_warnings(messages) -> None:
    """Let the running command print (and ``--strict`` refuse) warnings found deep in the core.

    A rig file's implausible values, for one, are found wherever a rig is loaded; the
    command prints them after its body (or before its error) and counts them for
    ``--strict`` and the JSON's ``warnings``. Outside a command this does nothing: the
    warnings stay on the object that carries them (e.g. :attr:`Rig.warnings`).
    """
    run = _CURRENT.get()
    if run is not None:
        run._noted.extend(m for m in messages if m not in run._noted)


def current_transaction() -> Transaction | None:
    """The transaction of the running command, if any."""
    return _CURRENT.get()


def _output_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


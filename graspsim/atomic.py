"""Files written whole or not at all, and folders held by one process at a time.

Every file graspsim writes (run.json, summary.json, sweep and dataset files, reports, checkpoints, baselines)
goes through `replacing`: written under a temporary name in the same folder, fsync'd, then renamed over the
old one (os.replace is atomic on one file system).  A kill, a full disk or a crash during the write leaves the
old file as it was (or none), never an empty or half-written one that makes a folder unusable.  A write that
fails raises WriteError: one sentence naming the file and the operating system's reason.  Appends (the
journal) stay appends and are the caller's; `write_failed` words their failures the same way.

`hold` keeps a folder to one process: an exclusive fcntl.flock on FOLDER/.lock, whose text names the holder
(pid, host, since, command) for the refusal a second process gets (FolderHeldError).  The operating system
drops the lock when its process ends, however it ends (kill -9 included), so a lock file left by a dead process
is simply taken over: no stale lock to clean up by hand.  The lock file itself stays (unlinking it would race
with a process that has just opened it); its text is cleared on release.
"""

from __future__ import annotations

import contextlib
import errno as errno_module
import json
import os
import shlex
import socket
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from graspsim.errors import GraspsimError, SpecError, escape_controls

try:
    import fcntl
except ImportError:  # not POSIX: folders are not locked
    fcntl = None  # type: ignore[assignment]

LOCK_FILE = ".lock"
# flock refused by the file system itself (some network mounts): the folder is used unlocked, with a note
_NO_LOCKS = {errno_module.ENOLCK, errno_module.ENOTSUP, errno_module.EOPNOTSUPP, errno_module.ENOSYS}
TEMPORARY_PREFIX = ".tmp-"  # FOLDER/.tmp-PID-NAME: hidden, the same suffix as NAME (OpenCV and matplotlib pick
# the format by it); one left by a killed writer is ignored by every reader and replaced by the next write


class WriteError(GraspsimError):
    """A file could not be written: names the file and the operating system's reason (no space left, a
    read-only file system, a folder that is a file); `hint` says what was kept and how to go on."""

    def __init__(self, path: str | Path, exc: OSError, hint: str = "", verb: str = "write") -> None:
        self.path, self.errno = Path(path), exc.errno
        self.reason = exc.strerror or str(exc) or type(exc).__name__
        super().__init__(f"could not {verb} {path}: {self.reason}" + (f"; {hint}" if hint else ""))


def write_failed(path: str | Path, exc: OSError, hint: str = "", verb: str = "write") -> WriteError:
    """The WriteError for an OSError met writing `path` (for writes that are not replacements: appends)."""
    return exc if isinstance(exc, WriteError) else WriteError(path, exc, hint, verb)


def temporary_name(path: Path) -> Path:
    return path.with_name(f"{TEMPORARY_PREFIX}{os.getpid()}-{path.name}")


def is_temporary(path: str | Path) -> bool:
    """Whether a file is a write in progress (or one a killed writer left): never a result."""
    return Path(path).name.startswith(TEMPORARY_PREFIX)


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_folder(folder: Path) -> None:
    """The rename itself made durable; best effort (some file systems refuse fsync on a folder)."""
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def replacing(path: str | Path, hint: str = "", fsync: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write; on a clean exit it is fsync'd and renamed over `path`.
    On any failure the temporary file is removed and `path` is left as it was; an OSError becomes WriteError."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        if fsync:
            _fsync_file(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise write_failed(path, exc, hint) from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    if fsync:
        _fsync_folder(path.parent)


def write_bytes(path: str | Path, data: bytes, hint: str = "") -> Path:
    """`path` holds `data` whole, or is left as it was (WriteError)."""
    path = Path(path)
    with replacing(path, hint) as tmp:
        tmp.write_bytes(data)
    return path


def write_text(path: str | Path, text: str, hint: str = "", encoding: str = "utf-8") -> Path:
    return write_bytes(path, text.encode(encoding), hint)


def write_json(path: str | Path, data: Any, indent: int | None = 2, hint: str = "") -> Path:
    """JSON with a final newline, written whole (the data is encoded before the file is touched)."""
    return write_text(path, json.dumps(data, indent=indent) + "\n", hint)


# ---- one process per folder ------------------------------------------------------------------------------


class FolderHeldError(SpecError):
    """Another live process holds the folder: the message names it (pid, host, since when, its command)."""

    def __init__(self, folder: Path, holder: dict[str, Any], what: str, flag: str) -> None:
        self.holder = holder
        self.source, self.field, self.value = str(folder), flag, str(folder)
        self.reason = f"is in use by {describe_holder(holder)}: wait for it to end, or use another {flag}"
        GraspsimError.__init__(self, f"{what} {folder} {self.reason}")


def describe_holder(holder: dict[str, Any]) -> str:
    """`pid 123 since 2024-05-01 10:00:00 (graspsim run ...)` (and `on HOST` where another host holds it), or
    what of it the lock file says; its text is escaped and cut short, as anything read from a file."""
    pid = holder.get("pid")
    if not isinstance(pid, int) or isinstance(pid, bool):
        return "another process"
    text = f"pid {pid}"
    if holder.get("host") and holder["host"] != socket.gethostname():
        text += f" on {_printable(holder['host'], 80)}"
    if holder.get("since"):
        text += f" since {_printable(holder['since'], 40)}"
    if holder.get("command"):
        text += f" ({_printable(holder['command'], 160)})"
    return text


def _printable(value: Any, limit: int) -> str:
    text = escape_controls(str(value))
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _holder_of(fd: int) -> dict[str, Any]:
    """What the lock file says of its holder ({} where it is empty or half written: it writes after locking)."""
    try:
        data = os.pread(fd, 4096, 0)
        holder = json.loads(data.decode("utf-8", errors="replace")) if data.strip() else {}
    except (OSError, ValueError):
        return {}
    return holder if isinstance(holder, dict) else {}


def _this_process() -> dict[str, Any]:
    return {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": shlex.join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "",
    }


@contextlib.contextmanager
def hold(folder: str | Path, what: str = "run directory", flag: str = "--out") -> Iterator[Path]:
    """Hold `folder` (created if missing) for this process until the block ends; another live holder is refused
    at once (FolderHeldError naming it, never a wait).  A lock of a dead process is taken over: the operating
    system released it when that process died.  The lock is per open file, so a folder held twice, even by
    this process, is refused the second time: callers hold different folders (a sweep holds its folder, each
    cell's run its own)."""
    folder = Path(folder)
    lock_path = folder / LOCK_FILE
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise write_failed(lock_path, exc) from None
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno in (errno_module.EWOULDBLOCK, errno_module.EAGAIN, errno_module.EACCES):
                    raise FolderHeldError(folder, _holder_of(fd), what, flag) from None
                if exc.errno not in _NO_LOCKS:
                    raise write_failed(lock_path, exc, verb="lock") from None
                reason = exc.strerror or exc
                print(
                    f"graspsim: note: {what} {folder} cannot be locked here ({reason}): make sure no other "
                    "graspsim writes into it meanwhile",
                    file=sys.stderr,
                    flush=True,
                )
        with contextlib.suppress(OSError):  # who holds it, for a refusal's message (a full disk: unnamed)
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(_this_process()).encode(), 0)
        try:
            yield folder
        finally:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)  # still held: no one reads a finished holder's name
    finally:
        os.close(fd)  # releases the lock


__all__ = [
    "LOCK_FILE",
    "FolderHeldError",
    "WriteError",
    "describe_holder",
    "hold",
    "is_temporary",
    "replacing",
    "write_bytes",
    "write_failed",
    "write_json",
    "write_text",
]

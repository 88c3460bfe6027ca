"""What the project's commands share about files: a folder lock, atomic writes, and "may I write there?" checks.

* :func:`lock_folder` -- an exclusive, non-blocking lock on an output folder (``fcntl.flock`` on the file
  :data:`LOCK_NAME` inside it), so that a second run into the same folder (two ``train.py``, two ``distill.py``,
  two ``sweep.py``) fails at once with one line naming the folder, instead of mixing or overwriting the first
  run's files.  The lock is the kernel's: it ends with the process that holds it, even after ``kill -9``.
* :func:`write_json_atomic` / :func:`write_bytes_atomic` -- a temporary file beside the target, then
  ``os.replace``: a reader (or an interrupted run) never sees a half-written file.
* :func:`check_output_folder` -- an output folder a run may create or write into: not empty text (``Path("")``
  is the current folder), not in a system folder (:data:`SYSTEM_DIRS`), not under a file.
* :func:`holds_files` -- whether a folder holds anything besides its lock file.
* :func:`read_json_file` -- a small JSON file as data, every defect a ``ValueError`` naming the file.
"""

from __future__ import annotations

import atexit
import errno
import json
import os
from pathlib import Path
from typing import Any

__all__ = [
    "LOCK_NAME",
    "MAX_JSON_BYTES",
    "SYSTEM_DIRS",
    "FolderLock",
    "FolderLockedError",
    "check_output_folder",
    "holds_files",
    "lock_folder",
    "pid_alive",
    "read_json_file",
    "write_bytes_atomic",
    "write_json_atomic",
]

#: The lock file :func:`lock_folder` keeps inside a locked folder (removed when the lock is released).
LOCK_NAME = ".lock"
#: Folders of the operating system (device files, kernel interfaces) that no run writes into.
SYSTEM_DIRS = (Path("/dev"), Path("/proc"), Path("/sys"))
#: The largest JSON file :func:`read_json_file` reads (bytes): settings and records, never bulk data.
MAX_JSON_BYTES = 2 * 1024 * 1024


def pid_alive(pid: int) -> bool:
    """Whether the process ``pid`` exists (another user's process counts as alive)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process
        return True
    return True


_HELD: dict[tuple[int, int], list[Any]] = {}  # the folders this process locked: (st_dev, st_ino) -> [fd, holders]


def _release_all() -> None:
    """At exit: every lock this process still holds is released and its lock file removed."""
    for key, entry in list(_HELD.items()):
        entry[1] = 1
        FolderLock(entry[2], key).release()


atexit.register(_release_all)


class FolderLockedError(ValueError):
    """Another process holds the lock of a folder (:func:`lock_folder`); the message is one line."""


class FolderLock:
    """An exclusive lock on ``folder`` held through the open file :data:`LOCK_NAME` inside it.

    Re-entrant within one process (a nested :func:`lock_folder` of the same folder shares the lock); released
    by :meth:`release` (or leaving the ``with`` block) once every holder has released it, and in any case
    when the process ends.
    """

    def __init__(self, folder: Path, key: tuple[int, int]) -> None:
        self.folder = folder
        self._key: tuple[int, int] | None = key

    @property
    def held(self) -> bool:
        """Whether this handle still holds the lock."""
        return self._key is not None

    def release(self) -> None:
        """Give the lock up (once per handle); the last holder removes the lock file and closes it."""
        key, self._key = self._key, None
        if key is None or key not in _HELD:
            return
        entry = _HELD[key]
        entry[1] -= 1
        if entry[1] > 0:
            return
        del _HELD[key]
        fd = entry[0]
        try:  # unlink while still locked, and only our own file: a waiting run then locks a fresh one
            path = self.folder / LOCK_NAME
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                path.unlink()
        except OSError:
            pass
        os.close(fd)

    def __enter__(self) -> FolderLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _holder(path: Path) -> str:
    try:
        pid = path.read_text().strip()
    except OSError:
        return ""
    return f" (process {pid})" if pid.isdigit() else ""


def lock_folder(folder: str | Path, what: str = "folder") -> FolderLock:
    """Take the exclusive lock of the existing folder ``folder`` at once, or fail.

    ``FolderLockedError`` (one line naming ``what`` and the folder) if another process holds it;
    ``ValueError`` if the lock file cannot be made (an unwritable folder, a folder that is not one).
    """
    import fcntl

    folder = Path(folder)
    try:
        st = os.stat(folder)
    except OSError as e:
        raise ValueError(f"{what} {str(folder)!r}: {e.strerror}") from None
    key = (st.st_dev, st.st_ino)
    if key in _HELD:
        _HELD[key][1] += 1
        return FolderLock(folder, key)
    path = folder / LOCK_NAME
    for _ in range(10):  # retried only if the file was replaced between open and flock (its holder released it)
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise ValueError(f"{what} {str(folder)!r}: cannot create its lock file: {e.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise FolderLockedError(
                    f"{what} {str(folder)!r} is in use: another run{_holder(path)} holds its lock "
                    f"{str(path)!r}; wait for it to end or choose another folder"
                ) from None
            raise ValueError(f"{what} {str(folder)!r}: cannot lock {str(path)!r}: {e.strerror}") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except OSError:
            same = False
        if not same:
            os.close(fd)
            continue
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _HELD[key] = [fd, 1, folder]
        return FolderLock(folder, key)
    raise FolderLockedError(f"{what} {str(folder)!r} is in use: its lock file keeps being replaced by another run")


def holds_files(folder: str | Path) -> bool:
    """Whether the folder ``folder`` holds any entry besides :data:`LOCK_NAME` (False if it does not exist)."""
    folder = Path(folder)
    if not folder.is_dir():
        return False
    return any(p.name != LOCK_NAME for p in folder.iterdir())


def check_output_folder(folder: str | Path, what: str) -> Path:
    """``folder`` as a :class:`Path`, once it is checked that a run may create or write into it; ``ValueError``
    naming ``what`` (e.g. ``"--work"``) if not.  Nothing is created.

    Refused: an empty path (it would be the current folder); a path (symlinks followed) in a system folder of
    :data:`SYSTEM_DIRS`; a path that is a file or lies under one; an existing folder that is not writable.
    """
    text = str(folder)
    if not text.strip():
        raise ValueError(f"{what} is empty; give the folder to write into")
    folder = Path(folder)
    resolved = folder.resolve()
    for system in SYSTEM_DIRS:
        if resolved.is_relative_to(system):
            raise ValueError(f"{what} {text!r} lies in the system folder {str(system)!r}")
    for part in (resolved, *resolved.parents):
        if part.exists():
            if not part.is_dir():
                where = "is a file" if part == resolved else f"lies under the file {str(part)!r}"
                raise ValueError(f"{what} {text!r} {where}, not a folder")
            if not os.access(part, os.W_OK | os.X_OK):
                raise ValueError(f"{what} {text!r}: folder {str(part)!r} is not writable")
            break
    return folder


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file beside it and ``os.replace`` (never half-written)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json_atomic(path: str | Path, data: Any, *, default: Any = str) -> None:
    """Write ``data`` as indented JSON (``default`` for other objects) to ``path`` atomically
    (:func:`write_bytes_atomic`)."""
    write_bytes_atomic(path, (json.dumps(data, indent=2, default=default) + "\n").encode())


def read_json_file(path: str | Path, what: str, max_bytes: int = MAX_JSON_BYTES) -> Any:
    """The JSON value of the file ``path``; ``ValueError`` naming ``what`` and the file if it is missing,
    unreadable, larger than ``max_bytes``, not UTF-8, not JSON (truncated) or nested too deeply."""
    path = Path(path)
    name = f"{what} {str(path)!r}"
    try:
        if not path.is_file():
            raise ValueError(f"{name} is not a file")
        size = path.stat().st_size
        if size > max_bytes:
            raise ValueError(f"{name} has {size:,} bytes, more than {max_bytes:,}")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read {name}: {getattr(e, 'strerror', None) or e}") from None
    from edt_lab._cli import json_loads

    try:
        return json_loads(text, name)  # an integer too long for a number names its key and the file
    except json.JSONDecodeError as e:
        raise ValueError(f"{name} is not valid JSON (truncated?): {e}") from None
    except RecursionError:
        raise ValueError(f"{name} is nested too deeply") from None

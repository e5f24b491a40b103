"""One ``artraj run`` per run folder: an exclusive lock on ``RUN/.artraj/lock``.

The lock is an ``flock`` on the file, which the kernel releases when its
holder exits, however it exits: a lock file left by a dead process (SIGKILL,
a crash) is simply taken over. The file holds the holder's pid and command
line, so a second run can say who has the folder. The file itself is never
removed (removing a lock file others may have opened would let two
processes hold "the" lock); it is emptied on release.
"""

from __future__ import annotations

import fcntl
import logging
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

log = logging.getLogger(__name__)

LOCK = Path(".artraj") / "lock"

#: run folders this process holds: resolved path -> (file descriptor, nesting depth)
_HELD: dict[Path, list[int]] = {}


def holder(run_dir: str | os.PathLike[str]) -> tuple[int | None, str]:
    """(pid, command line) written in RUN's lock file; (None, "") when there is none."""
    try:
        text = (Path(run_dir) / LOCK).read_text()
    except (OSError, UnicodeDecodeError):
        return None, ""
    first, _, rest = text.partition("\n")
    return (int(first) if first.strip().isdigit() else None), rest.strip()


@contextmanager
def run_lock(run_dir: str | os.PathLike[str], *, create: bool = True) -> Iterator[None]:
    """Hold RUN's lock for the block, or raise InputError at once naming the process that holds it.

    Re-entrant within a process (``artraj run`` holds it while it runs each
    stage's command). With ``create=False`` a folder without a lock file
    (no ``artraj run`` ever used it) is not given one: a stage run by hand
    then leaves the folder as it found it.
    """
    run_dir = Path(run_dir)
    key = run_dir.resolve()
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    path = run_dir / LOCK
    if not create and not path.exists():
        yield
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        pid, command = holder(run_dir)
        who = f"pid {pid}" if pid is not None else "a process that has not written its pid yet"
        raise InputError(f"{run_dir}: in use by another artraj ({who}{': ' + command if command else ''}), "
                         f"which holds {path}; wait for it to finish or stop it") from None
    try:
        pid, _ = holder(run_dir)
        if pid is not None and pid != os.getpid():
            log.info("%s: taking over the lock of pid %d, which is no longer running", path, pid)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n{' '.join(sys.argv)}\n".encode(), 0)
        _HELD[key] = [fd, 1]
        yield
    finally:
        _HELD.pop(key, None)
        try:
            os.ftruncate(fd, 0)
        finally:
            os.close(fd)  # releases the flock

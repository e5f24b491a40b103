"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Each write goes to a temporary file in the target's own directory (so the
final ``os.replace`` is a rename within one file system, atomic on POSIX and
Windows) and is renamed onto the target only when it is complete. The
temporary name carries the process id and random bytes, so concurrent
writers of the same target never share a temporary file, and it keeps the
target's suffix, because some writers choose the encoding from it
(``cv2.imwrite``) or append one when it is missing (``numpy.savez``).

:func:`one_unit` makes several writes one unit (a stage's outputs: all or
none), and :func:`recover` cleans up after a process killed while writing.
"""

from __future__ import annotations

import contextvars
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temp_path_for(path: str | os.PathLike[str], kind: str = "tmp", token: str | None = None) -> Path:
    """A fresh hidden path beside ``path``: ``.<stem>.<pid>.<random>.<kind><suffix>``.

    ``kind`` is "tmp" (being written), "bak" (the previous version, kept by
    :func:`one_unit`) or "new" (a marker: the target did not exist before).
    """
    target = Path(path)
    token = token or secrets.token_hex(6)
    return target.with_name(f".{target.stem}.{os.getpid()}.{token}.{kind}{target.suffix}")


#: the names temp_path_for makes: stem, pid, token, kind, suffix
LEFTOVER = re.compile(r"^\.(?P<stem>.*)\.(?P<pid>\d+)\.(?P<token>[0-9a-f]{12})\.(?P<kind>tmp|bak|new|done)(?P<suffix>.*)$")


# --- a stage's outputs as one unit ------------------------------------------


class _Unit:
    """The targets replaced so far in a :func:`one_unit` block and how to put each back."""

    def __init__(self, folder: Path | None) -> None:
        self.token = secrets.token_hex(6)
        self.folder = folder  # where the "done" marker goes
        self.undo: dict[Path, Path] = {}  # target -> its backup (.bak) or its marker (.new)

    def keep(self, target: Path) -> None:
        """Before ``target`` is first replaced: hard-link its current version aside, or mark it new."""
        if target in self.undo or any(LEFTOVER.match(p.name) for p in target.parents):
            return  # inside a folder being built under a temporary name, which is renamed into place whole
        if target.is_dir():
            backup = temp_path_for(target, "bak", self.token)
            target.rename(backup)  # the caller renames the new folder into place next
        elif target.exists():
            backup = temp_path_for(target, "bak", self.token)
            try:
                os.link(target, backup)  # no copy, no disk space
            except OSError:
                shutil.copy2(target, backup)
        else:
            backup = temp_path_for(target, "new", self.token)
            backup.touch()
        self.undo[target] = backup

    def commit(self) -> None:
        # the "done" marker first: a kill while the backups are removed leaves a unit recover() completes
        done = self._done_marker()
        if done is not None:
            done.touch()
        for backup in self.undo.values():
            _remove(backup)
        if done is not None:
            done.unlink(missing_ok=True)

    def rollback(self) -> None:
        for target, backup in reversed(self.undo.items()):
            _restore(target, backup)

    def _done_marker(self) -> Path | None:
        if not self.undo:
            return None
        folder = self.folder if self.folder is not None else min(self.undo, key=lambda p: len(p.parts)).parent
        return temp_path_for(folder / "unit", "done", self.token)


_UNIT: contextvars.ContextVar[_Unit | None] = contextvars.ContextVar("artraj_unit", default=None)


@contextmanager
def one_unit(folder: str | os.PathLike[str] | None = None) -> Iterator[None]:
    """The atomic writes inside the block take effect together: all of them, or none if the block raises.

    Each target replaced inside keeps its previous version beside it (a hard
    link, ``.<stem>.<pid>.<token>.bak<suffix>``, or a ``.new`` marker when it
    did not exist) until the block ends: then the backups are removed, or, if
    the block raised (a full disk, Ctrl-C, an error), put back. A process
    killed inside leaves them for :func:`recover` to put back. Nested blocks
    belong to the outermost one. ``folder`` (the run folder) holds the
    short-lived marker that the unit is complete, which :func:`recover` reads.
    """
    if _UNIT.get() is not None:
        yield
        return
    unit = _Unit(None if folder is None else Path(folder))
    token = _UNIT.set(unit)
    try:
        yield
    except BaseException:
        unit.rollback()
        raise
    else:
        unit.commit()
    finally:
        _UNIT.reset(token)


def replace_dir(new: str | os.PathLike[str], target: str | os.PathLike[str]) -> None:
    """Rename the complete folder ``new`` onto ``target``, removing an older ``target`` (inside a unit: at its end)."""
    new, target = Path(new), Path(target)
    unit = _UNIT.get()
    if unit is not None:
        unit.keep(target)
        new.rename(target)
        return
    old = None
    if target.exists():
        old = temp_path_for(target)
        target.rename(old)
    new.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _restore(target: Path, backup: Path) -> None:
    """Put ``target`` back as it was: its backup renamed onto it, or removed if the marker says it was new."""
    if LEFTOVER.match(backup.name)["kind"] == "new":
        _remove(target)
        backup.unlink(missing_ok=True)
        return
    if backup.is_dir():
        _remove(target)
        backup.rename(target)
    else:
        os.replace(backup, target)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process
    return True


def recover(folder: str | os.PathLike[str]) -> list[Path]:
    """Undo what processes that died while writing under ``folder`` left; returns the paths handled.

    Temporary files and folders (``.tmp``) of dead processes are removed; a
    unit (:func:`one_unit`) a dead process left half done is rolled back from
    its backups, or, if its ``done`` marker shows it had finished, completed.
    Files of live processes are left alone.
    """
    found: list[tuple[Path, re.Match]] = []
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in [*dirnames, *filenames]:
            m = LEFTOVER.match(name)
            if m and not _alive(int(m["pid"])):
                found.append((Path(dirpath) / name, m))
        dirnames[:] = [d for d in dirnames if not LEFTOVER.match(d)]  # nothing to look for inside leftovers
    done = {m["token"] for _, m in found if m["kind"] == "done"}
    for path, m in found:
        if m["kind"] == "tmp" or (m["kind"] in ("bak", "new") and m["token"] in done):
            _remove(path)
        elif m["kind"] in ("bak", "new"):
            _restore(path.with_name(m["stem"] + m["suffix"]), path)
    for path, m in found:
        if m["kind"] == "done":
            path.unlink(missing_ok=True)
    return [p for p, _ in found]


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; rename it onto ``path`` if the block succeeds.

    Parent directories of ``path`` are created. If the block raises (including
    KeyboardInterrupt), the temporary file is removed, ``path`` is left as it
    was, and the exception propagates. If the block succeeds without creating
    the temporary file, ``FileNotFoundError`` is raised and ``path`` is untouched.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path_for(target)
    try:
        yield tmp
        if not tmp.exists():
            raise FileNotFoundError(f"{tmp}: the block wrote nothing")
        unit = _UNIT.get()
        if unit is not None:
            unit.keep(target)
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (flushed to disk first); return ``path``."""
    target = Path(path)
    with atomic_path(target) as tmp:
        # "xb": fail rather than share a temporary file with anyone.
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    return target


def write_text_atomic(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically, newlines unchanged; return ``path``."""
    return write_bytes_atomic(path, text.encode(encoding))


def copy_atomic(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> Path:
    """Copy the file ``src`` to ``dst`` atomically; return ``dst``."""
    import shutil

    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)
    return Path(dst)

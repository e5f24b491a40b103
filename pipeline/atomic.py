"""Atomic file writes: a reader sees the old file or the new one, never half of one.

Each write goes to a temporary file in the target's own directory (so the
final ``os.replace`` is a rename within one file system, atomic on POSIX and
Windows) and is renamed onto the target only when it is complete. The
temporary name carries the process id and random bytes, so concurrent
writers of the same target never share a temporary file, and it keeps the
target's suffix, because some writers choose the encoding from it
(``cv2.imwrite``) or append one when it is missing (``numpy.savez``).
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def temp_path_for(path: str | os.PathLike[str]) -> Path:
    """A fresh hidden temporary path beside ``path``: ``.<stem>.<pid>.<random>.tmp<suffix>``."""
    target = Path(path)
    return target.with_name(f".{target.stem}.{os.getpid()}.{secrets.token_hex(6)}.tmp{target.suffix}")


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

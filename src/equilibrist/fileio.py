"""Atomic file output shared by every writer in the package.

A reader never sees a half-written file: output goes to a temporary file beside the
target and is renamed into place only when complete (``os.replace`` is atomic on one
file system); a failure leaves neither the target nor a temporary file behind.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from .errors import OutputError

__all__ = ["atomic_path", "atomic_write", "atomic_write_bytes", "make_folder"]


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); rename it into place on success.

    A reader never sees a half-written file: the output appears only when complete
    (``os.replace`` is atomic on one file system), and a failure leaves no temp file.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"cannot write {str(target)!r}: folder {str(folder)!r} does not exist")
    # os.open with mode 0o666 honours the umask, as a plain open() of the target would
    # (tempfile.mkstemp would leave the result readable by its owner only)
    for _ in range(100):
        tmp = folder / f".{target.name}.{secrets.token_hex(4)}.tmp{target.suffix}"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(f"cannot write {str(target)!r}: {err.strerror}") from None
        os.close(fd)
        break
    else:  # pragma: no cover - 100 collisions of 32 random bits
        raise OutputError(f"cannot write {str(target)!r}: no free temporary name")
    try:
        yield tmp
        try:
            os.replace(tmp, target)
        except OSError as err:
            raise OutputError(f"cannot write {str(target)!r}: {err.strerror}") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> Path:
    """Write ``path`` atomically by calling ``write`` on a binary file object."""
    target = Path(path)
    with atomic_path(target) as tmp, open(tmp, "wb") as fh:
        write(fh)
    return target


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(data))


def make_folder(folder: str | os.PathLike[str]) -> Path:
    """Create ``folder`` (and its parents) if missing; OutputError if that fails."""
    path = Path(folder)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create output folder {str(path)!r}: {err.strerror}") from None
    return path

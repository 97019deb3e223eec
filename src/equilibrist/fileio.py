"""The one atomic writer every file of the package goes through.

:func:`write_files` writes a set of files all or none: each file's bytes (rendered in
memory, or streamed as chunks for large outputs) go to a temporary file beside its
target, the size on disk is checked against the bytes produced (a short write on a full
disk raises nothing in numpy or matplotlib, but it shows here), the data is fsynced,
and only when every file of the set is complete are they renamed into place
(``os.replace`` is atomic on one file system).  A failure leaves neither a target of
the set nor a temporary file behind; targets not yet reached keep what they held.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import secrets
from collections.abc import Callable, Iterable, Iterator, Mapping
from pathlib import Path
from typing import IO, Any

from .errors import OutputError

__all__ = [
    "Content",
    "atomic_write_bytes",
    "json_bytes",
    "json_ready",
    "make_folder",
    "render",
    "write_files",
]

#: What a file holds: its bytes, or an iterable of byte chunks (streamed, for outputs
#: too large to hold in memory).
Content = bytes | Iterable[bytes]


def json_ready(value: Any) -> Any:
    """``value`` with non-finite floats as None and tuples and arrays as lists, nested
    through dicts and lists: what a result's ``to_json()`` gives (strict JSON).

    Examples
    --------
    >>> json_ready({"a": (1.0, float("nan")), "b": [float("inf")]})
    {'a': [1.0, None], 'b': [None]}
    """
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: json_ready(x) for k, x in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(x) for x in value]
    import numpy as np  # here, not at the top: the command line imports fileio before numpy

    if isinstance(value, np.ndarray):
        return json_ready(value.tolist())
    if isinstance(value, np.generic):
        return json_ready(value.item())
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def json_bytes(value: Any, *, indent: int | None = 2) -> bytes:
    """``value`` as strict JSON (RFC 8259) bytes with a final newline: the one way the
    package writes JSON.

    Non-finite floats become ``null`` (:func:`json_ready`), so no file ever holds the
    ``NaN`` or ``Infinity`` that strict parsers (JavaScript, ``jq``, Go) refuse; numpy
    scalars and arrays become numbers and lists.

    Examples
    --------
    >>> json_bytes({"x": float("nan"), "n": 3}, indent=None).decode().strip()
    '{"x": null, "n": 3}'
    """

    return (json.dumps(json_ready(value), indent=indent, allow_nan=False) + "\n").encode()


def render(write: Callable[[IO[bytes]], object]) -> bytes:
    """The bytes ``write`` produces on a binary file object (np.save, savefig, ...)."""
    buf = io.BytesIO()
    write(buf)
    return buf.getvalue()


def _reason(err: OSError) -> str:
    return err.strerror or type(err).__name__


def _temp_beside(target: Path) -> tuple[Path, int]:
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise OutputError(f"cannot write {str(target)!r}: folder {str(folder)!r} does not exist")
    # os.open with mode 0o666 honours the umask, as a plain open() of the target would
    # (tempfile.mkstemp would leave the result readable by its owner only)
    for _ in range(100):
        tmp = folder / f".{target.name}.{secrets.token_hex(4)}.tmp"
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(f"cannot write {str(target)!r}: {_reason(err)}") from None
    raise OutputError(f"cannot write {str(target)!r}: no free temporary name")  # pragma: no cover


def _write_temp(target: Path, content: Content) -> Path:
    """Write ``content`` to a temporary file beside ``target``, checked and fsynced."""
    tmp, fd = _temp_beside(target)
    try:
        produced = 0
        chunks = (content,) if isinstance(content, bytes | bytearray) else content
        with os.fdopen(fd, "wb") as fh:
            for chunk in chunks:
                fh.write(chunk)
                produced += len(chunk)
            fh.flush()
            os.fsync(fh.fileno())
            on_disk = os.fstat(fh.fileno()).st_size
        if on_disk != produced:
            raise OutputError(
                f"cannot write {str(target)!r}: {on_disk} of {produced} bytes reached the disk"
            )
        return tmp
    except OSError as err:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(err, OutputError):
            raise
        raise OutputError(f"cannot write {str(target)!r}: {_reason(err)}") from None
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _fsync_folder(folder: Path) -> None:
    # the renames are durable once the folder's entry table is on disk (POSIX)
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_files(files: Mapping[str | os.PathLike[str], Content]) -> list[Path]:
    """Write a set of files all or none; returns the targets in the order given.

    Parameters
    ----------
    files
        ``{target: content}``; content is bytes or an iterable of byte chunks.  The
        folders must exist (see :func:`make_folder`).

    Raises
    ------
    OutputError
        Naming the file that could not be written; no file of the set is left changed
        (a target replaced before a later rename failed is removed).
    """
    staged: list[tuple[Path, Path]] = []
    renamed: list[Path] = []
    try:
        for target, content in files.items():
            path = Path(target)
            if path.is_dir():
                raise OutputError(f"cannot write {str(path)!r}: it is a folder")
            staged.append((path, _write_temp(path, content)))
        for path, tmp in staged:
            try:
                os.replace(tmp, path)
            except OSError as err:
                raise OutputError(f"cannot write {str(path)!r}: {_reason(err)}") from None
            renamed.append(path)
    except BaseException as err:
        for _, tmp in staged:
            with contextlib.suppress(OSError):
                tmp.unlink()
        for path in renamed:
            with contextlib.suppress(OSError):
                path.unlink()
        if isinstance(err, OutputError) and len(files) > 1:
            raise OutputError(f"{err}; no file of the set written") from None
        raise
    for folder in {path.parent for path, _ in staged}:
        _fsync_folder(folder if str(folder) else Path("."))
    return [Path(t) for t in files]


def atomic_write_bytes(path: str | os.PathLike[str], data: Content) -> Path:
    """Write one file atomically (:func:`write_files` of one), creating its folder.

    Missing parent folders are created, and removed again if the write fails.
    """
    target = Path(path)
    with output_folder(target.parent if str(target.parent) else "."):
        return write_files({target: data})[0]


def make_folder(folder: str | os.PathLike[str]) -> list[Path]:
    """Create ``folder`` and its missing parents; returns the folders made, outermost first.

    The caller removes them (innermost first) if its work fails, so that a refused or
    failed command leaves nothing behind.

    Raises
    ------
    OutputError
        If ``folder`` is a file or cannot be created.
    """
    path = Path(folder)
    missing = [f for f in (path, *path.parents) if not f.exists()][::-1]
    if path.exists() and not path.is_dir():
        raise OutputError(f"cannot create output folder {str(path)!r}: it is a file")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        remove_folders(missing)
        raise OutputError(f"cannot create output folder {str(path)!r}: {_reason(err)}") from None
    return missing


def remove_folders(folders: Iterable[Path]) -> None:
    """Remove the folders (innermost first) that are empty; leave the rest."""
    for folder in reversed(list(folders)):
        with contextlib.suppress(OSError):
            folder.rmdir()


@contextlib.contextmanager
def output_folder(folder: str | os.PathLike[str]) -> Iterator[Path]:
    """Create ``folder`` for the body's outputs; on failure remove what was created.

    Folders this call made are removed again, if empty, when the body raises (a
    refused run, Ctrl-C, a full disk): nothing is left behind.
    """
    made = make_folder(folder)
    try:
        yield Path(folder)
    except BaseException:
        remove_folders(made)
        raise

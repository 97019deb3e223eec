"""Finished rows of a long experiment, kept as JSON so that a rerun resumes.

An experiment made of independent rows (one per controller and scenario in
:func:`equilibrist.compare.compare`) stores each finished row in a folder under a name
and a fingerprint of everything that decides it (sha256 of its inputs and the package
version).  A rerun with the same inputs takes the row from the folder; one with other
inputs computes it again under another name.  A file that cannot be read, is not JSON
or holds another fingerprint counts as absent: it is recomputed and replaced, never
fatal.  Writes go through the package's atomic writer.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .fileio import atomic_write_bytes, json_bytes, make_folder

__all__ = ["RowCache", "fingerprint", "json_default"]


def json_default(o: Any) -> Any:
    """JSON for numpy values; anything else is a programming error (TypeError)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


def fingerprint(data: Mapping[str, Any]) -> str:
    """sha256 of ``data`` as canonical JSON (sorted keys), with the package version."""
    from . import __version__

    text = json.dumps({"equilibrist": __version__, **data}, sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode()).hexdigest()


class RowCache:
    """Rows kept in ``folder`` (None: keep nothing).

    Parameters
    ----------
    folder
        Where the rows go; created on the first store.
    """

    def __init__(self, folder: str | os.PathLike[str] | None) -> None:
        self.folder = None if folder is None else Path(folder)

    def _path(self, name: str, fp: str) -> Path:
        assert self.folder is not None
        return self.folder / f"{name}-{fp[:12]}.json"

    def load(self, name: str, fp: str) -> dict[str, Any] | None:
        """The stored row ``name`` with fingerprint ``fp``, or None (absent or unusable)."""
        if self.folder is None:
            return None
        try:
            data = json.loads(self._path(name, fp).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("fingerprint") != fp:
            return None
        row = data.get("row")
        return row if isinstance(row, dict) else None

    def store(self, name: str, fp: str, row: Mapping[str, Any]) -> None:
        """Keep ``row`` (atomically)."""
        if self.folder is None:
            return
        make_folder(self.folder)
        atomic_write_bytes(self._path(name, fp), json_bytes({"fingerprint": fp, "row": row}))

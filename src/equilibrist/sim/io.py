"""Simulation outputs: trajectories as NPZ and CSV with named columns, summary JSON.

Every file is written atomically: to a temporary file in the target directory, then
renamed into place with :func:`os.replace`, so a reader never sees half a file;
:func:`write_together` does the same for a set of files (all or none).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import OutputError
from ..fileio import atomic_path, atomic_write
from ..params import PARAM_FIELDS
from .engine import RECORD_COLUMNS, Batch, Outcome

__all__ = [
    "TABLE_COLUMNS",
    "summary",
    "trajectory_table",
    "write_csv",
    "write_npz",
    "write_summary",
    "write_together",
]

#: Columns of :func:`trajectory_table` and of the CSV file.
TABLE_COLUMNS: tuple[str, ...] = (
    *RECORD_COLUMNS,
    "friction_margin_board",
    "friction_margin_floor",
    "floor_clearance",
    "board_overhang",
    "outcome",
)


def ensure_parent(path: str | os.PathLike[str]) -> None:
    """Create the folder of ``path`` (and its parents); OutputError if that fails."""
    folder = Path(path).parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(
            f"cannot write {str(path)!r}: cannot create folder {str(folder)!r} ({err.strerror})"
        ) from None


def _atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], None]) -> Path:
    ensure_parent(path)
    return atomic_write(path, write)


def write_together(jobs: Sequence[tuple[Path, Callable[[Path], object]]]) -> list[Path]:
    """Write a set of files all or none; returns the targets.

    Each ``write(tmp)`` of ``jobs = [(target, write), ...]`` writes a temporary file
    beside its target; only when every one has succeeded are they renamed into place.
    If a write or a rename fails, the temporary files and the targets already renamed
    by this call are removed (targets not yet reached keep what they held).

    Raises
    ------
    OutputError
        Naming the file that could not be written.
    """
    renamed: list[Path] = []

    @contextlib.contextmanager
    def staged(target: Path) -> Iterator[Path]:
        with atomic_path(target) as tmp:
            yield tmp
        renamed.append(target)

    try:
        with contextlib.ExitStack() as stack:
            for target, write in jobs:
                ensure_parent(target)
                tmp = stack.enter_context(staged(Path(target)))
                try:
                    write(tmp)
                except OutputError:
                    raise
                except OSError as err:
                    raise OutputError(f"cannot write {str(target)!r}: {err.strerror}") from None
    except OutputError as err:
        for path in renamed:
            with contextlib.suppress(OSError):
                path.unlink()
        raise OutputError(f"{err}; no file written") from None
    return [Path(target) for target, _ in jobs]


def trajectory_table(batch: Batch, index: int = 0) -> dict[str, NDArray]:
    """The recorded trajectory ``index`` with contact margins, ``{column: array}``.

    Margins (positive: safe): ``friction_margin_*`` = mu N - |T| (N; ``inf`` for an
    infinite mu), ``floor_clearance`` = height of the lower board end (m),
    ``board_overhang`` = L - R |beta|, the board left beyond the contact point (m).
    ``outcome`` repeats the trajectory's final outcome name on every row.
    """
    cols: dict[str, NDArray] = dict(batch.trajectory(index))
    opts = batch.options
    R = batch.params[index, PARAM_FIELDS.index("R")]
    L = float(opts["board_half_length"])
    with np.errstate(invalid="ignore"):
        for where, mu in (("board", opts["mu_board"]), ("floor", opts["mu_floor"])):
            normal, friction = cols[f"normal_{where}"], cols[f"friction_{where}"]
            cols[f"friction_margin_{where}"] = (
                np.full_like(normal, np.inf) if math.isinf(mu) else mu * normal - np.abs(friction)
            )
        al, be = cols["alpha"], cols["beta"]
        z_o = R * (1.0 + np.cos(al) + be * np.sin(al))
        cols["floor_clearance"] = z_o - L * np.abs(np.sin(al)) if math.isfinite(L) else z_o
        cols["board_overhang"] = L - R * np.abs(be)
    name = Outcome(int(batch.outcome[index])).name.lower()
    cols["outcome"] = np.full(cols["t"].shape, name)
    return cols


def write_npz(batch: Batch, path: str | os.PathLike[str]) -> Path:
    """Write the whole batch (outcomes, events, final states, records, inputs) as NPZ."""
    arrays: dict[str, Any] = {
        "outcome": batch.outcome,
        "outcome_names": np.array([o.name.lower() for o in Outcome]),
        "t_event": batch.t_event,
        "final_state": batch.final_state,
        "gains": batch.gains,
        "params": batch.params,
        "param_fields": np.array(PARAM_FIELDS),
        "options_json": np.array(json.dumps(batch.options)),
    }
    if batch.records is not None:
        arrays["records"] = batch.records
        arrays["record_columns"] = np.array(RECORD_COLUMNS)
    return _atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))


def write_csv(batch: Batch, path: str | os.PathLike[str], *, index: int = 0) -> Path:
    """Write trajectory ``index`` as CSV with a header row of :data:`TABLE_COLUMNS`."""
    cols = trajectory_table(batch, index)
    n = cols["t"].shape[0]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TABLE_COLUMNS)
    for r in range(n):
        w.writerow(
            [cols[c][r] if c == "outcome" else repr(float(cols[c][r])) for c in TABLE_COLUMNS]
        )
    data = buf.getvalue().encode("utf-8")
    return _atomic_write(path, lambda fh: fh.write(data))


def summary(batch: Batch, *, max_listed: int = 1000) -> dict[str, Any]:
    """JSON-ready summary: outcome counts, options and (up to ``max_listed``) per-run rows."""
    out: dict[str, Any] = {
        "n_trajectories": len(batch),
        "counts": batch.counts(),
        "options": batch.options,
    }
    n = min(len(batch), max_listed)
    names = batch.outcome_names
    out["trajectories"] = [
        {
            "outcome": names[i],
            "t_event": float(batch.t_event[i]),
            "final_state": [float(v) for v in batch.final_state[i]],
            "gains": [float(v) for v in batch.gains[i]],
        }
        for i in range(n)
    ]
    if n < len(batch):
        out["trajectories_left_out"] = len(batch) - n
    return out


def write_summary(batch: Batch, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Write :func:`summary` as JSON (non-finite numbers as strings "inf"/"nan")."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v

    text = json.dumps(clean(summary(batch, **kwargs)), indent=2) + "\n"
    return _atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))

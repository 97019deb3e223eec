"""Simulation outputs: trajectories as NPZ and CSV with named columns, summary JSON.

Each output is rendered to bytes (``*_bytes``); the ``write_*`` functions hand them to
the package's one atomic writer (:func:`equilibrist.fileio.write_files`), and a command
that writes several files passes them all to it at once, so they appear together or not
at all.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..fileio import atomic_write_bytes, json_bytes, render
from ..params import PARAM_FIELDS
from .results import RECORD_COLUMNS, Batch, Outcome

__all__ = [
    "TABLE_COLUMNS",
    "csv_bytes",
    "npz_bytes",
    "summary",
    "summary_bytes",
    "trajectory_table",
    "write_csv",
    "write_npz",
    "write_summary",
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


def trajectory_table(batch: Batch, index: int = 0) -> dict[str, NDArray]:
    """The recorded trajectory ``index`` with contact margins, ``{column: array}``.

    Margins (positive: safe): ``friction_margin_*`` = mu N - |T| (N; ``inf`` for an
    infinite mu), ``floor_clearance`` = height of the lower board end (m),
    ``board_overhang`` = L - R |beta|, the board left beyond the contact point (m).
    ``outcome`` repeats the trajectory's final outcome name on every row.
    """
    cols: dict[str, NDArray] = dict(batch.trajectory(index))
    lim = batch.limits
    R = batch.param("R")[index]
    L = lim.board_half_length
    with np.errstate(invalid="ignore"):
        for where, mu in (("board", lim.mu_board), ("floor", lim.mu_floor)):
            normal, friction = cols[f"normal_{where}"], cols[f"friction_{where}"]
            cols[f"friction_margin_{where}"] = (
                np.full_like(normal, np.inf) if math.isinf(mu) else mu * normal - np.abs(friction)
            )
        al, be = cols["alpha"], cols["beta"]
        z_o = R * (1.0 + np.cos(al) + be * np.sin(al))
        cols["floor_clearance"] = z_o - L * np.abs(np.sin(al)) if math.isfinite(L) else z_o
        cols["board_overhang"] = L - R * np.abs(be)
    name = Outcome(int(batch.outcome[index])).label
    cols["outcome"] = np.full(cols["t"].shape, name)
    return cols


def npz_bytes(batch: Batch) -> bytes:
    """The whole batch (outcomes, events, final states, records, inputs) as NPZ."""
    arrays: dict[str, Any] = {
        "outcome": batch.outcome,
        "outcome_names": np.array([o.label for o in Outcome]),
        "t_event": batch.t_event,
        "final_state": batch.final_state,
        "gains": batch.gains,
        "params": batch.params,
        "param_fields": np.array(PARAM_FIELDS),
        "options_json": np.array(json_bytes(batch.options, indent=None).decode()),
    }
    if batch.records is not None:
        arrays["records"] = batch.records
        arrays["record_columns"] = np.array(RECORD_COLUMNS)
    return render(lambda fh: np.savez_compressed(fh, **arrays))


def csv_bytes(batch: Batch, *, index: int = 0) -> bytes:
    """Trajectory ``index`` as CSV with a header row of :data:`TABLE_COLUMNS`."""
    cols = trajectory_table(batch, index)
    n = cols["t"].shape[0]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TABLE_COLUMNS)
    for r in range(n):
        w.writerow(
            [cols[c][r] if c == "outcome" else repr(float(cols[c][r])) for c in TABLE_COLUMNS]
        )
    return buf.getvalue().encode("utf-8")


def summary(
    batch: Batch,
    *,
    max_listed: int = 1000,
    warnings: list[str] | tuple[str, ...] = (),
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """JSON-ready summary: outcome counts, options, ``warnings`` (what the run was
    warned about, with the numbers: the results file must say it, not only stderr),
    ``extra`` entries (e.g. ``held``) and (up to ``max_listed``) per-run rows."""
    out: dict[str, Any] = {
        "n_trajectories": len(batch),
        "counts": batch.counts(),
        "options": batch.options,
        "warnings": list(warnings),
        **(extra or {}),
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


def summary_bytes(batch: Batch, **kwargs: Any) -> bytes:
    """:func:`summary` as JSON (non-finite numbers as strings "inf"/"nan")."""

    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return str(v)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v

    return json_bytes(clean(summary(batch, **kwargs)))


def write_npz(batch: Batch, path: str | os.PathLike[str]) -> Path:
    """Write :func:`npz_bytes` to ``path`` (atomically; the folder must exist)."""
    return atomic_write_bytes(path, npz_bytes(batch))


def write_csv(batch: Batch, path: str | os.PathLike[str], *, index: int = 0) -> Path:
    """Write :func:`csv_bytes` to ``path`` (atomically; the folder must exist)."""
    return atomic_write_bytes(path, csv_bytes(batch, index=index))


def write_summary(batch: Batch, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Write :func:`summary_bytes` to ``path`` (atomically; the folder must exist)."""
    return atomic_write_bytes(path, summary_bytes(batch, **kwargs))

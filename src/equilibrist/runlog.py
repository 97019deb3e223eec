"""Recorded runs: the log format every producer writes and identification reads.

A log is what a controller sees and does at its control rate: the sample times, the
voltage the motor got over each sample period, and the sensors - the angle estimates
alpha, beta (or the camera's raw image points of section 6) and the encoder's flywheel
speed phi'.  The simulator, the hardware-in-the-loop server and a user's own robot
write the same format; :func:`load_log` reads it and refuses a bad log with one line.

CSV (``.csv``)
    Lines starting with ``#`` are metadata ``# key = value`` (``format``, ``rate``,
    ``source``, and for image points the camera geometry ``z1``, ``z2``, ``h``, ``k``),
    then one header row and one row per sample::

        # format = equilibrist-log 1
        # rate = 200
        # source = equilibrist simulate
        t,u,alpha,beta,phi_dot
        0,0,0.01,0,0
        0.005,-1.25,0.0099,1e-05,-0.01
        ...

NPZ (``.npz``)
    One array per column and ``meta_json`` holding the metadata.

Columns (SI units):

=============================  =============================================================
``t``                          sample time, s, strictly increasing, evenly spaced
``u``                          voltage applied over [t_j, t_{j+1}), V (after saturation (4.5),
                               quantization and delay)
``phi_dot``                    flywheel speed from the encoder, rad/s
``alpha``, ``beta``            angle estimates, rad; *or* the image points below
``x1``, ``z1``, ``x2``, ``z2``  image coordinates of the markers N1, N2 (6.2), image units
optional                       ``u_command`` (the controller's command before the drive's
                               limits), ``alpha_dot``, ``beta_dot``; columns ``true_*``
                               (the true state of a simulated run, for checking a fit)
=============================  =============================================================
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ParameterError
from .fileio import atomic_write_bytes, json_bytes, render

__all__ = [
    "ANGLE_COLUMNS",
    "FORMAT",
    "IMAGE_COLUMNS",
    "MAX_JITTER",
    "MIN_SAMPLES",
    "REQUIRED_COLUMNS",
    "RunLog",
    "load_log",
    "write_log",
]

#: The format tag of the metadata.
FORMAT = "equilibrist-log 1"
#: Columns every log has.
REQUIRED_COLUMNS: tuple[str, ...] = ("t", "u", "phi_dot")
#: The angle estimates (one of the two sensor sets).
ANGLE_COLUMNS: tuple[str, ...] = ("alpha", "beta")
#: The camera's image points (the other sensor set).
IMAGE_COLUMNS: tuple[str, ...] = ("x1", "z1", "x2", "z2")
#: Further columns a log may carry.
OPTIONAL_COLUMNS: tuple[str, ...] = ("u_command", "alpha_dot", "beta_dot")
#: Prefix of the true-state columns of a simulated log.
TRUE_PREFIX = "true_"
#: Shortest log accepted, samples.
MIN_SAMPLES = 50
#: Largest deviation of a sample interval from the median interval, as a fraction of it
#: (timing jitter of a real loop); beyond it the log is refused as irregular.
MAX_JITTER = 0.1
#: Largest log read, bytes.
MAX_LOG_BYTES = 1 << 30


def _allowed(name: str) -> bool:
    known = (*REQUIRED_COLUMNS, *ANGLE_COLUMNS, *IMAGE_COLUMNS, *OPTIONAL_COLUMNS)
    return name in known or name.startswith(TRUE_PREFIX)


@dataclass(frozen=True, eq=False)
class RunLog:
    """A recorded run, checked (see the module docstring for the columns).

    Attributes
    ----------
    columns
        ``{name: array (n,)}``, every array float64 and finite.
    meta
        Metadata (``rate`` in Hz at least; ``source``; camera geometry for image points).

    Raises
    ------
    ParameterError
        For missing or unknown columns, NaN or infinite values, time not strictly
        increasing, fewer than :data:`MIN_SAMPLES` samples, or sample intervals that
        deviate from their median by more than ``max_jitter``.
    """

    columns: dict[str, NDArray[np.float64]]
    meta: dict[str, Any] = field(default_factory=dict)
    source: str = "log"
    max_jitter: float = MAX_JITTER

    def __post_init__(self) -> None:
        src = self.source
        if not isinstance(self.meta, Mapping):
            raise ParameterError(
                f"{src}: the metadata must be a table of key = value, got "
                f"{type(self.meta).__name__}",
                field="meta",
            )
        cols = {str(k): _real_column(src, str(k), v) for k, v in self.columns.items()}
        unknown = sorted(k for k in cols if not _allowed(k))
        if unknown:
            raise ParameterError(
                f"{src}: unknown column {unknown[0]!r}; a log has {', '.join(REQUIRED_COLUMNS)}, "
                f"{' and '.join(ANGLE_COLUMNS)} or {', '.join(IMAGE_COLUMNS)}, optionally "
                f"{', '.join(OPTIONAL_COLUMNS)} and true_* columns",
                field=unknown[0],
            )
        missing = [c for c in REQUIRED_COLUMNS if c not in cols]
        has_angles = all(c in cols for c in ANGLE_COLUMNS)
        has_images = all(c in cols for c in IMAGE_COLUMNS)
        if missing or not (has_angles or has_images):
            want = missing or ["alpha, beta (or x1, z1, x2, z2)"]
            raise ParameterError(f"{src}: missing column(s) {', '.join(want)}", field=want[0])
        for name, arr in cols.items():
            if arr.ndim != 1:
                raise ParameterError(
                    f"{src}: column {name!r} must be one value per sample, got shape {arr.shape}",
                    field=name,
                )
        n = cols["t"].shape[0]
        for name, arr in cols.items():
            if arr.shape != (n,):
                raise ParameterError(
                    f"{src}: column {name!r} has shape {arr.shape}, the log has {n} samples",
                    field=name,
                )
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ParameterError(
                    f"{src}: column {name!r} is not finite at sample {int(bad[0])} "
                    f"(t = {cols['t'][min(int(bad[0]), n - 1)]!r}): {arr[bad[0]]!r}",
                    field=name,
                )
        if n < MIN_SAMPLES:
            raise ParameterError(
                f"{src}: too short, {n} samples; a log needs at least {MIN_SAMPLES}",
                field="t",
            )
        dt = np.diff(cols["t"])
        if np.any(dt <= 0):
            j = int(np.flatnonzero(dt <= 0)[0])
            raise ParameterError(
                f"{src}: time is not strictly increasing at sample {j + 1} "
                f"({cols['t'][j]!r} then {cols['t'][j + 1]!r})",
                field="t",
            )
        period = float(np.median(dt))
        dev = np.abs(dt - period) / period
        if np.max(dev) > self.max_jitter:
            j = int(np.argmax(dev))
            raise ParameterError(
                f"{src}: sampling is irregular: interval {j} is {dt[j]!r} s against the median "
                f"{period!r} s ({dev[j]:.1%}; at most {self.max_jitter:.0%} allowed)",
                field="t",
            )
        meta = dict(self.meta)
        for key, (positive, unit) in NUMERIC_META.items():
            if key in meta:
                _check_meta_number(src, key, meta[key], positive=positive, unit=unit)
        rate = meta.get("rate")
        if rate is not None and abs(float(rate) * period - 1.0) > self.max_jitter:
            raise ParameterError(
                f"{src}: `rate` = {rate!r} Hz in the metadata disagrees with the sample "
                f"interval {period!r} s",
                field="rate",
            )
        meta["rate"] = float(rate) if rate is not None else 1.0 / period
        if has_images and not has_angles:
            geo = [k for k in ("z1", "z2", "h", "k") if k not in meta]
            if geo:
                raise ParameterError(
                    f"{src}: image points need the camera geometry in the metadata, missing "
                    f"{', '.join(geo)}",
                    field=geo[0],
                )
        object.__setattr__(self, "columns", cols)
        object.__setattr__(self, "meta", meta)

    def __len__(self) -> int:
        return int(self.columns["t"].shape[0])

    def __getitem__(self, name: str) -> NDArray[np.float64]:
        return self.columns[name]

    @property
    def rate(self) -> float:
        """Sample rate, Hz."""
        return float(self.meta["rate"])

    @property
    def sensors(self) -> str:
        """``"angles"`` or ``"images"``: which sensor set the log holds."""
        return "angles" if all(c in self.columns for c in ANGLE_COLUMNS) else "images"

    def csv_bytes(self) -> bytes:
        """The log as CSV (metadata comment lines, header, rows)."""
        buf = io.StringIO()
        for k, v in {"format": FORMAT, **self.meta}.items():
            buf.write(f"# {k} = {v}\n")
        names = list(self.columns)
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(names)
        data = np.column_stack([self.columns[c] for c in names])
        for row in data:
            w.writerow([repr(float(v)) for v in row])
        return buf.getvalue().encode("utf-8")

    def npz_bytes(self) -> bytes:
        """The log as NPZ (one array per column, ``meta_json``)."""
        arrays = {k: v for k, v in self.columns.items()}
        arrays["meta_json"] = np.array(
            json_bytes({"format": FORMAT, **self.meta}, indent=None).decode()
        )
        return render(lambda fh: np.savez_compressed(fh, **arrays))

    @classmethod
    def from_arrays(
        cls,
        columns: Mapping[str, ArrayLike],
        *,
        rate: float | None = None,
        source: str = "log",
        **meta: Any,
    ) -> RunLog:
        """A log from arrays; ``rate`` (Hz) and further metadata go to :attr:`meta`."""
        m = dict(meta)
        if rate is not None:
            m["rate"] = rate
        return cls(dict(columns), m, source=source)


#: Metadata that must be finite real numbers: key -> (must be > 0, unit).
NUMERIC_META: dict[str, tuple[bool, str]] = {
    "rate": (True, "Hz"),
    "dt": (True, "s"),
    "delay": (False, "samples"),
    "z1": (False, "m"),
    "z2": (False, "m"),
    "h": (True, "m"),
    "k": (True, ""),
}


def _check_meta_number(src: str, key: str, value: Any, *, positive: bool, unit: str) -> None:
    ok = (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and (value > 0 if positive else value >= 0 or key in ("z1", "z2"))
    )
    if not ok:
        allowed = "a finite number" + (
            " > 0" if positive else "" if key in ("z1", "z2") else " >= 0"
        )
        raise ParameterError(
            f"{src}: `{key}` in the metadata must be {allowed}"
            + (f" ({unit})" if unit else "")
            + f": {value!r}",
            field=key,
            value=value,
        )


def _real_column(src: str, name: str, values: Any) -> NDArray[np.float64]:
    """A column as float64, refusing complex, text and object data (which a float
    conversion would silently truncate or fail on with a traceback)."""
    arr = np.asarray(values)
    if np.iscomplexobj(arr):
        raise ParameterError(
            f"{src}: column {name!r} holds complex numbers; a log holds real samples",
            field=name,
        )
    if arr.dtype.kind not in "biuf":
        try:
            arr = arr.astype(float)
        except (TypeError, ValueError):
            raise ParameterError(
                f"{src}: column {name!r} holds {arr.dtype} values, not numbers", field=name
            ) from None
    return np.asarray(arr, dtype=float)


def _scalar(text: str) -> Any:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text else value


def _read_csv(text: str, source: str) -> tuple[dict[str, NDArray], dict[str, Any]]:
    meta: dict[str, Any] = {}
    lines = text.splitlines()
    body = []
    for line in lines:
        if line.startswith("#"):
            key, sep, value = line[1:].partition("=")
            if sep:
                meta[key.strip()] = _scalar(value)
        elif line.strip():
            body.append(line)
    if not body:
        raise ParameterError(f"{source}: no header row and no samples", field="t")
    reader = csv.reader(body)
    header = [h.strip() for h in next(reader)]
    if len(set(header)) != len(header):
        raise ParameterError(f"{source}: a column name is repeated in the header {header}")
    rows = list(reader)
    values = np.full((len(rows), len(header)), np.nan)
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise ParameterError(
                f"{source}: row {i + 1} has {len(row)} values, the header {len(header)}",
                field=header[0],
            )
        for j, cell in enumerate(row):
            try:
                values[i, j] = float(cell)
            except ValueError:
                raise ParameterError(
                    f"{source}: row {i + 1}, column {header[j]!r} is not a number: {cell!r}",
                    field=header[j],
                ) from None
    return {h: values[:, j] for j, h in enumerate(header)}, meta


def load_log(path: str | os.PathLike[str], *, max_jitter: float = MAX_JITTER) -> RunLog:
    """Read a log (``.csv`` or ``.npz``) and check it (see :class:`RunLog`).

    Raises
    ------
    ParameterError
        For an unreadable, oversized or malformed file or a log that fails the checks,
        in one line naming the file, the column and the sample.
    """
    import stat

    p = Path(path)
    try:
        st = p.stat()
    except OSError as err:
        raise ParameterError(f"cannot read log {str(p)!r}: {err.strerror}") from None
    if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_LOG_BYTES:
        raise ParameterError(
            f"log {str(p)!r} must be a regular file of at most {MAX_LOG_BYTES} bytes"
        )
    suffix = p.suffix.lower()
    if suffix == ".csv":
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as err:
            raise ParameterError(f"cannot read log {str(p)!r}: {err}") from None
        cols, meta = _read_csv(text, str(p))
    elif suffix == ".npz":
        try:
            with np.load(p, allow_pickle=False) as z:
                cols = {k: z[k] for k in z.files if k != "meta_json"}
                meta = json.loads(str(z["meta_json"])) if "meta_json" in z.files else {}
        except (OSError, ValueError, KeyError, EOFError) as err:
            raise ParameterError(f"cannot read log {str(p)!r}: {err}") from None
        if not isinstance(meta, dict):
            raise ParameterError(
                f"{p}: `meta_json` must be a JSON object of key: value, got {type(meta).__name__}",
                field="meta_json",
            )
    else:
        raise ParameterError(f"log {str(p)!r} must end in .csv or .npz")
    fmt = meta.pop("format", FORMAT)
    if fmt != FORMAT:
        raise ParameterError(f"{p}: `format` must be {FORMAT!r}: {fmt!r}", field="format")
    return RunLog(cols, meta, source=str(p), max_jitter=max_jitter)


def write_log(log: RunLog, path: str | os.PathLike[str]) -> Path:
    """Write ``log`` as CSV or NPZ by the suffix of ``path`` (atomically)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in (".csv", ".npz"):
        raise ParameterError(f"`path` must end in .csv or .npz: {str(p)!r}", field="path")
    return atomic_write_bytes(p, log.csv_bytes() if suffix == ".csv" else log.npz_bytes())

"""Shared pieces of the command line: the parser, list options, the robot, the controller
options, the option groups of a run, and the one output rule.

The output rule.  A command that writes files has ``--out FOLDER`` with a documented
default.  :class:`Outputs` checks the folder before any work (it is not a file, the
files' names are not folders, the nearest existing parent takes files), creates it and
its missing parents only when the files are written (or when the work itself needs it,
for resumable chunks), writes the whole set through the package's one atomic writer
(all or none), removes the folders it created if that fails, and prints ``wrote PATH``
for every file.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import OutputError, ParameterError
from ..fileio import Content, make_folder, remove_folders, write_files
from ..params import RobotParams
from ..registry import (
    controller_names,
    describe_controllers,
    design_gains,
    engine_law,
    get_controller,
)
from ..tolerance import Tolerances, load_robot

__all__ = [
    "Outputs",
    "Parser",
    "UsageError",
    "add_controller_option",
    "add_dask_options",
    "add_out_option",
    "controller_gains",
    "controller_law",
    "float_list",
    "name_list",
    "robot",
]


class UsageError(Exception):
    """A command-line mistake argparse found: printed as one line, exit code 2."""


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, but lines break at spaces only (names like paper-slow stay
    whole)."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and raise instead of exiting."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        # no abbreviations: `--controller` must not silently mean `--controllers`
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        sub = self.prog.removeprefix("equilibrist").strip()
        raise UsageError(f"equilibrist: error: {sub + ': ' if sub else ''}{message}")


def float_list(count: int | None = None, what: str = "numbers") -> Callable[[str], list[float]]:
    """An argparse type: comma-separated finite numbers (exactly ``count`` if given)."""

    def parse(text: str) -> list[float]:
        parts = [s for s in text.replace(" ", "").split(",") if s]
        try:
            values = [float(v) for v in parts]
        except ValueError:
            values = []
        ok = bool(values) and all(math.isfinite(v) for v in values)
        if not ok or (count is not None and len(values) != count):
            n = f"{count} " if count is not None else ""
            raise argparse.ArgumentTypeError(
                f"expected {n}finite comma-separated {what}, got {text!r}"
            )
        return values

    return parse


def name_list(allowed: Sequence[str], what: str) -> Callable[[str], list[str]]:
    """An argparse type: comma-separated names from ``allowed``, at least one, no repeats."""

    def parse(text: str) -> list[str]:
        names = [s.strip() for s in text.split(",") if s.strip()]
        bad = [n for n in names if n not in allowed]
        if not names or bad or len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what} from {', '.join(allowed)} (each once), "
                f"got {text!r}"
            )
        return names

    return parse


def positive(kind: type = float, *, allow_zero: bool = False, upper: float | None = None):
    """An argparse type: a finite number > 0 (>= 0 with ``allow_zero``), <= ``upper``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        ok = (
            value is not None and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
        )
        ok = ok and (upper is None or value <= upper)
        if not ok:
            low = ">= 0" if allow_zero else "> 0"
            rng = f"{low} and <= {upper:g}" if upper is not None else low
            word = "an integer" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"expected {word} {rng}, got {text!r}")
        return value

    return parse


def count(text: str) -> int:
    """An argparse type: a whole number, also written like 1e4 (exactly integral)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value)):
        raise argparse.ArgumentTypeError(
            f"expected a whole number such as 10000 or 1e4, got {text!r}"
        )
    return int(value)


#: Largest parameter file read, bytes (a robot file is a few hundred bytes).
MAX_PARAMS_BYTES = 1 << 20


def robot(args: argparse.Namespace) -> RobotParams:
    """The robot of ``--params FILE`` (a regular file of sane size), or section 7.

    The file's ``[tolerance]`` table is validated too (:func:`robot_and_tolerances`).
    """
    return robot_and_tolerances(args)[0]


def robot_and_tolerances(args: argparse.Namespace) -> tuple[RobotParams, Tolerances]:
    """The robot of ``--params FILE`` and its tolerances (none for section 7)."""
    if args.params is None:
        return RobotParams(), Tolerances()
    if not str(args.params).strip():
        raise ParameterError(
            "`--params` must name a TOML robot file, not be empty", field="--params"
        )
    path = Path(args.params)
    try:
        st = path.stat()
    except OSError as err:
        raise ParameterError(
            f"`--params` {str(path)!r}: cannot read it ({err.strerror})", field="--params"
        ) from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        raise ParameterError(
            f"`--params` {str(path)!r} must be a regular file (a TOML robot file)",
            field="--params",
        )
    if st.st_size > MAX_PARAMS_BYTES:
        raise ParameterError(
            f"`--params` {str(path)!r} must be a TOML robot file of at most "
            f"{MAX_PARAMS_BYTES} bytes, it has {st.st_size}",
            field="--params",
        )
    return load_robot(path)


def add_out_option(parser: Any, default: str, *, what: str = "output folder") -> None:
    """``--out DIR`` with its documented default: the one output rule of every command
    that writes files (:class:`Outputs` creates it and its missing parents)."""
    help_ = f"{what} (default ./{default})"
    parser.add_argument("--out", default=default, metavar="DIR", help=help_)


def add_dask_options(parser: Any) -> None:
    """``--workers`` and ``--scheduler``: where a chunked run goes (none: this process)."""
    parser.add_argument("--workers", type=int, default=None, help="start a local Dask cluster")
    parser.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")


def add_controller_option(
    parser: argparse.ArgumentParser,
    *,
    default: str = "paper-slow",
    linear_only: bool = True,
    engine_only: bool = False,
) -> None:
    """``--controller NAME`` (registered names) and ``--gains K1,...,K5``.

    ``engine_only``: the laws the engine evaluates itself (linear and engine laws)."""
    sel = {"linear_only": linear_only and not engine_only, "engine_only": engine_only}
    names = controller_names(**sel)
    listing = "; ".join(describe_controllers(**sel).splitlines())
    parser.add_argument(
        "--controller",
        default=default,
        metavar="NAME",
        help=f"registered controller (default {default}): {listing}",
    )
    parser.add_argument(
        "--gains",
        type=float_list(5, "gains k1,k2,k3,k4,k5 (V per SI unit)"),
        default=None,
        metavar="K1,...,K5",
        help="five gains of (4.3) instead of --controller, e.g. --gains=-64,4.5,-14.4,0.53,-0.95",
    )
    parser.set_defaults(_controller_names=names)


def controller_law(
    args: argparse.Namespace, params: RobotParams, *, rate: float | None
) -> tuple[str, NDArray[np.float64], Any]:
    """(label, gains, law) of ``--controller``/``--gains`` for the engine: a linear law's
    gains and None, or an engine law's starting gains and its law
    (:func:`equilibrist.registry.engine_law`)."""
    if args.gains is not None:
        label, gains = controller_gains(args, params, rate=rate)
        return label, gains, None
    spec = get_controller(args.controller, option="--controller")
    if not spec.engine:
        raise ParameterError(
            f"`--controller` {args.controller!r} runs in the Python loop and is not offered "
            f"here; engine laws: {', '.join(controller_names(engine_only=True))}",
            field="--controller",
            value=args.controller,
        )
    gains, law = engine_law(args.controller, params, rate=rate, option="--controller")
    return args.controller, gains, law


def controller_gains(
    args: argparse.Namespace, params: RobotParams, *, rate: float | None
) -> tuple[str, NDArray[np.float64]]:
    """(label, gains) of ``--controller``/``--gains`` for ``params`` at ``rate``."""
    if args.gains is not None:
        return "gains " + ",".join(f"{g:g}" for g in args.gains), np.asarray(args.gains, float)
    spec = get_controller(args.controller, option="--controller")
    if not spec.linear:
        raise ParameterError(
            f"`--controller` {args.controller!r} runs in the Python loop and is not offered "
            f"here; linear laws: {', '.join(controller_names(linear_only=True))}",
            field="--controller",
            value=args.controller,
        )
    return args.controller, design_gains(args.controller, params, rate=rate, option="--controller")


class Outputs:
    """The files one command writes into ``--out``, checked before any work.

    Parameters
    ----------
    folder
        The ``--out`` folder.
    names
        The file names (relative to ``folder``) the command may write.

    Raises
    ------
    OutputError
        If ``folder`` is a file, a name is a folder, or no existing parent takes files.
    """

    def __init__(self, folder: str | os.PathLike[str], names: Sequence[str]) -> None:
        text = str(folder)
        if not text.strip():
            raise OutputError("`--out` must be a folder path, not empty")
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputError(f"`--out` must be a folder: {text!r} is a file")
        for name in names:
            if (self.folder / name).is_dir():
                raise OutputError(
                    f"`--out` must be a folder where {name} can be written: "
                    f"{str(self.folder / name)!r} is a folder"
                )
        existing = next(p for p in (self.folder, *self.folder.parents) if p.exists())
        if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
            raise OutputError(
                f"`--out` {text!r} cannot be created or written: {str(existing)!r} is not a "
                "writable folder"
            )
        self.names = tuple(names)
        self._made: list[Path] = []

    def create(self) -> Path:
        """Create the folder now (for work that writes into it as it goes)."""
        try:
            self._made += make_folder(self.folder)
        except OutputError as err:
            raise OutputError(f"`--out`: {err}") from None
        return self.folder

    @contextlib.contextmanager
    def working(self) -> Iterator[Path]:
        """Create the folder for work that writes into it as it goes (resumable
        chunks); if the work fails, remove the folders created that it left empty."""
        folder = self.create()
        try:
            yield folder
        except BaseException:
            self.discard()
            raise

    def discard(self) -> None:
        """Remove the folders this object created, if they are empty."""
        remove_folders(self._made)
        self._made = []

    def write(self, files: Mapping[str, Content], *, echo: bool = True) -> list[Path]:
        """Write ``{name: content}`` into the folder, all or none; print ``wrote PATH``."""
        unknown = sorted(set(files) - set(self.names))
        if unknown:  # pragma: no cover - a programming error of the command
            raise AssertionError(f"undeclared outputs {unknown}")
        self.create()
        try:
            paths = write_files({self.folder / name: data for name, data in files.items()})
        except OutputError as err:
            self.discard()
            raise OutputError(f"`--out` {str(self.folder)!r}: {err}") from None
        except BaseException:
            self.discard()
            raise
        if echo:
            for path in paths:
                print(f"wrote {path}")
        return paths


def note(text: str) -> None:
    """One line of information on stderr (not part of a command's output)."""
    print(f"equilibrist: {text}", file=sys.stderr, flush=True)


def announce_compile(n_trajectories: int = 1) -> None:
    """Say so before the first run compiles the simulation core (instead of 20 s of
    silence)."""
    from ..sim.core import compiled_ready

    if not compiled_ready(n_trajectories):
        note(
            "compiling the simulation core (the first run after an install takes about 20 s; "
            "later runs load it from numba's cache)"
        )

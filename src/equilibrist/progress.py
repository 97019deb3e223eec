"""Progress through the named stages of a long command (``demo``, ``experiment``, ...).

:class:`Stages` shows one rich bar on stderr over the whole run: the stage now running
by name and number (``demo: region slice (2/7)``), the time elapsed and an ETA from the
stages' expected shares of the run; inside a countable stage (robots, generations) its
count and rate too; on a terminal only (not in a log or a pipe). The trajectory batches
keep their own bar (:class:`equilibrist.runner.ProgressBar`). Disabled, it only records
the stages it went through (:attr:`Stages.seen`), which is what the tests read.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping
from typing import Any

from .errors import ParameterError

__all__ = ["Stages"]


class Stages:
    """A progress display through named stages.

    Parameters
    ----------
    enabled
        False: nothing is shown (the stages are still recorded in :attr:`seen`).
    description
        The command, left of the stage name.
    weights
        ``{stage name: expected share of the run}`` in the order the stages run (any
        positive numbers, e.g. measured seconds); the bar and its ETA advance by them.
    console
        A ``rich.console.Console`` to draw on (default: stderr).
    """

    def __init__(
        self,
        enabled: bool,
        description: str,
        weights: Mapping[str, float],
        *,
        console: Any = None,
    ) -> None:
        if not weights or any(not (w > 0) for w in weights.values()):
            raise ParameterError("`weights` must give each stage a share > 0", field="weights")
        self.enabled = enabled
        self.description = description
        self.weights = dict(weights)
        self.seen: list[str] = []
        #: seconds each stage took (what the weights of a command are measured from)
        self.seconds: dict[str, float] = {}
        self._console = console
        self._p: Any = None

    def __enter__(self) -> Stages:
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            console = self._console or Console(stderr=True)
            if not console.is_terminal:
                # a log file or a pipe: a live bar would only leave its last state (and,
                # after a refusal, a blank line before the one-line error)
                return self
            self._p = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.fields[count]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=console,
                transient=False,
            )
            self._p.__enter__()
            self._task = self._p.add_task(
                self.description, total=sum(self.weights.values()), count=""
            )
        return self

    def __exit__(self, *exc: object) -> None:
        self._close()
        if self._p is not None:
            if exc[0] is not None:
                # a refusal or an interrupt: its one line is all stderr should carry
                self._p.live.transient = True
            else:
                self._p.update(self._task, description=f"{self.description}: done")
            self._p.__exit__(*exc)
            self._p = None

    def start(self, name: str) -> None:
        """End the stage now running (if any) and begin stage ``name``: for code that
        runs its stages one after another without a block for each."""
        self._close()
        self._open = self.stage(name)
        self._open.__enter__()

    def _close(self) -> None:
        running = getattr(self, "_open", None)
        if running is not None:
            self._open = None
            running.__exit__(None, None, None)

    def _label(self, name: str) -> str:
        number = list(self.weights).index(name) + 1
        return f"{self.description}: {name} ({number}/{len(self.weights)})"

    @contextlib.contextmanager
    def stage(self, name: str, *, total: int | None = None, unit: str = "") -> Iterator[Any]:
        """Run the block as stage ``name``; yields ``advance(k=1)`` for a countable
        stage of ``total`` ``unit`` (shown as count and rate), else a no-op."""
        if name not in self.weights:
            raise ParameterError(
                f"`name` must be one of the stages {', '.join(self.weights)}: {name!r}",
                field="name",
            )
        self.seen.append(name)
        weight = self.weights[name]
        done = [0]
        t0 = time.perf_counter()

        def advance(k: int = 1) -> None:
            done[0] += k
            if self._p is None or not total:
                return
            rate = done[0] / max(time.perf_counter() - t0, 1e-9)
            count = f"{done[0]}/{total} {unit}, {rate:.2g} {unit}/s"
            step = weight * k / total if done[0] <= total else 0.0
            self._p.update(self._task, advance=step, count=count, refresh=done[0] == total)

        if self._p is not None:
            count = f"0/{total} {unit}" if total else ""
            self._p.update(self._task, description=self._label(name), count=count, refresh=True)
        yield advance
        self.seconds[name] = time.perf_counter() - t0
        if self._p is not None:
            left = weight * (1 - min(done[0], total) / total) if total else weight
            self._p.update(self._task, advance=left, count="")

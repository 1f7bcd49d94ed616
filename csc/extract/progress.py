"""Showing extraction to a person: progress bars on a terminal, plain lines otherwise,
and the summary table at the end. Only this module of csc.extract imports rich.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from typing import Protocol, TextIO

from rich import box
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table

from csc.extract.report import DONE, FAILED, SKIPPED, DriveResult, ProgressEvent


class View(Protocol):
    """Where the runner sends what happens (called from the runner's threads)."""

    def begin(self, total: int) -> None:
        """TOTAL drives are about to run."""
        ...

    def event(self, event: ProgressEvent) -> None:
        """A drive's progress (any worker, any order)."""
        ...

    def result(self, result: DriveResult) -> None:
        """A drive finished: done, skipped or failed."""
        ...

    def end(self) -> None:
        """Every drive has finished."""
        ...


def _outcome(result: DriveResult) -> str:
    if result.status == DONE:
        return (
            f"done in {result.seconds:.1f} s: {result.frames} frames, {result.persons} persons, "
            f"{result.scans} scans"
        )
    if result.status == SKIPPED:
        return "skipped: up to date (--force redoes it)"
    return f"failed: {result.error}"


class PlainView:
    """One line per drive started, per quarter of it read, and per drive finished."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.lock = threading.Lock()
        self.total = self.finished = 0
        self.quarters: dict[str, int] = {}

    def _line(self, text: str) -> None:
        with self.lock:
            print(f"extract: {text}", file=self.stream, flush=True)

    def begin(self, total: int) -> None:
        """Print how many drives there are."""
        self.total = total
        self._line(f"{total} drive{'s' if total != 1 else ''}")

    def event(self, event: ProgressEvent) -> None:
        """Print a drive's start, then each quarter of it the first time it is passed."""
        quarter = int(event.fraction * 4)
        if event.drive not in self.quarters:
            self.quarters[event.drive] = 0
            self._line(f"{event.drive}: started")
        elif 0 < quarter < 4 and quarter > self.quarters[event.drive]:
            self.quarters[event.drive] = quarter
            self._line(f"{event.drive}: {quarter * 25}%")

    def result(self, result: DriveResult) -> None:
        """Print the drive's outcome, numbered in finishing order."""
        self.finished += 1
        self._line(f"[{self.finished}/{self.total}] {result.drive}: {_outcome(result)}")

    def end(self) -> None:
        """Nothing: each line was printed as it happened."""


class RichView:
    """An overall bar and one bar per drive in progress (on stderr)."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        )
        self.lock = threading.Lock()
        self.overall: TaskID | None = None
        self.bars: dict[str, TaskID] = {}

    def begin(self, total: int) -> None:
        """Start the bars, with an overall bar of TOTAL drives."""
        self.progress.start()
        self.overall = self.progress.add_task("all drives", total=total)

    def event(self, event: ProgressEvent) -> None:
        """Move the drive's bar (made on its first event) to its percentage."""
        with self.lock:
            bar = self.bars.get(event.drive)
            if bar is None:
                bar = self.bars[event.drive] = self.progress.add_task(event.drive, total=100)
            self.progress.update(bar, completed=round(event.fraction * 100))

    def result(self, result: DriveResult) -> None:
        """Replace the drive's bar with a line of its outcome and advance the overall bar."""
        with self.lock:
            bar = self.bars.pop(result.drive, None)
            if bar is not None:
                self.progress.remove_task(bar)
            self.progress.console.print(f"{result.drive}: {_outcome(result)}", highlight=False)
            if self.overall is not None:
                self.progress.advance(self.overall)

    def end(self) -> None:
        """Stop the bars (they stay on the screen)."""
        self.progress.stop()


def make_view(stream: TextIO) -> View:
    """Bars on a terminal, plain lines when `stream` is a file or a pipe."""
    if stream.isatty():
        return RichView(Console(file=stream))
    return PlainView(stream)


def _minutes(seconds: float) -> str:
    return f"{int(seconds // 60)}:{seconds % 60:04.1f}"


def summary_table(results: Sequence[DriveResult]) -> Table:
    """Drives, duration, frames, persons, scans, seconds and status; a total row."""
    table = Table(box=box.SIMPLE_HEAD, title="csc extract", title_justify="left")
    for name, justify in (
        ("drive", "left"),
        ("duration", "right"),
        ("frames", "right"),
        ("persons", "right"),
        ("scans", "right"),
        ("seconds", "right"),
        ("status", "left"),
    ):
        table.add_column(name, justify=justify)  # type: ignore[arg-type]
    for r in results:
        table.add_row(
            r.drive,
            _minutes(r.duration_s),
            str(r.frames),
            str(r.persons),
            str(r.scans),
            f"{r.seconds:.1f}",
            f"{r.status} (recovered)" if r.recovered else r.status,
        )
    failed = [r for r in results if r.status == FAILED]
    table.add_section()
    table.add_row(
        f"{len(results)} drives ({len(failed)} failed)",
        _minutes(sum(r.duration_s for r in results)),
        str(sum(r.frames for r in results)),
        str(sum(r.persons for r in results)),
        str(sum(r.scans for r in results)),
        f"{sum(r.seconds for r in results):.1f}",
        "",
    )
    return table


def print_summary(results: Sequence[DriveResult], stream: TextIO) -> None:
    """The summary table, then one line per failed drive saying why."""
    console = Console(file=stream, width=None if stream.isatty() else 160, highlight=False)
    console.print(summary_table(results))
    for budget in sorted({r.threads for r in results if r.threads}):
        console.print(f"threads: {budget}", soft_wrap=True)
    jobs = [f"{r.drive} in job {r.slurm_job}" for r in results if r.slurm_job]
    if jobs:
        console.print(f"slurm: {'; '.join(jobs)}", soft_wrap=True)
    for r in results:
        if r.status == FAILED:
            console.print(f"failed: {r.drive}: {r.error}", soft_wrap=True)

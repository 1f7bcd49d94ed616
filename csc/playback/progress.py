"""Progress of a render on stderr: a bar on a terminal, a line per quarter otherwise
(as `csc extract` shows its drives)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

Callback = Callable[[int, int], None]


@contextlib.contextmanager
def frame_progress(stream: TextIO, label: str) -> Iterator[Callback]:
    """A callback (frames done, frames in all) that shows the progress of LABEL."""
    if stream.isatty():
        bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=Console(file=stream),
            transient=False,
        )
        task = bar.add_task(label, total=None)
        with bar:
            yield lambda done, total: bar.update(task, completed=done, total=total)
        return
    shown = [0]

    def line(done: int, total: int) -> None:
        quarter = 4 * done // max(total, 1)
        if quarter > shown[0] or done == 1:
            shown[0] = max(shown[0], quarter)
            print(f"render: {label}: {done}/{total} frames", file=stream, flush=True)

    yield line

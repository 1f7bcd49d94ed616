"""What a drive's task reports back: progress events on the way, a result at the end.

Both are small frozen dataclasses, so they travel from worker processes and Dask
workers to the process that shows the progress.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any, Protocol

log = logging.getLogger(__name__)

DONE, SKIPPED, FAILED = "done", "skipped", "failed"


@dataclass(frozen=True)
class ProgressEvent:
    """A drive started (`fraction` 0) or got as far as `fraction` of its bag time."""

    drive: str
    fraction: float


@dataclass(frozen=True)
class DriveResult:
    """One drive's outcome, for the progress view and the summary table."""

    drive: str
    path: str
    status: str
    error: str = ""
    duration_s: float = 0.0
    frames: int = 0
    persons: int = 0
    scans: int = 0
    seconds: float = 0.0
    recovered: bool = False  # read from a bag cut short or never indexed, as far as valid
    threads: str = ""  # the thread budget it ran with (csc.extract.threads), when extracted
    slurm_job: str = ""  # the SLURM job it was extracted in, if any


class Sink(Protocol):
    """The worker's end of a progress channel (queue.Queue, a manager queue, distributed.Queue)."""

    def put(self, item: Any) -> Any:
        """Send ITEM (picklable) to the parent process; may raise when the channel is lost."""
        ...


class Reporter:
    """Sends a drive's progress at most every `interval_s`; never fails the drive."""

    def __init__(self, sink: Sink | None, drive: str, *, interval_s: float = 0.5) -> None:
        self.sink, self.drive, self.interval_s = sink, drive, interval_s
        self.last_s = -float("inf")

    def __call__(self, fraction: float) -> None:
        """Report the drive FRACTION (0-1) of the way: at most every `interval_s`, 0 always."""
        now = time.monotonic()
        if self.sink is None or (fraction > 0 and now - self.last_s < self.interval_s):
            return
        self.last_s = now
        try:
            self.sink.put(ProgressEvent(self.drive, fraction))
        except Exception as err:  # a lost progress channel must not cost the drive
            log.debug("progress channel lost: %s", err)
            self.sink = None

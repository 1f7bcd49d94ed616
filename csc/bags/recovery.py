"""What a read of a cut-off recording recovered, and the time-ordered merge of its chunks.

A bag read without its index (a ROS1 bag, an MCAP without its summary) is read by a
linear scan of its records (csc.bags.ros1_scan, csc.bags.mcap_scan); the scan's source
says what it recovered in a `Recovery`, which `csc inspect`, the extract summary and the
manifest show. The chunks such a scan finds are read out in log-time order by
`merge_chunks`: while one chunk is read out, reading threads decompress the next ones
(the codecs release the GIL), and a chunk is opened only when its messages are due, so a
few chunks are in memory at a time whatever the file's size.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, TypeVar

from csc.bags.source import RawMessage

READERS = 2  # threads decompressing the chunks ahead of the one read out

C = TypeVar("C")
M = TypeVar("M")


class NothingRecoveredError(ValueError):
    """A file cut short before its first complete chunk or record: nothing to read."""


@dataclass(frozen=True)
class Recovery:
    """What a scan of a file without its index (or cut short) could read.

    `messages` complete messages up to log time `end_s`; `lost_bytes` at the end of the
    file belong to no complete chunk or record (0 when only the index was missing).
    """

    messages: int
    end_s: float
    lost_bytes: int
    file_bytes: int

    def line(self) -> str:
        """The one line `csc inspect` prints for it."""
        return (
            f"recovered: {self.messages} messages up to t = {self.end_s:.3f} s, "
            f"≈ {self.lost_bytes} bytes lost at the end"
        )

    def as_dict(self) -> dict[str, float | int]:
        """For the manifest."""
        return {
            "messages": self.messages,
            "end_s": self.end_s,
            "lost_bytes": self.lost_bytes,
            "file_bytes": self.file_bytes,
        }


def merge_chunks(
    chunks: Sequence[C],
    start_ns: Callable[[C], int],
    read: Callable[[C], Any],
    messages: Callable[[C, Any], list[tuple[int, M]]],
) -> Iterator[M]:
    """Every chunk's messages, merged in log-time order (ties keep the file's order).

    `chunks` are sorted by `start_ns` (their earliest message's time); `read` loads and
    decompresses one (on a reading thread), `messages` lists its (time, message) pairs.
    """
    if not chunks:
        return
    pool = ThreadPoolExecutor(READERS, thread_name_prefix="csc-scan")
    queued: deque[tuple[C, Future[Any]]] = deque()
    upcoming = iter(chunks)

    def loaded(chunk: C) -> Any:
        while len(queued) <= READERS and (following := next(upcoming, None)) is not None:
            queued.append((following, pool.submit(read, following)))
        expected, future = queued.popleft()
        if expected is not chunk:  # pragma: no cover - the merge's order is the list's
            raise RuntimeError("chunks opened out of order")
        return future.result()

    def one(k: int, chunk: C) -> Iterator[tuple[int, int, int, M | None]]:
        yield start_ns(chunk), k, -1, None  # the chunk is opened when its messages are due
        found = messages(chunk, loaded(chunk))
        found.sort(key=lambda m: m[0])
        for i, (t, message) in enumerate(found):
            yield t, k, i, message

    try:
        for _, _, _, message in heapq.merge(*(one(k, c) for k, c in enumerate(chunks))):
            if message is not None:
                yield message
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def in_span(
    messages: Iterable[RawMessage], start_ns: int | None, stop_ns: int | None
) -> Iterator[RawMessage]:
    """The time-ordered MESSAGES with log times in [START_NS, STOP_NS) (None: unbounded);
    stops reading at the first message past the span."""
    for message in messages:
        t_ns = message[2]
        if stop_ns is not None and t_ns >= stop_ns:
            return
        if start_ns is None or t_ns >= start_ns:
            yield message


@dataclass(frozen=True)
class VideoRecovery:
    """What a camera's video beside a USyd bag lacks of the frames its frame_info names.

    `missing` frames are not in the tables, by reason (csc.bags.video.REASONS: damaged,
    after damage up to the next IDR, past the end of a video cut short, unlocated after
    damage that hides how many frames it spans); `missing_counters` are their frame_info
    counters as inclusive ranges; `missing_from_s` is the frame time of the first of the
    missing frames that run to the last one frame_info names (past the end of a video cut
    short, or lost to damage after which no frame decodes): from then on the camera is
    missing. None: the last frame is there.
    """

    camera: str
    video: str
    frames_named: int
    frames_kept: int
    missing: dict[str, int]
    missing_counters: tuple[tuple[int, int], ...]
    missing_from_s: float | None

    @property
    def n_missing(self) -> int:
        """Frames frame_info names that are not in the tables."""
        return sum(self.missing.values())

    def line(self) -> str:
        """The one line `csc inspect` and the manifest's notes give for it."""
        why = ", ".join(f"{n} {reason}" for reason, n in self.missing.items() if n)
        text = (
            f"video {self.camera} recovered: {self.frames_kept} of {self.frames_named} frames, "
            f"{self.n_missing} missing ({why})"
        )
        if self.missing_from_s is not None:
            text += f"; the camera is missing from t = {self.missing_from_s:.3f} s"
        return text

    def as_dict(self) -> dict[str, object]:
        """For the manifest."""
        return {
            "video": self.video,
            "frames_named": self.frames_named,
            "frames_kept": self.frames_kept,
            "frames_missing": self.n_missing,
            "missing": dict(self.missing),
            "missing_counters": [list(r) for r in self.missing_counters],
            "missing_from_s": self.missing_from_s,
        }


def counter_ranges(counters: Iterable[int]) -> tuple[tuple[int, int], ...]:
    """Sorted COUNTERS as inclusive (first, last) ranges of consecutive values."""
    out: list[tuple[int, int]] = []
    for c in sorted(set(counters)):
        if out and c == out[-1][1] + 1:
            out[-1] = (out[-1][0], c)
        else:
            out.append((c, c))
    return tuple(out)

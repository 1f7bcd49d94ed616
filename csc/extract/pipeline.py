"""One drive's extraction: a single pass over `drive.records()` into the drive's tables.

The routing is csc.extract.core's `ExtractionCore`; this module runs it in four stages
that overlap: a reader thread routes the records (odometry, GPS and scan rows are gathered
there; frames are subsampled to `camera_hz`; a USyd video is decoded there, every frame,
by FFmpeg's video decode threads), a frame-preparation thread converts the kept frames at
reduced size and batches them, the calling thread runs the detector, and a fusion thread
runs the scan stage on each scan with its nearest detected frames. Bounded queues between
them keep memory flat whatever the drive's length. Video and JPEG decoding, the detector
and numpy release the GIL, so the stages run in parallel. The detector runs batches in
`detector_workers` threads at once, below the other stages' priority (and the video
decode threads, which the reader starts): every frame of the video must be decoded, in
order, while the detector's batches can wait in their queue.
"""

from __future__ import annotations

import collections
import logging
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from csc.bags import open_drive
from csc.bags.drive import Drive
from csc.bags.records import CameraInfoRecord, ImageRecord, PointCloudRecord, Role, TransformRecord
from csc.config import Config
from csc.extract.core import (
    CALIBRATION,
    Detections,
    ExtractionCore,
    FrameDetector,
    FramePreparation,
    PreparedFrame,
    frame_boxes,
)
from csc.extract.errors import ExtractError
from csc.extract.scans import FrameBoxes, ScanStage
from csc.tables import remove_leftovers, write_tables

__all__ = ["Detections", "DriveOutput", "FrameDetector", "Timings", "extract_drive"]

log = logging.getLogger(__name__)

_END = object()
_POLL_S = 0.1


@dataclass(frozen=True)
class Timings:
    """Wall seconds of the whole drive, and the busy seconds of each stage."""

    total_s: float
    read_s: float
    decode_s: float  # frame preparation's
    detect_s: float
    write_s: float


@dataclass(frozen=True)
class DriveOutput:
    """What one drive's pass read and wrote."""

    name: str
    layout: str
    start_s: float
    end_s: float
    counts: dict[str, int]
    skipped: dict[str, int]
    notes: list[str]
    messages: dict[str, int]
    tables: dict[str, int]
    timings: Timings
    # what a recovery scan read of a bag cut short or never indexed, and what the videos
    # beside a USyd bag lacked (`videos`); None: all of it
    recovered: dict[str, Any] | None = None


def _recovered(drive: Any) -> dict[str, Any] | None:
    """The manifest's `recovered` entry: what a recovery scan read of the bag, and under
    `videos` what each camera's video lacked (None: the whole bag, every frame)."""
    recovery = getattr(drive, "recovery", None)
    out: dict[str, Any] = {} if recovery is None else dict(recovery.as_dict())
    videos = getattr(drive, "video_recovery", None)
    lacking = videos() if callable(videos) else []
    if lacking:
        out["videos"] = {v.camera: v.as_dict() for v in lacking}
    return out or None


def _put(q: queue.Queue[Any], item: object, stop: threading.Event) -> bool:
    while not stop.is_set():
        try:
            q.put(item, timeout=_POLL_S)
        except queue.Full:
            continue
        return True
    return False


def _get(q: queue.Queue[Any], stop: threading.Event) -> Iterator[Any]:
    """Items until the end marker (or until `stop` is set)."""
    while not stop.is_set():
        try:
            item = q.get(timeout=_POLL_S)
        except queue.Empty:
            continue
        if item is _END:
            return
        yield item


DETECTOR_NICE = 5  # the detector threads' priority below the reader's, preparation's, fusion's


def _yield_to_stages() -> None:
    """Run this detector thread below the stages' priority (Linux: nice is per thread).

    The reader (with the video decode threads, which inherit its priority) decodes every
    frame of the video, in order, while the detector's batches can wait. Where both want
    a core, the reader goes first; when its queue is full it waits and the detector has
    the cores (the 5-minute drive of `python -m bench realistic`: 89 s, against 95 s at equal
    priority and 112 s with the stages below the detector).
    """
    if hasattr(os, "setpriority"):
        try:
            tid = threading.get_native_id()
            os.setpriority(
                os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + DETECTOR_NICE
            )
        except OSError:
            pass


class _Queued:
    """Where the core hands the scan stage's input: the fusion thread's queue, in order."""

    def __init__(self, q: queue.Queue[Any], stop: threading.Event) -> None:
        self.q, self.stop = q, stop

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        """Queue one scan and its nearest frames, in stream order."""
        _put(self.q, (scan, frames), self.stop)

    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        """Queue a calibration record, in order with the scans."""
        _put(self.q, record, self.stop)


class _Stage(threading.Thread):
    """A pipeline thread that keeps its exception for the caller and stops the others."""

    def __init__(
        self,
        name: str,
        target: Callable[[], None],
        stop: threading.Event,
    ) -> None:
        super().__init__(name=name, daemon=True)
        self._work, self.stop = target, stop
        self.error: BaseException | None = None
        self.seconds = 0.0

    def run(self) -> None:
        start = time.perf_counter()
        try:
            self._work()
        except BaseException as err:  # handed to the caller, which re-raises it
            self.error = err
            self.stop.set()
        finally:
            self.seconds = time.perf_counter() - start


class _Pass:
    """One drive's `ExtractionCore` run in threads: reader, frame preparation, detector
    workers and fusion, with bounded queues between them."""

    def __init__(
        self,
        drive: Drive,
        config: Config,
        *,
        detector: FrameDetector | None,
        scan_stage: ScanStage | None,
        progress: Callable[[float], None] | None,
        detector_workers: int = 1,
    ) -> None:
        self.drive, self.config = drive, config
        self.detector_workers = detector_workers
        self._lock = threading.Lock()
        self.detector, self.scan_stage, self.progress = detector, scan_stage, progress
        self.stop = threading.Event()
        depth = config.extract.queue_frames
        self.to_prepare: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self.to_detect: queue.Queue[Any] = queue.Queue(maxsize=max(2, depth // 8))
        self.to_fuse: queue.Queue[Any] = queue.Queue(maxsize=max(4, depth // 2))
        self.preparation = FramePreparation.of(config)
        self.detect_s = 0.0
        self.core = ExtractionCore(
            config,
            [c.camera for c in drive.plan.cameras],
            detecting=detector is not None,
            stage=_Queued(self.to_fuse, self.stop) if scan_stage is not None else None,
        )

    # -- reader thread ---------------------------------------------------------------------
    def read(self) -> None:
        drive, span_s = self.drive, max(self.drive.end_s - self.drive.start_s, 1e-9)
        for n, record in enumerate(drive.records()):
            if self.stop.is_set():
                return
            item = self.core.route(record)
            if item is not None and not _put(self.to_prepare, item, self.stop):
                return
            if self.progress is not None and n % 64 == 0:
                self.progress(min(1.0, max(0.0, (record.t_s - drive.start_s) / span_s)))
        _put(self.to_prepare, _END, self.stop)

    # -- frame-preparation thread ------------------------------------------------------------
    def prepare(self) -> None:
        """Kept frames decoded at reduced size, in batches of `[detector] batch_size` frames
        (scans and calibration ride along, in order)."""
        batch: list[object] = []
        n_frames, size = 0, self.config.detector.batch_size
        for item in _get(self.to_prepare, self.stop):
            if isinstance(item, ImageRecord):
                frame = self.preparation.prepare(item)
                if frame is None:
                    continue
                batch.append(frame)
                n_frames += 1
            else:
                batch.append(item)
            if n_frames >= size:
                if not _put(self.to_detect, batch, self.stop):
                    return
                batch, n_frames = [], 0
        if batch:
            _put(self.to_detect, batch, self.stop)
        _put(self.to_detect, _END, self.stop)

    # -- the calling thread: detector and scan stage ---------------------------------------
    def detect(self) -> None:
        """Batches to the detector, DETECTOR_WORKERS at a time; results handled in order."""
        workers = max(1, self.detector_workers)
        in_flight: collections.deque[tuple[list[object], Future[Any] | None]]
        in_flight = collections.deque()
        with ThreadPoolExecutor(
            workers, thread_name_prefix="csc-detect", initializer=_yield_to_stages
        ) as pool:
            for batch in _get(self.to_detect, self.stop):
                frames = [x for x in batch if isinstance(x, PreparedFrame)]
                future = None
                if frames and self.detector is not None:
                    future = pool.submit(self._detect_frames, self.detector, frames)
                in_flight.append((batch, future))
                while len(in_flight) > workers:  # one more waiting than running
                    self._deliver(*in_flight.popleft())
            while in_flight and not self.stop.is_set():
                self._deliver(*in_flight.popleft())
        self.core.finish()
        _put(self.to_fuse, _END, self.stop)

    def _detect_frames(
        self, detector: FrameDetector, frames: list[PreparedFrame]
    ) -> Sequence[Detections]:
        start = time.perf_counter()
        found = detector.detect([f.image for f in frames])
        with self._lock:
            self.detect_s += time.perf_counter() - start
        if len(found) != len(frames):
            raise RuntimeError(f"detector returned {len(found)} results for {len(frames)} frames")
        return found

    def _deliver(self, batch: list[Any], future: Future[Sequence[Detections]] | None) -> None:
        """A batch's frames with their detections, and its scans, on to the core."""
        results = iter(future.result() if future is not None else [])
        for item in batch:
            if isinstance(item, PreparedFrame):
                self.core.frame(frame_boxes(item, next(results)), t_receive=item.t_receive)
            else:
                self.core.deliver(item)

    # -- fusion thread: the scan stage -------------------------------------------------------
    def fuse(self) -> None:
        stage = self.scan_stage
        for item in _get(self.to_fuse, self.stop):
            if stage is None:
                continue
            if isinstance(item, CALIBRATION):
                stage.calibration(item)
            else:
                stage.scan(*item)

    # -- driving the stages -----------------------------------------------------------------
    def run(self) -> tuple[float, float]:
        """Run the stages to the end; the reader's and frame preparation's busy seconds."""
        reader, preparation, fusion = (
            _Stage(name, work, self.stop)
            for name, work in (
                ("csc-read", self.read),
                ("csc-prepare-frames", self.prepare),
                ("csc-fuse", self.fuse),
            )
        )
        stages = (reader, preparation, fusion)
        for stage in stages:
            stage.start()
        try:
            self.detect()
        except BaseException:
            self.stop.set()
            raise
        finally:
            for stage in stages:
                stage.join()
        for stage in stages:
            if stage.error is not None:
                raise stage.error
        return reader.seconds, self.preparation.seconds


def _stage_skips(stage: ScanStage | None) -> Counter[str]:
    """What the scan stage could not use (its `counts`, if it keeps any), for the manifest."""
    counts = getattr(stage, "counts", None)
    if not isinstance(counts, Mapping):
        return Counter()
    return Counter(
        {f"fusion: {what}": int(n) for what, n in counts.items() if what != "scans fused" and n}
    )


def _finish_stage(stage: ScanStage | None, folder: Path) -> Mapping[str, int]:
    """The scan stage's tables written into FOLDER (file name -> rows; none without a stage)."""
    if stage is None:
        return {}
    try:
        return stage.finish(folder)
    except OSError as err:
        raise ExtractError(
            f"{folder}: cannot write ({err.strerror or err}); check that the output "
            "folder is writable and has space"
        ) from None


def extract_drive(
    path: Path,
    *,
    folder: Path,
    config: Config,
    detector: FrameDetector | None,
    scan_stage: ScanStage | None = None,
    progress: Callable[[float], None] | None = None,
    detector_workers: int = 1,
) -> DriveOutput:
    """Read one drive in one pass and write its tables into `folder` (each atomically).

    `detector` None lists the kept frames without decoding them (`n_persons` empty).
    `detector_workers`: batches detected at once, each in its own thread (with a
    one-thread torch, two on two cores keep both busy where frame preparation leaves room).
    Raises the CscError of csc.bags for a drive that cannot be read.
    """
    start = time.perf_counter()
    with open_drive(path, config, required=(Role.ODOMETRY,)) as drive:
        work = _Pass(
            drive,
            config,
            detector=detector,
            scan_stage=scan_stage,
            progress=progress,
            detector_workers=detector_workers,
        )
        read_s, prepare_s = work.run()
        written = time.perf_counter()
        tables = work.core.tables()
        remove_leftovers(folder)
        write_tables(folder, tables)
        rows = {name: table.num_rows for name, table in tables.items()}
        rows.update(_finish_stage(scan_stage, folder))
        skipped = Counter(drive.stats.skipped) + work.preparation.skipped + work.core.skipped
        skipped += _stage_skips(scan_stage)
        end = time.perf_counter()
        return DriveOutput(
            name=drive.name,
            layout=drive.layout,
            start_s=drive.start_s,
            end_s=drive.end_s,
            counts=work.core.summary(skipped),
            skipped=dict(sorted(skipped.items())),
            notes=list(drive.stats.notes),
            messages=dict(sorted(drive.stats.messages.items())),
            tables=rows,
            recovered=_recovered(drive),
            timings=Timings(
                total_s=end - start,
                read_s=read_s,
                decode_s=prepare_s,
                detect_s=work.detect_s,
                write_s=end - written,
            ),
        )

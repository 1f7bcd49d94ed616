"""One drive's extraction: a single pass over `drive.records()` into the drive's tables.

Four stages overlap: a reader thread runs the pass (odometry, GPS and scan rows are
gathered there; frames are subsampled to `camera_hz`; a USyd video is decoded there,
every frame), a decoder thread converts the kept frames at reduced size and batches
them, the calling thread runs the detector, and a fusion thread runs the scan stage on
each scan with its nearest detected frames. Bounded queues between them keep memory flat
whatever the drive's length. Video and JPEG decoding, the detector and numpy release the
GIL, so the stages run in parallel. The detector runs batches in `detector_workers`
threads at once, below the other stages' priority (and FFmpeg's frame threads, which the
reader starts): every frame of the video must be decoded, in order, while the detector's
batches can wait in their queue.
"""

from __future__ import annotations

import collections
import logging
import math
import os
import queue
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from csc.bags import open_drive
from csc.bags.drive import Drive
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Role,
    TransformRecord,
)
from csc.config import Config
from csc.errors import FrameDecodeError
from csc.extract import odometry
from csc.extract.errors import ExtractError
from csc.extract.scans import FrameBoxes, NearestFrames, ScanStage, measurement_time
from csc.tables import (
    DETECTIONS,
    FRAMES,
    ODOMETRY,
    SCANS,
    SCHEMAS,
    Columns,
    remove_leftovers,
    write_tables,
)
from csc.timejoin import join_by_time
from csc.units import MPS_TO_KPH

log = logging.getLogger(__name__)

U8 = npt.NDArray[np.uint8]
REDUCES = (8, 4, 2, 1)
_END = object()
_CALIBRATION = (TransformRecord, CameraInfoRecord)
_POLL_S = 0.1

_ODOMETRY_RAW = pa.schema(
    [(name, pa.float64()) for name in ("t", "t_receive", "speed_mps", "yaw_rate", "x", "y")]
    + [(name, pa.float64()) for name in ("qx", "qy", "qz", "qw")]
)
_GPS_RAW = pa.schema([(name, pa.float64()) for name in ("t", "lat", "lon")])


class Detections(Protocol):
    """A detector's output for one frame (csc.detect.Detections)."""

    @property
    def boxes_xyxy(self) -> npt.NDArray[np.float32]:
        """Boxes (n, 4): x1, y1, x2, y2 in pixels of the original image."""
        ...

    @property
    def scores(self) -> npt.NDArray[np.float32]:
        """Each box's score (n,), 0-1."""
        ...


class FrameDetector(Protocol):
    """Anything that finds persons in BGR frames (csc.detect.Detector, or a test's fake)."""

    def detect(self, frames: Sequence[U8]) -> Sequence[Detections]:
        """Persons in each of FRAMES (BGR uint8, any size), one Detections per frame, in order."""
        ...


@dataclass(frozen=True)
class Timings:
    """Wall seconds of the whole drive, and the busy seconds of each stage."""

    total_s: float
    read_s: float
    decode_s: float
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


def auto_reduce(width: int, height: int, input_size: int, *, letterbox: bool) -> int:
    """The largest decode reduction that loses no pixel the network sees.

    A letterboxed input scales the longer side to `input_size`; a plain resize scales
    each side to it, so then the shorter side must stay >= `input_size`.
    """
    side = max(width, height) if letterbox else min(width, height)
    return next(r for r in REDUCES if r == 1 or side // r >= input_size)


class FrameSampler:
    """Keeps a camera's first frame in each 1/camera_hz slot of the bag's clock.

    Slots are absolute (floor(t · hz)), so the same frames are kept whatever the drive's
    start time or layout.
    """

    def __init__(self, camera_hz: float) -> None:
        self.hz = camera_hz
        self.last: dict[str, int] = {}

    def keep(self, camera: str, t: float) -> bool:
        """Whether CAMERA's frame at T (s, bag clock) is the first of a new slot, so is kept."""
        slot = math.floor(t * self.hz)
        if slot <= self.last.get(camera, -(1 << 62)):
            return False
        self.last[camera] = slot
        return True


@dataclass(frozen=True)
class _Frame:
    """A kept frame, decoded (possibly reduced); width and height are the original's."""

    t: float
    t_receive: float
    camera: str
    frame_index: int
    width: int
    height: int
    image: U8 = field(repr=False)


@dataclass(frozen=True)
class _CameraSize:
    width: int
    height: int
    reduce: int
    reduced_hw: tuple[int, int]


class FrameDecoder:
    """Decodes kept frames at the camera's reduction, learnt from its first frame."""

    def __init__(self, *, decode_reduce: int, input_size: int, letterbox: bool) -> None:
        self.decode_reduce, self.input_size, self.letterbox = decode_reduce, input_size, letterbox
        self.sizes: dict[str, _CameraSize] = {}
        self.skipped: Counter[str] = Counter()
        self.seconds = 0.0

    def _first(self, record: ImageRecord) -> tuple[_CameraSize, U8]:
        full = record.decode(1)
        height, width = full.shape[:2]
        reduce = self.decode_reduce or auto_reduce(
            width, height, self.input_size, letterbox=self.letterbox
        )
        image = full if reduce == 1 else record.decode(reduce)
        return _CameraSize(width, height, reduce, image.shape[:2]), image

    def decode(self, record: ImageRecord) -> _Frame | None:
        """A kept frame decoded at its camera's reduction; None if undecodable (then counted).

        A frame whose size differs from the camera's first is decoded at full size instead.
        """
        start = time.perf_counter()
        try:
            size = self.sizes.get(record.camera)
            if size is None:
                size, image = self._first(record)
                self.sizes[record.camera] = size
            else:
                image = record.decode(size.reduce)
                if image.shape[:2] != size.reduced_hw:  # the camera changed size
                    image = record.decode(1)
                    size = _CameraSize(image.shape[1], image.shape[0], 1, image.shape[:2])
        except FrameDecodeError as err:
            self.skipped[f"{record.topic}: {err}"] += 1
            return None
        finally:
            self.seconds += time.perf_counter() - start
        t = measurement_time(record.stamp_s, record.t_s)
        return _Frame(
            t, record.t_s, record.camera, record.frame_index, size.width, size.height, image
        )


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


DETECTOR_NICE = 5  # the detector threads' priority below the reader's, decoder's, fusion's


def _yield_to_stages() -> None:
    """Run this detector thread below the stages' priority (Linux: nice is per thread).

    The reader (with FFmpeg's frame threads, which inherit its priority) decodes every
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
    """Where NearestFrames hands each scan and its frames: the fusion thread's queue."""

    def __init__(self, q: queue.Queue[Any], stop: threading.Event) -> None:
        self.q, self.stop = q, stop

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        """Queue one scan and its nearest frames, in stream order."""
        _put(self.q, (scan, frames), self.stop)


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
    """The state of one drive's pass, shared by its three stages."""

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
        self.to_decode: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self.to_detect: queue.Queue[Any] = queue.Queue(maxsize=max(2, depth // 8))
        self.odometry = Columns(_ODOMETRY_RAW)
        self.gps = Columns(_GPS_RAW)
        self.scans = Columns(SCHEMAS[SCANS])
        self.frames = Columns(SCHEMAS[FRAMES])
        self.detections = Columns(SCHEMAS[DETECTIONS])
        self.counts: Counter[str] = Counter()
        self.skipped: Counter[str] = Counter()  # records the pass itself leaves out
        self.sampler = FrameSampler(config.detector.camera_hz)
        self.decoder = FrameDecoder(
            decode_reduce=config.extract.decode_reduce,
            input_size=config.detector.input_size,
            letterbox=config.detector.letterbox,
        )
        self.detect_s = 0.0
        cameras = [c.camera for c in drive.plan.cameras] if detector is not None else []
        self.to_fuse: queue.Queue[Any] = queue.Queue(maxsize=max(4, depth // 2))
        self.matcher = (
            NearestFrames(cameras, _Queued(self.to_fuse, self.stop))
            if scan_stage is not None
            else None
        )

    # -- reader thread ---------------------------------------------------------------------
    def read(self) -> None:
        drive, span_s = self.drive, max(self.drive.end_s - self.drive.start_s, 1e-9)
        for n, record in enumerate(drive.records()):
            if self.stop.is_set():
                return
            if isinstance(record, OdometryRecord):
                self._odometry(record)
            elif isinstance(record, ImageRecord):
                self._image(record)
            elif isinstance(record, PointCloudRecord):
                self._scan(record)
            elif isinstance(record, GpsRecord):
                self._gps(record)
            elif self.scan_stage is not None and not _put(self.to_decode, record, self.stop):
                return
            if self.progress is not None and n % 64 == 0:
                self.progress(min(1.0, max(0.0, (record.t_s - drive.start_s) / span_s)))
        _put(self.to_decode, _END, self.stop)

    def _odometry(self, r: OdometryRecord) -> None:
        p, q = r.position_m, r.orientation_xyzw
        t = measurement_time(r.stamp_s, r.t_s)
        if not math.isfinite(t + r.speed_mps + r.yaw_rate_radps):  # NaN or inf in any
            self.skipped[f"{r.topic}: non-finite speed or yaw rate"] += 1
            return
        self.odometry.append(
            t=t,
            t_receive=r.t_s,
            speed_mps=r.speed_mps,
            yaw_rate=r.yaw_rate_radps,
            x=p[0],
            y=p[1],
            qx=q[0],
            qy=q[1],
            qz=q[2],
            qw=q[3],
        )

    def _gps(self, r: GpsRecord) -> None:
        self.counts["gps_fixes"] += 1
        if r.status < 0 or not (math.isfinite(r.lat_deg) and math.isfinite(r.lon_deg)):
            self.counts["gps_no_fix"] += 1
            return
        self.gps.append(t=measurement_time(r.stamp_s, r.t_s), lat=r.lat_deg, lon=r.lon_deg)

    def _scan(self, r: PointCloudRecord) -> None:
        t = measurement_time(r.stamp_s, r.t_s)
        self.scans.append(t=t, t_receive=r.t_s, n_points=len(r.points))
        if self.scan_stage is not None:
            _put(self.to_decode, r, self.stop)

    def _image(self, r: ImageRecord) -> None:
        self.counts["images"] += 1
        t = measurement_time(r.stamp_s, r.t_s)
        if not self.sampler.keep(r.camera, t):
            return
        if self.detector is None:
            self.frames.append(
                t=t, t_receive=r.t_s, camera=r.camera, frame_index=r.frame_index,
                width=0, height=0, n_persons=0,
            )  # fmt: skip
        else:
            _put(self.to_decode, r, self.stop)

    # -- decoder thread --------------------------------------------------------------------
    def decode(self) -> None:
        batch: list[object] = []
        n_frames, size = 0, self.config.detector.batch_size
        for item in _get(self.to_decode, self.stop):
            if isinstance(item, ImageRecord):
                frame = self.decoder.decode(item)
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
                frames = [x for x in batch if isinstance(x, _Frame)]
                future = None
                if frames and self.detector is not None:
                    future = pool.submit(self._detect_frames, self.detector, frames)
                in_flight.append((batch, future))
                while len(in_flight) > workers:  # one more waiting than running
                    self._deliver(*in_flight.popleft())
            while in_flight and not self.stop.is_set():
                self._deliver(*in_flight.popleft())
        if self.matcher is not None:
            self.matcher.finish()
        _put(self.to_fuse, _END, self.stop)

    def _detect_frames(self, detector: FrameDetector, frames: list[_Frame]) -> Sequence[Any]:
        start = time.perf_counter()
        found = detector.detect([f.image for f in frames])
        with self._lock:
            self.detect_s += time.perf_counter() - start
        if len(found) != len(frames):
            raise RuntimeError(f"detector returned {len(found)} results for {len(frames)} frames")
        return found

    def _deliver(self, batch: list[object], future: Future[Any] | None) -> None:
        """A batch's frames with their detections, and its scans, on to the tables and fusion."""
        results = iter(future.result() if future is not None else [])
        for item in batch:
            if isinstance(item, _Frame):
                self._detected(item, next(results))
            elif isinstance(item, PointCloudRecord) and self.matcher is not None:
                self.matcher.scan(item)
            elif isinstance(item, _CALIBRATION) and self.scan_stage is not None:
                _put(self.to_fuse, item, self.stop)  # in order with the scans

    # -- fusion thread: the scan stage -------------------------------------------------------
    def fuse(self) -> None:
        stage = self.scan_stage
        for item in _get(self.to_fuse, self.stop):
            if stage is None:
                continue
            if isinstance(item, _CALIBRATION):
                stage.calibration(item)
            else:
                stage.scan(*item)

    def _detected(self, frame: _Frame, found: Detections) -> None:
        height, width = frame.image.shape[:2]
        scale = np.array([frame.width / width, frame.height / height] * 2, dtype=np.float32)
        boxes = np.asarray(found.boxes_xyxy, dtype=np.float32).reshape(-1, 4) * scale
        scores = np.asarray(found.scores, dtype=np.float32).reshape(-1)
        n = len(boxes)
        self.frames.append(
            t=frame.t, t_receive=frame.t_receive, camera=frame.camera,
            frame_index=frame.frame_index, width=frame.width, height=frame.height,
            n_persons=n,
        )  # fmt: skip
        if n:
            self.detections.extend(
                t=frame.t, camera=frame.camera, frame_index=frame.frame_index,
                x1=boxes[:, 0], y1=boxes[:, 1], x2=boxes[:, 2], y2=boxes[:, 3], score=scores,
            )  # fmt: skip
        if self.matcher is not None:
            self.matcher.frame(
                FrameBoxes(
                    frame.camera, frame.t, frame.frame_index, frame.width, frame.height,
                    boxes, scores, frame.image,
                )
            )  # fmt: skip

    # -- driving the stages -----------------------------------------------------------------
    def run(self) -> tuple[float, float]:
        """Run the three stages to the end; the reader's and decoder's busy seconds."""
        reader, decoder, fusion = (
            _Stage(name, work, self.stop)
            for name, work in (
                ("csc-read", self.read),
                ("csc-decode", self.decode),
                ("csc-fuse", self.fuse),
            )
        )
        stages = (reader, decoder, fusion)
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
        return reader.seconds, self.decoder.seconds

    # -- tables ------------------------------------------------------------------------------
    def odometry_table(self) -> pa.Table:
        raw, cfg = self.odometry, self.config.extract
        col = raw.numpy
        t, speed, yaw_rate = col("t"), col("speed_mps"), col("yaw_rate")
        quat = np.stack([col("qx"), col("qy"), col("qz"), col("qw")], axis=1)
        fixes = np.stack([self.gps.numpy("lat"), self.gps.numpy("lon")], axis=1)
        latlon = join_by_time(t, self.gps.numpy("t"), fixes, max_gap_s=cfg.gps_max_gap_s)
        columns = {
            "t": t,
            "t_receive": col("t_receive"),
            "speed_mps": speed,
            "speed_kph": speed * MPS_TO_KPH,
            "yaw_rate": yaw_rate,
            "x": col("x"),
            "y": col("y"),
            "yaw": odometry.yaw_from_quaternion(quat),
            "lat": latlon[:, 0],
            "lon": latlon[:, 1],
        }
        # rows in bag (receive) order; header stamps that go backwards are sorted into place,
        # since every later stage reads the table as a time series sorted by `t`
        if t.size > 1 and not (t[1:] >= t[:-1]).all():
            order = np.argsort(t, kind="stable")
            self.counts["odometry_out_of_order"] = int((t[1:] < t[:-1]).sum())
            columns = {name: values[order] for name, values in columns.items()}
        return pa.Table.from_pydict(columns, schema=SCHEMAS[ODOMETRY])

    def frames_table(self) -> pa.Table:
        if self.detector is not None:
            return self.frames.table()
        missing = np.ones(self.frames.rows, dtype=bool)
        return self.frames.table(nulls={"width": missing, "height": missing, "n_persons": missing})


def _stage_skips(stage: ScanStage | None) -> Counter[str]:
    """What the scan stage could not use (its `counts`, if it keeps any), for the manifest."""
    counts = getattr(stage, "counts", None)
    if not isinstance(counts, Mapping):
        return Counter()
    return Counter(
        {f"fusion: {what}": int(n) for what, n in counts.items() if what != "scans fused" and n}
    )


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
    one-thread torch, two on two cores keep both busy where the decoder leaves room).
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
        read_s, decode_s = work.run()
        written = time.perf_counter()
        tables = {
            ODOMETRY: work.odometry_table(),
            FRAMES: work.frames_table(),
            DETECTIONS: work.detections.table(),
            SCANS: work.scans.table(),
        }
        remove_leftovers(folder)
        write_tables(folder, tables)
        rows = {name: table.num_rows for name, table in tables.items()}
        if scan_stage is not None:
            try:
                rows.update(scan_stage.finish(folder))
            except OSError as err:
                raise ExtractError(
                    f"{folder}: cannot write ({err.strerror or err}); check that the output "
                    "folder is writable and has space"
                ) from None
        skipped = Counter(drive.stats.skipped) + work.decoder.skipped + work.skipped
        skipped += _stage_skips(scan_stage)
        end = time.perf_counter()
        n_persons = work.detections.rows
        counts = {
            "odometry": work.odometry.rows,
            "gps_fixes": work.counts["gps_fixes"],
            "gps_no_fix": work.counts["gps_no_fix"],
            "images": work.counts["images"],
            "frames": work.frames.rows,
            "persons": n_persons,
            "scans": work.scans.rows,
            "points": int(work.scans.numpy("n_points").sum()),
            "skipped": sum(skipped.values()),
        }
        if work.counts["odometry_out_of_order"]:
            counts["odometry_out_of_order"] = work.counts["odometry_out_of_order"]
        return DriveOutput(
            name=drive.name,
            layout=drive.layout,
            start_s=drive.start_s,
            end_s=drive.end_s,
            counts=counts,
            skipped=dict(sorted(skipped.items())),
            notes=list(drive.stats.notes),
            messages=dict(sorted(drive.stats.messages.items())),
            tables=rows,
            recovered=_recovered(drive),
            timings=Timings(
                total_s=end - start,
                read_s=read_s,
                decode_s=decode_s,
                detect_s=work.detect_s,
                write_s=end - written,
            ),
        )

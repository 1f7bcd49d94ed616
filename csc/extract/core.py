"""The serial core of a drive's extraction: each record, in bag order, to where it belongs.

`ExtractionCore.route` takes a record into the tables (odometry, GPS, scan counts, the
frames kept without detection) and says what goes on: a kept frame to frame preparation
and the detector, a scan or a calibration record to the scan stage. `frame` takes a
detected frame (its boxes in pixels of the original image) into the frames and detections
tables and the scan matcher; `deliver` hands scans to the matcher and calibration to the
scan stage. `run` does all of it in one thread, with a function that detects one frame;
csc.extract.pipeline runs the same core in its threads, with queues between them, and the
benches call it the way extraction does. The table maths is csc.extract.odometry's.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.config import Config
from csc.errors import FrameDecodeError
from csc.extract import odometry
from csc.extract.scans import FrameBoxes, NearestFrames, ScanSink, measurement_time
from csc.tables import DETECTIONS, FRAMES, ODOMETRY, SCANS, SCHEMAS, Columns

U8 = npt.NDArray[np.uint8]
REDUCES = (8, 4, 2, 1)
CALIBRATION = (TransformRecord, CameraInfoRecord)

_ODOMETRY_RAW = pa.schema([(name, pa.float64()) for name in odometry.RAW_COLUMNS])
_GPS_RAW = pa.schema([(name, pa.float64()) for name in odometry.GPS_COLUMNS])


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


class StageInput(ScanSink, Protocol):
    """Where the core hands the scan stage's input: the stage itself (csc.extract.scans
    ScanStage), or a queue to the thread that runs it."""

    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        """Extrinsics (/tf_static) and intrinsics (CameraInfo), in bag order with the scans."""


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
class PreparedFrame:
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


class FramePreparation:
    """Decodes kept frames at the camera's reduction, learnt from its first frame."""

    def __init__(self, *, decode_reduce: int, input_size: int, letterbox: bool) -> None:
        self.decode_reduce, self.input_size, self.letterbox = decode_reduce, input_size, letterbox
        self.sizes: dict[str, _CameraSize] = {}
        self.skipped: Counter[str] = Counter()
        self.seconds = 0.0

    @classmethod
    def of(cls, config: Config) -> FramePreparation:
        """Frame preparation as CONFIG's `[extract] decode_reduce` and `[detector]` ask."""
        return cls(
            decode_reduce=config.extract.decode_reduce,
            input_size=config.detector.input_size,
            letterbox=config.detector.letterbox,
        )

    def _first(self, record: ImageRecord) -> tuple[_CameraSize, U8]:
        full = record.decode(1)
        height, width = full.shape[:2]
        reduce = self.decode_reduce or auto_reduce(
            width, height, self.input_size, letterbox=self.letterbox
        )
        image = full if reduce == 1 else record.decode(reduce)
        return _CameraSize(width, height, reduce, image.shape[:2]), image

    def prepare(self, record: ImageRecord) -> PreparedFrame | None:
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
        return PreparedFrame(
            t, record.t_s, record.camera, record.frame_index, size.width, size.height, image
        )


def frame_boxes(frame: PreparedFrame, found: Detections) -> FrameBoxes:
    """A prepared frame with the detector's boxes, scaled to pixels of the original image."""
    height, width = frame.image.shape[:2]
    scale = np.array([frame.width / width, frame.height / height] * 2, dtype=np.float32)
    boxes = np.asarray(found.boxes_xyxy, dtype=np.float32).reshape(-1, 4) * scale
    scores = np.asarray(found.scores, dtype=np.float32).reshape(-1)
    return FrameBoxes(
        frame.camera, frame.t, frame.frame_index, frame.width, frame.height, boxes, scores,
        frame.image,
    )  # fmt: skip


FrameBoxer = Callable[[ImageRecord], FrameBoxes | None]
"""What gives a kept frame its boxes in a serial run (None: the frame is left out)."""


def detecting_with(detector: FrameDetector, preparation: FramePreparation) -> FrameBoxer:
    """A kept frame prepared and detected on its own (a serial run's FrameBoxer)."""

    def boxed(record: ImageRecord) -> FrameBoxes | None:
        frame = preparation.prepare(record)
        if frame is None:
            return None
        [found] = detector.detect([frame.image])
        return frame_boxes(frame, found)

    return boxed


class ExtractionCore:
    """One drive's records routed, in bag order, to its tables, the frame sampler, the
    detector's frames and the scan matcher (no threads: see the module's docstring).

    `cameras`: those the scan matcher waits for; `detecting` False lists the kept frames
    without decoding them (`n_persons` empty); `stage`: where scans (paired with their
    nearest frames) and calibration go, None for no scan stage.
    """

    def __init__(
        self,
        config: Config,
        cameras: Collection[str],
        *,
        detecting: bool,
        stage: StageInput | None,
    ) -> None:
        self.config, self.detecting, self.stage = config, detecting, stage
        self.odometry = Columns(_ODOMETRY_RAW)
        self.gps = Columns(_GPS_RAW)
        self.scans = Columns(SCHEMAS[SCANS])
        self.frames = Columns(SCHEMAS[FRAMES])
        self.detections = Columns(SCHEMAS[DETECTIONS])
        self.counts: Counter[str] = Counter()
        self.skipped: Counter[str] = Counter()  # records the core itself leaves out
        self.sampler = FrameSampler(config.detector.camera_hz)
        self.matcher = (
            NearestFrames(cameras if detecting else [], stage) if stage is not None else None
        )

    # -- records, in bag order ----------------------------------------------------------------
    def route(self, record: Record) -> Record | None:
        """Take RECORD into the tables; what goes on to frame preparation and detection (a
        kept frame) or to `deliver` (a scan or calibration, with a scan stage), else None."""
        if isinstance(record, OdometryRecord):
            self._odometry(record)
        elif isinstance(record, ImageRecord):
            return self._image(record)
        elif isinstance(record, PointCloudRecord):
            t = measurement_time(record.stamp_s, record.t_s)
            self.scans.append(t=t, t_receive=record.t_s, n_points=len(record.points))
            return record if self.stage is not None else None
        elif isinstance(record, GpsRecord):
            self._gps(record)
        elif self.stage is not None:
            return record
        return None

    def _odometry(self, r: OdometryRecord) -> None:
        p, q = r.position_m, r.orientation_xyzw
        t = measurement_time(r.stamp_s, r.t_s)
        if not math.isfinite(t + r.speed_mps + r.yaw_rate_radps):  # NaN or inf in any
            self.skipped[f"{r.topic}: non-finite speed or yaw rate"] += 1
            return
        self.odometry.append(
            t=t, t_receive=r.t_s, speed_mps=r.speed_mps, yaw_rate=r.yaw_rate_radps,
            x=p[0], y=p[1], qx=q[0], qy=q[1], qz=q[2], qw=q[3],
        )  # fmt: skip

    def _gps(self, r: GpsRecord) -> None:
        self.counts["gps_fixes"] += 1
        if r.status < 0 or not (math.isfinite(r.lat_deg) and math.isfinite(r.lon_deg)):
            self.counts["gps_no_fix"] += 1
            return
        self.gps.append(t=measurement_time(r.stamp_s, r.t_s), lat=r.lat_deg, lon=r.lon_deg)

    def _image(self, r: ImageRecord) -> ImageRecord | None:
        self.counts["images"] += 1
        t = measurement_time(r.stamp_s, r.t_s)
        if not self.sampler.keep(r.camera, t):
            return None
        if self.detecting:
            return r
        self.frames.append(
            t=t, t_receive=r.t_s, camera=r.camera, frame_index=r.frame_index,
            width=0, height=0, n_persons=0,
        )  # fmt: skip
        return None

    # -- after detection, in the same order ---------------------------------------------------
    def frame(self, frame: FrameBoxes, *, t_receive: float) -> None:
        """Take a detected frame (received at T_RECEIVE, on the bag's clock) into the frames
        and detections tables and the scan matcher."""
        n = len(frame.boxes_xyxy)
        self.frames.append(
            t=frame.t, t_receive=t_receive,
            camera=frame.camera, frame_index=frame.frame_index, width=frame.width,
            height=frame.height, n_persons=n,
        )  # fmt: skip
        if n:
            boxes = frame.boxes_xyxy
            self.detections.extend(
                t=frame.t, camera=frame.camera, frame_index=frame.frame_index,
                x1=boxes[:, 0], y1=boxes[:, 1], x2=boxes[:, 2], y2=boxes[:, 3],
                score=frame.scores,
            )  # fmt: skip
        if self.matcher is not None:
            self.matcher.frame(frame)

    def deliver(self, record: Record) -> None:
        """A record `route` passed on, other than a frame: a scan to the matcher, calibration
        to the scan stage (in order with the scans); anything else is left out."""
        if isinstance(record, PointCloudRecord) and self.matcher is not None:
            self.matcher.scan(record)
        elif isinstance(record, CALIBRATION) and self.stage is not None:
            self.stage.calibration(record)

    def finish(self) -> None:
        """The drive has ended: every scan still waiting for a frame goes to the stage."""
        if self.matcher is not None:
            self.matcher.finish()

    # -- serially -------------------------------------------------------------------------------
    def take(self, record: Record, boxes: FrameBoxer | None = None) -> None:
        """Route RECORD and see it through at once: a kept frame gets its BOXES (None: it is
        left out), anything else passed on is delivered."""
        item = self.route(record)
        if isinstance(item, ImageRecord):
            found = boxes(item) if boxes is not None else None
            if found is not None:
                self.frame(found, t_receive=item.t_s)
        elif item is not None:
            self.deliver(item)

    def run(self, records: Iterable[Record], boxes: FrameBoxer | None = None) -> None:
        """The whole drive in this thread: every record taken (see `take`), then `finish`."""
        for record in records:
            self.take(record, boxes)
        self.finish()

    # -- the tables ---------------------------------------------------------------------------
    def odometry_table(self) -> pa.Table:
        """The odometry table (csc.tables ODOMETRY); counts the stamps that went back."""
        raw = {name: self.odometry.numpy(name) for name in odometry.RAW_COLUMNS}
        gps = {name: self.gps.numpy(name) for name in odometry.GPS_COLUMNS}
        columns, back = odometry.odometry_columns(raw, gps, self.config.extract)
        if back:
            self.counts["odometry_out_of_order"] = back
        return pa.Table.from_pydict(columns, schema=SCHEMAS[ODOMETRY])

    def frames_table(self) -> pa.Table:
        """The kept frames (csc.tables FRAMES); without detection, no sizes or persons."""
        if self.detecting:
            return self.frames.table()
        missing = np.ones(self.frames.rows, dtype=bool)
        return self.frames.table(nulls={"width": missing, "height": missing, "n_persons": missing})

    def tables(self) -> dict[str, pa.Table]:
        """Every table of the drive, by file name (csc.tables)."""
        return {
            ODOMETRY: self.odometry_table(),
            FRAMES: self.frames_table(),
            DETECTIONS: self.detections.table(),
            SCANS: self.scans.table(),
        }

    def summary(self, skipped: Mapping[str, int]) -> dict[str, int]:
        """The manifest's `counts` of the drive (after `tables`), with SKIPPED all records
        left out."""
        counts = {
            "odometry": self.odometry.rows,
            "gps_fixes": self.counts["gps_fixes"],
            "gps_no_fix": self.counts["gps_no_fix"],
            "images": self.counts["images"],
            "frames": self.frames.rows,
            "persons": self.detections.rows,
            "scans": self.scans.rows,
            "points": int(self.scans.numpy("n_points").sum()),
            "skipped": sum(skipped.values()),
        }
        if self.counts["odometry_out_of_order"]:
            counts["odometry_out_of_order"] = self.counts["odometry_out_of_order"]
        return counts

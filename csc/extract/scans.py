"""The hook for the 3D-pedestrian stage: each lidar scan with the nearest frame's boxes.

The fusion stage (csc.extract.pedestrians.FusionStage) implements `ScanStage`; extraction
calls it in the same one pass over the bag: `calibration()` with every tf_static transform
and CameraInfo in bag order, then `scan()` once per lidar scan with, for each camera, the
detected frame nearest in time, then `finish()` to write its tables. Without a stage
extraction stores per-scan counts only (`scans.parquet`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from csc.bags.records import CameraInfoRecord, PointCloudRecord, TransformRecord
from csc.config import Config


def measurement_time(stamp_s: float, t_s: float) -> float:
    """The header stamp, or the receive time where the header was never filled in."""
    return stamp_s if stamp_s > 0 else t_s


@dataclass(frozen=True)
class FrameBoxes:
    """One detected frame: its person boxes in pixels of the original image."""

    camera: str
    t: float
    frame_index: int
    width: int
    height: int
    boxes_xyxy: npt.NDArray[np.float32] = field(repr=False)
    scores: npt.NDArray[np.float32] = field(repr=False)
    # the decoded frame (possibly at reduced size), for pictures such as the fusion overlay
    image: npt.NDArray[np.uint8] | None = field(default=None, repr=False, compare=False)


class ScanStage(Protocol):
    """Per-scan work done during extraction (the 3D-pedestrian stage)."""

    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        """Extrinsics (/tf_static) and intrinsics (CameraInfo), as they arrive."""

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        """One lidar scan, and per camera the detected frame nearest in time (if any)."""

    def finish(self, folder: Path) -> Mapping[str, int]:
        """Write the stage's tables into the drive's folder; their file names → rows."""


ScanStageFactory = Callable[[Config], ScanStage]


class ScanSink(Protocol):
    """What takes the paired scans: a ScanStage, or a queue to the thread running one."""

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        """One lidar scan, and per camera the detected frame nearest in time (if any)."""


@dataclass
class _Pending:
    scan: PointCloudRecord
    t: float
    best: dict[str, FrameBoxes]
    after: set[str] = field(default_factory=set)


class NearestFrames:
    """Pairs each scan with the nearest detected frame of every camera, in stream order.

    A scan is handed on once every camera has delivered a frame at or after it (later
    frames are only farther), or once the stream is `max_wait_s` past it (a camera
    that stopped), or at the end: memory stays bounded whatever the drive's length.
    """

    def __init__(
        self, cameras: Collection[str], stage: ScanSink, *, max_wait_s: float = 1.0
    ) -> None:
        self.cameras = set(cameras)
        self.stage = stage
        self.max_wait_s = max_wait_s
        self.last: dict[str, FrameBoxes] = {}
        self.pending: deque[_Pending] = deque()
        self.newest_t = -np.inf

    def frame(self, frame: FrameBoxes) -> None:
        """Take a detected frame, in stream order; pending scans it completes go to the stage."""
        self.last[frame.camera] = frame
        for p in self.pending:
            best = p.best.get(frame.camera)
            if best is None or abs(frame.t - p.t) < abs(best.t - p.t):
                p.best[frame.camera] = frame
            if frame.t >= p.t:
                p.after.add(frame.camera)
        self._advance(frame.t)

    def scan(self, scan: PointCloudRecord) -> None:
        """Take a lidar scan, in stream order; it waits for the nearest frame of every camera."""
        t = measurement_time(scan.stamp_s, scan.t_s)
        self.pending.append(_Pending(scan, t, dict(self.last)))
        self._advance(t)

    def finish(self) -> None:
        """Hand every scan still pending to the stage (the stream has ended)."""
        while self.pending:
            self._emit()

    def _advance(self, t: float) -> None:
        self.newest_t = max(self.newest_t, t)
        while self.pending and (
            self.pending[0].after >= self.cameras
            or self.newest_t - self.pending[0].t > self.max_wait_s
        ):
            self._emit()

    def _emit(self) -> None:
        p = self.pending.popleft()
        self.stage.scan(p.scan, p.best)

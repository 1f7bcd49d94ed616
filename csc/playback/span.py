"""The drive's bag read again, over one span only: the front camera's frames, the lidar
scans that the 3D matches came from, and the calibration to project them.

Spans are in receive time (the bag's own clock, what its index is sorted by); the tables'
`t` is the measurement time, so frames and scans are recognised by their measurement time
(`csc.extract.scans.measurement_time`, the same as extraction's). The calibration
(`/tf_static`, CameraInfo; collected by csc.fusion.calibration) usually lies before the
span: a first, short pass from the bag's start reads until it is complete.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.bags import open_drive
from csc.bags.drive import Drive
from csc.bags.records import (
    CameraInfoRecord,
    ImageRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.config import Config
from csc.extract.scans import measurement_time
from csc.fusion import CameraModel, Extrinsics
from csc.fusion.calibration import Calibration

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]


@dataclass
class ViewCalibration:
    """The calibration seen so far for one camera's view: the bag's transforms and camera
    models (csc.fusion Calibration, with its CameraInfo checks) and the lidar's frame."""

    camera: str
    optical: bool = True
    lidar_frame: str = ""
    seen: Calibration = field(init=False)

    def __post_init__(self) -> None:
        self.seen = Calibration(camera_frame_optical=self.optical)

    @property
    def model(self) -> CameraModel | None:
        """The camera's model, None until a usable CameraInfo arrives."""
        return self.seen.camera(self.camera)

    def add(self, record: Record) -> None:
        """Take what a record tells of the calibration (other records are ignored)."""
        if isinstance(record, TransformRecord):
            self.seen.add_transform(record)
        elif isinstance(record, CameraInfoRecord) and record.camera == self.camera:
            problem = self.seen.add_camera_info(record)
            if problem is not None:
                log.info("camera %s: %s", self.camera, problem)
        elif isinstance(record, PointCloudRecord) and not self.lidar_frame:
            self.lidar_frame = record.frame_id

    def extrinsics(self, lidar_frame: str | None = None) -> Extrinsics | None:
        """Lidar -> base_link and -> the camera, or None while the tf chain is incomplete."""
        return self.seen.extrinsics(lidar_frame or self.lidar_frame, self.camera)

    def lidar_to_base(self, lidar_frame: str | None = None) -> F64 | None:
        """The lidar's pose in base_link (4x4), or None while it is unknown."""
        return self.seen.lidar_to_base(lidar_frame or self.lidar_frame)

    def complete(self, *, camera: bool = True) -> bool:
        """Whether the lidar's pose (and with CAMERA the camera's model and pose) is known."""
        if camera:
            return self.model is not None and self.extrinsics() is not None
        return self.lidar_to_base() is not None


def read_calibration(
    bag: Path,
    config: Config,
    calibration: ViewCalibration,
    *,
    until_s: float | None,
    camera: bool = True,
) -> ViewCalibration:
    """Fill CALIBRATION from the bag's start until it is complete (see
    `ViewCalibration.complete`), or until receive time UNTIL_S (None: the bag's end)."""
    with open_drive(bag, config, required=()) as drive:
        for record in drive.records(end_s=until_s):
            calibration.add(record)
            if calibration.complete(camera=camera):
                break
    return calibration


def span_records(
    drive: Drive, camera: str, start_s: float, end_s: float
) -> Iterator[tuple[int | None, Record]]:
    """The drive's records received between START_S and END_S, in bag order, each with its
    frame key where it is a frame of CAMERA (`frame_key`), else None."""
    by_index = any(c.camera == camera and c.kind == "video" for c in drive.plan.cameras)
    for record in drive.records(start_s=start_s, end_s=end_s):
        key = None
        if isinstance(record, ImageRecord) and record.camera == camera:
            key = record.frame_index if by_index else time_key(record_time(record))
        yield key, record


def frame_keys(frames: pd.DataFrame, drive: Drive, camera: str) -> list[int]:
    """The key of each of the table's FRAMES as `span_records` gives it: the video frame
    number for a camera recorded to a video (its frame times depend on where the read
    starts), else the measurement time."""
    if any(c.camera == camera and c.kind == "video" for c in drive.plan.cameras):
        return [int(i) for i in frames["frame_index"].to_numpy()]
    return [time_key(float(t)) for t in frames["t"].to_numpy(np.float64)]


def time_key(t_s: float) -> int:
    """A measurement time as a dictionary key (microseconds): tables and records agree."""
    return round(t_s * 1e6)


def record_time(record: Record) -> float:
    """A record's measurement time, as the tables give it."""
    return measurement_time(record.stamp_s, record.t_s)

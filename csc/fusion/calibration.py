"""A bag's calibration as it arrives: `/tf_static` transforms and each camera's CameraInfo.

Extraction's fusion stage and playback both collect it here, with one set of checks: a
camera keeps its first usable CameraInfo, and an unusable one (a focal length not > 0, a
matrix that is not finite, a distortion model or image size csc cannot project with) is
refused with a one-line reason. Extrinsics follow from the transforms on demand, cached
until a new transform may change them.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from csc.errors import CscError
from csc.fusion.camera import CameraModel, camera_from_info
from csc.fusion.extrinsics import Extrinsics, sensor_extrinsics, transform_between

if TYPE_CHECKING:  # csc.bags imports rosbags and cv2 at package import
    from csc.bags.records import CameraInfoRecord, TransformRecord

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
BASE_FRAME = "base_link"


def camera_model(info: CameraInfoRecord) -> CameraModel | str:
    """A CameraInfo's camera model, or why it cannot be used, in one line
    (`unusable CameraInfo (...)`)."""
    k = np.asarray(info.k, dtype=np.float64)
    if not (np.isfinite(k).all() and k[0, 0] > 0 and k[1, 1] > 0):
        return "unusable CameraInfo (focal length not > 0)"
    try:
        return camera_from_info(info)
    except CscError as err:
        return f"unusable CameraInfo ({err})"


class Calibration:
    """The transforms and camera models seen so far, and the extrinsics they give.

    `camera_frame_optical`: whether a camera's CameraInfo frame is its optical frame (as
    `[fusion] camera_frame_optical`).
    """

    def __init__(self, *, camera_frame_optical: bool = True) -> None:
        self.optical = camera_frame_optical
        self.transforms: dict[tuple[str, str], TransformRecord] = {}
        self.cameras: dict[str, CameraModel] = {}
        self.camera_frames: dict[str, str] = {}
        self._extrinsics: dict[tuple[str, str], Extrinsics | None] = {}
        self._poses: dict[str, F64 | None] = {}

    def add_transform(self, record: TransformRecord) -> None:
        """Keep a transform; it replaces any earlier one between the same frames."""
        self.transforms[(record.parent, record.child)] = record
        self._extrinsics.clear()  # a new transform may complete or change a chain
        self._poses.clear()

    def add_camera_info(self, record: CameraInfoRecord) -> str | None:
        """Keep a camera's first usable CameraInfo; why one is refused (see `camera_model`),
        None if it is kept or the camera already has one."""
        if record.camera in self.cameras:
            return None
        model = camera_model(record)
        if isinstance(model, str):
            return model
        self.cameras[record.camera] = model
        self.camera_frames[record.camera] = record.frame_id
        return None

    def camera(self, name: str) -> CameraModel | None:
        """Camera NAME's model, None until a usable CameraInfo arrives."""
        return self.cameras.get(name)

    def extrinsics(self, lidar_frame: str, camera: str) -> Extrinsics | None:
        """Lidar -> base_link and -> CAMERA (optical), None while the tf chain or the
        camera's frame is unknown."""
        if not lidar_frame or camera not in self.camera_frames:
            return None
        key = (lidar_frame, camera)
        if key not in self._extrinsics:
            try:
                self._extrinsics[key] = sensor_extrinsics(
                    self.transforms.values(),
                    lidar_frame=lidar_frame,
                    camera_frame=self.camera_frames[camera],
                    camera_frame_optical=self.optical,
                )
            except CscError as err:
                log.info("no extrinsics %s -> %s: %s", lidar_frame, camera, err)
                self._extrinsics[key] = None
        return self._extrinsics[key]

    def lidar_to_base(self, lidar_frame: str) -> F64 | None:
        """The lidar's pose in base_link (4x4), None while it is unknown."""
        if not lidar_frame:
            return None
        if lidar_frame not in self._poses:
            try:
                pose: F64 | None = transform_between(
                    self.transforms.values(), source=lidar_frame, target=BASE_FRAME
                )
            except CscError:
                pose = None
            self._poses[lidar_frame] = pose
        return self._poses[lidar_frame]

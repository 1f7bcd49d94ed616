"""Time-stamped records that the bag readers yield, already converted to numpy.

These types import no bag library, so every later stage can use them. Times are float64
seconds: `t_s` is the bag's receive time of the message, `stamp_s` the time the sensor
measured it (the message header, or for USyd videos the corrected camera clock).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Protocol

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


class Role(StrEnum):
    """What a topic is used for; `open_drive(required=...)` names the roles a drive must have."""

    ODOMETRY = "odometry"
    GPS = "gps"
    LIDAR = "lidar"
    TF_STATIC = "tf_static"
    IMAGE = "image"


@dataclass(frozen=True, slots=True)
class OdometryRecord:
    """nav_msgs/Odometry or geometry_msgs/TwistStamped: velocity in the child frame.

    `position_m` and `orientation_xyzw` are NaN for TwistStamped, which carries no pose.
    """

    t_s: float
    stamp_s: float
    topic: str
    frame_id: str
    child_frame_id: str
    position_m: F64
    orientation_xyzw: F64
    linear_mps: F64
    angular_radps: F64

    @property
    def speed_mps(self) -> float:
        """Forward speed: `twist.twist.linear.x`, as the USyd car reports it."""
        return float(self.linear_mps[0])

    @property
    def yaw_rate_radps(self) -> float:
        """Yaw rate (rad/s, counter-clockwise positive): `twist.twist.angular.z`."""
        return float(self.angular_radps[2])


@dataclass(frozen=True, slots=True)
class GpsRecord:
    """sensor_msgs/NavSatFix. `status` < 0 means no fix."""

    t_s: float
    stamp_s: float
    topic: str
    frame_id: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    status: int
    position_covariance: F64


@dataclass(frozen=True, slots=True)
class TransformRecord:
    """One transform of a tf2_msgs/TFMessage: pose of `child` in `parent`."""

    t_s: float
    stamp_s: float
    topic: str
    parent: str
    child: str
    translation_m: F64
    rotation_xyzw: F64

    def matrix(self) -> F64:
        """The 4×4 homogeneous matrix mapping child coordinates into the parent frame."""
        x, y, z, w = self.rotation_xyzw
        rot = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        out = np.eye(4)
        out[:3, :3] = rot
        out[:3, 3] = self.translation_m
        return out


@dataclass(frozen=True, slots=True)
class CameraInfoRecord:
    """sensor_msgs/CameraInfo: intrinsics and the distortion model (`equidistant` is fisheye)."""

    t_s: float
    stamp_s: float
    topic: str
    camera: str
    frame_id: str
    width: int
    height: int
    distortion_model: str
    d: F64
    k: F64
    r: F64
    p: F64


class ImagePayload(Protocol):
    """Encoded or raw image data; decoding is deferred so callers decode only what they use."""

    def decode(self, reduce: int = 1) -> npt.NDArray[np.uint8]:
        """BGR uint8 array (H/reduce, W/reduce, 3); raises FrameDecodeError."""
        ...


@dataclass(frozen=True, slots=True)
class ImageRecord:
    """One camera frame: CompressedImage, raw Image, or a frame of a USyd video.

    `frame_index` is the frame's index in its camera's stream (the video frame number for
    the USyd layout, the message count on the topic otherwise).
    """

    t_s: float
    stamp_s: float
    topic: str
    camera: str
    frame_id: str
    frame_index: int
    payload: ImagePayload = field(repr=False)

    def decode(self, reduce: int = 1) -> npt.NDArray[np.uint8]:
        """Decode to BGR, optionally reduced by 2, 4 or 8 in each dimension."""
        return self.payload.decode(reduce)


@dataclass(frozen=True, slots=True)
class PointCloudRecord:
    """sensor_msgs/PointCloud2 as a structured array over the message's own buffer.

    `points` has one named field per PointCloud2 field (x, y, z, intensity, ring, time
    for the Velodyne); it is a zero-copy view unless the rows were padded.
    """

    t_s: float
    stamp_s: float
    topic: str
    frame_id: str
    points: npt.NDArray[np.void] = field(repr=False)

    def xyz(self) -> npt.NDArray[np.float32]:
        """An (N, 3) float32 copy of the coordinates."""
        pts = self.points
        return np.stack([pts["x"], pts["y"], pts["z"]], axis=1).astype(np.float32, copy=False)


Record = (
    OdometryRecord | GpsRecord | TransformRecord | CameraInfoRecord | ImageRecord | PointCloudRecord
)

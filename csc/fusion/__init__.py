"""3D pedestrians from lidar-camera fusion (pure computation: arrays in, arrays out).

ground (self-returns, local ground) -> clusters (ground-plane connected components) ->
hulls -> camera (projection to an XYZUV cloud) -> classify (classifyPolygons, in-bounds
check) -> scan (one scan end to end); calibration collects the extrinsics and camera models
from a bag's records. The sanity check over all matches is csc.sanity.
`overlay` draws the result on a camera frame (it imports cv2; nothing else here does).
"""

from csc.fusion.calibration import Calibration
from csc.fusion.camera import CameraModel, CameraModelError, Projection, camera_from_info
from csc.fusion.classify import Matches, MatchMode
from csc.fusion.extrinsics import (
    BODY_TO_OPTICAL,
    Extrinsics,
    TransformChainError,
    sensor_extrinsics,
    transform_between,
)
from csc.fusion.scan import (
    PEDESTRIAN_COLUMNS,
    Objects,
    PointLabel,
    ScanFusion,
    detect_objects,
    fuse_camera,
    pedestrian_columns,
)

__all__ = [
    "BODY_TO_OPTICAL",
    "PEDESTRIAN_COLUMNS",
    "Calibration",
    "CameraModel",
    "CameraModelError",
    "Extrinsics",
    "MatchMode",
    "Matches",
    "Objects",
    "PointLabel",
    "Projection",
    "ScanFusion",
    "TransformChainError",
    "camera_from_info",
    "detect_objects",
    "fuse_camera",
    "pedestrian_columns",
    "sensor_extrinsics",
    "transform_between",
]

"""3D pedestrians from lidar-camera fusion (pure computation: arrays in, arrays out).

ground (self-returns, local ground) -> clusters (ground-plane connected components) ->
hulls -> camera (projection to an XYZUV cloud) -> classify (classifyPolygons, in-bounds
check) -> scan (one scan end to end) -> sanity (box height vs range over all matches).
`overlay` draws the result on a camera frame (it imports cv2; nothing else here does).
"""

from csc.fusion.camera import CameraModel, CameraModelError, Projection, camera_from_info
from csc.fusion.classify import Matches, MatchMode
from csc.fusion.extrinsics import (
    BODY_TO_OPTICAL,
    Extrinsics,
    TransformChainError,
    sensor_extrinsics,
    transform_between,
)
from csc.fusion.sanity import SanityError, SanityFit, apply_sanity, fit_sanity
from csc.fusion.scan import (
    PEDESTRIAN_COLUMNS,
    Objects,
    PointLabel,
    ScanFusion,
    detect_objects,
    fuse_camera,
    fuse_scan,
    pedestrian_rows,
)

__all__ = [
    "BODY_TO_OPTICAL",
    "PEDESTRIAN_COLUMNS",
    "CameraModel",
    "CameraModelError",
    "Extrinsics",
    "MatchMode",
    "Matches",
    "Objects",
    "PointLabel",
    "Projection",
    "SanityError",
    "SanityFit",
    "ScanFusion",
    "TransformChainError",
    "apply_sanity",
    "camera_from_info",
    "detect_objects",
    "fit_sanity",
    "fuse_camera",
    "fuse_scan",
    "pedestrian_rows",
    "sensor_extrinsics",
    "transform_between",
]

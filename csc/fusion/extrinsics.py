"""Sensor extrinsics from `/tf_static`: chains of transforms between named frames.

Conventions: a `TransformRecord` is the pose of `child` in `parent`, so its `matrix()`
maps child coordinates into the parent frame. `transform_between(..., source, target)`
returns the 4x4 matrix that maps `source` coordinates into `target`, walking the tf tree
through any frames in between (lidar -> base_link -> camera, or directly).

ROS camera optical frames are z forward, x right, y down (REP 103). The USyd bags give
each camera's frame (`gmsl_centre_link`, ...) as an optical frame: the dataset's own
projection code applies K directly to the points the inverse tf maps into it. Where a bag
gives the camera as a body frame (x forward, y left, z up), `BODY_TO_OPTICAL` is applied
after the chain (`camera_frame_optical = false` in the config).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from csc.errors import BagError

if TYPE_CHECKING:  # csc.bags imports rosbags and cv2 at package import
    from csc.bags.records import TransformRecord

F64 = npt.NDArray[np.float64]

BODY_TO_OPTICAL: F64 = np.array(
    [
        [0.0, -1.0, 0.0, 0.0],  # x_optical (right) = -y_body (left)
        [0.0, 0.0, -1.0, 0.0],  # y_optical (down) = -z_body (up)
        [1.0, 0.0, 0.0, 0.0],  # z_optical (forward) = x_body (forward)
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""Maps body-frame coordinates (x forward, y left, z up) into the optical frame of the
same origin; the tf quaternion of optical in body is (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5)."""


class TransformChainError(BagError):
    """`/tf_static` has no chain of transforms between two frames."""


def _frame(name: str) -> str:
    return name.lstrip("/")


def transform_between(transforms: Iterable[TransformRecord], *, source: str, target: str) -> F64:
    """The 4x4 matrix mapping `source` coordinates into `target` (breadth-first over tf)."""
    edges: dict[str, dict[str, F64]] = {}
    for tf in transforms:  # a later transform of the same pair replaces an earlier one
        parent, child = _frame(tf.parent), _frame(tf.child)
        child_to_parent = tf.matrix()
        edges.setdefault(child, {})[parent] = child_to_parent
        edges.setdefault(parent, {})[child] = np.asarray(
            np.linalg.inv(child_to_parent), dtype=np.float64
        )
    source, target = _frame(source), _frame(target)
    if source == target:
        return np.eye(4)
    found: dict[str, F64] = {source: np.eye(4)}
    queue = deque([source])
    while queue:
        frame = queue.popleft()
        for nxt, step in edges.get(frame, {}).items():
            if nxt not in found:
                found[nxt] = np.asarray(step @ found[frame], dtype=np.float64)
                if nxt == target:
                    return found[nxt]
                queue.append(nxt)
    frames = ", ".join(sorted(edges)) or "none"
    raise TransformChainError(
        f"/tf_static has no chain of transforms from {source!r} to {target!r}; its frames: {frames}"
    )


@dataclass(frozen=True, slots=True, eq=False)
class Extrinsics:
    """Where the lidar is: in base_link and in one camera's optical frame."""

    lidar_to_base: F64
    lidar_to_camera: F64

    @property
    def base_to_camera(self) -> F64:
        """The 4x4 matrix mapping base_link coordinates into the camera's optical frame."""
        return self.lidar_to_camera @ np.linalg.inv(self.lidar_to_base)


def sensor_extrinsics(
    transforms: Iterable[TransformRecord],
    *,
    lidar_frame: str,
    camera_frame: str,
    base_frame: str = "base_link",
    camera_frame_optical: bool = True,
) -> Extrinsics:
    """Lidar -> base_link and lidar -> camera (optical) from one bag's `/tf_static`."""
    tfs = list(transforms)
    lidar_to_base = transform_between(tfs, source=lidar_frame, target=base_frame)
    lidar_to_camera = transform_between(tfs, source=lidar_frame, target=camera_frame)
    if not camera_frame_optical:
        lidar_to_camera = BODY_TO_OPTICAL @ lidar_to_camera
    return Extrinsics(lidar_to_base=lidar_to_base, lidar_to_camera=lidar_to_camera)


def apply(matrix: F64, points: npt.ArrayLike) -> F64:
    """Apply a 4x4 homogeneous transform to (N, 3) points.

    The result is the transpose of a C-ordered (3, N) array: its columns x, y, z are
    contiguous, which is what the per-coordinate arithmetic downstream wants.
    """
    pts = np.asarray(points).reshape(-1, 3)
    rot = matrix[:3, :3].astype(pts.dtype) if pts.dtype == np.float32 else matrix[:3, :3]
    cols = (rot @ pts.T).astype(np.float64, copy=False) + matrix[:3, 3:4]
    return np.asarray(cols.T)

"""The synthetic car's sensors: where they sit (/tf_static) and the front camera's fisheye model.

The camera model is OpenCV's fisheye (`equidistant` in CameraInfo): a point (X, Y, Z) of the
optical frame at angle θ = atan(r/Z) from the axis lands at radius
θd = θ(1 + k1θ² + k2θ⁴ + k3θ⁶ + k4θ⁸) on the normalised image plane. `project` is the same
formula as `cv2.fisheye.projectPoints`, so boxes drawn here match what csc computes later.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]

BASE_FRAME = "base_link"
LIDAR_FRAME = "velodyne_front_link"
CAMERA_FRAME = "gmsl_centre_link"
# The optical frame (x right, y down, z forward) in base_link, before the camera's pitch:
# columns are the optical axes in base_link coordinates.
OPTICAL_IN_BASE = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@dataclass(frozen=True)
class FisheyeCamera:
    """Intrinsics of an equidistant (OpenCV fisheye) camera."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    d: tuple[float, float, float, float]

    def k_matrix(self) -> F64:
        """The 3x3 camera matrix K (pixels), as CameraInfo's `k` holds it."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, pts: npt.ArrayLike) -> F64:
        """(N, 3) optical-frame points with Z > 0 → (N, 2) pixels, as cv2.fisheye does."""
        p = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
        a, b = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
        r = np.hypot(a, b)
        theta = np.arctan(r)
        t2 = theta * theta
        k1, k2, k3, k4 = self.d
        theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
        scale = np.where(r > 1e-8, theta_d / np.maximum(r, 1e-8), 1.0)
        return np.stack([self.fx * a * scale + self.cx, self.fy * b * scale + self.cy], axis=1)

    def unproject(self, uv: npt.ArrayLike) -> F64:
        """(N, 2) pixels → (N, 3) unit rays in the optical frame (Newton on θd(θ))."""
        q = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        xd = (q[:, 0] - self.cx) / self.fx
        yd = (q[:, 1] - self.cy) / self.fy
        theta_d = np.hypot(xd, yd)
        k1, k2, k3, k4 = self.d
        theta = theta_d.copy()
        for _ in range(8):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            theta = theta - f / df
        sin_t = np.sin(theta)
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(theta_d > 1e-12, xd / theta_d, 0.0)
            uy = np.where(theta_d > 1e-12, yd / theta_d, 0.0)
        return np.stack([ux * sin_t, uy * sin_t, np.cos(theta)], axis=1)


def default_camera(width: int = 960, height: int = 604) -> FisheyeCamera:
    """A front camera like the USyd car's (≈120° horizontal field), at `width` × `height`."""
    f = 470.0 * width / 960
    return FisheyeCamera(
        width=width,
        height=height,
        fx=f,
        fy=f,
        cx=width / 2,
        cy=height / 2,
        d=(-0.02, 0.004, -0.001, 0.0),
    )


@dataclass(frozen=True)
class Extrinsic:
    """Pose of a sensor frame in base_link: p_base = rotation @ p_sensor + translation."""

    child: str
    translation_m: tuple[float, float, float]
    rotation: F64 = field(repr=False)

    def quaternion_xyzw(self) -> F64:
        """The rotation as a quaternion (x, y, z, w), as tf messages carry it."""
        return np.asarray(Rotation.from_matrix(self.rotation).as_quat(), dtype=np.float64)

    def matrix(self) -> F64:
        """The 4x4 homogeneous transform from the sensor frame into base_link."""
        out = np.eye(4)
        out[:3, :3] = self.rotation
        out[:3, 3] = self.translation_m
        return out


def _rpy(roll_deg: float, pitch_deg: float, yaw_deg: float) -> F64:
    rot = Rotation.from_euler("xyz", [roll_deg, pitch_deg, yaw_deg], degrees=True)
    return np.asarray(rot.as_matrix(), dtype=np.float64)


@dataclass(frozen=True)
class Rig:
    """The sensors: extrinsics of the lidar and the front camera, the camera's intrinsics."""

    camera: FisheyeCamera
    lidar: Extrinsic
    front: Extrinsic

    @property
    def camera_origin_m(self) -> F64:
        """The camera's position in base_link (m)."""
        return np.asarray(self.front.translation_m, dtype=np.float64)

    @property
    def lidar_origin_m(self) -> F64:
        """The lidar's position in base_link (m)."""
        return np.asarray(self.lidar.translation_m, dtype=np.float64)

    def base_to_optical(self, pts_base: npt.ArrayLike) -> F64:
        """(N, 3) base_link points → the camera's optical frame."""
        p = np.asarray(pts_base, dtype=np.float64).reshape(-1, 3) - self.camera_origin_m
        return np.asarray(p @ self.front.rotation, dtype=np.float64)


def default_rig(width: int = 960, height: int = 604) -> Rig:
    """Lidar at about (1.2, 0, 1.37) pitched 1.5° down, camera at (1.75, 0, 1.45) pitched 4°."""
    return Rig(
        camera=default_camera(width, height),
        lidar=Extrinsic(LIDAR_FRAME, (1.2, 0.0, 1.37), _rpy(0.3, 1.5, 0.2)),
        front=Extrinsic(CAMERA_FRAME, (1.75, 0.0, 1.45), _rpy(0.0, 4.0, 0.0) @ OPTICAL_IN_BASE),
    )

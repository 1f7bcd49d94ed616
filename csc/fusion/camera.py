"""Calibrated camera models and the projection of lidar points to pixels (an XYZUV cloud).

Two models, as in OpenCV and ROS CameraInfo, vectorised in numpy and checked against
`cv2.projectPoints` and `cv2.fisheye.projectPoints` by the tests:

* `plumb_bob` / `rational_polynomial` (pinhole): D = (k1, k2, p1, p2[, k3[, k4, k5, k6]]),
  radial (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶) plus tangential terms.
* `equidistant` (fisheye): D = (k1, k2, k3, k4), θ = atan(r),
  θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), the point is drawn at radius θd.

Pixels are those of the image of `width` x `height` (u right, v down, pixel centres at
integers). A point is projected only where the model is valid: in front of the camera
(depth > min_depth_m) and inside the model's monotonic domain (beyond the first maximum of
the distortion curve, polynomial models fold back into the image and would put points
behind the lens's field of view on the picture).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from csc.errors import BagError
from csc.fusion.extrinsics import apply

if TYPE_CHECKING:  # csc.bags imports rosbags and cv2 at package import
    from csc.bags.records import CameraInfoRecord

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bool = npt.NDArray[np.bool_]


class CameraModelError(BagError):
    """A CameraInfo's distortion model or coefficients cannot be used."""


class DistortionModel(StrEnum):
    """CameraInfo `distortion_model` names csc can project with."""

    PLUMB_BOB = "plumb_bob"
    RATIONAL_POLYNOMIAL = "rational_polynomial"
    EQUIDISTANT = "equidistant"


def _pinhole_radial(r2: F64, d: F64) -> F64:
    k1, k2, _, _, k3, k4, k5, k6 = d
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    return np.asarray(num / den, dtype=np.float64)


def _fisheye_theta_d(theta: F64, d: F64) -> F64:
    t2 = theta * theta
    return np.asarray(theta * (1 + t2 * (d[0] + t2 * (d[1] + t2 * (d[2] + t2 * d[3])))))


def _monotonic_limit(curve: F64, grid: F64) -> float:
    """The first grid value where `curve` stops increasing (inf where it never does)."""
    falling = np.flatnonzero(np.diff(curve) <= 0)
    return float(grid[falling[0]]) if falling.size else float("inf")


@dataclass(frozen=True, slots=True, eq=False)
class CameraModel:
    """One camera's intrinsics: K (3x3), distortion D, image size, and the model's domain.

    `limit` is computed: the largest normalised radius r = |(x, y)| / z (pinhole) or
    incidence angle θ in radians (fisheye) that the model projects.
    """

    model: DistortionModel
    k: F64
    d: F64
    width: int
    height: int
    limit: float = field(init=False)

    def __post_init__(self) -> None:
        n = 8 if self.model is not DistortionModel.EQUIDISTANT else 4
        d = np.asarray(self.d, dtype=np.float64).reshape(-1)
        if d.size > n and np.any(d[n:] != 0):
            raise CameraModelError(
                f"{self.model} camera: {d.size} distortion coefficients, csc uses {n} "
                f"(thin-prism and tilt terms are not supported): {d.tolist()}"
            )
        d = np.pad(d[:n], (0, n - min(d.size, n)))
        object.__setattr__(self, "d", d)
        object.__setattr__(self, "k", np.asarray(self.k, dtype=np.float64).reshape(3, 3))
        if self.model is DistortionModel.EQUIDISTANT:
            grid = np.linspace(0.0, np.pi / 2, 4001)
            limit = min(_monotonic_limit(_fisheye_theta_d(grid, d), grid), np.pi / 2)
        else:
            grid = np.linspace(0.0, 20.0, 20001)
            limit = _monotonic_limit(grid * _pinhole_radial(grid * grid, d), grid)
        object.__setattr__(self, "limit", limit)

    def project(self, points_cam: npt.ArrayLike, *, min_depth_m: float = 1e-6) -> tuple[F64, Bool]:
        """Pixels (N, 2) of camera-frame points and where the model is valid for them.

        uv is NaN where not valid (behind the camera, or outside the model's domain).
        """
        pts = np.asarray(points_cam, dtype=np.float64).reshape(-1, 3)
        x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
        front = z > min_depth_m
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return self._project(x, y, z, front)

    def _project(self, x: F64, y: F64, z: F64, front: Bool) -> tuple[F64, Bool]:
        a = x / z
        b = y / z
        r2 = a * a + b * b
        if self.model is DistortionModel.EQUIDISTANT:
            r = np.sqrt(r2)
            theta = np.arctan(r)
            valid = front & (theta < self.limit)
            scale = np.where(r > 1e-12, _fisheye_theta_d(theta, self.d) / r, 1.0)
            xd, yd = a * scale, b * scale
        else:
            valid = front & (r2 < self.limit**2)
            radial = _pinhole_radial(r2, self.d)
            p1, p2 = self.d[2], self.d[3]
            xd = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
            yd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
        k = self.k
        uv = np.column_stack([k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]])
        uv[~valid] = np.nan
        return uv, valid

    def in_image(self, uv: F64) -> Bool:
        """Pixels inside the image: 0 <= u < width and 0 <= v < height (NaN: outside)."""
        u, v = uv[:, 0], uv[:, 1]
        with np.errstate(invalid="ignore"):
            return np.asarray((u >= 0) & (u < self.width) & (v >= 0) & (v < self.height))


def camera_from_info(info: CameraInfoRecord) -> CameraModel:
    """The camera model of a CameraInfo (`plumb_bob`, `rational_polynomial`, `equidistant`)."""
    name = info.distortion_model.strip().lower()
    d = np.asarray(info.d, dtype=np.float64).reshape(-1)
    if name in ("", "none") and not np.any(d):
        name = DistortionModel.PLUMB_BOB
    if name == "fisheye":  # the name some drivers use for OpenCV's equidistant model
        name = DistortionModel.EQUIDISTANT
    try:
        model = DistortionModel(name)
    except ValueError:
        known = ", ".join(m.value for m in DistortionModel)
        raise CameraModelError(
            f"{info.topic}: CameraInfo distortion model {info.distortion_model!r} is not "
            f"supported; csc projects with {known}"
        ) from None
    if info.width <= 0 or info.height <= 0:
        raise CameraModelError(f"{info.topic}: CameraInfo image size {info.width}x{info.height}")
    return CameraModel(model=model, k=info.k, d=d, width=int(info.width), height=int(info.height))


@dataclass(frozen=True, slots=True, eq=False)
class Projection:
    """The points that land in the image: their input indices, pixels and camera depth."""

    index: I64
    uv: F64
    depth_m: F64

    def xyzuv(self, points: npt.ArrayLike) -> F64:
        """The XYZUV cloud: (P, 5) rows of the projected points' xyz (any frame) and u, v."""
        xyz = np.asarray(points, dtype=np.float64)[self.index]
        return np.column_stack([xyz, self.uv])


def project_points(
    points: npt.ArrayLike, *, camera: CameraModel, to_camera: F64, min_depth_m: float = 0.2
) -> Projection:
    """Project (N, 3) points through `to_camera` (4x4 into the optical frame) and `camera`.

    Points behind the camera, outside the model's domain or outside the image are dropped.
    """
    cam = apply(to_camera, points)
    uv, valid = camera.project(cam, min_depth_m=min_depth_m)
    keep = np.flatnonzero(valid & camera.in_image(uv))
    return Projection(index=keep.astype(np.int64), uv=uv[keep], depth_m=cam[keep, 2])

"""A known scene seen by a simulated VLP-16: the ground truth of the fusion tests and bench.

Shapes are given in base_link (x forward, y left, z up); `scan` casts the lidar's rays
(16 rings from -15 to +15 degrees, 1800 azimuths) against them, all rays at once, and
returns the nearest hit of each ray in the lidar frame with the id of the shape it hit.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

GROUND_ID = -1
"""Shape id of the ground in `LidarScan.shape_id`; cylinders are 0.., walls follow them."""
BODY_ID = -2
"""Shape id of the vehicle's own body (self-returns)."""


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical cylinder: a person (r about 0.25 m, 1.7 m tall) or a pole."""

    x_m: float
    y_m: float
    radius_m: float
    z0_m: float
    z1_m: float


@dataclass(frozen=True, slots=True)
class Wall:
    """A vertical rectangle standing on the segment (x0, y0)-(x1, y1)."""

    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float
    z0_m: float
    z1_m: float


@dataclass(frozen=True, slots=True)
class Ground:
    """The plane z = z0 + slope_x * x + slope_y * y."""

    z0_m: float = 0.0
    slope_x: float = 0.0
    slope_y: float = 0.0

    def z_at(self, x_m: F64, y_m: F64) -> F64:
        """The ground's height (m) under each point (X_M, Y_M) of base_link."""
        return self.z0_m + self.slope_x * x_m + self.slope_y * y_m


@dataclass(frozen=True, slots=True)
class Scene:
    """Ground, cylinders, walls and the vehicle's body box (min xyz, max xyz) in base_link."""

    ground: Ground = field(default_factory=Ground)
    cylinders: tuple[Cylinder, ...] = ()
    walls: tuple[Wall, ...] = ()
    body_min_m: tuple[float, float, float] = (-0.5, -0.7, 0.0)
    body_max_m: tuple[float, float, float] = (2.6, 0.7, 1.45)


@dataclass(frozen=True, slots=True)
class LidarScan:
    """One simulated sweep: points in the lidar frame and the shape each came from."""

    xyz_lidar: npt.NDArray[np.float32]
    shape_id: I64


def velodyne_directions(rings: int = 16, azimuths: int = 1800) -> F64:
    """Unit ray directions in the lidar frame, azimuth-major like the VLP-16's firing order."""
    azimuth = np.linspace(0.0, 2 * np.pi, azimuths, endpoint=False)[:, None]
    elevation = np.deg2rad(np.linspace(-15.0, 15.0, rings))[None, :]
    dirs = np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.broadcast_to(np.sin(elevation), (azimuths, rings)),
        ],
        axis=-1,
    )
    return dirs.reshape(-1, 3)


def _hit_ground(origin: F64, dirs: F64, ground: Ground) -> F64:
    normal = np.array([ground.slope_x, ground.slope_y, -1.0])
    denom = dirs @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(origin @ normal + ground.z0_m) / denom
    return np.where(t > 0, t, np.inf)


def _hit_cylinders(origin: F64, dirs: F64, cylinders: tuple[Cylinder, ...]) -> F64:
    """(rays, cylinders) distance to each cylinder's outside, inf where missed."""
    if not cylinders:
        return np.empty((len(dirs), 0))
    c = np.array([[cy.x_m, cy.y_m, cy.radius_m, cy.z0_m, cy.z1_m] for cy in cylinders])
    ox, oy = origin[0] - c[:, 0], origin[1] - c[:, 1]
    dx, dy = dirs[:, :1], dirs[:, 1:2]
    a = dx * dx + dy * dy
    b = 2 * (dx * ox + dy * oy)
    cc = ox * ox + oy * oy - c[:, 2] ** 2
    disc = b * b - 4 * a * cc
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / (2 * a)
    z = origin[2] + t * dirs[:, 2:3]
    ok = (disc >= 0) & (t > 0) & (z >= c[:, 3]) & (z <= c[:, 4])
    return np.where(ok, t, np.inf)


def _hit_walls(origin: F64, dirs: F64, walls: tuple[Wall, ...]) -> F64:
    if not walls:
        return np.empty((len(dirs), 0))
    w = np.array([[v.x0_m, v.y0_m, v.x1_m, v.y1_m, v.z0_m, v.z1_m] for v in walls])
    ex, ey = w[:, 2] - w[:, 0], w[:, 3] - w[:, 1]
    px, py = w[:, 0] - origin[0], w[:, 1] - origin[1]
    dx, dy = dirs[:, :1], dirs[:, 1:2]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (px * ey - py * ex) / denom
        s = (px * dy - py * dx) / denom
    z = origin[2] + t * dirs[:, 2:3]
    ok = (t > 0) & (s >= 0) & (s <= 1) & (z >= w[:, 4]) & (z <= w[:, 5])
    return np.where(ok, t, np.inf)


def _hit_box(origin: F64, dirs: F64, lo: F64, hi: F64) -> F64:
    """Slab test against an axis-aligned box; the ray may start inside it (then: exit)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - origin) / dirs
        t1 = (hi - origin) / dirs
    near = np.nanmax(np.minimum(t0, t1), axis=1)
    far = np.nanmin(np.maximum(t0, t1), axis=1)
    t = np.where(near > 0, near, far)
    return np.where((far >= near) & (t > 0), t, np.inf)


def scan(
    scene: Scene,
    *,
    lidar_to_base: F64,
    max_range_m: float = 100.0,
    noise_m: float = 0.01,
    seed: int = 0,
    rings: int = 16,
    azimuths: int = 1800,
) -> LidarScan:
    """Cast every ray of one sweep; rays that hit nothing within `max_range_m` are dropped."""
    dirs_lidar = velodyne_directions(rings, azimuths)
    rot, origin = lidar_to_base[:3, :3], lidar_to_base[:3, 3]
    dirs = dirs_lidar @ rot.T
    hits = np.column_stack(
        [
            _hit_ground(origin, dirs, scene.ground),
            _hit_box(origin, dirs, np.array(scene.body_min_m), np.array(scene.body_max_m)),
            _hit_cylinders(origin, dirs, scene.cylinders),
            _hit_walls(origin, dirs, scene.walls),
        ]
    )
    nearest = np.argmin(hits, axis=1)
    t = hits[np.arange(len(hits)), nearest]
    keep = t <= max_range_m
    rng = np.random.default_rng(seed)
    t = t[keep] + rng.normal(0.0, noise_m, int(keep.sum()))
    ids = np.array([GROUND_ID, BODY_ID], dtype=np.int64)
    shape_id = np.where(nearest[keep] < 2, ids[np.minimum(nearest[keep], 1)], nearest[keep] - 2)
    xyz = (dirs_lidar[keep] * t[:, None]).astype(np.float32)
    return LidarScan(xyz_lidar=xyz, shape_id=shape_id.astype(np.int64))


def cylinder_surface(cylinder: Cylinder, *, n_around: int = 24, n_up: int = 9) -> F64:
    """Points on a cylinder's side, for drawing its box in a camera image."""
    angle = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    z = np.linspace(cylinder.z0_m, cylinder.z1_m, n_up)
    a, zz = np.meshgrid(angle, z)
    return np.column_stack(
        [
            cylinder.x_m + cylinder.radius_m * np.cos(a).ravel(),
            cylinder.y_m + cylinder.radius_m * np.sin(a).ravel(),
            zz.ravel(),
        ]
    )


def person(x_m: float, y_m: float, ground: Ground, height_m: float = 1.75) -> Cylinder:
    """A person-sized cylinder standing on the ground at (x, y)."""
    z0 = float(ground.z_at(np.asarray(x_m), np.asarray(y_m)))
    return Cylinder(x_m, y_m, 0.25, z0, z0 + height_m)

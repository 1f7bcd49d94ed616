"""A VLP-16-like lidar: 16 rings from −15° to +15°, about 1808 firings per 10 Hz sweep.

Rays are cast in base_link (the scene is moved into the car's frame, so the rays and
their azimuth bins are computed once) against the ground, the walls, the poles and the
people; points come out in the sensor frame with the Velodyne driver's fields
(x, y, z, intensity, ring, time). The whole sweep is cast at the scan's stamp, i.e.
without the motion smear of a spinning sensor; `time` is each firing's offset in the
sweep. Rays that hit nothing within 100 m, or closer than 0.9 m, return no point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from csc.bags.pointcloud import VELODYNE_POINT_DTYPE
from csc.synth.raycast import Hit, RayBins, cast
from csc.synth.rig import Rig
from csc.synth.world import CANOPY, Cylinders, Walls, World

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

# VLP-16 laser order within a firing sequence (elevation in degrees)
LASER_ELEVATIONS_DEG = (-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15)
FIRINGS_PER_SWEEP = 1808  # 10 Hz: one 16-laser sequence every 55.3 µs
LASER_SPACING_S = 2.304e-6
SWEEP_S = 0.1
MAX_RANGE_M = 100.0
MIN_RANGE_M = 0.9
RANGE_NOISE_M = 0.012


@dataclass(frozen=True)
class Scan:
    """One synthetic sweep: Velodyne points (sensor frame) and the returns on each person given."""

    points: npt.NDArray[np.void]  # VELODYNE_POINT_DTYPE, sensor frame
    hits_per_person: I64  # lidar returns on each person of the `people` given


def _rotate(px: F32, py: F32, pose: tuple[float, float, float]) -> tuple[F32, F32]:
    x, y, yaw = pose
    c, s = np.float32(np.cos(yaw)), np.float32(np.sin(yaw))
    dx, dy = px - np.float32(x), py - np.float32(y)
    return c * dx + s * dy, -s * dx + c * dy


def walls_in_base(walls: Walls, pose: tuple[float, float, float]) -> Walls:
    """Walls in base_link of a car at pose (x, y, yaw) of the local frame."""
    x0, y0 = _rotate(walls.x0, walls.y0, pose)
    x1, y1 = _rotate(walls.x1, walls.y1, pose)
    return Walls(x0, y0, x1, y1, walls.height_m, walls.colour)


def cylinders_in_base(cyl: Cylinders, pose: tuple[float, float, float]) -> Cylinders:
    """Cylinders in base_link of a car at pose (x, y, yaw) of the local frame."""
    cx, cy = _rotate(cyl.x, cyl.y, pose)
    return Cylinders(cx, cy, cyl.radius_m, cyl.z0_m, cyl.z1_m)


class Lidar:
    """Casts one sweep at a time from the lidar's pose on the car."""

    def __init__(self, rig: Rig) -> None:
        n_lasers = len(LASER_ELEVATIONS_DEG)
        # clockwise seen from above, as a VLP-16 spins; the sweep starts behind the car
        azimuth = np.pi - 2 * np.pi * np.arange(FIRINGS_PER_SWEEP) / FIRINGS_PER_SWEEP
        elev = np.radians(np.asarray(LASER_ELEVATIONS_DEG, dtype=np.float64))
        az, el = np.meshgrid(azimuth, elev, indexing="ij")
        dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1)
        self.dirs_sensor = dirs.reshape(-1, 3).astype(np.float32)
        self.dirs_base = (self.dirs_sensor @ rig.lidar.rotation.T.astype(np.float32)).astype(
            np.float32
        )
        self.origin = rig.lidar_origin_m.astype(np.float32)
        self.bins = RayBins.of(self.dirs_base)
        ring_of_laser = np.argsort(np.argsort(LASER_ELEVATIONS_DEG))
        self.ring = np.tile(ring_of_laser, FIRINGS_PER_SWEEP).astype(np.uint16)
        firing = np.repeat(np.arange(FIRINGS_PER_SWEEP), n_lasers) * (SWEEP_S / FIRINGS_PER_SWEEP)
        self.time = (
            firing + np.tile(np.arange(n_lasers), FIRINGS_PER_SWEEP) * LASER_SPACING_S
        ).astype(np.float32)

    def scan(
        self,
        *,
        world: World,
        walls: Walls,
        poles: Cylinders,
        pole_kind: I64,
        people: Cylinders,
        pose: tuple[float, float, float],
        rng: np.random.Generator,
    ) -> Scan:
        """One sweep of the car at `pose`; walls, poles and people near it in the local frame."""
        hits = cast(
            self.origin,
            self.dirs_base,
            walls=walls_in_base(walls, pose),
            poles=cylinders_in_base(poles, pose),
            people=cylinders_in_base(people, pose),
            max_range_m=MAX_RANGE_M,
            bins=self.bins,
        )
        keep = (hits.kind != Hit.NONE) & (hits.t >= MIN_RANGE_M)
        idx = np.flatnonzero(keep)
        t = hits.t[idx] + rng.normal(0.0, RANGE_NOISE_M, len(idx)).astype(np.float32)
        kind = hits.kind[idx]
        which = hits.index[idx]
        pts = np.zeros(len(idx), dtype=VELODYNE_POINT_DTYPE)
        xyz = self.dirs_sensor[idx] * t[:, None]
        pts["x"], pts["y"], pts["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
        pts["ring"] = self.ring[idx]
        pts["time"] = self.time[idx]
        pts["intensity"] = self._intensity(
            world=world,
            pose=pose,
            kind=kind,
            which=which,
            t=t,
            idx=idx,
            pole_kind=pole_kind,
            rng=rng,
        )
        n_people = len(people)
        on_person = which[kind == Hit.PERSON]
        per_person = np.bincount(on_person, minlength=n_people).astype(np.int64)
        return Scan(pts, per_person)

    def _intensity(
        self,
        *,
        world: World,
        pose: tuple[float, float, float],
        kind: npt.NDArray[np.int8],
        which: npt.NDArray[np.int32],
        t: F32,
        idx: npt.NDArray[np.intp],
        pole_kind: I64,
        rng: np.random.Generator,
    ) -> F32:
        """Reflectivity by surface: road paint bright, asphalt dark, foliage faint."""
        out = np.empty(len(kind), dtype=np.float32)
        ground = kind == Hit.GROUND
        p = self.origin + self.dirs_base[idx[ground]] * t[ground, None]
        x, y, yaw = pose
        c, s = np.cos(yaw), np.sin(yaw)
        wx = (x + c * p[:, 0] - s * p[:, 1]).astype(np.float32)
        wy = (y + s * p[:, 0] + c * p[:, 1]).astype(np.float32)
        lum = world.ground_at(wx, wy).astype(np.float32).mean(axis=1)
        out[ground] = 2.0 + 0.012 * lum * lum / 2.55
        out[kind == Hit.WALL] = 40.0 + 10.0 * (which[kind == Hit.WALL] % 3)
        pole = kind == Hit.POLE
        out[pole] = np.where(pole_kind[which[pole]] == CANOPY, 8.0, 55.0)
        out[kind == Hit.PERSON] = 30.0
        out += rng.normal(0.0, 2.0, len(out)).astype(np.float32)
        return np.clip(out, 0.0, 255.0)

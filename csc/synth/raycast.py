"""Vectorised ray casting against the ground plane, vertical walls and vertical cylinders.

Shared by the lidar (one ray per laser firing) and the camera's background (one ray per
pixel of a reduced image). Every function is numpy over (rays × objects) in float32; no
Python loop runs over rays or points.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from csc.synth.world import Cylinders, Walls

F32 = npt.NDArray[np.float32]
I32 = npt.NDArray[np.int32]
NO_HIT = np.float32(np.inf)
EPS = np.float32(1e-3)


class Hit(IntEnum):
    """What a ray hit first."""

    NONE = 0
    GROUND = 1
    WALL = 2
    POLE = 3
    PERSON = 4


@dataclass(frozen=True)
class Hits:
    """Per ray: distance along the (unit) ray, what it hit, and which one (index in its group)."""

    t: F32
    kind: npt.NDArray[np.int8]
    index: I32


def _nearest(t: F32) -> tuple[F32, I32]:
    """Row-wise minimum of a (rays × objects) matrix of distances and its column."""
    if t.shape[1] == 0:
        return np.full(t.shape[0], NO_HIT, dtype=np.float32), np.zeros(t.shape[0], np.int32)
    idx = np.argmin(t, axis=1).astype(np.int32)
    return np.take_along_axis(t, idx[:, None], axis=1)[:, 0], idx


def cast_ground(origin: F32, dirs: F32) -> F32:
    """Distance to the plane z = 0 (inf for rays that do not go down)."""
    dz = dirs[:, 2]
    with np.errstate(divide="ignore"):
        t = np.where(dz < -1e-6, -origin[2] / dz, NO_HIT)
    return t.astype(np.float32, copy=False)


def cast_walls(origin: F32, dirs: F32, walls: Walls) -> tuple[F32, I32]:
    """Nearest wall along each ray: solve o + t·d = p + u·(q − p) in the plane, then check z."""
    dx, dy, dz = dirs[:, 0:1], dirs[:, 1:2], dirs[:, 2:3]
    ex, ey = walls.x1 - walls.x0, walls.y1 - walls.y0
    wx, wy = walls.x0 - origin[0], walls.y0 - origin[1]
    denom = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / denom
        t = (wx * ey - wy * ex) * inv
        u = (wx * dy - wy * dx) * inv
    z = origin[2] + t * dz
    ok = (t > EPS) & (u >= 0) & (u <= 1) & (z >= 0) & (z <= walls.height_m)
    return _nearest(np.where(ok, t, NO_HIT))


def cast_cylinders(origin: F32, dirs: F32, cyl: Cylinders) -> tuple[F32, I32]:
    """Nearest vertical cylinder wall along each ray (entry point, between z0 and z1)."""
    dx, dy, dz = dirs[:, 0:1], dirs[:, 1:2], dirs[:, 2:3]
    wx, wy = origin[0] - cyl.x, origin[1] - cyl.y
    a = dx * dx + dy * dy
    b = dx * wx + dy * wy
    c = wx * wx + wy * wy - cyl.radius_m * cyl.radius_m
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / a
    z = origin[2] + t * dz
    ok = (disc > 0) & (t > EPS) & (z >= cyl.z0_m) & (z <= cyl.z1_m) & (c > 0)
    return _nearest(np.where(ok, t, NO_HIT))


AZIMUTH_BINS = 720


@dataclass(frozen=True)
class RayBins:
    """Rays grouped by horizontal azimuth, so each object is tested only against its sector."""

    order: I32  # ray indices sorted by bin
    start: npt.NDArray[np.int64]  # bin b holds order[start[b]:start[b + 1]]

    @classmethod
    def of(cls, dirs: F32) -> RayBins:
        """The bins of unit ray directions DIRS (N, 3), by azimuth in the ground plane."""
        b = _bin_of(np.arctan2(dirs[:, 1], dirs[:, 0]))
        order = np.argsort(b, kind="stable").astype(np.int32)
        counts = np.bincount(b, minlength=AZIMUTH_BINS)
        return cls(order, np.concatenate([[0], np.cumsum(counts)]))


def _bin_of(azimuth: npt.NDArray[np.floating]) -> npt.NDArray[np.int64]:
    b = np.floor((azimuth + np.pi) * (AZIMUTH_BINS / (2 * np.pi))).astype(np.int64)
    return np.asarray(np.clip(b, 0, AZIMUTH_BINS - 1), dtype=np.int64)


def _ragged_arange(counts: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Concatenated aranges: [0..counts[0]), [0..counts[1]), ..."""
    total = int(counts.sum())
    offsets = np.repeat(np.cumsum(counts) - counts, counts)
    return np.arange(total, dtype=np.int64) - offsets


def _pairs(
    bins: RayBins, lo: npt.NDArray[np.floating], width: npt.NDArray[np.floating]
) -> tuple[I32, I32]:
    """(ray, object) pairs for every ray in the azimuth sector [lo, lo + width] of each object."""
    b0 = _bin_of(lo) - 1
    nb = _bin_of(np.minimum(lo + width, np.pi)) - b0 + 2
    wraps = lo + width > np.pi  # the sector runs past +π: continue from the first bins
    nb = np.where(wraps, AZIMUTH_BINS - b0 + _bin_of(lo + width - 2 * np.pi) + 2, nb)
    obj = np.repeat(np.arange(len(lo)), nb)
    b = (np.repeat(b0, nb) + _ragged_arange(nb)) % AZIMUTH_BINS
    n_rays = bins.start[b + 1] - bins.start[b]
    ray = bins.order[np.repeat(bins.start[b], n_rays) + _ragged_arange(n_rays)]
    return ray.astype(np.int32), np.repeat(obj, n_rays).astype(np.int32)


def _wall_sectors(origin: F32, walls: Walls) -> tuple[F32, F32]:
    a0 = np.arctan2(walls.y0 - origin[1], walls.x0 - origin[0])
    a1 = np.arctan2(walls.y1 - origin[1], walls.x1 - origin[0])
    span = np.mod(a1 - a0 + np.pi, 2 * np.pi) - np.pi
    lo = np.where(span >= 0, a0, a1)
    return lo.astype(np.float32), np.abs(span).astype(np.float32)


def _cylinder_sectors(origin: F32, cyl: Cylinders) -> tuple[F32, F32]:
    dist = np.hypot(cyl.x - origin[0], cyl.y - origin[1])
    half = np.arcsin(np.clip(cyl.radius_m / np.maximum(dist, 1e-3), 0.0, 1.0))
    mid = np.arctan2(cyl.y - origin[1], cyl.x - origin[0])
    lo = np.mod(mid - half + np.pi, 2 * np.pi) - np.pi
    return lo.astype(np.float32), (2 * half).astype(np.float32)


def _reduce(n_rays: int, ray: I32, obj: I32, t: F32) -> tuple[F32, I32]:
    """Per ray, the smallest t over its pairs and the object that gave it."""
    best = np.full(n_rays, NO_HIT, dtype=np.float32)
    np.minimum.at(best, ray, t)
    index = np.zeros(n_rays, dtype=np.int32)
    win = np.isfinite(t) & (t == best[ray])
    index[ray[win]] = obj[win]
    return best, index


def cast_walls_binned(origin: F32, dirs: F32, walls: Walls, bins: RayBins) -> tuple[F32, I32]:
    """`cast_walls`, testing each wall only against the rays in its azimuth sector."""
    ray, obj = _pairs(bins, *_wall_sectors(origin, walls))
    d = dirs[ray]
    ex, ey = (walls.x1 - walls.x0)[obj], (walls.y1 - walls.y0)[obj]
    wx, wy = walls.x0[obj] - origin[0], walls.y0[obj] - origin[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.float32(1.0) / (d[:, 0] * ey - d[:, 1] * ex)
        t = (wx * ey - wy * ex) * inv
        u = (wx * d[:, 1] - wy * d[:, 0]) * inv
    z = origin[2] + t * d[:, 2]
    ok = (t > EPS) & (u >= 0) & (u <= 1) & (z >= 0) & (z <= walls.height_m[obj])
    return _reduce(len(dirs), ray, obj, np.where(ok, t, NO_HIT))


def cast_cylinders_binned(origin: F32, dirs: F32, cyl: Cylinders, bins: RayBins) -> tuple[F32, I32]:
    """`cast_cylinders`, testing each cylinder only against the rays in its azimuth sector."""
    ray, obj = _pairs(bins, *_cylinder_sectors(origin, cyl))
    d = dirs[ray]
    wx, wy = origin[0] - cyl.x[obj], origin[1] - cyl.y[obj]
    r = cyl.radius_m[obj]
    a = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    b = d[:, 0] * wx + d[:, 1] * wy
    c = wx * wx + wy * wy - r * r
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t = (-b - np.sqrt(disc)) / a
    z = origin[2] + t * d[:, 2]
    ok = (disc > 0) & (t > EPS) & (z >= cyl.z0_m[obj]) & (z <= cyl.z1_m[obj]) & (c > 0)
    return _reduce(len(dirs), ray, obj, np.where(ok, t, NO_HIT))


def cast(
    origin: F32,
    dirs: F32,
    *,
    walls: Walls,
    poles: Cylinders,
    people: Cylinders | None = None,
    max_range_m: float = 120.0,
    bins: RayBins | None = None,
) -> Hits:
    """The first thing each unit ray from `origin` hits within `max_range_m`.

    `bins` (the rays grouped by azimuth, reusable while the rays stay the same in the
    horizontal plane) makes the cost grow with the rays each object can reach, not with
    rays × objects.
    """
    bins = RayBins.of(dirs) if bins is None else bins
    n = len(dirs)
    empty = (np.full(n, NO_HIT, dtype=np.float32), np.zeros(n, np.int32))
    candidates = [
        (cast_ground(origin, dirs), np.zeros(n, np.int32), Hit.GROUND),
        (*(cast_walls_binned(origin, dirs, walls, bins) if len(walls) else empty), Hit.WALL),
        (*(cast_cylinders_binned(origin, dirs, poles, bins) if len(poles) else empty), Hit.POLE),
    ]
    if people is not None and len(people):
        candidates.append((*cast_cylinders_binned(origin, dirs, people, bins), Hit.PERSON))
    t_all = np.stack([c[0] for c in candidates], axis=1)
    which = np.argmin(t_all, axis=1)
    t = np.take_along_axis(t_all, which[:, None], axis=1)[:, 0]
    index = np.stack([c[1] for c in candidates], axis=1)
    idx = np.take_along_axis(index, which[:, None], axis=1)[:, 0]
    kinds = np.array([c[2] for c in candidates], dtype=np.int8)[which]
    kinds[t > max_range_m] = Hit.NONE
    return Hits(t=t, kind=kinds, index=idx.astype(np.int32))


def near(origin: F32, walls: Walls, poles: Cylinders, range_m: float) -> tuple[Walls, Cylinders]:
    """The walls and poles within `range_m` of `origin` in the plane (what a cast can reach)."""
    keep_w, keep_p = near_masks(origin, walls, poles, range_m)
    return walls.subset(keep_w), poles.subset(keep_p)


def near_masks(
    origin: F32, walls: Walls, poles: Cylinders, range_m: float
) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Which walls and which poles `near` keeps (to select what goes with them, e.g. kinds)."""
    keep_w = walls.distance_to(float(origin[0]), float(origin[1])) < range_m
    keep_p = np.hypot(poles.x - origin[0], poles.y - origin[1]) < range_m
    return keep_w, keep_p

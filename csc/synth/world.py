"""The static campus around the loop: building facades (walls), poles and the painted ground.

Facades are vertical wall segments along the edges of an inner block (inside the loop)
and an outer ring of buildings; poles are lamp posts and tree trunks (vertical
cylinders). The ground is one top-down colour map of the whole campus at 0.1 m per
pixel, painted by road type (asphalt with lane markings, a marked vehicle way between
pavers, paved shared space), with the speed bumps as yellow bands. The campus does not
depend on the seed: only the people and the driver do.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from csc.roads import RoadType
from csc.synth.route import CORNER_RADIUS_M, Route

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]

GROUND_RES_M = 0.1
WORLD_SEED = 20180517
# BGR colours
FACADE_COLOURS = np.array(
    [[140, 180, 210], [70, 90, 160], [150, 150, 150], [185, 205, 222], [120, 130, 140]],
    dtype=np.float32,
)
GLASS_BGR = np.array([95, 80, 60], dtype=np.float32)
POLE_BGR = np.array([60, 62, 64], dtype=np.float32)
TRUNK_BGR = np.array([40, 60, 80], dtype=np.float32)
CANOPY_BGR = np.array([50, 105, 70], dtype=np.float32)
OUTSIDE_BGR = (45, 45, 45)
POLE, TRUNK, CANOPY = 0, 1, 2  # kinds of pole


@dataclass(frozen=True)
class Walls:
    """Vertical wall segments from (x0, y0) to (x1, y1), from the ground to `height_m`."""

    x0: F32
    y0: F32
    x1: F32
    y1: F32
    height_m: F32
    colour: npt.NDArray[np.int16]

    def __len__(self) -> int:
        return len(self.x0)

    def subset(self, keep: npt.NDArray[np.bool_]) -> Walls:
        """The walls KEEP selects (a boolean mask)."""
        return Walls(
            self.x0[keep],
            self.y0[keep],
            self.x1[keep],
            self.y1[keep],
            self.height_m[keep],
            self.colour[keep],
        )

    def distance_to(self, x: float, y: float) -> F64:
        """Each wall's shortest distance to the point (x, y)."""
        ex, ey = self.x1 - self.x0, self.y1 - self.y0
        u = ((x - self.x0) * ex + (y - self.y0) * ey) / np.maximum(ex * ex + ey * ey, 1e-9)
        u = np.clip(u, 0.0, 1.0)
        return np.asarray(np.hypot(self.x0 + u * ex - x, self.y0 + u * ey - y), dtype=np.float64)


@dataclass(frozen=True)
class Cylinders:
    """Vertical cylinders (poles, trunks, people): centre, radius, bottom and top heights."""

    x: F32
    y: F32
    radius_m: F32
    z0_m: F32
    z1_m: F32

    def __len__(self) -> int:
        return len(self.x)

    def subset(self, keep: npt.NDArray[np.bool_] | npt.NDArray[np.intp]) -> Cylinders:
        """The cylinders KEEP selects (a boolean mask or indices)."""
        return Cylinders(
            self.x[keep], self.y[keep], self.radius_m[keep], self.z0_m[keep], self.z1_m[keep]
        )


def _f32(values: list[float] | F64) -> F32:
    return np.asarray(values, dtype=np.float32)


@dataclass(frozen=True)
class World:
    """Everything static: walls, poles, the ground map and its placement."""

    walls: Walls
    poles: Cylinders
    pole_kind: npt.NDArray[np.int64]  # POLE, TRUNK or CANOPY
    ground_bgr: U8  # rows go south (y decreasing), columns east
    ground_x0_m: float
    ground_y1_m: float

    def ground_pixel(self, x_m: F32, y_m: F32) -> tuple[F32, F32]:
        """Local (x, y) → (column, row) of the ground map, for cv2.remap."""
        col = (x_m - np.float32(self.ground_x0_m)) * np.float32(1 / GROUND_RES_M)
        row = (np.float32(self.ground_y1_m) - y_m) * np.float32(1 / GROUND_RES_M)
        return col, row

    def ground_at(self, x_m: F32, y_m: F32) -> U8:
        """Nearest ground-map colours (N, 3) at local points (outside: the border colour)."""
        col, row = self.ground_pixel(x_m, y_m)
        h, w = self.ground_bgr.shape[:2]
        c = np.clip(col.astype(np.int32), 0, w - 1)
        r = np.clip(row.astype(np.int32), 0, h - 1)
        return self.ground_bgr[r, c]


def _block_edges(route: Route) -> tuple[list[tuple[float, float, float, float]], ...]:
    """Inner block and outer ring of facades as rectangle edges (x0, y0, x1, y1)."""
    legs = route.legs
    r = CORNER_RADIUS_M
    ox, oy = route.offset_m
    x_lo, x_hi, y_lo, y_hi = -r + ox, legs[0].length_m - r + ox, oy, legs[1].length_m + oy
    yb, xr = y_lo + legs[0].left_facade_m, x_hi - legs[1].left_facade_m
    yt, xl = y_hi - legs[2].left_facade_m, x_lo + legs[3].left_facade_m
    inner = [(xl, yb, xr, yb), (xr, yb, xr, yt), (xr, yt, xl, yt), (xl, yt, xl, yb)]
    ob, orr = y_lo - legs[0].right_facade_m, x_hi + legs[1].right_facade_m
    ot, ol = y_hi + legs[2].right_facade_m, x_lo - legs[3].right_facade_m
    outer = [(ol, ob, orr, ob), (orr, ob, orr, ot), (orr, ot, ol, ot), (ol, ot, ol, ob)]
    return inner, outer


def _facades(route: Route, rng: np.random.Generator) -> Walls:
    """Each block edge broken into buildings 12–35 m long with narrow gaps between them."""
    inner, outer = _block_edges(route)
    cols: dict[str, list[float]] = {k: [] for k in ("x0", "y0", "x1", "y1", "h", "c")}
    for edges, away in ((inner, 1.0), (outer, -1.0)):
        for x0, y0, x1, y1 in edges:
            length = math.hypot(x1 - x0, y1 - y0)
            ux, uy = (x1 - x0) / length, (y1 - y0) / length
            # the block's inside is on the edge's left for the inner block (it runs anticlockwise)
            nx, ny = -uy * away, ux * away
            a = 0.0
            while a < length - 1.0:
                b = min(length, a + float(rng.uniform(12.0, 35.0)))
                setback = float(rng.uniform(0.0, 1.5))
                pa = (x0 + ux * a + nx * setback, y0 + uy * a + ny * setback)
                pb = (x0 + ux * b + nx * setback, y0 + uy * b + ny * setback)
                height = float(rng.uniform(8.0, 22.0))
                colour = int(rng.integers(len(FACADE_COLOURS)))
                for key, value in zip(
                    ("x0", "y0", "x1", "y1", "h", "c"), (*pa, *pb, height, colour), strict=True
                ):
                    cols[key].append(value)
                if setback > 0.2:  # the building's side walls, so no crack shows through
                    for p in (pa, pb):
                        base = (p[0] - nx * setback, p[1] - ny * setback)
                        for key, value in zip(
                            ("x0", "y0", "x1", "y1", "h", "c"),
                            (*base, *p, height, colour),
                            strict=True,
                        ):
                            cols[key].append(value)
                a = b + (float(rng.uniform(0.5, 3.0)) if rng.random() < 0.5 else 0.0)
    return Walls(
        _f32(cols["x0"]),
        _f32(cols["y0"]),
        _f32(cols["x1"]),
        _f32(cols["y1"]),
        _f32(cols["h"]),
        np.asarray(cols["c"], dtype=np.int16),
    )


def _poles(route: Route, rng: np.random.Generator) -> tuple[Cylinders, npt.NDArray[np.int64]]:
    """Lamp posts beside roads; street trees (trunk and canopy) along every stretch.

    Each tree is two cylinders: a trunk from the ground and a canopy 3–9 m up. The
    canopies are what an upward lidar ring hits along a street, as on the real campus.
    """
    s_list: list[float] = []
    d_list: list[float] = []
    tree: list[bool] = []
    for stretch in route.stretches:
        straight_end = stretch.s1_m - CORNER_RADIUS_M * math.pi / 2
        if stretch.road_type is RoadType.REGULAR:
            for s in np.arange(stretch.s0_m + 8.0, straight_end - 5.0, 30.0):
                s_list += [float(s), float(s) + 15.0]
                d_list += [2.6, -6.2]
                tree += [False, False]
            for s in np.arange(stretch.s0_m + 4.0, straight_end - 4.0, 16.0):
                s_list += [float(s), float(s) + 8.0]
                d_list += [5.5, -8.0]
                tree += [True, True]
        elif stretch.road_type is RoadType.SEMI_SHARED:
            for s in np.arange(stretch.s0_m + 6.0, straight_end - 5.0, 16.0):
                s_list += [float(s), float(s) + 8.0]
                d_list += [2.9, -2.9]
                tree += [True, True]
        else:
            n = int((straight_end - stretch.s0_m) / 9.0)
            s_list += list(rng.uniform(stretch.s0_m + 5.0, straight_end - 5.0, n))
            side = np.where(rng.random(n) < 0.5, -1.0, 1.0)
            d_list += list(side * rng.uniform(5.0, 11.0, n))
            tree += [True] * n
    x, y = route.to_world(np.asarray(s_list), np.asarray(d_list))
    is_tree = np.asarray(tree)
    n_trees = int(is_tree.sum())
    radius = np.concatenate([np.where(is_tree, 0.2, 0.09), rng.uniform(1.8, 2.6, n_trees)])
    z0 = np.concatenate([np.zeros(len(x)), rng.uniform(2.8, 3.5, n_trees)])
    z1 = np.concatenate([np.where(is_tree, 3.6, 6.0), rng.uniform(7.5, 10.0, n_trees)])
    kind = np.concatenate([np.where(is_tree, TRUNK, POLE), np.full(n_trees, CANOPY)])
    cyl = Cylinders(
        _f32(np.concatenate([x, x[is_tree]])),
        _f32(np.concatenate([y, y[is_tree]])),
        _f32(radius),
        _f32(z0),
        _f32(z1),
    )
    return cyl, kind


def _paint_ground(route: Route, walls: Walls, rng: np.random.Generator) -> tuple[U8, float, float]:
    """Colour every ground-map pixel near the path from its nearest path point (s, d)."""
    margin = 4.0
    x0 = float(min(walls.x0.min(), walls.x1.min())) - margin
    x1 = float(max(walls.x0.max(), walls.x1.max())) + margin
    y0 = float(min(walls.y0.min(), walls.y1.min())) - margin
    y1 = float(max(walls.y0.max(), walls.y1.max())) + margin
    w, h = int((x1 - x0) / GROUND_RES_M), int((y1 - y0) / GROUND_RES_M)
    cols = (x0 + (np.arange(w) + 0.5) * GROUND_RES_M).astype(np.float32)
    rows = (y1 - (np.arange(h) + 0.5) * GROUND_RES_M).astype(np.float32)
    inner, _ = _block_edges(route)
    ix0, iy0 = inner[0][0], inner[0][1]
    ix1, iy1 = inner[2][0], inner[2][1]
    in_x = (cols > ix0 + 1.0) & (cols < ix1 - 1.0)
    in_y = (rows > iy0 + 1.0) & (rows < iy1 - 1.0)
    ring = ~(in_y[:, None] & in_x[None, :])  # the inner block's inside is never seen
    flat = np.flatnonzero(ring.ravel())
    gx = cols[flat % w]
    gy = rows[flat // w]
    tree = cKDTree(np.stack([route.x_m, route.y_m], axis=1))
    dist, idx = tree.query(np.stack([gx, gy], axis=1), distance_upper_bound=30.0)
    near = np.isfinite(dist)
    flat, gx, gy, idx = flat[near], gx[near], gy[near], idx[near]
    yaw = route.yaw[idx]
    d = (gy - route.y_m[idx]) * np.cos(yaw) - (gx - route.x_m[idx]) * np.sin(yaw)
    s = route.s_m[idx]
    colours = np.empty((len(s), 3), dtype=np.float32)
    for stretch in route.stretches:
        sel = np.flatnonzero((s >= stretch.s0_m) & (s <= stretch.s1_m))
        colours[sel] = _paint_stretch(stretch.road_type, s[sel], d[sel])
    for feature in route.features:
        if feature.kind != "bump":
            continue
        band = (s >= feature.s0_m) & (s <= feature.s1_m) & (np.abs(d + 1.75) < 3.6)
        stripe = np.mod(d + 10.0, 0.8) < 0.4
        colours[band & stripe] = (20, 20, 20)
        colours[band & ~stripe] = (20, 200, 235)
    colours += rng.normal(0.0, 5.0, (len(s), 1)).astype(np.float32)
    image = np.empty((h * w, 3), dtype=np.uint8)
    image[:] = OUTSIDE_BGR
    image[flat] = np.clip(colours, 0, 255).astype(np.uint8)
    # a little blur: far ground samples the map sparsely, and sharp joints would alias
    blurred = cv2.GaussianBlur(image.reshape(h, w, 3), (5, 5), 1.0)
    return np.asarray(blurred, dtype=np.uint8), x0, y1


ASPHALT = (62, 62, 64)
KERB = (150, 150, 148)
CONCRETE = (165, 170, 175)
GRASS = (60, 125, 75)
LINE = (225, 225, 225)
WAY = (80, 74, 92)
PAVER = (150, 165, 180)
BRICK = (105, 130, 165)
JOINT = (125, 140, 160)
BRICK_JOINT = (95, 118, 150)


def _paint_stretch(road: RoadType, s: F64, d: F64) -> F32:
    """Ground colours (N, 3) of points at arc length `s`, offset `d` on a stretch of `road`."""
    out = np.empty((len(s), 3), dtype=np.float32)

    def put(mask: npt.NDArray[np.bool_], bgr: tuple[int, int, int]) -> None:
        out[mask] = bgr

    if road is RoadType.REGULAR:
        out[:] = CONCRETE
        put((d > 2.0) & (d < 3.3), GRASS)
        put((d < -5.45) & (d > -6.9), GRASS)
        put((d >= -5.45) & (d <= 1.95), KERB)
        put((d >= -5.25) & (d <= 1.75), ASPHALT)
        put((np.abs(d + 1.75) < 0.08) & (np.mod(s, 6.0) < 3.0), LINE)
        put((np.abs(d - 1.5) < 0.06) | (np.abs(d + 5.0) < 0.06), LINE)
    elif road is RoadType.SEMI_SHARED:
        out[:] = PAVER
        put((np.mod(s, 0.6) < 0.05) | (np.mod(d, 0.6) < 0.05), JOINT)
        put(np.abs(d) <= 1.9, WAY)
        put(np.abs(np.abs(d) - 1.8) < 0.07, LINE)
    else:
        out[:] = BRICK
        put(
            (np.mod(s, 0.45) < 0.05) | (np.mod(d + 0.2 * np.floor(s / 0.45), 0.9) < 0.05),
            BRICK_JOINT,
        )
    return out


@functools.lru_cache(maxsize=2)
def build_world(route: Route) -> World:
    """The campus for `route` (cached: it is the same for every seed)."""
    rng = np.random.default_rng(WORLD_SEED)
    walls = _facades(route, rng)
    poles, kind = _poles(route, rng)
    ground, x0, y1 = _paint_ground(route, walls, rng)
    return World(walls, poles, kind, ground, x0, y1)


@functools.lru_cache(maxsize=1)
def campus_route() -> Route:
    """The campus loop, built once per process."""
    return Route()

"""The front camera's frames: the campus rendered through the fisheye model, people pasted in.

* Ground and sky are rendered at full resolution: each pixel's ray meets the ground at
  a point fixed in base_link (computed once), so a frame is one `cv2.remap` of the
  campus's ground map, hazed with distance.
* Walls, poles and tree canopies come from ray casting at 1/`reduce` resolution
  (default 1/4), scaled up and laid over the ground where they are nearer.
* Each visible person is a sprite (a crop of a real photo) scaled to the box that the
  person's body (a cylinder) projects to through the same fisheye model. People behind a
  wall, out of view, too small (under 8 px), or mostly hidden by nearer people are not
  drawn and not counted; the others are pasted far to near.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from csc.synth.lidar import cylinders_in_base, walls_in_base
from csc.synth.pedestrians import People
from csc.synth.raycast import Hit, Hits, RayBins, cast, cast_walls
from csc.synth.rig import Rig
from csc.synth.sprites import Sprite, paste
from csc.synth.world import (
    CANOPY,
    CANOPY_BGR,
    FACADE_COLOURS,
    GLASS_BGR,
    OUTSIDE_BGR,
    POLE_BGR,
    TRUNK,
    TRUNK_BGR,
    Cylinders,
    Walls,
    World,
)

F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]
I64 = npt.NDArray[np.int64]

HAZE_BGR = np.array([215, 205, 200], dtype=np.float32)
ZENITH_BGR = np.array([205, 150, 95], dtype=np.float32)
HAZE_M = 160.0
GROUND_MAX_M = 250.0
MAX_PERSON_RANGE_M = 60.0
MIN_BOX_PX = 8
MIN_IN_VIEW = 0.5  # share of a box inside the image for the person to be drawn
MAX_HIDDEN = 0.6  # share of a box under nearer people beyond which it is not drawn
SUN_DIR = np.array([0.45, 0.8])  # in the local frame, for facade shading


@dataclass(frozen=True)
class DrawnPerson:
    """One person as the frame shows them."""

    index: int  # into the People given to `render`
    box: tuple[int, int, int, int]  # x1, y1, x2, y2: pixels where the sprite was drawn
    center_base_m: tuple[float, float, float]  # body centre in base_link (x fwd, y left, z up)
    range_m: float  # horizontal distance from base_link's origin
    hidden: float  # share of the box under nearer people


class Camera:
    """Renders frames of the front camera from the car's pose."""

    def __init__(self, rig: Rig, world: World, *, reduce: int = 4) -> None:
        self.rig, self.world, self.reduce = rig, world, reduce
        cam = rig.camera
        w, h = cam.width, cam.height
        jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays = cam.unproject(np.stack([jj.ravel(), ii.ravel()], axis=1)) @ rig.front.rotation.T
        origin = rig.camera_origin_m
        self.origin = origin.astype(np.float32)
        dz = rays[:, 2]
        with np.errstate(divide="ignore"):
            t = np.where(dz < -1e-4, -origin[2] / dz, np.inf)
        ground = t < GROUND_MAX_M
        t_g = np.where(ground, t, 0.0)
        self.gx = (origin[0] + t_g * rays[:, 0]).reshape(h, w).astype(np.float32)
        self.gy = (origin[1] + t_g * rays[:, 1]).reshape(h, w).astype(np.float32)
        dist = np.hypot(self.gx, self.gy).ravel()
        haze = np.where(ground, 1.0 - np.exp(-dist / HAZE_M), 1.0)
        self.haze_w = haze.reshape(h, w).astype(np.float32)
        self.ground_w = (1.0 - self.haze_w).astype(np.float32)
        elevation = np.arcsin(np.clip(dz, -1.0, 1.0))
        up = np.clip(elevation / 0.7, 0.0, 1.0)[:, None]
        sky = HAZE_BGR * (1 - up) + ZENITH_BGR * up
        self.sky = sky.reshape(h, w, 3).astype(np.uint8)
        # the reduced grid for walls and poles
        lw, lh = w // reduce, h // reduce
        lj, li = np.meshgrid(
            (np.arange(lw) + 0.5) * reduce - 0.5, (np.arange(lh) + 0.5) * reduce - 0.5
        )
        low = cam.unproject(np.stack([lj.ravel(), li.ravel()], axis=1)) @ rig.front.rotation.T
        self.low_dirs = low.astype(np.float32)
        self.low_shape = (lh, lw)
        self.low_bins = RayBins.of(self.low_dirs)

    # -- the scene --------------------------------------------------------------------------
    def background(
        self, pose: tuple[float, float, float], walls: Walls, poles: Cylinders, pole_kind: I64
    ) -> U8:
        """The frame without people for the car at POSE (x, y in m, yaw in rad; local frame).

        Ground and sky at full resolution, hazed with distance; walls and poles (POLE_KIND gives
        each pole's kind, hence its colour) cast at 1/`reduce` and laid over them. BGR uint8.
        """
        x, y, yaw = pose
        c, s = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))
        wx = np.float32(x) + c * self.gx - s * self.gy
        wy = np.float32(y) + s * self.gx + c * self.gy
        col, row = self.world.ground_pixel(wx, wy)
        ground = cv2.remap(
            self.world.ground_bgr,
            col,
            row,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=OUTSIDE_BGR,
        )
        image = cv2.blendLinear(ground, self.sky, self.ground_w, self.haze_w)
        walls_b = walls_in_base(walls, pose)
        poles_b = cylinders_in_base(poles, pose)
        hits = cast(self.origin, self.low_dirs, walls=walls_b, poles=poles_b, bins=self.low_bins)
        colour, solid = self._solid_colours(hits, walls_b, pole_kind, yaw)
        lh, lw = self.low_shape
        h, w = image.shape[:2]
        up = cv2.resize(colour.reshape(lh, lw, 3), (w, h), interpolation=cv2.INTER_LINEAR)
        mask = cv2.resize(
            solid.reshape(lh, lw).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR
        )
        cv2.copyTo(up, (mask > 0.5).astype(np.uint8), image)
        return np.asarray(image, dtype=np.uint8)

    def _solid_colours(
        self, hits: Hits, walls: Walls, pole_kind: I64, yaw: float
    ) -> tuple[U8, npt.NDArray[np.bool_]]:
        n = len(hits.t)
        colour = np.zeros((n, 3), dtype=np.float32)
        wall = hits.kind == Hit.WALL
        pole = hits.kind == Hit.POLE
        if wall.any():
            k = hits.index[wall]
            p = self.origin + self.low_dirs[wall] * hits.t[wall, None]
            ex, ey = walls.x1[k] - walls.x0[k], walls.y1[k] - walls.y0[k]
            length = np.maximum(np.hypot(ex, ey), 1e-3)
            along = ((p[:, 0] - walls.x0[k]) * ex + (p[:, 1] - walls.y0[k]) * ey) / length
            sun = np.array(
                [
                    SUN_DIR[0] * math.cos(yaw) + SUN_DIR[1] * math.sin(yaw),
                    -SUN_DIR[0] * math.sin(yaw) + SUN_DIR[1] * math.cos(yaw),
                ]
            )
            shade = 0.7 + 0.3 * np.abs(-ey * sun[0] + ex * sun[1]) / length
            base = FACADE_COLOURS[walls.colour[k]] * shade[:, None]
            z = p[:, 2]
            window = (np.mod(along, 3.2) > 0.7) & (np.mod(along, 3.2) < 2.3)
            window &= (np.mod(z, 3.4) > 1.0) & (np.mod(z, 3.4) < 2.5) & (z > 3.0)
            base[window] = GLASS_BGR
            colour[wall] = base
        if pole.any():
            kinds = pole_kind[hits.index[pole]]
            pc = np.where((kinds == CANOPY)[:, None], CANOPY_BGR, POLE_BGR)
            pc = np.where((kinds == TRUNK)[:, None], TRUNK_BGR, pc)
            hit = self.origin + self.low_dirs[pole] * hits.t[pole, None]
            speckle = np.mod(np.sin(hit @ np.array([12.9898, 78.233, 37.719])) * 43758.5453, 1.0)
            leafy = ((kinds == CANOPY) * 50 * (speckle - 0.5))[:, None]
            colour[pole] = pc + leafy
        haze = 1.0 - np.exp(-np.where(np.isfinite(hits.t), hits.t, 1e3) / HAZE_M)
        hazed = colour * (1 - haze[:, None]) + HAZE_BGR * haze[:, None]
        return np.clip(hazed, 0, 255).astype(np.uint8), wall | pole

    # -- people ------------------------------------------------------------------------------
    def place_people(
        self, pose: tuple[float, float, float], people: People, walls: Walls
    ) -> list[DrawnPerson]:
        """The people the frame shows, nearest first, with the boxes their sprites fill."""
        if not len(people):
            return []
        cam = self.rig.camera
        base = cylinders_in_base(people.cylinders(), pose)
        bx, by = base.x.astype(np.float64), base.y.astype(np.float64)
        rng_m = np.hypot(bx, by)
        order = np.argsort(rng_m)
        phi = np.linspace(0, 2 * np.pi, 12, endpoint=False)
        levels = np.array([0.0, 0.5, 1.0])
        walls_b = walls_in_base(walls, pose)
        drawn: list[DrawnPerson] = []
        cover = np.zeros((cam.height, cam.width), dtype=bool)
        for i in order:
            if rng_m[i] > MAX_PERSON_RANGE_M:
                break
            h, r = float(people.height_m[i]), float(people.radius_m[i])
            ring = np.stack([bx[i] + r * np.cos(phi), by[i] + r * np.sin(phi)], axis=1)
            pts = np.concatenate(
                [np.column_stack([ring, np.full(len(phi), z * h)]) for z in levels]
            )
            opt = self.rig.base_to_optical(pts)
            if (opt[:, 2] < 0.3).any():
                continue
            uv = cam.project(opt)
            x1, y1 = math.floor(uv[:, 0].min()), math.floor(uv[:, 1].min())
            x2, y2 = math.ceil(uv[:, 0].max()) + 1, math.ceil(uv[:, 1].max()) + 1
            if y2 - y1 < MIN_BOX_PX:
                continue
            cx1, cy1 = max(0, x1), max(0, y1)
            cx2, cy2 = min(cam.width, x2), min(cam.height, y2)
            if cx2 <= cx1 or cy2 <= cy1:
                continue
            inside = (cx2 - cx1) * (cy2 - cy1) / ((x2 - x1) * (y2 - y1))
            if inside < MIN_IN_VIEW:
                continue
            if self._behind_wall(np.array([bx[i], by[i], 0.55 * h]), walls_b):
                continue
            hidden = float(cover[cy1:cy2, cx1:cx2].mean())
            if hidden > MAX_HIDDEN:
                continue
            cover[cy1:cy2, cx1:cx2] = True
            drawn.append(
                DrawnPerson(
                    index=int(i),
                    box=(x1, y1, x2, y2),
                    center_base_m=(float(bx[i]), float(by[i]), h / 2),
                    range_m=float(rng_m[i]),
                    hidden=hidden,
                )
            )
        return drawn

    def _behind_wall(self, target: F64, walls: Walls) -> bool:
        ray = (target - self.origin).astype(np.float32)
        dist = float(np.linalg.norm(ray))
        t, _ = cast_walls(self.origin, (ray / dist)[None, :], walls)
        return bool(t[0] < dist)

    def render(
        self,
        pose: tuple[float, float, float],
        *,
        walls: Walls,
        poles: Cylinders,
        pole_kind: I64,
        people: People,
        sprites: tuple[Sprite, ...],
        drawn: list[DrawnPerson] | None = None,
    ) -> tuple[U8, list[DrawnPerson]]:
        """One frame (BGR) and the people drawn in it (clipped boxes: the pixels drawn).

        DRAWN: `place_people`'s answer for this pose, if already known.
        """
        image = self.background(pose, walls, poles, pole_kind)
        if drawn is None:
            drawn = self.place_people(pose, people, walls)
        h, w = image.shape[:2]
        out = []
        for person in reversed(drawn):
            x1, y1, x2, y2 = person.box
            clip = (max(0, x1), max(0, y1), min(w, x2), min(h, y2))
            paste(image, sprites[int(people.sprite[person.index])], person.box, clip)
            out.append(
                DrawnPerson(person.index, clip, person.center_base_m, person.range_m, person.hidden)
            )
        return image, out[::-1]

"""The campus loop the synthetic car drives: stretches of road types, sharp turns, speed bumps.

A rounded rectangle in the local metric frame (x east, y north, centred on the origin of
`geo`), driven anticlockwise, so the inside of the loop is on the car's left. Positions
along it are arc lengths `s_m` (unwrapped: lap k covers [k·L, (k+1)·L)) and lateral
offsets `d_m` (positive to the left of the car's path, which is the left lane: the USyd
car drives on the left).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from csc.roads import RoadType
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Stretch:
    """One leg of the loop (its straight and the corner after it) of one road type."""

    name: str
    road_type: RoadType
    s0_m: float
    s1_m: float
    speed_limit_kph: float
    left_facade_m: float  # buildings' distance to the left of the path
    right_facade_m: float  # ... and to the right (a positive number)


@dataclass(frozen=True)
class Feature:
    """A sharp turn or a speed bump: the driver slows for it, the profile leaves it out."""

    kind: str  # "turn" | "bump"
    name: str
    s0_m: float
    s1_m: float
    speed_kph: float
    margin_m: float  # the excluded zone reaches this far before and after

    @property
    def zone(self) -> tuple[float, float]:
        """The arc lengths (m) the excluded zone spans: the feature plus `margin_m` each side."""
        return self.s0_m - self.margin_m, self.s1_m + self.margin_m


@dataclass(frozen=True)
class LegSpec:
    """One leg of the loop as designed: road type, length and limit, facades (m), bump position."""

    name: str
    road_type: RoadType
    length_m: float  # corner to corner of the centre-line rectangle
    speed_limit_kph: float
    left_facade_m: float
    right_facade_m: float
    bump_at: float | None  # fraction of the straight


CAMPUS_LEGS = (
    LegSpec("Physics Road", RoadType.REGULAR, 260.0, 25.0, 10.0, 10.0, 0.62),
    LegSpec("Eastern Avenue", RoadType.SEMI_SHARED, 140.0, 20.0, 8.0, 9.0, None),
    LegSpec("Science Road", RoadType.SHARED, 260.0, 15.0, 14.0, 16.0, None),
    LegSpec("Fisher Road", RoadType.SEMI_SHARED, 140.0, 20.0, 8.0, 9.0, 0.5),
)
CORNER_RADIUS_M = 9.0
TURN_LATERAL_ACCEL_MPS2 = 1.2
BUMP_KPH = 8.0
BUMP_LENGTH_M = 0.6
EXCLUDE_MARGIN_M = 15.0
SAMPLE_M = 0.1


class Route:
    """The loop sampled every 0.1 m: position, heading and curvature against arc length."""

    def __init__(self, legs: tuple[LegSpec, ...] = CAMPUS_LEGS) -> None:
        radius = CORNER_RADIUS_M
        xs: list[npt.NDArray[Any]] = [np.zeros(1)]
        ys: list[npt.NDArray[Any]] = [np.zeros(1)]
        yaws: list[npt.NDArray[Any]] = [np.zeros(1)]
        kappas: list[npt.NDArray[Any]] = [np.zeros(1)]
        stretches, features = [], []
        s, x, y, yaw = 0.0, 0.0, 0.0, 0.0
        for leg in legs:
            straight = leg.length_m - 2 * radius
            s_leg = s
            n = round(straight / SAMPLE_M)
            u = np.arange(1, n + 1) * SAMPLE_M
            xs.append(x + u * math.cos(yaw))
            ys.append(y + u * math.sin(yaw))
            yaws.append(np.full(n, yaw))
            kappas.append(np.zeros(n))
            if leg.bump_at is not None:
                s_bump = s + straight * leg.bump_at
                features.append(
                    Feature(
                        "bump",
                        f"{leg.name} speed bump",
                        s_bump - BUMP_LENGTH_M / 2,
                        s_bump + BUMP_LENGTH_M / 2,
                        BUMP_KPH,
                        EXCLUDE_MARGIN_M,
                    )
                )
            x, y, s = x + straight * math.cos(yaw), y + straight * math.sin(yaw), s + straight
            arc = radius * math.pi / 2
            n = round(arc / SAMPLE_M)
            phi = np.arange(1, n + 1) * SAMPLE_M / radius
            cx, cy = x - radius * math.sin(yaw), y + radius * math.cos(yaw)
            xs.append(cx + radius * np.sin(yaw + phi))
            ys.append(cy - radius * np.cos(yaw + phi))
            yaws.append(yaw + phi)
            kappas.append(np.full(n, 1 / radius))
            turn_kph = math.sqrt(TURN_LATERAL_ACCEL_MPS2 * radius) * MPS_TO_KPH
            features.append(
                Feature("turn", f"{leg.name} corner", s, s + arc, turn_kph, EXCLUDE_MARGIN_M)
            )
            yaw += math.pi / 2
            x, y, s = cx + radius * math.sin(yaw), cy - radius * math.cos(yaw), s + arc
            stretches.append(
                Stretch(
                    leg.name,
                    leg.road_type,
                    s_leg,
                    s,
                    leg.speed_limit_kph,
                    leg.left_facade_m,
                    leg.right_facade_m,
                )
            )
        self.length_m = s
        x_all, y_all = np.concatenate(xs), np.concatenate(ys)
        # centre the loop on the origin of the local frame
        self.offset_m = np.array([-(legs[0].length_m / 2 - radius), -legs[1].length_m / 2])
        self.s_m = np.arange(len(x_all)) * SAMPLE_M
        self.s_m[-1] = self.length_m
        self.x_m = x_all + self.offset_m[0]
        self.y_m = y_all + self.offset_m[1]
        self.yaw = np.concatenate(yaws)
        self.kappa = np.concatenate(kappas)
        self.stretches = tuple(stretches)
        self.features = tuple(features)
        self.legs = legs

    @property
    def corner_arc_m(self) -> float:
        """Arc length (m) of one rounded corner."""
        return CORNER_RADIUS_M * math.pi / 2

    # -- queries over arc length (vectorised; s is unwrapped, taken modulo the lap) ------
    def wrap(self, s_m: npt.ArrayLike) -> F64:
        """Arc lengths S_M (m, unwrapped) taken into the first lap, [0, L)."""
        return np.mod(np.asarray(s_m, dtype=np.float64), self.length_m)

    def pose(self, s_m: npt.ArrayLike) -> tuple[F64, F64, F64]:
        """(x, y, yaw) of the path at `s_m`."""
        s = self.wrap(s_m)
        return (
            np.interp(s, self.s_m, self.x_m),
            np.interp(s, self.s_m, self.y_m),
            np.interp(s, self.s_m, self.yaw),
        )

    def curvature(self, s_m: float) -> float:
        """The path's curvature (1/m, positive turning left) at arc length S_M."""
        return float(np.interp(self.wrap(s_m), self.s_m, self.kappa))

    def to_world(self, s_m: npt.ArrayLike, d_m: npt.ArrayLike) -> tuple[F64, F64]:
        """Route coordinates (arc length, left offset) → local (x, y)."""
        x, y, yaw = self.pose(s_m)
        d = np.asarray(d_m, dtype=np.float64)
        return x - d * np.sin(yaw), y + d * np.cos(yaw)

    def stretch_at(self, s_m: float) -> Stretch:
        """The stretch (leg and the corner after it) that holds arc length S_M."""
        s = float(self.wrap(s_m))
        for stretch in self.stretches:
            if s < stretch.s1_m:
                return stretch
        return self.stretches[-1]

    def lap_distance(self, a_m: float, b_m: float) -> float:
        """Signed distance from a to b along the loop, in (−L/2, L/2]."""
        half = self.length_m / 2
        return float((b_m - a_m + half) % self.length_m - half)

    def excluded(self, s_m: float) -> Feature | None:
        """The turn or bump whose excluded zone holds `s_m`, if any."""
        for feature in self.features:
            z0, z1 = feature.zone
            if 0 <= self.lap_distance(z0, s_m) <= z1 - z0:
                return feature
        return None

    def road_type_at(self, s_m: float) -> RoadType:
        """The segments file's label here: `exclude` in a turn or bump zone, else the stretch's."""
        return RoadType.EXCLUDE if self.excluded(s_m) else self.stretch_at(s_m).road_type

"""The intended path and where a pedestrian lies along it.

The path is the arc the vehicle would follow with its current curvature κ = yaw rate /
speed (no steering angle is recorded). In the vehicle frame (x forward, y left, origin on
the path) a point gets

* `s`: its distance along the arc to the point of the arc nearest to it (negative or
  undefined behind the vehicle), and
* `d`: its lateral distance from the arc beyond the vehicle's half-width (0 inside the
  swept corridor).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
STRAIGHT_CURVATURE = 1e-4  # 1/m: below this a path is a straight line (radius > 10 km)


def curvature_from_yaw_rate(
    yaw_rate_radps: npt.ArrayLike, speed_mps: npt.ArrayLike, *, min_speed_mps: float
) -> F64:
    """κ = yaw rate / speed (1/m, positive to the left): the path's curvature without a
    steering topic (the USyd bags have none).

    Undefined (NaN) below MIN_SPEED_MPS (`[controller] curvature_min_speed_mps`), where the
    ratio is dominated by noise, and where the yaw rate or speed is; `along_path` takes an
    undefined curvature as straight ahead.
    """
    w = np.asarray(yaw_rate_radps, dtype=np.float64)
    v = np.asarray(speed_mps, dtype=np.float64)
    moving = np.abs(v) >= min_speed_mps
    safe = np.where(moving, v, 1.0)
    return np.where(moving, w / safe, np.nan)


def along_path(
    x_m: npt.ArrayLike, y_m: npt.ArrayLike, curvature: npt.ArrayLike, half_width_m: float
) -> tuple[F64, F64]:
    """(s, d) of points (x, y) for paths of the given curvature (broadcast together).

    s < 0 means the point is behind the vehicle. d = max(0, |offset from the arc| - half
    width). On a curve, s is the arc length to the point's angle around the turn centre
    (in (-πR, πR]); the part of the circle behind the vehicle gives s < 0. An undefined
    (NaN) curvature is a straight path.
    """
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    k = np.asarray(curvature, dtype=np.float64)
    x, y, k = np.broadcast_arrays(x, y, k)
    straight = ~(np.abs(k) >= STRAIGHT_CURVATURE)  # NaN: straight
    k_safe = np.where(straight, 1.0, k)
    radius = 1.0 / k_safe  # signed: centre at (0, radius)
    # angle around the centre from the vehicle (at angle -pi/2 seen from a left-turn centre)
    vx, vy = x, y - radius
    ux, uy = np.zeros_like(radius), -radius
    phi = np.arctan2(ux * vy - uy * vx, ux * vx + uy * vy)
    s_curve = np.abs(radius) * phi * np.sign(k_safe)
    offset_curve = np.abs(np.hypot(vx, vy) - np.abs(radius))
    s = np.where(straight, x, s_curve)
    offset = np.where(straight, np.abs(y), offset_curve)
    d = np.maximum(0.0, offset - half_width_m)
    return s, d

"""Odometry columns from raw arrays: heading, curvature and GPS joined by time.

Pure numpy: no files, no bag library. Times are float64 seconds on the bag's clock.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

MPS_TO_KPH = 3.6


def yaw_from_quaternion(xyzw: F64) -> F64:
    """Heading (rad, about z) of (n, 4) quaternions x, y, z, w; NaN rows stay NaN."""
    x, y, z, w = xyzw[:, 0], xyzw[:, 1], xyzw[:, 2], xyzw[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def curvature(speed_mps: F64, yaw_rate_radps: F64, *, min_speed_mps: float) -> F64:
    """κ = yaw rate / speed (1/m): the path's curvature where no steering angle is recorded.

    Undefined (NaN) below `min_speed_mps`, where the ratio is dominated by noise.
    """
    moving = np.abs(speed_mps) >= min_speed_mps
    safe = np.where(moving, speed_mps, 1.0)
    return np.where(moving, yaw_rate_radps / safe, np.nan)

"""Odometry columns from raw arrays: the heading (curvature is csc.controller.path's).

Pure numpy: no files, no bag library. Times are float64 seconds on the bag's clock.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def yaw_from_quaternion(xyzw: F64) -> F64:
    """Heading (rad, about z) of (n, 4) quaternions x, y, z, w; NaN rows stay NaN."""
    x, y, z, w = xyzw[:, 0], xyzw[:, 1], xyzw[:, 2], xyzw[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))

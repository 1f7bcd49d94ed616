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


def join_by_time(t_s: F64, fix_t_s: F64, values: F64, *, max_gap_s: float) -> F64:
    """`values` (one per fix, (m,) or (m, k)) linearly interpolated at times `t_s`.

    A time gets a value only between two fixes at most `max_gap_s` apart (or exactly at a
    fix); before the first fix, after the last and inside longer gaps it is NaN.
    """
    order = np.argsort(fix_t_s, kind="stable")
    ft, fv = fix_t_s[order], values[order]
    shape = (len(t_s), *fv.shape[1:])
    if len(ft) == 0:
        return np.full(shape, np.nan)
    right = np.searchsorted(ft, t_s, side="right")
    lo = np.clip(right - 1, 0, len(ft) - 1)
    hi = np.clip(right, 0, len(ft) - 1)
    gap = ft[hi] - ft[lo]
    between = (right > 0) & (right < len(ft)) & (gap <= max_gap_s)
    at_fix = (right > 0) & (t_s == ft[lo])
    weight = np.where(gap > 0, (t_s - ft[lo]) / np.where(gap > 0, gap, 1.0), 0.0)
    if fv.ndim > 1:
        weight = weight[:, None]
    out = fv[lo] + weight * (fv[hi] - fv[lo])
    valid = between | at_fix
    if fv.ndim > 1:
        valid = valid[:, None]
    return np.where(valid, out, np.nan).reshape(shape)

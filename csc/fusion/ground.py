"""Self-returns and ground: which lidar points can belong to an object standing on the ground.

All in base_link (x forward, y left, z up), so a tilted lidar needs no special case.
The ground is estimated per cell of a ground-plane grid rather than as one plane, so a
gently sloping or crowned road works: a cell's ground is its lowest point, unless that
point lies higher above the lowest point of the surrounding window of cells than the
steepest slope allows (the cell is then covered by an object: a wall, a person's legs),
where the window's lowest point is taken instead. A point's height is its z above the
ground of its cell.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy import ndimage

F64 = npt.NDArray[np.float64]
Bool = npt.NDArray[np.bool_]


def keep_mask(
    points_base: F64,
    *,
    self_box_min_m: Sequence[float],
    self_box_max_m: Sequence[float],
    max_range_m: float,
) -> Bool:
    """Points outside the vehicle's own box and within `max_range_m` (horizontally).

    NaN coordinates (no return) compare false, so such points are never kept.
    """
    x, y, z = points_base[:, 0], points_base[:, 1], points_base[:, 2]
    (x0, y0, z0), (x1, y1, z1) = self_box_min_m, self_box_max_m
    inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1) & (z >= z0) & (z <= z1)
    return np.asarray(~inside & (x * x + y * y <= max_range_m**2) & ~np.isnan(z))


def ground_z(
    points_base: F64,
    *,
    valid: Bool | None = None,
    cell_m: float,
    window_cells: int,
    max_slope: float,
    extent_m: float,
) -> F64:
    """The local ground height under each point (points within `extent_m` of base_link).

    Only `valid` points (default: all) count as candidates for the lowest point of a cell.
    """
    n = int(np.ceil(2 * extent_m / cell_m)) + 1
    inv = 1.0 / cell_m
    i = ((points_base[:, 0] + extent_m) * inv).astype(np.intp)
    j = ((points_base[:, 1] + extent_m) * inv).astype(np.intp)
    np.clip(i, 0, n - 1, out=i)  # casting truncates toward 0: clipped cells hold no valid point
    np.clip(j, 0, n - 1, out=j)
    flat = i * n + j
    z = points_base[:, 2] if valid is None else np.where(valid, points_base[:, 2], np.inf)
    lowest = np.full(n * n, np.inf)
    np.minimum.at(lowest, flat, z)
    grid = lowest.reshape(n, n)
    window = ndimage.minimum_filter(grid, size=window_cells, mode="constant", cval=np.inf)
    step_m = max_slope * cell_m * (window_cells // 2 + 1)
    with np.errstate(invalid="ignore"):  # inf - inf where a whole window is empty
        ground = np.where(grid - window <= step_m, grid, window)
    return np.asarray(ground.reshape(-1)[flat])

"""Anonymous objects: the obstacle points grouped by Euclidean distance in the ground plane.

The points are binned into ground-plane cells of `cell_m`; occupied cells that touch
(8-neighbours) form one object (connected components of the occupancy grid, scipy's
`ndimage.label`). Two points share an object when a chain of occupied cells joins them:
objects nearer than one cell always merge, objects farther apart than 2√2 cells never
do. The ground plane rather than 3D, because the VLP-16's rings are 2° apart (0.35 m at
10 m, 0.7 m at 20 m): a 3D distance would cut a distant person into one object per ring.

Cluster ids follow the grid's raster order, so they do not depend on the order of the
points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]

EIGHT_NEIGHBOURS = np.ones((3, 3), dtype=bool)


def label_points(xy: F64, *, cell_m: float, min_points: int) -> I64:
    """A cluster id per point (0..K-1), -1 for points of clusters under `min_points`."""
    if len(xy) == 0:
        return np.empty(0, dtype=np.int64)
    x, y = xy[:, 0], xy[:, 1]  # per column: reductions over axis 0 of (N, 2) are slow
    inv = 1.0 / cell_m
    i = ((x - x.min()) * inv).astype(np.intp)
    j = ((y - y.min()) * inv).astype(np.intp)
    grid = np.zeros((int(i.max()) + 1, int(j.max()) + 1), dtype=bool)
    grid[i, j] = True
    cells, count = ndimage.label(grid, structure=EIGHT_NEIGHBOURS)
    raw = cells[i, j].astype(np.intp) - 1
    sizes = np.bincount(raw, minlength=count)
    big = sizes >= min_points
    compact = np.where(big, np.cumsum(big) - 1, -1)
    return np.asarray(compact[raw], dtype=np.int64)


@dataclass(frozen=True, slots=True, eq=False)
class Clusters:
    """Per-cluster summaries, index = cluster id; coordinates in base_link.

    `range_m` is the horizontal distance of the centroid from base_link; `extent_m` the
    size of the axis-aligned box of the points; `ground_z_m` the mean local ground under
    the points.
    """

    centroid_m: F64
    range_m: F64
    min_m: F64
    max_m: F64
    n_points: I64
    ground_z_m: F64

    def __len__(self) -> int:
        return len(self.n_points)

    @property
    def extent_m(self) -> F64:
        """Size (m) of each cluster's axis-aligned box along x, y, z: (K, 3)."""
        return np.asarray(self.max_m - self.min_m)

    @property
    def ids(self) -> I64:
        """The cluster ids 0 … K-1."""
        return np.arange(len(self), dtype=np.int64)


def summarise(points_base: F64, labels: I64, ground_z_m: F64) -> Clusters:
    """Centroid, range, extent, point count and ground height of each cluster."""
    keep = np.flatnonzero(labels >= 0)
    lab, gz = labels[keep], ground_z_m[keep]
    cols = [points_base[keep, i] for i in range(3)]  # contiguous columns
    k = int(lab.max()) + 1 if lab.size else 0
    n = np.bincount(lab, minlength=k)
    safe = np.maximum(n, 1)
    centroid = np.column_stack([np.bincount(lab, cols[i], k) / safe for i in range(3)])
    centroid = centroid.reshape(-1, 3)
    lo = np.full((3, k), np.inf)
    hi = np.full((3, k), -np.inf)
    for i in range(3):  # per coordinate: contiguous columns, no sort
        np.minimum.at(lo[i], lab, cols[i])
        np.maximum.at(hi[i], lab, cols[i])
    return Clusters(
        centroid_m=centroid,
        range_m=np.hypot(centroid[:, 0], centroid[:, 1]),
        min_m=lo.T,
        max_m=hi.T,
        n_points=n.astype(np.int64),
        ground_z_m=np.bincount(lab, gz, k) / safe,
    )

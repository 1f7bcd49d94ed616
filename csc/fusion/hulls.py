"""Concave hulls of clusters in the ground plane (shapely's concave hull, one C call).

A hull's cost grows faster than its number of points, so each cluster's points are first
thinned to one per `cell_m` cell (5 cm: the outline moves by at most that much).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import shapely

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


def concave_hulls(
    xy: F64, labels: I64, ids: npt.ArrayLike, *, ratio: float, cell_m: float = 0.05
) -> dict[int, shapely.Geometry]:
    """The hull of each cluster in `ids` (a Polygon; a LineString or Point if degenerate).

    `xy` and `labels` may be any points with their cluster ids (e.g. only clustered ones).
    """
    wanted = np.unique(np.asarray(ids, dtype=np.int64))
    if wanted.size == 0 or xy.size == 0:
        return {}
    x, y = xy[:, 0], xy[:, 1]
    inv = 1.0 / cell_m
    parts = []
    for c in wanted:  # one pass per wanted cluster (not per point)
        sel = np.flatnonzero(labels == c)
        i = ((x[sel] - x[sel].min()) * inv).astype(np.int64)
        j = ((y[sel] - y[sel].min()) * inv).astype(np.int64)
        _, first = np.unique(i * (int(j.max()) + 1) + j, return_index=True)
        parts.append(np.column_stack([x[sel[first]], y[sel[first]]]))
    geoms = shapely.multipoints(
        np.vstack(parts), indices=np.repeat(np.arange(len(parts)), [len(p) for p in parts])
    )
    hulls = shapely.concave_hull(geoms, ratio=ratio)
    return {int(c): h for c, h in zip(wanted, hulls, strict=True)}

"""`classifyPolygons` (the paper's Algorithm 1): which lidar cluster, if any, is each person box.

For every box and cluster, `n_in` is the number of the cluster's projected points inside
the box and the *overlap* is `n_in / n_image`, the fraction of the cluster's points that
land in the image which fall inside the box. A cluster may validate a box when

* overlap > `cluster_overlap` (0.8): the box takes the whole cluster (mode `cluster`);
* overlap > `points_overlap` (0.3): the box takes only its points of it (mode `points`);
* (with `group_boxes`) the cluster is more than `cluster_overlap` inside the union of all
  person boxes: a group of people in one cluster, each box takes its points (`points`);

and it has at least `min_box_points` points in the box. Of the clusters that may, the box
takes the one with the highest score `n_in × overlap` = n_in² / n_image: the raw number of
overlapped points weighted by the fraction, so a small clutter cluster entirely inside the
box (fraction 1, few points) loses to the person behind it (fraction 0.9, many points),
and a wall (many points, small fraction) is not eligible at all. Each box takes one
cluster at most; a cluster may validate several boxes (a group).

The in-bounds check then compares each box's height with the height a person of
`person_min_height_m` .. `person_max_height_m` standing at the match would have in the
image (the camera model projects the person's feet and head), allowing the factor
`box_height_tolerance` either way; the lower bound is skipped for boxes cut by the
image's top or bottom edge.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from csc.fusion.camera import CameraModel
from csc.fusion.clusters import Clusters

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bool = npt.NDArray[np.bool_]


class MatchMode(StrEnum):
    """What part of the cluster is the pedestrian."""

    CLUSTER = "cluster"
    POINTS = "points"


@dataclass(frozen=True, slots=True)
class MatchThresholds:
    """The thresholds of `classify_polygons` (the [fusion] config keys of the same names)."""

    cluster_overlap: float = 0.8
    points_overlap: float = 0.3
    group_boxes: bool = True
    min_box_points: int = 3


@dataclass(frozen=True, slots=True, eq=False)
class Overlaps:
    """Box x cluster tallies of projected points: `n_in` (M, K), `inside` (M, P)."""

    inside: Bool
    n_in: I64
    n_image: I64
    n_union: I64

    @property
    def fraction(self) -> F64:
        return np.asarray(self.n_in / np.maximum(self.n_image, 1))

    @property
    def union_fraction(self) -> F64:
        return np.asarray(self.n_union / np.maximum(self.n_image, 1))


def overlaps(boxes_xyxy: F64, uv: F64, labels: I64, n_clusters: int) -> Overlaps:
    """Count each cluster's projected points (pixels `uv`, cluster `labels`) in each box."""
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    u, v = uv[:, 0], uv[:, 1]
    inside = (
        (u >= boxes[:, :1]) & (u <= boxes[:, 2:3]) & (v >= boxes[:, 1:2]) & (v <= boxes[:, 3:4])
    )
    rows, cols = np.nonzero(inside)
    k = max(n_clusters, 1)
    n_in = np.bincount(rows * k + labels[cols], minlength=len(boxes) * k).reshape(len(boxes), k)
    union = inside.any(axis=0)
    return Overlaps(
        inside=inside,
        n_in=n_in[:, :n_clusters].astype(np.int64),
        n_image=np.bincount(labels, minlength=n_clusters).astype(np.int64),
        n_union=np.bincount(labels[union], minlength=n_clusters).astype(np.int64),
    )


@dataclass(frozen=True, slots=True, eq=False)
class Matches:
    """One row per validated box: the pedestrian's position in base_link and the evidence.

    `overlap` is the fraction of the cluster's in-image points inside the box; `n_points`
    the points taken as the pedestrian; `range_m` the horizontal distance from base_link,
    `camera_range_m` the distance from the camera; `expected_*_px` the box heights a
    person of the configured heights would give there; `in_bounds` the check's verdict.
    """

    box_id: I64
    cluster_id: I64
    mode: npt.NDArray[np.str_]
    overlap: F64
    n_points: I64
    position_m: F64
    ground_z_m: F64
    box_height_px: F64
    range_m: F64
    camera_range_m: F64
    expected_min_px: F64
    expected_max_px: F64
    in_bounds: Bool

    def __len__(self) -> int:
        return len(self.box_id)

    def take(self, index: npt.ArrayLike) -> Matches:
        """The matches at `index` (a boolean mask or integer positions)."""
        idx = np.asarray(index)
        return Matches(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})


def classify_polygons(
    boxes_xyxy: F64,
    *,
    uv: F64,
    labels: I64,
    points_base: F64,
    clusters: Clusters,
    thresholds: MatchThresholds,
) -> Matches:
    """Validate each person box by its best cluster (module docstring); bounds not checked.

    `uv`, `labels` and `points_base` describe the clustered points that project into the
    image: pixels, cluster id and base_link position.
    """
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    tab = overlaps(boxes, uv, labels, len(clusters))
    frac = tab.fraction
    eligible = frac > thresholds.points_overlap
    if thresholds.group_boxes:
        eligible |= tab.union_fraction[None, :] > thresholds.cluster_overlap
    eligible &= tab.n_in >= thresholds.min_box_points
    score = np.where(eligible, tab.n_in * frac, -1.0)
    if score.size == 0:
        return _empty()
    best = np.argmax(score, axis=1)
    rows = np.arange(len(boxes))
    box_id = np.flatnonzero(score[rows, best] > 0)
    cluster_id = best[box_id]
    overlap = frac[box_id, cluster_id]
    whole = overlap > thresholds.cluster_overlap
    # points mode: the centroid of the cluster's points inside the box
    weights = tab.inside[box_id] & (labels[None, :] == cluster_id[:, None])
    n_in = weights.sum(axis=1)
    in_box = (weights.astype(np.float64) @ points_base) / np.maximum(n_in, 1)[:, None]
    position = np.where(whole[:, None], clusters.centroid_m[cluster_id], in_box)
    n = len(box_id)
    nan = np.full(n, np.nan)
    return Matches(
        box_id=box_id.astype(np.int64),
        cluster_id=cluster_id.astype(np.int64),
        mode=np.where(whole, MatchMode.CLUSTER.value, MatchMode.POINTS.value),
        overlap=overlap,
        n_points=np.where(whole, clusters.n_points[cluster_id], n_in).astype(np.int64),
        position_m=position.reshape(-1, 3),
        ground_z_m=clusters.ground_z_m[cluster_id],
        box_height_px=boxes[box_id, 3] - boxes[box_id, 1],
        range_m=np.hypot(position[:, 0], position[:, 1]),
        camera_range_m=nan.copy(),
        expected_min_px=nan.copy(),
        expected_max_px=nan.copy(),
        in_bounds=np.ones(n, dtype=bool),
    )


def _empty() -> Matches:
    i, f = np.empty(0, dtype=np.int64), np.empty(0)
    return Matches(
        box_id=i,
        cluster_id=i,
        mode=np.empty(0, dtype="<U7"),
        overlap=f,
        n_points=i,
        position_m=np.empty((0, 3)),
        ground_z_m=f,
        box_height_px=f,
        range_m=f,
        camera_range_m=f,
        expected_min_px=f,
        expected_max_px=f,
        in_bounds=np.empty(0, dtype=bool),
    )


def person_height_px(
    xy_m: F64, ground_z_m: F64, height_m: float, *, camera: CameraModel, base_to_camera: F64
) -> F64:
    """Image height (pixels) of a person `height_m` tall standing at each (x, y) on the ground.

    The feet and head are projected without clipping to the image; NaN where either is
    outside the camera model's domain (behind the camera).
    """
    n = len(xy_m)
    feet = np.column_stack([xy_m, ground_z_m])
    head = np.column_stack([xy_m, ground_z_m + height_m])
    both = np.vstack([feet, head])
    cam = both @ base_to_camera[:3, :3].T + base_to_camera[:3, 3]
    uv, _ = camera.project(cam)
    return np.asarray(np.linalg.norm(uv[:n] - uv[n:], axis=1))


def check_bounds(
    matches: Matches,
    boxes_xyxy: F64,
    *,
    camera: CameraModel,
    base_to_camera: F64,
    min_height_m: float,
    max_height_m: float,
    tolerance: float,
    edge_px: float = 2.0,
) -> Matches:
    """Fill the expected heights and the camera range, and decide `in_bounds`."""
    if len(matches) == 0:
        return matches
    xy, gz = matches.position_m[:, :2], matches.ground_z_m
    lo = person_height_px(xy, gz, min_height_m, camera=camera, base_to_camera=base_to_camera)
    hi = person_height_px(xy, gz, max_height_m, camera=camera, base_to_camera=base_to_camera)
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)[matches.box_id]
    cut = (boxes[:, 1] <= edge_px) | (boxes[:, 3] >= camera.height - 1 - edge_px)
    h = matches.box_height_px
    with np.errstate(invalid="ignore"):
        too_short = ~cut & (h < lo / tolerance)
        too_tall = h > hi * tolerance
    cam = matches.position_m @ base_to_camera[:3, :3].T + base_to_camera[:3, 3]
    return replace(
        matches,
        camera_range_m=np.linalg.norm(cam, axis=1),
        expected_min_px=lo,
        expected_max_px=hi,
        in_bounds=~(too_short | too_tall),
    )

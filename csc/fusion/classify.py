"""`classifyPolygons` (the paper's Algorithm 1): which lidar cluster, if any, is each person box.

For every box and cluster, `n_in` is the number of the cluster's projected points inside
the box and the *overlap* is `n_in / n_image`, the fraction of the cluster's points that
land in the image which fall inside the box. A cluster may validate a box when

* overlap > `cluster_overlap` (0.8): the box takes the whole cluster (mode `cluster`);
* overlap > `points_overlap` (0.3): the box takes only its points of it (mode `points`);
* (with `group_boxes`) the cluster is more than `cluster_overlap` inside the union of all
  person boxes: a group of people in one cluster, each box takes its points (`points`),
  provided `min_box_points` of them are its own (in no other box): the box of someone
  hidden behind a nearer person does not take that person's points a second time;

and it has at least `min_box_points` points in the box. Of the clusters that may, the box
takes the one with the highest score `n_in × overlap` = n_in² / n_image: the raw number of
overlapped points weighted by the fraction, so a small clutter cluster entirely inside the
box (fraction 1, few points) loses to the person behind it (fraction 0.9, many points),
and a wall (many points, small fraction) is not eligible at all. Clusters whose *feet*
agree with the box come first, whatever their score: the ground point under the centroid
of their points in the box projects within `feet_tolerance` box heights of the box's
bottom edge (every cluster agrees with a box cut by the image's bottom edge). So a tree
trunk or pole in front of a farther person loses to the person, while a box with no
agreeing cluster still takes its best one, for the in-bounds and sanity checks to judge.
Each box takes one cluster at most; a cluster may validate several boxes (a group).

The match's position is the body axis: the centroid of the points taken (the whole
cluster's, or the cluster's points in the box) moved `pi/4 * body_radius_m` away from the
lidar, horizontally, because the lidar sees only the near half of a body (`body_axis`).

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

from csc.config import FusionConfig
from csc.fusion.camera import CameraModel
from csc.fusion.clusters import Clusters
from csc.fusion.extrinsics import apply

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Bool = npt.NDArray[np.bool_]


class MatchMode(StrEnum):
    """What part of the cluster is the pedestrian."""

    CLUSTER = "cluster"
    POINTS = "points"


@dataclass(frozen=True, slots=True)
class MatchThresholds:
    """The thresholds of `classify_polygons`: the [fusion] config keys of the same names."""

    cluster_overlap: float
    points_overlap: float
    group_boxes: bool
    min_box_points: int
    feet_tolerance: float
    body_radius_m: float

    @classmethod
    def of(cls, config: FusionConfig) -> MatchThresholds:
        """The thresholds a [fusion] config sets."""
        return cls(**{f.name: getattr(config, f.name) for f in fields(cls)})


@dataclass(frozen=True, slots=True, eq=False)
class Overlaps:
    """Box x cluster tallies of projected points: `n_in` (M, K), `inside` (M, P).

    `n_own` (M, K) counts those of the `n_in` points that lie in no other box; `sum_m`
    (M, K, 3) is the sum of the base_link positions of each cluster's points in each box
    (zeros when no positions were given), so `sum_m / n_in` is their centroid.
    """

    inside: Bool
    n_in: I64
    n_own: I64
    n_image: I64
    n_union: I64
    sum_m: F64

    @property
    def fraction(self) -> F64:
        """The overlap (M, K): share of each cluster's in-image points inside each box (0: none)."""
        return np.asarray(self.n_in / np.maximum(self.n_image, 1))

    @property
    def union_fraction(self) -> F64:
        """Per cluster (K): share of its in-image points inside any box (0 if none)."""
        return np.asarray(self.n_union / np.maximum(self.n_image, 1))


def overlaps(
    boxes_xyxy: F64, uv: F64, labels: I64, n_clusters: int, points_base: F64 | None = None
) -> Overlaps:
    """Count each cluster's projected points (pixels `uv`, cluster `labels`) in each box.

    With `points_base` (the points' positions), also sum their positions per box and cluster.
    """
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    u, v = uv[:, 0], uv[:, 1]
    inside = (
        (u >= boxes[:, :1]) & (u <= boxes[:, 2:3]) & (v >= boxes[:, 1:2]) & (v <= boxes[:, 3:4])
    )
    rows, cols = np.nonzero(inside)
    k = max(n_clusters, 1)
    pair = rows * k + labels[cols]
    size = len(boxes) * k
    n_in = np.bincount(pair, minlength=size).reshape(len(boxes), k)
    own = inside.sum(axis=0)[cols] == 1
    n_own = np.bincount(pair[own], minlength=size).reshape(len(boxes), k)
    sums = np.zeros((len(boxes), n_clusters, 3))
    if points_base is not None:
        for i in range(3):  # per coordinate: bincount takes 1-D weights
            w = np.bincount(pair, points_base[cols, i], minlength=size)
            sums[:, :, i] = w.reshape(len(boxes), k)[:, :n_clusters]
    union = inside.any(axis=0)
    return Overlaps(
        inside=inside,
        n_in=n_in[:, :n_clusters].astype(np.int64),
        n_own=n_own[:, :n_clusters].astype(np.int64),
        n_image=np.bincount(labels, minlength=n_clusters).astype(np.int64),
        n_union=np.bincount(labels[union], minlength=n_clusters).astype(np.int64),
        sum_m=sums,
    )


@dataclass(frozen=True, slots=True, eq=False)
class Matches:
    """One row per validated box: the pedestrian's position in base_link and the evidence.

    `overlap` is the fraction of the cluster's in-image points inside the box; `n_points`
    the points taken as the pedestrian; `range_m` the horizontal distance from base_link,
    `camera_range_m` the distance from the camera; `expected_*_px` the box heights a
    person of the configured heights would give there; `in_bounds` the check's verdict;
    `box_cut` whether the box touches the image's top or bottom edge (its height is then
    only a lower bound of the person's).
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
    box_cut: Bool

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
    camera: CameraModel | None = None,
    base_to_camera: F64 | None = None,
    sensor_origin_m: F64 | None = None,
) -> Matches:
    """Validate each person box by its best cluster (module docstring); bounds not checked.

    `uv`, `labels` and `points_base` describe the clustered points that project into the
    image: pixels, cluster id and base_link position. With `camera` and `base_to_camera`
    the clusters whose feet agree with the box's bottom edge are preferred;
    `sensor_origin_m` (the lidar in base_link, default its origin) is where the body axis
    is pushed back from.
    """
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    tab = overlaps(boxes, uv, labels, len(clusters), points_base)
    frac = tab.fraction
    eligible = frac > thresholds.points_overlap
    if thresholds.group_boxes:  # a group: the box needs points that are its own
        group = tab.union_fraction[None, :] > thresholds.cluster_overlap
        eligible |= group & (tab.n_own >= thresholds.min_box_points)
    eligible &= tab.n_in >= thresholds.min_box_points
    score = np.where(eligible, tab.n_in * frac, -1.0)
    if score.size == 0:
        return _empty()
    pair_m = tab.sum_m / np.maximum(tab.n_in, 1)[:, :, None]
    if camera is not None and base_to_camera is not None and thresholds.feet_tolerance > 0:
        feet = feet_agree(
            boxes,
            pair_m,
            clusters.ground_z_m,
            eligible,
            camera=camera,
            base_to_camera=base_to_camera,
            tolerance=thresholds.feet_tolerance,
        )
        score = np.where(feet, score + score.max() + 1.0, score)
    best = np.argmax(score, axis=1)
    rows = np.arange(len(boxes))
    box_id = np.flatnonzero(score[rows, best] > 0)
    cluster_id = best[box_id]
    overlap = frac[box_id, cluster_id]
    whole = overlap > thresholds.cluster_overlap
    # points mode: the centroid of the cluster's points inside the box
    surface = np.where(
        whole[:, None], clusters.centroid_m[cluster_id], pair_m[box_id, cluster_id]
    ).reshape(-1, 3)
    origin = np.zeros(3) if sensor_origin_m is None else np.asarray(sensor_origin_m)
    position = body_axis(surface, origin, thresholds.body_radius_m)
    n = len(box_id)
    nan = np.full(n, np.nan)
    return Matches(
        box_id=box_id.astype(np.int64),
        cluster_id=cluster_id.astype(np.int64),
        mode=np.where(whole, MatchMode.CLUSTER.value, MatchMode.POINTS.value),
        overlap=overlap,
        n_points=np.where(
            whole, clusters.n_points[cluster_id], tab.n_in[box_id, cluster_id]
        ).astype(np.int64),
        position_m=position,
        ground_z_m=clusters.ground_z_m[cluster_id],
        box_height_px=boxes[box_id, 3] - boxes[box_id, 1],
        range_m=np.hypot(position[:, 0], position[:, 1]),
        camera_range_m=nan.copy(),
        expected_min_px=nan.copy(),
        expected_max_px=nan.copy(),
        in_bounds=np.ones(n, dtype=bool),
        box_cut=np.zeros(n, dtype=bool),
    )


def body_axis(surface_m: F64, sensor_origin_m: F64, radius_m: float) -> F64:
    """The body axis behind the centroid of the lidar returns on a body of `radius_m`.

    A lidar samples a round body evenly in azimuth, i.e. evenly across its width as seen
    from the sensor, so the returns' centroid lies (pi/4) * radius in front of the axis
    (the mean depth of a half circle sampled evenly across its diameter): move it that
    far away from the sensor, horizontally.
    """
    out = np.array(surface_m, dtype=np.float64).reshape(-1, 3)
    if radius_m <= 0 or len(out) == 0:
        return out
    d = out[:, :2] - sensor_origin_m[:2]
    norm = np.hypot(d[:, 0], d[:, 1])
    unit = d / np.maximum(norm, 1e-9)[:, None]
    out[:, :2] += unit * (np.pi / 4 * radius_m)
    return out


def feet_agree(
    boxes_xyxy: F64,
    pair_m: F64,
    ground_z_m: F64,
    eligible: Bool,
    *,
    camera: CameraModel,
    base_to_camera: F64,
    tolerance: float,
    edge_px: float = 2.0,
) -> Bool:
    """(M, K): the box's bottom edge is within `tolerance` box heights of the feet of a person
    standing at the centroid of the cluster's points in the box (eligible pairs only).

    A box cut by the image's bottom edge shows no feet: every eligible cluster agrees.
    """
    out = np.zeros(eligible.shape, dtype=bool)
    m, k = np.nonzero(eligible)
    if m.size == 0:
        return out
    feet = np.column_stack([pair_m[m, k, :2], ground_z_m[k]])
    cam = apply(base_to_camera, feet)
    uv, valid = camera.project(cam)
    box = boxes_xyxy[m]
    cut = box[:, 3] >= camera.height - 1 - edge_px
    with np.errstate(invalid="ignore"):
        near = valid & (np.abs(uv[:, 1] - box[:, 3]) <= tolerance * (box[:, 3] - box[:, 1]))
    out[m, k] = near | cut
    return out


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
        box_cut=np.empty(0, dtype=bool),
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
    cam = apply(base_to_camera, both)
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
    cam = apply(base_to_camera, matches.position_m)
    return replace(
        matches,
        camera_range_m=np.linalg.norm(cam, axis=1),
        expected_min_px=lo,
        expected_max_px=hi,
        in_bounds=~(too_short | too_tall),
        box_cut=cut,
    )

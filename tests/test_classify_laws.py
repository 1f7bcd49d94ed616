"""classifyPolygons' rules that classify.py's docstrings state, with known answers (what
`make mutate` found unpinned): the overlap thresholds and their boundaries, the score,
groups, the tallies and the body axis."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import numpy.typing as npt
import pytest

from csc.fusion.classify import MatchThresholds, body_axis, classify_polygons, overlaps
from csc.fusion.clusters import Clusters

F64 = npt.NDArray[np.float64]
T = MatchThresholds(
    cluster_overlap=0.8,
    points_overlap=0.3,
    group_boxes=False,
    min_box_points=3,
    feet_tolerance=0.0,
    body_radius_m=0.0,
)


def scene(
    layout: list[tuple[int, int, float]],
) -> tuple[F64, F64, npt.NDArray[np.int64], F64, Clusters]:
    """Clusters of N points, IN of them inside box B (boxes 10 px wide, 20 px apart; the
    rest far outside every box); cluster k's points stand at x = 10 + k m, y = the point's
    index / 10, z = 1 m. LAYOUT: (n, in, box)."""
    n_boxes = int(max(b for _, _, b in layout)) + 1
    boxes = np.array([[20.0 * b, 0.0, 20.0 * b + 10, 10.0] for b in range(n_boxes)])
    uv, labels, base = [], [], []
    for k, (n, n_in, b) in enumerate(layout):
        for i in range(n):
            uv.append([20.0 * b + 5 if i < n_in else 1000.0 + i, 5.0])
            labels.append(k)
            base.append([10.0 + k, i / 10, 1.0])
    pts = np.array(base)
    lab = np.array(labels, dtype=np.int64)
    k_n = len(layout)
    up = np.array([0.0, 0.0, 0.5])
    cent = np.array([pts[lab == k].mean(axis=0) + up for k in range(k_n)])
    clusters = Clusters(
        centroid_m=cent,
        range_m=np.hypot(cent[:, 0], cent[:, 1]),
        min_m=cent - 0.3,
        max_m=cent + 0.3,
        n_points=np.array([n for n, _, _ in layout], dtype=np.int64),
        ground_z_m=np.zeros(k_n),
    )
    return boxes, np.array(uv), lab, pts, clusters


def test_overlap_thresholds_and_minimum_points_at_their_boundaries() -> None:
    # overlap 0.9, 0.5, exactly 0.8, exactly 0.3; 3 points (the minimum), 2 points
    boxes, uv, lab, pts, cl = scene(
        [(10, 9, 0), (10, 5, 1), (10, 8, 2), (10, 3, 3), (3, 3, 4), (2, 2, 5)]
    )
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T)
    assert m.box_id.tolist() == [0, 1, 2, 4] and m.cluster_id.tolist() == [0, 1, 2, 4]
    assert m.mode.tolist() == ["cluster", "points", "points", "cluster"]
    assert m.overlap.tolist() == pytest.approx([0.9, 0.5, 0.8, 1.0])
    assert m.n_points.tolist() == [10, 5, 8, 3]
    assert m.n_points.dtype == np.int64 and m.box_id.dtype == np.int64
    # the whole cluster: its centroid; points: the centroid of those in the box
    want = [cl.centroid_m[0], pts[10:15].mean(axis=0), pts[20:28].mean(axis=0), cl.centroid_m[4]]
    np.testing.assert_allclose(m.position_m, np.array(want))
    np.testing.assert_allclose(m.range_m, np.hypot(m.position_m[:, 0], m.position_m[:, 1]))
    assert m.box_height_px.tolist() == [10.0] * 4
    np.testing.assert_array_equal(m.ground_z_m, cl.ground_z_m[[0, 1, 2, 4]])
    assert m.in_bounds.all() and not m.box_cut.any()
    assert np.isnan(m.camera_range_m).all() and np.isnan(m.expected_min_px).all()


def test_the_box_takes_the_cluster_with_most_points_times_overlap() -> None:
    # one box: clutter (4 of 4 inside: 4 x 1), a person (18 of 20: 18 x 0.9 = 16.2), a wall
    # (25 of 100: many points, overlap 0.25, not eligible)
    boxes, uv, lab, pts, cl = scene([(4, 4, 0), (20, 18, 0), (100, 25, 0)])
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T)
    assert m.cluster_id.tolist() == [1] and m.mode.tolist() == ["cluster"]
    alone = classify_polygons(
        boxes,
        uv=uv[lab == 2],
        labels=np.zeros(100, np.int64),
        points_base=pts[lab == 2],
        clusters=Clusters(
            cl.centroid_m[2:],
            cl.range_m[2:],
            cl.min_m[2:],
            cl.max_m[2:],
            cl.n_points[2:],
            cl.ground_z_m[2:],
        ),
        thresholds=T,
    )
    assert len(alone) == 0  # the wall alone validates nothing


def _group(n_boxes: int) -> tuple[F64, F64, npt.NDArray[np.int64], F64, Clusters]:
    """One cluster of 40 points, 9 in each of N_BOXES boxes (each 0.225 of it), the rest out."""
    uv = np.array(
        [[20.0 * (i // 9) + 5 if i < 9 * n_boxes else 1000.0 + i, 5.0] for i in range(40)]
    )
    boxes = np.array([[20.0 * b, 0.0, 20.0 * b + 10, 10.0] for b in range(n_boxes)])
    pts = np.column_stack([np.full(40, 8.0), np.arange(40) / 10, np.ones(40)])
    cent = pts.mean(axis=0, keepdims=True)
    cl = Clusters(
        cent, np.hypot(cent[:, 0], cent[:, 1]), cent - 1, cent + 1, np.array([40]), np.zeros(1)
    )
    return boxes, uv, np.zeros(40, np.int64), pts, cl


def test_a_group_in_one_cluster_validates_each_box_with_its_own_points() -> None:
    on = MatchThresholds(0.8, 0.3, True, 3, 0.0, 0.0)
    boxes, uv, lab, pts, cl = _group(4)  # 36 of 40 inside the boxes: 0.9 > 0.8
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=on)
    assert m.box_id.tolist() == [0, 1, 2, 3] and m.mode.tolist() == ["points"] * 4
    assert m.n_points.tolist() == [9] * 4
    off = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T)
    assert len(off) == 0  # each box alone holds too little of the cluster
    boxes3, uv3, *_ = _group(3)
    few = classify_polygons(boxes3, uv=uv3, labels=lab, points_base=pts, clusters=cl, thresholds=on)
    assert len(few) == 0  # 27 of 40 (0.675) inside the boxes: not a group
    # a fifth box over the first one (someone hidden behind): none of its points is its own
    hidden = np.vstack([boxes, boxes[:1]])
    m = classify_polygons(hidden, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=on)
    assert m.box_id.tolist() == [1, 2, 3]  # the first box's points are no longer its own


def test_overlaps_tallies_known_answer() -> None:
    boxes = np.array([[0.0, 0.0, 10.0, 10.0], [5.0, 0.0, 15.0, 10.0]])
    uv = np.array([[1.0, 1.0], [6.0, 5.0], [12.0, 5.0], [10.0, 10.0], [50.0, 5.0], [7.0, 2.0]])
    labels = np.array([0, 0, 0, 1, 1, 2])
    base = np.arange(18, dtype=np.float64).reshape(6, 3)
    tab = overlaps(boxes, uv, labels, 3, base)
    # box 0 holds points 0, 1, 3 (its edge counts), 5; box 1 holds 1, 2, 3, 5
    assert tab.n_in.tolist() == [[2, 1, 1], [2, 1, 1]]
    assert tab.n_own.tolist() == [[1, 0, 0], [1, 0, 0]]  # points 1, 3, 5 are in both
    assert tab.n_image.tolist() == [3, 2, 1] and tab.n_union.tolist() == [3, 1, 1]
    assert tab.sum_m[0, 0].tolist() == (base[0] + base[1]).tolist()
    assert tab.sum_m[1, 0].tolist() == (base[1] + base[2]).tolist()
    assert tab.sum_m[1, 2].tolist() == base[5].tolist()
    assert tab.fraction == pytest.approx(np.array([[2 / 3, 0.5, 1.0], [2 / 3, 0.5, 1.0]]))
    assert tab.union_fraction.tolist() == pytest.approx([1.0, 0.5, 1.0])
    none = overlaps(boxes, uv, labels, 3)
    assert not none.sum_m.any() and none.sum_m.shape == (2, 3, 3)


def test_body_axis_is_pi_over_4_radii_behind_the_returns() -> None:
    surface = np.array([[10.0, 0.0, 1.0], [3.0, 4.0, 0.5]])
    got = body_axis(surface, np.zeros(3), 0.4)
    shift = math.pi / 4 * 0.4
    np.testing.assert_allclose(
        got, [[10.0 + shift, 0.0, 1.0], [3.0 + 0.6 * shift, 4.0 + 0.8 * shift, 0.5]]
    )
    # away from the sensor, horizontally, wherever it is
    moved = body_axis(surface[:1], np.array([10.0, -2.0, 1.5]), 0.4)
    np.testing.assert_allclose(moved, [[10.0, shift, 1.0]])
    assert body_axis(surface, np.zeros(3), 0.0).tolist() == surface.tolist()


def test_no_match_has_the_columns_and_types_of_matches() -> None:
    boxes, uv, lab, pts, cl = scene([(10, 9, 0)])
    some = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T)
    for none in (
        classify_polygons(boxes[:0], uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T),
        classify_polygons(
            boxes + 500, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T
        ),
    ):
        assert len(none) == 0
        for f in fields(some):
            got, want = getattr(none, f.name), getattr(some, f.name)
            assert got.dtype.kind == want.dtype.kind, f.name
            assert got.shape == (0, *want.shape[1:]), f.name
        assert none.mode.dtype.itemsize >= np.dtype("<U7").itemsize  # room for "cluster"

"""classifyPolygons' rules that classify.py's docstrings state, with known answers (what
`make mutate` found unpinned): the overlap thresholds and their boundaries, the score,
groups, the tallies and the body axis."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import numpy.typing as npt
import pytest

from csc.fusion.camera import CameraModel, DistortionModel
from csc.fusion.classify import (
    Matches,
    MatchThresholds,
    body_axis,
    check_bounds,
    classify_polygons,
    feet_agree,
    overlaps,
)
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


def test_box_edges_count_and_tallies_are_integers() -> None:
    boxes = np.array([[0.0, 0.0, 10.0, 10.0]])
    uv = np.array([[0.0, 0.0], [10.0, 10.0], [-0.01, 5.0], [5.0, -0.01]])
    tab = overlaps(boxes, uv, np.zeros(4, np.int64), 1)
    assert tab.inside.tolist() == [[True, True, False, False]]  # all four edges are inside
    for f in ("n_in", "n_own", "n_image", "n_union"):
        assert getattr(tab, f).dtype == np.int64, f


def test_integer_boxes_and_a_single_point_in_points_mode() -> None:
    # a 3-point cluster with 1 point in the box (overlap 1/3, score 1/3): with a minimum of
    # one point the box takes that point, at its own position
    boxes, uv, lab, pts, cl = scene([(3, 1, 0)])
    one = MatchThresholds(0.8, 0.3, False, 1, 0.0, 0.0)
    m = classify_polygons(
        boxes.astype(np.int64), uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=one
    )
    assert m.mode.tolist() == ["points"] and m.n_points.tolist() == [1]
    np.testing.assert_allclose(m.position_m, pts[:1])
    assert m.box_height_px.dtype == np.float64


def test_score_is_points_times_overlap_not_points_over_overlap() -> None:
    # 10 of 10 (score 10) against 12 of 30 (0.4: score 4.8, where 12 / 0.4 would be 30)
    boxes, uv, lab, pts, cl = scene([(10, 10, 0), (30, 12, 0)])
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=T)
    assert m.cluster_id.tolist() == [0]


def test_group_boundaries() -> None:
    on = MatchThresholds(0.8, 0.3, True, 9, 0.0, 0.0)
    boxes, uv, lab, pts, cl = _group(4)  # 9 own points each: exactly the minimum
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=on)
    assert m.box_id.tolist() == [0, 1, 2, 3]
    # 32 of 40 inside the boxes: exactly 0.8, not more: not a group
    uv8 = uv.copy()
    uv8[[8, 17, 26, 35], 0] = 2000.0
    on8 = MatchThresholds(0.8, 0.3, True, 3, 0.0, 0.0)
    m = classify_polygons(boxes, uv=uv8, labels=lab, points_base=pts, clusters=cl, thresholds=on8)
    assert len(m) == 0


def test_the_body_axis_from_the_default_and_a_given_sensor_origin() -> None:
    boxes, uv, lab, pts, cl = scene([(10, 9, 0)])
    r = MatchThresholds(0.8, 0.3, False, 3, 0.0, 0.4)
    c = cl.centroid_m[0]
    m = classify_polygons(boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=r)
    np.testing.assert_allclose(m.position_m, [body_axis(c[None], np.zeros(3), 0.4)[0]])
    at = np.array([c[0], c[1] - 2.0, 1.5])  # the sensor level with the centroid, 2 m right
    m = classify_polygons(
        boxes, uv=uv, labels=lab, points_base=pts, clusters=cl, thresholds=r, sensor_origin_m=at
    )
    np.testing.assert_allclose(m.position_m, [c + np.array([0.0, math.pi / 4 * 0.4, 0.0])])
    # integer input, and a return closer than 1 m to the sensor
    near = body_axis(np.array([[0, 0, 1], [0.5, 0, 1]]), np.zeros(3), 0.4)
    np.testing.assert_allclose(near[1], [0.5 + math.pi / 4 * 0.4, 0.0, 1.0])
    whole = body_axis(np.array([[2, 0, 1]]), np.zeros(3), 0.4)  # integer metres
    np.testing.assert_allclose(whole, [[2.0 + math.pi / 4 * 0.4, 0.0, 1.0]])


F_PX, CX, CY, W_PX, H_PX = 500.0, 320.0, 240.0, 640, 480
# base_link (x ahead, y left, z up) to the optical frame of a camera 1.5 m up, looking ahead
BASE_TO_CAMERA = np.array(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.5], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


def _camera() -> CameraModel:
    k = np.array([[F_PX, 0.0, CX], [0.0, F_PX, CY], [0.0, 0.0, 1.0]])
    return CameraModel(DistortionModel.PLUMB_BOB, k, np.zeros(5), W_PX, H_PX)


def test_feet_agree_within_the_tolerance_of_the_box_height() -> None:
    # cluster 0 at 10 m (feet at v = 240 + 500·1.5/10 = 315), cluster 1 at 5 m (v = 390)
    pair = np.zeros((4, 2, 3))
    pair[:, 0, 0], pair[:, 1, 0] = 10.0, 5.0
    pair[3, 0, 0] = -5.0  # behind the camera: no feet to see
    boxes = np.array(
        [
            [0.0, 235.0, 10.0, 315.0],  # bottom on cluster 0's feet
            [0.0, 255.0, 10.0, 335.0],  # 20 px below: exactly 0.25 of its 80 px
            [0.0, 397.0, 10.0, 477.0],  # cut by the image's bottom edge (479 - 2)
            [0.0, 396.5, 10.0, 476.5],  # not quite cut
        ]
    )
    eligible = np.ones((4, 2), dtype=bool)
    eligible[0, 1] = False
    got = feet_agree(
        boxes,
        pair,
        np.zeros(2),
        eligible,
        camera=_camera(),
        base_to_camera=BASE_TO_CAMERA,
        tolerance=0.25,
    )
    assert got.dtype == np.bool_
    assert got.tolist() == [[True, False], [True, False], [True, True], [False, False]]
    only = np.zeros((4, 2), dtype=bool)
    only[0, 0] = True
    one = feet_agree(
        boxes,
        pair,
        np.zeros(2),
        only,
        camera=_camera(),
        base_to_camera=BASE_TO_CAMERA,
        tolerance=0.25,
    )
    assert one.tolist() == [[True, False], [False, False], [False, False], [False, False]]


def test_a_cluster_whose_feet_agree_beats_a_higher_score() -> None:
    # a pole at 5 m wholly in the box (score 20) and a person at 10 m (12 of 13): the box's
    # bottom edge is at the person's feet
    boxes = np.array([[300.0, 225.0, 340.0, 315.0]])
    uv = np.array([[320.0, 300.0]] * 32 + [[900.0, 5.0]])
    lab = np.array([0] * 20 + [1] * 13, dtype=np.int64)
    pts = np.array([[5.0, 0.0, 1.0]] * 20 + [[10.0, 0.0, 1.0]] * 13)
    cent = np.array([[5.0, 0.0, 1.0], [10.0, 0.0, 1.0]])
    cl = Clusters(cent, cent[:, 0].copy(), cent - 0.2, cent + 0.2, np.array([20, 13]), np.zeros(2))

    def best(tolerance: float, **camera: object) -> list[int]:
        t = MatchThresholds(0.8, 0.3, False, 3, tolerance, 0.0)
        m = classify_polygons(
            boxes,
            uv=uv,
            labels=lab,
            points_base=pts,
            clusters=cl,
            thresholds=t,
            **camera,  # type: ignore[arg-type]
        )
        return m.cluster_id.tolist()

    assert best(0.25) == [0]  # no camera: the score alone
    assert best(0.25, camera=_camera(), base_to_camera=BASE_TO_CAMERA) == [1]
    assert best(0.0, camera=_camera(), base_to_camera=BASE_TO_CAMERA) == [0]  # feet off
    assert best(0.25, camera=_camera()) == [0]  # no extrinsics: no feet
    assert best(0.25, base_to_camera=BASE_TO_CAMERA) == [0]


def test_bounds_known_answers_at_their_edges() -> None:
    # a match at 10 m: 1.5 m tall is 75 px, 2.1 m is 105 px; tolerance 1.25: 60 .. 131.25 px
    top = [255.0, 256.0, 183.75, 183.0, 2.0, 2.5, 437.0, 436.5]
    bottom = [315.0, 315.0, 315.0, 315.0, 42.0, 42.5, 477.0, 476.5]
    boxes = np.array([[300.0, t, 340.0, b] for t, b in zip(top, bottom, strict=True)])
    n = len(boxes)
    pos = np.tile([10.0, 0.0, 1.0], (n, 1))
    m = Matches(
        box_id=np.arange(n, dtype=np.int64),
        cluster_id=np.zeros(n, np.int64),
        mode=np.full(n, "cluster"),
        overlap=np.ones(n),
        n_points=np.full(n, 10, np.int64),
        position_m=pos,
        ground_z_m=np.zeros(n),
        box_height_px=boxes[:, 3] - boxes[:, 1],
        range_m=np.full(n, 10.0),
        camera_range_m=np.full(n, np.nan),
        expected_min_px=np.full(n, np.nan),
        expected_max_px=np.full(n, np.nan),
        in_bounds=np.ones(n, bool),
        box_cut=np.zeros(n, bool),
    )
    got = check_bounds(
        m,
        boxes,
        camera=_camera(),
        base_to_camera=BASE_TO_CAMERA,
        min_height_m=1.5,
        max_height_m=2.1,
        tolerance=1.25,
    )
    # 60 px: in; 59: short; 131.25: in; 132: tall; 40 px cut at the top (y1 <= 2) or the
    # bottom (y2 >= 477): no lower bound; 40 px just inside the image: short
    assert got.in_bounds.tolist() == [True, False, True, False, True, False, True, False]
    assert got.box_cut.tolist() == [False] * 4 + [True, False, True, False]
    np.testing.assert_allclose(got.expected_min_px, 75.0)
    np.testing.assert_allclose(got.expected_max_px, 105.0)
    np.testing.assert_allclose(got.camera_range_m, math.hypot(10.0, 0.5))
    assert (
        check_bounds(
            m.take(np.zeros(n, bool)),
            boxes,
            camera=_camera(),
            base_to_camera=BASE_TO_CAMERA,
            min_height_m=1.5,
            max_height_m=2.1,
            tolerance=1.25,
        ).box_id.size
        == 0
    )

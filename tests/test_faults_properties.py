"""Properties of the pure functions the fault suite leans on (the ones no other test states).

Binning of densities, zone labelling and monotonicity in k have their own property tests
(test_profile, test_segments, test_controller); these add the speed bins, the speed
formulas, path projection on arcs, the per-step minimum, classifyPolygons' invariants and
the odometry invariants extraction now guarantees (sorted, finite).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from csc.config import FusionConfig
from csc.controller.path import along_path
from csc.controller.proximity import SpeedLaw, proximity_kph
from csc.fusion.classify import MatchThresholds, classify_polygons
from csc.fusion.clusters import Clusters
from csc.profile.binning import SpeedBins

finite = st.floats(-1e6, 1e6, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.5, 20), st.lists(st.floats(-50, 300), min_size=1, max_size=50))
def test_every_speed_falls_in_the_bin_whose_range_holds_it(width: float, speeds: list[float]):
    bins = SpeedBins.covering(width, max(speeds))
    codes = bins.codes(speeds)
    lower = bins.lower_kph()
    for speed, c in zip(speeds, codes, strict=True):
        s = max(speed, 0.0)
        assert 0 <= c < bins.n_bins
        assert lower[c] <= s + 1e-9
        assert c == bins.n_bins - 1 or s < lower[c] + width + 1e-9


@settings(max_examples=100, deadline=None)
@given(
    a=st.floats(0.1, 5),
    t_r=st.floats(0, 2),
    m=st.floats(0, 5),
    r=st.lists(st.floats(-10, 200), min_size=2, max_size=20),
)
def test_braking_speed_stops_within_the_room_left(a: float, t_r: float, m: float, r: list[float]):
    law = SpeedLaw("braking", a, t_r, m, 3.0)
    ranges = np.sort(np.array(r))
    v = law.speed_mps(ranges)
    assert (v >= -1e-12).all() and (np.diff(v) >= -1e-9).all()  # never negative, monotone
    room = np.maximum(0.0, ranges - m)
    stopping = v * t_r + v * v / (2 * a)  # reaction distance + braking distance
    np.testing.assert_allclose(stopping, room, rtol=1e-9, atol=1e-7)
    ttc = SpeedLaw("ttc", a, t_r, m, 2.5).speed_mps(ranges)
    np.testing.assert_allclose(ttc * 2.5, room, atol=1e-9)


@settings(max_examples=150, deadline=None)
@given(
    radius=st.floats(5, 200),
    left=st.booleans(),
    frac=st.floats(-0.95, 0.95),
    offset=st.floats(-4, 4),
    hw=st.floats(0, 1.5),
)
def test_a_point_beside_an_arc_projects_to_its_arc_length_and_offset(
    radius: float, left: bool, frac: float, offset: float, hw: float
) -> None:
    k = 1 / radius if left else -1 / radius
    s0 = frac * math.pi * radius
    theta = s0 / radius
    r = radius - offset  # offset > 0: towards the turn centre
    x, y = r * math.sin(theta), radius - r * math.cos(theta)
    if not left:
        y = -y
    s, d = along_path(np.array([x]), np.array([y]), np.array([k]), hw)
    np.testing.assert_allclose(s[0], s0, atol=1e-6 * radius)
    np.testing.assert_allclose(d[0], max(0.0, abs(offset) - hw), atol=1e-7 * radius)


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-50, 50), y=st.floats(-20, 20), hw=st.floats(0, 2))
def test_straight_path_is_x_and_lateral_clearance(x: float, y: float, hw: float) -> None:
    s, d = along_path(np.array([x]), np.array([y]), np.array([0.0]), hw)
    assert s[0] == x and d[0] == max(0.0, abs(y) - hw)


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_proximity_is_the_per_step_minimum_of_the_relevant_rows(data: st.DataObject) -> None:
    n = data.draw(st.integers(0, 30))
    steps = np.array(data.draw(st.lists(st.integers(0, 5), min_size=n, max_size=n)), np.intp)
    s = np.array(data.draw(st.lists(st.floats(-10, 50), min_size=n, max_size=n)))
    d = np.array(data.draw(st.lists(st.floats(0, 10), min_size=n, max_size=n)))
    k = data.draw(st.floats(0.1, 10))
    law = SpeedLaw("braking", 1.5, 0.3, 2.0, 3.0)
    out = proximity_kph(steps, s, d, n_steps=6, scale=k, law=law, max_range_m=30.0)
    for step in range(6):
        rows = (steps == step) & (s > 0) & (s <= 30)
        if not rows.any():
            assert np.isnan(out[step])
        else:
            want = (law.speed_mps(s[rows] + k * d[rows]) * 3.6).min()
            np.testing.assert_allclose(out[step], want)


def _clusters(labels: np.ndarray, points: np.ndarray, n: int) -> Clusters:
    cent = np.array(
        [points[labels == i].mean(axis=0) if (labels == i).any() else np.zeros(3) for i in range(n)]
    ).reshape(n, 3)
    return Clusters(
        centroid_m=cent,
        range_m=np.hypot(cent[:, 0], cent[:, 1]),
        min_m=cent.copy(),
        max_m=cent.copy(),
        n_points=np.bincount(labels, minlength=n).astype(np.int64),
        ground_z_m=np.zeros(n),
    )


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_points=st.integers(0, 150),
    n_boxes=st.integers(0, 6),
    n_clusters=st.integers(1, 6),
    group=st.booleans(),
)
def test_classify_polygons_invariants(
    seed: int, n_points: int, n_boxes: int, n_clusters: int, group: bool
) -> None:
    """A box is validated once at most, by a cluster that overlaps it enough; the modes follow
    the thresholds; and the order of the boxes changes nothing but their ids."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0, 100, (n_points, 2))
    labels = rng.integers(0, n_clusters, n_points)
    points = rng.normal(size=(n_points, 3)) + labels[:, None] * 3.0
    xy = rng.uniform(0, 100, (n_boxes, 2))
    boxes = np.hstack([xy, xy + rng.uniform(1, 60, (n_boxes, 2))])
    th = replace(MatchThresholds.of(FusionConfig()), group_boxes=group)
    clusters = _clusters(labels, points, n_clusters)
    args = {"uv": uv, "labels": labels, "points_base": points, "clusters": clusters}
    m = classify_polygons(boxes, thresholds=th, **args)
    assert len(set(m.box_id.tolist())) == len(m)
    assert np.all((m.overlap >= 0) & (m.overlap <= 1))
    assert np.all((m.mode == "cluster") == (m.overlap > th.cluster_overlap))
    if not group:
        assert np.all(m.overlap > th.points_overlap)
    assert np.all(m.n_points >= th.min_box_points)
    order = rng.permutation(n_boxes)
    p = classify_polygons(boxes[order], thresholds=th, **args)
    got = sorted(zip(order[p.box_id].tolist(), p.cluster_id.tolist(), strict=True))
    assert got == sorted(zip(m.box_id.tolist(), m.cluster_id.tolist(), strict=True))

"""3D detection on known scenes: self-returns, sloped ground, clusters, hulls."""

from __future__ import annotations

import numpy as np
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.fusion import usyd_extrinsics
from csc.config import FusionConfig
from csc.fusion import scene as sc
from csc.fusion.clusters import label_points
from csc.fusion.scan import PointLabel, detect_objects

EX = usyd_extrinsics()
CFG = FusionConfig(all_hulls=True)


def test_sloped_ground_is_removed_and_people_on_it_are_kept() -> None:
    ground = sc.Ground(z0_m=-0.4, slope_x=0.08, slope_y=-0.05)  # 8 % up ahead, 5 % to the side
    people = tuple(sc.person(x, y, ground) for x, y in [(6, 2), (12, -3), (9, 5)])
    scan = sc.scan(sc.Scene(ground=ground, cylinders=people), lidar_to_base=EX.lidar_to_base)
    objects = detect_objects(scan.xyz_lidar, lidar_to_base=EX.lidar_to_base, config=CFG)
    label = objects.label
    on_ground = scan.shape_id == sc.GROUND_ID
    kept = label != PointLabel.DROPPED
    assert np.mean(label[on_ground & kept] == PointLabel.GROUND) > 0.995
    assert np.all(label[scan.shape_id == sc.BODY_ID] == PointLabel.DROPPED)  # self-returns
    assert len(objects.clusters) == 3
    for i, p in enumerate(people):
        mine = scan.shape_id == i
        true_ground = ground.z_at(np.array([p.x_m]), np.array([p.y_m]))[0]
        above = mine & (objects.points_base[:, 2] > true_ground + 0.3)  # feet count as ground
        ids = np.unique(label[above])
        assert ids.size == 1 and ids[0] >= 0  # each person is exactly one cluster
        c = ids[0]
        np.testing.assert_allclose(objects.clusters.centroid_m[c, :2], [p.x_m, p.y_m], atol=0.3)
        assert abs(objects.clusters.ground_z_m[c] - true_ground) < 0.15
        hull = objects.hulls[int(c)]
        assert hull.geom_type == "Polygon"
        assert 0.005 < hull.area < 0.2  # the seen half of the 0.5 m footprint (0.196 m²)
        assert hull.distance(shapely.Point(p.x_m, p.y_m)) < 0.3


def test_two_objects_farther_apart_than_the_tolerance_are_two_clusters() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal([5.0, 0.0], 0.1, (50, 2))
    b = rng.normal([5.0, 1.0], 0.1, (50, 2))
    noise = np.array([[20.0, 20.0], [20.1, 20.0]])  # two points: under min_points
    labels = label_points(np.vstack([a, b, noise]), cell_m=0.2, min_points=5)
    assert len(set(labels[:50])) == 1 and len(set(labels[50:100])) == 1
    assert labels[0] != labels[50]
    assert labels[100:].tolist() == [-1, -1]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 300))
def test_clustering_does_not_depend_on_point_order(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-5, 5, (n, 2))
    perm = rng.permutation(n)
    labels = label_points(xy, cell_m=0.4, min_points=3)
    shuffled = label_points(xy[perm], cell_m=0.4, min_points=3)
    np.testing.assert_array_equal(shuffled, labels[perm])

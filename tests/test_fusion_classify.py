"""classifyPolygons, the in-bounds check and the sanity check on known geometry."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st

from bench.fusion import true_boxes, usyd_camera, usyd_extrinsics
from csc.config import FusionConfig, SanityConfig
from csc.fusion import scene as sc
from csc.fusion.classify import Matches, overlaps
from csc.fusion.scan import (
    PEDESTRIAN_COLUMNS,
    ScanFusion,
    detect_objects,
    fuse_camera,
    pedestrian_columns,
)
from csc.sanity import SanityError, SanityFit, apply_sanity, fit_sanity

CAM, EX, CFG = usyd_camera(), usyd_extrinsics(), FusionConfig()


def fuse(scene: sc.Scene, boxes: np.ndarray) -> ScanFusion:
    """The scene's scan fused with BOXES, as extraction's fusion stage does it."""
    scan = sc.scan(scene, lidar_to_base=EX.lidar_to_base)
    objects = detect_objects(scan.xyz_lidar, lidar_to_base=EX.lidar_to_base, config=CFG)
    return fuse_camera(objects, boxes, camera=CAM, base_to_camera=EX.base_to_camera, config=CFG)


def pedestrian_rows(matches: Matches, *, t_s: float, camera: str) -> pd.DataFrame:
    """`pedestrians.parquet` rows (PEDESTRIAN_COLUMNS) of one scan's matches for one camera."""
    n = len(matches)
    columns = pedestrian_columns(matches, t_s=t_s, camera=camera)
    columns["t"] = np.full(n, t_s, dtype=np.float64)
    columns["camera"] = pd.Series([camera] * n, dtype="string")
    columns["mode"] = pd.Series(matches.mode, dtype="string")
    return pd.DataFrame(columns).loc[:, list(PEDESTRIAN_COLUMNS)]


def test_a_person_in_front_of_the_camera_is_matched_at_its_position() -> None:
    scene = sc.Scene(cylinders=(sc.person(8.0, 0.5, sc.Ground()),))
    boxes = true_boxes(scene, CAM, EX, 1)
    fused = fuse(scene, boxes)
    m = fused.matches
    assert len(m) == 1 and len(fused.rejected) == 0
    assert m.box_id.tolist() == [0] and m.mode.tolist() == ["cluster"]
    assert m.overlap[0] > 0.95
    # the lidar sees the near half of the 0.25 m radius cylinder; the match is its axis
    np.testing.assert_allclose(m.position_m[0, :2], [8.0, 0.5], atol=0.05)
    assert m.position_m[0, 2] == pytest.approx(0.9, abs=0.12)
    assert m.range_m[0] == pytest.approx(np.hypot(8.0, 0.5), abs=0.05)
    assert m.expected_min_px[0] < m.box_height_px[0] < m.expected_max_px[0]
    rows = pedestrian_rows(m, t_s=12.5, camera="A0")
    assert tuple(rows.columns) == PEDESTRIAN_COLUMNS
    assert rows.loc[0, "t"] == 12.5 and rows.loc[0, "mode"] == "cluster"
    assert rows.loc[0, "cluster_id"] == m.cluster_id[0]
    hull = fused.objects.hulls[int(m.cluster_id[0])]
    assert hull.distance(shapely.Point(8.0, 0.5)) < 0.3


def test_a_group_of_three_in_one_cluster_validates_three_boxes() -> None:
    g = sc.Ground()
    group = tuple(sc.person(7.0, y, g) for y in (-0.5, 0.0, 0.5))
    boxes = true_boxes(sc.Scene(cylinders=group), CAM, EX, 3)
    fused = fuse(sc.Scene(cylinders=group), boxes)
    m = fused.matches
    assert len(fused.clusters) == 1
    assert sorted(m.box_id.tolist()) == [0, 1, 2]
    assert set(m.cluster_id.tolist()) == {0}
    assert set(m.mode.tolist()) == {"points"}
    order = np.argsort(m.box_id)
    np.testing.assert_allclose(m.position_m[order, 1], [-0.5, 0.0, 0.5], atol=0.2)


def test_a_person_beats_a_small_clutter_cluster_in_its_box() -> None:
    g = sc.Ground()
    walker = sc.person(9.0, 0.0, g)
    bollard = sc.Cylinder(6.0, 0.0, 0.08, 0.0, 1.2)  # inside the box's frustum, nearer
    boxes = true_boxes(sc.Scene(cylinders=(walker,)), CAM, EX, 1)
    fused = fuse(sc.Scene(ground=g, cylinders=(walker, bollard)), boxes)
    assert len(fused.clusters) == 2
    assert fused.matches.range_m[0] == pytest.approx(9.0, abs=0.1)


def person_matches(seed: int) -> pd.DataFrame:
    """True-box matches of people 1.55-1.95 m tall at 4-20 m: the sanity fit's population."""
    rng = np.random.default_rng(seed)
    g = sc.Ground()
    xs = rng.uniform(4, 20, 4)
    people = tuple(
        sc.person(x, y, g, h)
        for x, y, h in zip(
            xs, rng.uniform(-0.3, 0.3, 4) * xs, rng.uniform(1.55, 1.95, 4), strict=True
        )
    )
    scene = sc.Scene(cylinders=people)
    fused = fuse(scene, true_boxes(scene, CAM, EX, len(people)))
    return pedestrian_rows(fused.matches, t_s=float(seed), camera="A0")


def test_a_pole_in_a_person_box_at_another_range_is_rejected() -> None:
    g = sc.Ground()
    ghost = sc.person(8.0, 0.0, g)  # the detector's box; the lidar sees no one there
    box = true_boxes(sc.Scene(cylinders=(ghost,)), CAM, EX, 1)
    # a pole 1.5x farther from the camera (at x = 1.6 m): plausible for the in-bounds
    # check, off the height-range law
    pole = sc.Cylinder(11.0, 0.0, 0.1, 0.0, 4.0)
    pole_fused = fuse(sc.Scene(cylinders=(pole,)), box)
    assert len(pole_fused.matches) == 1  # the in-bounds check lets it through ...
    pole_row = pedestrian_rows(pole_fused.matches, t_s=99.0, camera="A0")
    frame = pd.concat([*(person_matches(s) for s in range(8)), pole_row], ignore_index=True)
    fit = fit_sanity(frame["box_height_px"], frame["camera_range_m"])
    checked = apply_sanity(frame, fit)
    assert not checked["sane"].iloc[-1]  # ... the sanity check rejects it
    assert checked["zscore"].iloc[-1] > SanityConfig().z_limit  # a box too tall for that range
    assert checked["sane"].iloc[:-1].mean() > 0.9
    assert fit.coef[1] == pytest.approx(-1.0, abs=0.15)  # height ∝ 1/range
    # a pole 2.5x farther is already out of bounds: no person that far gives so tall a box
    far = fuse(sc.Scene(cylinders=(sc.Cylinder(20.0, 0.0, 0.1, 0.0, 4.0),)), box)
    assert len(far.matches) == 0 and len(far.rejected) == 1
    assert (
        far.rejected.box_height_px[0] > far.rejected.expected_max_px[0] * CFG.box_height_tolerance
    )


def test_sanity_fit_round_trips_through_json_and_rejects_outliers() -> None:
    rng = np.random.default_rng(0)
    r = rng.uniform(3, 25, 200)
    h = 1010 * rng.uniform(1.55, 1.9, 200) / r
    h[:5] *= 2.5  # boxes far too tall for their range
    for form in ("loglog", "inverse"):
        fit = fit_sanity(h, r, form=form, z_limit=2.0, iterations=2)
        z = fit.zscore(h, r)
        assert np.all(z[:5] > 2.0)
        assert fit.n_rejected >= 5
        back = SanityFit.from_dict(json.loads(json.dumps(fit.to_dict())))
        assert back == fit
    with pytest.raises(SanityError, match="at least 3"):
        fit_sanity([100.0, 50.0], [5.0, 10.0])
    with pytest.raises(SanityError, match="form 'cubic'"):
        SanityFit.from_dict({**fit.to_dict(), "form": "cubic"})


def test_cut_boxes_are_left_out_of_the_fit_and_judged_one_sided() -> None:
    """A close person with their feet out of the frame: a short box, yet no mismatch."""
    rng = np.random.default_rng(1)
    r = rng.uniform(3, 25, 200)
    h = 1010 * rng.uniform(1.55, 1.9, 200) / r
    whole = fit_sanity(h, r)
    # close people cut by the image's bottom edge: boxes 40-60 % of a whole person's
    cut_r = np.full(20, 2.5)
    cut_h = 1010 * 1.7 / cut_r * rng.uniform(0.4, 0.6, 20)
    rr, hh = np.concatenate([r, cut_r]), np.concatenate([h, cut_h])
    cut = np.concatenate([np.zeros(200, bool), np.ones(20, bool)])
    fit = fit_sanity(hh, rr, exclude=cut)
    assert fit.coef == whole.coef and fit.n_matches == 200  # the cut boxes took no part
    frame = pd.DataFrame({"box_height_px": hh, "camera_range_m": rr, "box_cut": cut})
    frame.loc[len(frame)] = [3.0 * 1010 * 1.7 / 2.5, 2.5, True]  # cut, yet far too tall
    frame.loc[len(frame)] = [0.5 * 1010 * 1.7 / 2.5, 2.5, False]  # whole and too short
    checked = apply_sanity(frame, fit)
    assert checked["sane"].iloc[200:220].all()  # short because cut: accepted
    assert checked["zscore"].iloc[200:220].lt(-fit.z_limit).all()  # ... though |z| is large
    assert not checked["sane"].iloc[220] and not checked["sane"].iloc[221]
    without = apply_sanity(frame.drop(columns="box_cut"), fit)  # no column: two-sided
    assert not without["sane"].iloc[200:220].any()


@settings(max_examples=50, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_points=st.integers(0, 200),
    n_boxes=st.integers(1, 6),
    n_clusters=st.integers(1, 8),
)
def test_overlap_is_a_fraction(seed: int, n_points: int, n_boxes: int, n_clusters: int) -> None:
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0, 100, (n_points, 2))
    labels = rng.integers(0, n_clusters, n_points)
    xy = rng.uniform(0, 100, (n_boxes, 2))
    boxes = np.hstack([xy, xy + rng.uniform(0, 60, (n_boxes, 2))])
    tab = overlaps(boxes, uv, labels, n_clusters)
    assert tab.n_in.shape == (n_boxes, n_clusters)
    assert np.all((tab.fraction >= 0) & (tab.fraction <= 1))
    assert np.all(tab.n_in <= tab.n_union[None, :])
    assert np.all(tab.n_union <= tab.n_image)


def test_overlay_draws_the_matched_points_over_the_box() -> None:
    from csc.fusion.overlay import draw_overlay

    scene = sc.Scene(cylinders=(sc.person(8.0, 0.5, sc.Ground()),))
    boxes = true_boxes(scene, CAM, EX, 1)
    fused = fuse(scene, boxes)
    frame = np.zeros((CAM.height, CAM.width, 3), np.uint8)
    out = draw_overlay(frame, fused, boxes)
    assert out.shape == frame.shape and not frame.any()
    x1, y1, x2, y2 = boxes[0].round().astype(int)
    assert out[y1 : y2 + 1, x1 : x2 + 1].any(axis=2).mean() > 0.05

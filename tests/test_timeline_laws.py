"""The replay timeline's rules that timeline.py's docstrings state, with known answers
(what `make mutate` found unpinned): the step grid, the latest event within its hold, the
front camera's count, each step's scan, the track of a drive (its curvature, labels,
pedestrians, tracks and planned paths), which layers a config computes, the path-aware
layer's judged speed, the final speed and every column of the timeline."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import pytest

from csc.config import Config, ControllerConfig
from csc.controller.final import BINDING_NAMES
from csc.controller.timeline import (
    TIMELINE_COLUMNS,
    DriveInputs,
    Placed,
    Track,
    drop_short_runs,
    final_kph,
    front_counts,
    latest_within,
    paper_layer,
    path_layer,
    path_layer_kph,
    pedestrians_per_step,
    planned_paths,
    step_grid,
    timeline,
    track_of,
    uses_paper_layer,
    uses_path_layer,
)
from csc.segments import parse_segments
from csc.track.tracker import TRACK_COLUMNS

F64 = npt.NDArray[np.float64]
V = 5.0  # m/s: the drives below go +x at 18 kph
PED_X = 30.0  # a person standing on the route 30 m from the drive's start


def braking_kph(r: float, a: float = 1.5, tr: float = 0.3, m: float = 2.0, f: float = 3.5) -> float:
    """The braking law's speed for a person R m from base_link (the defaults' a, t_r, m, f)."""
    return 3.6 * (-a * tr + math.sqrt((a * tr) ** 2 + 2 * a * max(0.0, r - f - m)))


def config(**controller: Any) -> Config:
    base = Config()
    return dataclasses.replace(base, controller=dataclasses.replace(base.controller, **controller))


def odometry(duration_s: float = 6.0, **columns: float) -> pd.DataFrame:
    """50 Hz odometry of a car driving +x at V from the origin, with its pose."""
    t = np.arange(0.0, duration_s + 1e-9, 0.02)
    table = pd.DataFrame(
        {"t": t, "speed_kph": V * 3.6, "yaw_rate": 0.0, "x": V * t, "y": 0.0, "yaw": 0.0}
    )
    return table.assign(**columns)


def standing(duration_s: float = 6.0, x: float = PED_X) -> pd.DataFrame:
    """A person standing at (X, 0) of the odometry frame, seen by every scan (10 Hz) in the
    vehicle frame."""
    scans = np.arange(0.0, duration_s + 1e-9, 0.1)
    return pd.DataFrame({"t": scans, "x": x - V * scans, "y": np.zeros(scans.size)})


def truth(t: F64, x: float, y: float = 0.0) -> pd.DataFrame:
    """A tracks table of one confirmed person standing at (X, Y) at times T."""
    n = t.size
    return pd.DataFrame(
        {
            "t": t,
            "track_id": np.zeros(n, dtype=np.int64),
            "x": np.full(n, x),
            "y": np.full(n, y),
            "vx_mps": 0.0,
            "vy_mps": 0.0,
            "speed_mps": 0.0,
            "pos_std_m": 0.0,
            "vel_std_mps": 0.0,
            "age_s": np.inf,
            "hits": np.full(n, 10, dtype=np.int64),
            "misses": np.zeros(n, dtype=np.int64),
            "confirmed": True,
            "measured": True,
        },
        columns=list(TRACK_COLUMNS),
    )


def no_frames() -> pd.DataFrame:
    return pd.DataFrame({"t": pd.Series(dtype=float), "n_persons": pd.Series(dtype=int)})


def no_pedestrians() -> pd.DataFrame:
    return pd.DataFrame({c: pd.Series(dtype=float) for c in ("t", "x", "y")})


def posed_track(cfg: Config | None = None, *, with_truth: bool = True, **kw: Any) -> Track:
    """The 6 s drive with the person of `standing`; its tracks: that person's truth."""
    drive = DriveInputs("d", odometry(), no_frames(), standing())
    track = track_of(drive, None, cfg or config(**kw), "A0")
    if with_truth:
        track = dataclasses.replace(track, tracks=truth(track.t, PED_X))
    return track


# --- the step grid, holds and counts ----------------------------------------------------


def test_the_step_grid_spans_the_odometry_ends_included() -> None:
    two = pd.DataFrame({"t": [0.0, 1.0]})
    assert step_grid(two, 0.5).tolist() == [0.0, 0.5, 1.0]
    assert step_grid(pd.DataFrame({"t": [3.0, 1.0, np.nan, 2.0]}), 1.0).tolist() == [1.0, 2.0, 3.0]
    assert step_grid(pd.DataFrame({"t": [1.0, np.nan]}), 0.5).shape == (0,)  # < 2 times


def test_latest_within_takes_the_latest_event_at_most_hold_s_before() -> None:
    events = np.array([0.0, 0.5, 10.0])
    steps = np.array([-1.0, 0.0, 0.4, 1.0, 1.01, 5.0, 10.0, 10.5])
    assert latest_within(steps, events, 0.5).tolist() == [-1, 0, 0, 1, -1, -1, 2, 2]


def test_latest_within_one_or_no_event() -> None:
    steps = np.array([0.0, 1.0, 2.0])
    one = latest_within(steps, np.array([1.0]), 0.5)
    assert one.tolist() == [-1, 0, -1]
    none = latest_within(steps, np.empty(0), 0.5)
    assert none.tolist() == [-1, -1, -1]
    assert np.array([7, 8])[none[none >= 0]].size == 0  # an index array like the others


def test_the_front_cameras_count_is_held_one_and_a_half_frame_periods() -> None:
    """A0 at 5 Hz (period 0.2 s: held 0.3 s), counts 4, 2, 1; A1's frames are not its."""
    frames = pd.DataFrame(
        {
            "t": [0.4, 0.0, 0.2, 0.1, 0.3],
            "camera": ["A0", "A0", "A0", "A1", "A1"],
            "n_persons": [1, 4, 2, 9, 9],
        }
    )
    steps = np.array([-0.1, 0.0, 0.1, 0.2, 0.45, 0.7, 0.71])
    got = front_counts(frames, "A0", steps)
    assert got[1:6].tolist() == [4.0, 4.0, 2.0, 1.0, 1.0]
    assert np.isnan(got[0]) and np.isnan(got[6])
    assert np.isnan(front_counts(frames, "B0", steps)).all()  # no frame of that camera


def test_frames_without_a_camera_column_are_the_cameras_and_one_frame_holds_0_3_s() -> None:
    frames = pd.DataFrame({"t": [1.0], "n_persons": [3]})
    got = front_counts(frames, "A0", np.array([0.9, 1.0, 1.3, 1.31]))
    assert got[1:3].tolist() == [3.0, 3.0]  # one frame: a 0.2 s period is assumed
    assert np.isnan(got[0]) and np.isnan(got[3])
    assert np.isnan(front_counts(no_frames(), "A0", np.array([0.0, 1.0]))).all()


@pytest.mark.parametrize("t", [[0.0, 0.4], [0.0, 0.4, 0.8, 1.0, 1.4]])
def test_the_frame_period_is_the_median_spacing_of_the_frames(t: list[float]) -> None:
    """Frames 0.4 s apart (one 0.2 s early): held 0.6 s after the last."""
    frames = pd.DataFrame({"t": t, "camera": "A0", "n_persons": 1})
    got = front_counts(frames, "A0", t[-1] + np.array([0.55, 0.65]))
    assert got[0] == 1.0 and np.isnan(got[1])


def test_each_step_gets_the_rows_of_its_latest_scan_in_the_tables_order() -> None:
    """Scans at 0, 0.1 and 1 s (three, two and 20 people) in no time order: a step takes
    its scan's rows for SCAN_HOLD_S (0.15 s), in the order the table gives them."""
    t = np.array([0.1, 0.0, 0.1, 0.0, 0.0, *np.full(20, 1.0)])
    rows = np.arange(t.size)
    peds = pd.DataFrame({"t": t, "x": rows.astype(float), "y": 0.0})
    shuffled = np.random.default_rng(3).permutation(t.size)
    peds = peds.iloc[shuffled].reset_index(drop=True)
    steps = np.array([0.0, 0.1, 0.3, 1.0, 1.2])
    step, row = pedestrians_per_step(peds, steps)
    got = [(int(s), float(peds["x"][r])) for s, r in zip(step, row, strict=True)]
    by_step = {k: [x for s, x in got if s == k] for k in range(steps.size)}
    order = peds["x"].tolist()  # the table's order of the rows
    assert by_step[0] == [x for x in order if x in (1.0, 3.0, 4.0)]
    assert by_step[1] == [x for x in order if x in (0.0, 2.0)]
    assert by_step[2] == [] and by_step[4] == []  # more than 0.15 s after a scan
    assert by_step[3] == [x for x in order if x >= 5.0]
    assert step.tolist() == sorted(step.tolist())


def test_a_run_of_exactly_min_steps_is_kept() -> None:
    v = np.array([np.nan, 5.0, 5.0, 5.0, np.nan, 4.0, 4.0, np.nan])
    out = drop_short_runs(v, 3)
    assert out[1:4].tolist() == [5.0, 5.0, 5.0] and np.isnan(out[5:7]).all()
    assert drop_short_runs(v, 1)[5:7].tolist() == [4.0, 4.0]


def test_which_layers_a_config_computes() -> None:
    cases = {("paper", True): (True, True), ("paper", False): (True, False)}
    cases |= {("path", True): (True, True), ("path", False): (False, True)}
    for (proximity, both), (paper, path) in cases.items():
        cfg = ControllerConfig(proximity=proximity, both_layers=both)
        assert (uses_paper_layer(cfg), uses_path_layer(cfg)) == (paper, path)


# --- a drive's track --------------------------------------------------------------------


def test_a_track_has_the_curvature_of_yaw_rate_over_speed_and_people_on_that_arc() -> None:
    """Turning left at 0.1 rad/s at 18 kph: curvature 0.02 /m (radius 50 m). A person on
    that arc 10 m ahead is 10 m along the path and on it (d = 0); below 0.5 m/s the
    curvature is undefined."""
    odo = odometry(2.0, yaw_rate=0.1).drop(columns=["x", "y", "yaw"])
    odo.loc[odo["t"] > 1.5, "speed_kph"] = 1.0
    scans = np.arange(0.0, 1.01, 0.1)
    angle = 10.0 / 50.0
    peds = pd.DataFrame(
        {"t": scans, "x": 50.0 * math.sin(angle), "y": 50.0 * (1.0 - math.cos(angle))}
    )
    track = track_of(DriveInputs("d", odo, no_frames(), peds), None, config(), "A0")
    moving = track.t <= 1.5 - 0.02
    assert track.curvature[moving] == pytest.approx(0.02)
    assert np.isnan(track.curvature[track.t > 1.52]).all()
    assert track.ped_s_m == pytest.approx(np.full(track.ped_s_m.size, 10.0))
    assert track.ped_d_m == pytest.approx(np.zeros(track.ped_d_m.size), abs=1e-9)
    assert track.ped_step.tolist() == list(range(12))  # the last scan held to 1.1 s (0.15)
    assert track.driver_kph[0] == pytest.approx(18.0)


def test_a_drive_without_segments_is_unlabelled_at_the_default_limit() -> None:
    frames = pd.DataFrame({"t": np.arange(0.0, 6.01, 0.2), "camera": "A0", "n_persons": 2})
    track = track_of(DriveInputs("d", odometry(), frames, no_pedestrians()), None, config(), "A0")
    assert track.road_type.tolist() == [""] * track.t.size
    assert track.legal_kph.tolist() == [25.0] * track.t.size
    assert track.n_2d.tolist() == [2.0] * track.t.size
    assert track.n_3d.tolist() == [0] * track.t.size and track.ped_step.size == 0
    assert track.tracks.empty


def test_a_time_range_labels_its_own_drive_only() -> None:
    """A drive without GPS, labelled by a time range of drive d: shared at 10 kph for
    t in [1, 2] s; the same drive replayed as e is unlabelled."""
    feature = {
        "type": "Feature",
        "geometry": None,
        "properties": {
            "drive": "d",
            "t_start_s": 1.0,
            "t_end_s": 2.0,
            "road_type": "shared",
            "speed_limit_kph": 10,
        },
    }
    seg = parse_segments({"type": "FeatureCollection", "features": [feature]})
    for name, want in (("d", "shared"), ("e", "")):
        drive = DriveInputs(name, odometry(3.0), no_frames(), no_pedestrians())
        track = track_of(drive, seg, config(), "A0")
        inside = (track.t >= 1.0 - 1e-9) & (track.t <= 2.0 + 1e-9)
        assert set(track.road_type[inside]) == {want} and set(track.road_type[~inside]) == {""}
        limit = 10.0 if want else 25.0
        assert set(track.legal_kph[inside]) == {limit} and set(track.legal_kph[~inside]) == {25.0}


def test_a_posed_drive_tracks_its_people_in_the_odometry_frame() -> None:
    """The person standing 30 m along the route, seen by every scan for 1 s; the lidar
    scans go on without them to 3 s: the track stands at (30, 0) and lives through its
    10 missed scans (1 s) after the last sighting, then ends."""
    peds = standing(1.0)
    scans = np.arange(0.0, 3.01, 0.1)
    drive = DriveInputs("d", odometry(3.0), no_frames(), peds, scan_times=scans)
    tracks = track_of(drive, None, config(), "A0").tracks
    assert set(tracks["track_id"]) == {0}
    seen = tracks[tracks["measured"]]
    assert seen["x"].to_numpy() == pytest.approx(np.full(len(seen), PED_X), abs=1e-6)
    assert seen["y"].to_numpy() == pytest.approx(np.zeros(len(seen)), abs=1e-6)
    assert tracks["t"].max() == pytest.approx(2.0)  # 10 misses after 1.0 s
    assert not tracks[tracks["t"] > 1.05]["measured"].any()


def test_a_posed_drive_plans_on_its_own_route_from_the_cars_pose() -> None:
    """18 kph along +x (2 m left of the frame's x axis) for 6 s (30 m): the route never
    reaches 40 m ahead, so at every step the path is the arc from the car's pose; 12 s
    (60 m) reach it for the first 4 s."""
    cfg = config()
    for duration, route_until in ((6.0, -1.0), (12.0, 4.0)):
        odo = odometry(duration, y=2.0)
        t = step_grid(odo, 0.1)
        paths, arc = planned_paths(odo, t, np.zeros(t.size), cfg)
        assert paths.from_route.tolist() == (t <= route_until + 1e-9).tolist()
        assert paths.x[:, 0] == pytest.approx(V * t)
        assert paths.y == pytest.approx(np.full(paths.y.shape, 2.0))
        assert paths.x[:, -1] == pytest.approx(V * t + 40.0)
        assert arc == pytest.approx(V * t)


def test_the_route_path_ignores_the_heading_the_arc_uses_the_unwrapped_yaw() -> None:
    """Driving -x (yaw pi, its readings either side of the wrap at +-pi, one missing): the
    route's paths run -x, and so do the arcs at the route's end, from the car's pose."""
    odo = odometry(12.0)
    n = len(odo)
    odo["x"] = -V * odo["t"]
    odo["yaw"] = np.where(np.arange(n) % 2 == 0, math.pi - 1e-3, -math.pi + 1e-3)
    odo.loc[n // 2, "yaw"] = np.nan
    t = step_grid(odo, 0.1)
    paths, _ = planned_paths(odo, t, np.zeros(t.size), config())
    assert paths.from_route[:5].all() and not paths.from_route[-5:].any()
    assert paths.x[:, 0] == pytest.approx(-V * t, abs=1e-6)
    assert paths.x[:, -1] - paths.x[:, 0] == pytest.approx(np.full(t.size, -40.0), abs=0.01)
    assert paths.y[:, -1] == pytest.approx(np.zeros(t.size), abs=0.05)


def test_steps_in_an_odometry_gap_have_no_route() -> None:
    """Odometry for t in [0, 2] and [5, 20] s: the steps between have no pose, and a path
    never bridges the gap; the car's arc position is along the route either side."""
    odo = odometry(20.0)
    odo = odo[(odo["t"] <= 2.0) | (odo["t"] >= 5.0)].reset_index(drop=True)
    t = np.array([1.0, 3.0, 4.0, 6.0])
    paths, arc = planned_paths(odo, t, np.zeros(t.size), config())
    assert paths.from_route.tolist() == [False, False, False, True]
    assert paths.x[3, 0] == pytest.approx(30.0) and paths.x[3, -1] == pytest.approx(70.0)
    assert arc[0] == pytest.approx(5.0) and arc[3] > arc[0]


def test_a_paper_only_replay_plans_no_path_and_tracks_no_one() -> None:
    track = posed_track(config(both_layers=False), with_truth=False)
    n = track.t.size
    assert track.paths.x.shape == (n, 0) and not track.paths.from_route.any()
    assert track.tracks.empty and track.arc_m.tolist() == [0.0] * n
    assert track.ped_step.size > 0  # the paper's layer still has the person


def test_placed_puts_the_tracks_on_each_steps_path() -> None:
    track = posed_track()
    placed = Placed.of(track, track.tracks)
    assert placed.on.s_m == pytest.approx(PED_X - V * track.t[placed.step])
    assert placed.on.l_m == pytest.approx(np.zeros(placed.step.size), abs=1e-9)


# --- the layers and the final speed ------------------------------------------------------


def test_the_paper_layer_at_one_k_for_every_step() -> None:
    """At t = 2 s the person is 20 m ahead on the path: the braking law's speed at any k."""
    track = posed_track()
    prox, final = paper_layer(track, np.full(track.t.size, np.nan), 3.0, config())
    i = round(2.0 / 0.1)
    assert prox[i] == pytest.approx(braking_kph(20.0), rel=1e-6)
    assert final[i] == pytest.approx(min(25.0, braking_kph(20.0)), rel=1e-6)


def test_the_path_layer_judges_the_car_at_the_lower_of_the_legal_and_context_speeds() -> None:
    """A person standing in the path 30 m ahead (at t = 0): at 25 kph the car's body would
    reach them within the 5 s horizon (and the 1 s margin): a conflict, the braking speed
    to 30 m. At 10 kph (the context's, or the zone's limit) it would not: no speed."""
    track = posed_track(proximity="path")
    n = track.t.size
    cfg = config(proximity="path")
    nan = np.full(n, np.nan)
    plain, _ = path_layer(track, nan, cfg)
    assert plain[0] == pytest.approx(braking_kph(PED_X), rel=1e-6)
    slow_context, _ = path_layer(track, np.full(n, 10.0), cfg)
    assert np.isnan(slow_context[0])
    slow_zone = dataclasses.replace(track, legal_kph=np.full(n, 10.0))
    assert np.isnan(path_layer(slow_zone, nan, cfg)[0][0])
    assert np.isnan(path_layer(slow_zone, np.full(n, 20.0), cfg)[0][0])
    # given the judged speed directly; undefined: the default limit (25 kph)
    assert path_layer_kph(track, nan, cfg)[0] == pytest.approx(braking_kph(PED_X), rel=1e-6)
    assert np.isnan(path_layer_kph(track, np.full(n, 10.0), cfg)[0])
    assert path_layer_kph(track, np.full(n, 25.0), cfg)[0] == plain[0]
    # later, 15 m ahead, the conflict is there at 10 kph too
    i = round(3.0 / 0.1)
    assert slow_context[i] == pytest.approx(braking_kph(15.0), rel=1e-6)


def test_the_final_speed_is_the_lowest_layer_its_falls_bounded() -> None:
    track = posed_track(with_truth=False)
    n = 4
    short = dataclasses.replace(track, t=track.t[:n], legal_kph=np.full(n, 25.0))
    context = np.array([20.0, np.nan, 30.0, np.nan])
    prox = np.array([np.nan, 15.0, 40.0, np.nan])
    plain = final_kph(short, context, prox, config().controller)
    assert plain.tolist() == [20.0, 15.0, 25.0, 25.0]
    # at most 1 m/s² (0.36 kph a 0.1 s step) downwards; rises are never limited
    bounded = final_kph(short, context, prox, config(max_decel_mps2=1.0).controller)
    assert bounded.tolist() == pytest.approx([20.0, 19.64, 25.0, 25.0])


# --- the timeline -----------------------------------------------------------------------


def test_every_column_of_a_path_layer_timeline() -> None:
    """`[controller] proximity = "path"` on the posed drive, 2 persons in view, a context
    of 22 kph, k = 3 and 5: at t = 0 the person is 30 m ahead (legal binds), at 3 s 15 m
    (the proximity binds)."""
    frames = pd.DataFrame({"t": np.arange(0.0, 6.01, 0.2), "camera": "A0", "n_persons": 2})
    cfg = config(proximity="path")
    drive = DriveInputs("d", odometry(), frames, standing())
    track = track_of(drive, None, cfg, "A0")
    track = dataclasses.replace(track, tracks=truth(track.t, PED_X))
    n = track.t.size
    context = np.full(n, 22.0)
    tl = timeline(track, context, [3, 5], cfg)
    assert list(tl.columns) == list(TIMELINE_COLUMNS) and len(tl) == 2 * n
    assert tl["scale"].dtype == np.float64 and tl["scale"].tolist() == [3.0] * n + [5.0] * n
    one = tl[tl["scale"] == 5.0].reset_index(drop=True)
    assert one["t"].to_numpy() == pytest.approx(track.t)
    assert one["road_type"].astype(str).tolist() == [""] * n
    assert one["driver_kph"].to_numpy() == pytest.approx(np.full(n, 18.0))
    assert one["legal_kph"].tolist() == [25.0] * n and one["context_kph"].tolist() == [22.0] * n
    assert one["n_2d"].tolist() == [2.0] * n and one["n_3d"].tolist() == [1] * n
    assert one["n_3d"].dtype == np.int64 and one["curvature"].tolist() == [0.0] * n
    for speed in (c for c in TIMELINE_COLUMNS if c.endswith("_kph")):
        assert one[speed].dtype == np.float64, speed
    for i, ahead, binding in ((0, 30.0, "legal"), (30, 15.0, "proximity")):
        row = one.iloc[i]
        want = braking_kph(ahead)
        assert row["path_proximity_kph"] == pytest.approx(want, rel=1e-6)
        assert row["proximity_kph"] == row["path_proximity_kph"]
        assert row["paper_proximity_kph"] == pytest.approx(want, rel=1e-6)  # d = 0: any k
        assert row["path_final_kph"] == pytest.approx(min(22.0, want), rel=1e-6)
        assert row["final_kph"] == row["path_final_kph"]
        assert row["paper_final_kph"] == pytest.approx(min(22.0, want), rel=1e-6)
        assert row["binding"] == (binding if want < 22.0 else "context")
    assert set(one["binding"].cat.categories) == set(BINDING_NAMES)


def test_a_timeline_of_one_layer_leaves_the_others_columns_undefined() -> None:
    path_only = config(proximity="path", both_layers=False)
    track = posed_track(path_only)
    nan = np.full(track.t.size, np.nan)
    tl = timeline(track, nan, [3.0], path_only)
    assert tl["paper_proximity_kph"].isna().all() and tl["paper_final_kph"].isna().all()
    assert tl["proximity_kph"].iloc[0] == pytest.approx(braking_kph(PED_X), rel=1e-6)
    assert tl["proximity_kph"].equals(tl["path_proximity_kph"])
    paper_only = config(both_layers=False)
    track = posed_track(paper_only, with_truth=False)
    tl = timeline(track, nan, [3.0], paper_only)
    assert tl["path_proximity_kph"].isna().all() and tl["path_final_kph"].isna().all()
    for speed in ("path_proximity_kph", "path_final_kph", "paper_proximity_kph"):
        assert tl[speed].dtype == np.float64, speed
    assert tl["proximity_kph"].iloc[20] == pytest.approx(braking_kph(20.0), rel=1e-6)
    assert tl["proximity_kph"].equals(tl["paper_proximity_kph"])

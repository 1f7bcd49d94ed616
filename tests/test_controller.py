"""The 3-layer controller: known answers for each layer and the final speed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from csc.config import Config, ControllerConfig
from csc.controller.context import ContextError, context_from_profiles, paper_context
from csc.controller.final import binding_layer, limit_decrease, minimum_of_layers
from csc.controller.legal import legal_kph
from csc.controller.path import along_path, curvature_from_yaw_rate
from csc.controller.proximity import SpeedLaw, effective_range_m, proximity_kph
from csc.controller.timeline import DriveInputs, drop_short_runs, timeline, track_of
from csc.profile.binning import DensityBins

CFG = ControllerConfig()  # a = 1.5 m/s², t_r = 0.3 s, m = 2 m, f = 3.5 m, half width 0.9 m
LAW = SpeedLaw.of(CFG)
BINS = DensityBins.of([0, 3, 6, 9])


def braking_kph(r: float, a: float = 1.5, tr: float = 0.3, m: float = 2.0, f: float = 3.5) -> float:
    return 3.6 * (-a * tr + math.sqrt((a * tr) ** 2 + 2 * a * max(0.0, r - f - m)))


def one_step(x: float, y: float, scale: float = 3.0, curvature: float = 0.0) -> float:
    s, d = along_path(np.array([x]), np.array([y]), np.array([curvature]), CFG.half_width_m)
    return float(
        proximity_kph(
            np.array([0]), s, d, n_steps=1, scale=scale, law=LAW, max_range_m=CFG.max_range_m
        )[0]
    )


def test_pedestrian_on_the_path_at_10_m_gives_the_formula() -> None:
    assert one_step(10.0, 0.0) == pytest.approx(braking_kph(10.0))
    # room = 10 - 3.5 - 2 = 4.5 m: v = -0.45 + sqrt(0.45² + 2·1.5·4.5) = 3.2517 m/s
    assert braking_kph(10.0) == pytest.approx(11.706, abs=0.01)
    # inside the half-width still counts as on the path (d = 0)
    assert one_step(10.0, -0.9) == pytest.approx(braking_kph(10.0))


def test_three_metres_beside_the_path_with_k3_counts_as_nine_metres_further() -> None:
    assert one_step(10.0, 0.9 + 3.0, scale=3.0) == pytest.approx(braking_kph(19.0))
    assert one_step(10.0, -(0.9 + 3.0), scale=5.0) == pytest.approx(braking_kph(25.0))


def test_behind_beyond_range_and_none_are_undefined() -> None:
    assert math.isnan(one_step(-5.0, 0.0))
    assert math.isnan(one_step(31.0, 0.0))
    empty = np.empty(0)
    out = proximity_kph(
        np.empty(0, dtype=np.intp), empty, empty, n_steps=3, scale=3, law=LAW, max_range_m=30
    )
    assert np.isnan(out).all()


def test_within_the_stop_margin_the_speed_is_zero() -> None:
    assert one_step(5.4, 0.0) == 0.0  # 5.4 m from base_link: 1.9 m from the bumper


def test_ttc_form() -> None:
    law = SpeedLaw.of(ControllerConfig(method="ttc", ttc_s=2.0))
    assert law.speed_mps(15.5)[()] == pytest.approx(5.0)  # (15.5 - 3.5 - 2) / 2


def test_curved_path_arc_length_and_offset() -> None:
    radius = 20.0
    k = 1.0 / radius  # turning left
    theta = 0.5
    on_arc = (radius * math.sin(theta), radius - radius * math.cos(theta))
    s, d = along_path(np.array([on_arc[0]]), np.array([on_arc[1]]), np.array([k]), 0.9)
    assert s[0] == pytest.approx(radius * theta)
    assert d[0] == pytest.approx(0.0)
    # 3 m + half-width outside the arc, same angle: d = 3
    out = (radius + 3.9) / radius
    s, d = along_path(
        np.array([on_arc[0] * out]),
        np.array([radius - radius * math.cos(theta) * out]),
        np.array([k]),
        0.9,
    )
    assert s[0] == pytest.approx(radius * theta)
    assert d[0] == pytest.approx(3.0)
    # mirrored for a right turn
    s, d = along_path(np.array([on_arc[0]]), np.array([-on_arc[1]]), np.array([-k]), 0.9)
    assert s[0] == pytest.approx(radius * theta) and d[0] == pytest.approx(0.0)
    # a person straight ahead on a left curve lies right of the path
    s, d = along_path(np.array([10.0]), np.array([0.0]), np.array([k]), 0.9)
    assert d[0] > 1.0


def test_curvature_is_undefined_when_slow_and_the_path_then_straight() -> None:
    k = curvature_from_yaw_rate(
        np.array([0.5, 0.5, 0.5]), np.array([5.0, 0.1, np.nan]), min_speed_mps=0.5
    )
    assert k[0] == pytest.approx(0.1) and np.isnan(k[1:]).all()
    s, d = along_path(np.array([10.0]), np.array([2.0]), k[1:2], 0.9)
    assert (s[0], d[0]) == pytest.approx((10.0, 1.1))  # a straight path


def test_minimum_binding_and_no_pedestrian_case() -> None:
    legal = np.array([25.0, 25.0, 25.0])
    context = np.array([14.7, np.nan, 30.0])
    prox = np.array([np.nan, 10.0, np.nan])
    final = minimum_of_layers(legal, context, prox)
    assert final.tolist() == [14.7, 10.0, 25.0]
    assert binding_layer(legal, context, prox).tolist() == ["context", "proximity", "legal"]
    assert legal_kph([np.nan, 10.0], 25.0).tolist() == [25.0, 10.0]


@settings(max_examples=80, deadline=None)
@given(
    xs=st.lists(st.floats(-10, 40), min_size=1, max_size=8),
    ys=st.lists(st.floats(-10, 10), min_size=8, max_size=8),
    k1=st.floats(0.1, 10),
    dk=st.floats(0, 10),
    curvature=st.floats(-0.1, 0.1),
)
def test_raising_k_never_lowers_the_final_speed(
    xs: list[float], ys: list[float], k1: float, dk: float, curvature: float
) -> None:
    x = np.array(xs)
    y = np.array(ys[: len(xs)])
    s, d = along_path(x, y, np.full(x.size, curvature), 0.9)
    step = np.zeros(x.size, dtype=np.intp)
    low = proximity_kph(step, s, d, n_steps=1, scale=k1, law=LAW, max_range_m=30)
    high = proximity_kph(step, s, d, n_steps=1, scale=k1 + dk, law=LAW, max_range_m=30)
    legal, ctx = np.array([25.0]), np.array([14.7])
    f_low = minimum_of_layers(legal, ctx, low)[0]
    f_high = minimum_of_layers(legal, ctx, high)[0]
    assert f_high >= f_low - 1e-9
    assert (np.isnan(low) == np.isnan(high)).all()


def test_scale_must_be_positive() -> None:
    with pytest.raises(ValueError, match="> 0"):
        effective_range_m([1.0], [1.0], 0.0)


def test_context_layer_returns_the_profile_value_per_bin_and_road() -> None:
    shared = pd.DataFrame({"density_bin": ["0-2", "3-5", "6-8", "9+"], "mean_kph": [15, 13, 11, 9]})
    table = context_from_profiles(
        {"shared+semi-shared": shared}, BINS, ["shared", "semi-shared", "regular"], fallback=True
    )
    got = table.lookup_kph(
        ["shared", "shared", "semi-shared", "regular", "regular", "", "exclude", "shared"],
        [0, 4, 7, 2, 12, 3, 3, np.nan],
    )
    assert got[:5].tolist() == [15.0, 13.0, 11.0, 20.0, 18.8]  # regular from the paper
    assert np.isnan(got[5:]).all()
    assert table.source["regular"] == "paper"
    assert table.source["shared"] == "shared+semi-shared"
    with pytest.raises(ContextError, match="no speed profile for road type regular"):
        context_from_profiles({"shared": shared}, BINS, ["regular"], fallback=False)
    paper = paper_context(BINS)
    assert paper.lookup_kph(["shared"] * 4, [0, 3, 6, 9]).tolist() == [14.7, 13.0, 11.1, 8.5]


def test_deceleration_limit_bounds_falls_only() -> None:
    speed = np.array([20.0, 20.0, 5.0, 5.0, 5.0, 5.0, 30.0])
    out = limit_decrease(speed, 0.1, 2.0, 0.0)  # 2 m/s² = 0.72 kph per 0.1 s step
    assert out[2] == pytest.approx(20.0 - 0.72)
    assert out[-1] == 30.0
    assert limit_decrease(speed, 0.1, 0.0, 0.0).tolist() == speed.tolist()


def test_short_runs_are_filtered() -> None:
    v = np.array([np.nan, 5.0, np.nan, 4.0, 4.0, 4.0, np.nan])
    out = drop_short_runs(v, 2)
    assert np.isnan(out[1]) and out[3:6].tolist() == [4.0, 4.0, 4.0]


def test_timeline_of_a_drive_with_one_standing_pedestrian() -> None:
    """Driving straight at 5 m/s towards a person standing on the path 40 m ahead."""
    t = np.arange(0, 6.0, 0.02)
    odometry = pd.DataFrame(
        {"t": t, "speed_kph": np.full(t.size, 18.0), "yaw_rate": np.zeros(t.size)}
    )
    scans = np.arange(0, 6.0, 0.1)
    pedestrians = pd.DataFrame({"t": scans, "x": 40.0 - 5.0 * scans, "y": np.zeros(scans.size)})
    frames = pd.DataFrame({"t": scans[::2], "camera": "A0", "n_persons": 1})
    drive = DriveInputs("d", odometry, frames, pedestrians)
    config = Config()
    track = track_of(drive, None, config, "A0")
    tl = timeline(
        track, paper_context(BINS).lookup_kph(track.road_type, track.n_2d), [3.0, 5.0], config
    )
    assert set(tl["scale"]) == {3.0, 5.0}
    one = tl[tl["scale"] == 3.0].reset_index(drop=True)
    # no segments: unlabelled road, no context; legal is the default limit
    assert one["legal_kph"].eq(25.0).all() and one["context_kph"].isna().all()
    assert (one["n_3d"] == 1).all()
    # at t = 2 s the person is 30 m ahead: just in range; at t = 4 s, 20 m ahead
    row = one.iloc[round(4.0 / 0.1)]
    assert row["proximity_kph"] == pytest.approx(braking_kph(20.0), rel=1e-6)
    assert row["final_kph"] == pytest.approx(min(25.0, braking_kph(20.0)))
    assert math.isnan(one.iloc[5]["proximity_kph"])  # 37.5 m: beyond max_range_m


def _drive_tables(folder: Path, *, with_pedestrians: bool = True) -> None:
    """A 20 s drive east at 18 km/h; 2 persons in view; one person on the path 6 m ahead."""
    folder.mkdir(parents=True)
    t = np.arange(0, 20.0, 0.02)
    lon = 151.19 + np.linspace(0, 0.001, t.size)
    pd.DataFrame(
        {
            "t": t,
            "speed_kph": np.full(t.size, 18.0),
            "yaw_rate": np.zeros(t.size),
            "lat": np.full(t.size, -33.888),
            "lon": lon,
        }
    ).to_parquet(folder / "odometry.parquet")
    tf = np.arange(0, 20.0, 0.2)
    pd.DataFrame(
        {"t": tf, "camera": "A0", "frame_index": np.arange(tf.size), "n_persons": 2}
    ).to_parquet(folder / "frames.parquet")
    if with_pedestrians:
        ts = np.arange(10.0, 12.0, 0.1)
        pd.DataFrame({"t": ts, "x": 6.0, "y": 0.0, "z": 0.0, "range": 6.0}).to_parquet(
            folder / "pedestrians.parquet"
        )


def _zones(path: Path) -> Path:
    ring = [[151.18, -33.89], [151.2, -33.89], [151.2, -33.88], [151.18, -33.88], [151.18, -33.89]]
    path.write_text(
        json.dumps(
            {
                "type": "FeatureCollection",
                "features": [
                    {
                        "type": "Feature",
                        "geometry": {"type": "Polygon", "coordinates": [ring]},
                        "properties": {"road_type": "shared", "speed_limit_kph": 20, "name": "p"},
                    }
                ],
            }
        )
    )
    return path


def test_replay_end_to_end_on_tables(tmp_path: Path) -> None:
    """`replay` computes in memory; `write_replay` writes what it computed."""
    from csc.controller.replay import load_inputs, replay, write_replay
    from csc.segments import load_segments

    _drive_tables(tmp_path / "data" / "d1")
    _drive_tables(tmp_path / "data" / "d2", with_pedestrians=False)
    seg = load_segments(_zones(tmp_path / "zones.geojson"))
    before = sorted(tmp_path.rglob("*"))
    inputs = load_inputs(tmp_path / "data", tmp_path / "profiles", seg, Config())
    result = replay(inputs, Config(), [3, 5])
    assert sorted(tmp_path.rglob("*")) == before  # no file written, none created
    assert result.context_sources == {"shared": "paper"} and result.drives == ("d1", "d2")
    tl = result.timelines["d1"]
    out = tmp_path / "replay"
    files = write_replay(result, out)
    pd.testing.assert_frame_equal(pd.read_parquet(out / "d1" / "timeline.parquet"), tl)
    assert files.timelines == (out / "d1" / "timeline.parquet", out / "d2" / "timeline.parquet")
    assert set(tl["scale"]) == {3.0, 5.0}
    assert len(tl) == 2 * 200  # 20 s at 0.1 s, two scales
    assert (tl["legal_kph"] == 20.0).all()
    assert tl["context_kph"].eq(14.7).all()  # 2 persons on shared road: the paper's 0-2 bin
    near = tl[(tl["t"] >= 10.0) & (tl["t"] < 11.95)]
    assert near["proximity_kph"].to_numpy() == pytest.approx(braking_kph(6.0))
    assert near["final_kph"].to_numpy() == pytest.approx(braking_kph(6.0))
    assert (near["binding"] == "proximity").all()
    far = tl[tl["t"] < 9.9]
    assert far["proximity_kph"].isna().all() and far["final_kph"].eq(14.7).all()
    metrics = pd.read_csv(out / "metrics.csv")
    pd.testing.assert_frame_equal(metrics, result.metrics, check_dtype=False)
    row = metrics[(metrics["drive"] == "d2") & (metrics["road_type"] == "shared")].iloc[0]
    assert row["mean_diff_kph"] == pytest.approx(14.7 - 18.0)
    assert row["share_conservative"] == 1.0 and row["share_context"] == 1.0
    assert (out / "histogram.png").stat().st_size > 10_000
    assert (out / "d1" / "timeline.png").stat().st_size > 10_000
    assert any("no pedestrians.parquet" in n for n in result.notes)
    # both proximity layers, side by side; the odometry has no pose, so no tracks: the
    # path layer never slows the car, the paper's does for the person on the path
    layers = pd.read_csv(out / "layers.csv")
    pd.testing.assert_frame_equal(layers, result.layers, check_dtype=False)
    d1 = layers[(layers["drive"] == "d1") & (layers["road_type"] == "shared")]
    paper3 = d1[(d1["layer"] == "paper") & (d1["scale"] == 3.0)].iloc[0]
    path = d1[d1["layer"] == "path"].iloc[0]
    at3 = tl[tl["scale"] == 3.0]
    assert paper3["share_proximity"] == pytest.approx((at3["binding"] == "proximity").mean())
    assert 0.09 < paper3["share_proximity"] < 0.12  # 2 s of the person, of 20 s
    assert path["share_proximity"] == 0.0 and np.isnan(path["scale"])
    assert path["progress_ratio"] == pytest.approx(14.7 / 18.0)
    assert paper3["progress_ratio"] < path["progress_ratio"]
    np.testing.assert_allclose(tl["paper_final_kph"], tl["final_kph"])  # paper: the default
    assert tl["path_proximity_kph"].isna().all()
    assert pd.read_parquet(out / "d1" / "tracks.parquet").empty
    safety = pd.read_csv(out / "safety.csv")
    assert set(safety["reference"]) == {"tracks"} and set(safety["layer"]) == {"paper", "path"}


def test_replay_cli_prints_both_layers(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from csc.cli import app

    _drive_tables(tmp_path / "data" / "d1")
    zones = _zones(tmp_path / "zones.geojson")
    args = ["replay", "--data", str(tmp_path / "data"), "--segments", str(zones)]
    args += ["--profiles", str(tmp_path / "p"), "--out", str(tmp_path / "r"), "--scale", "1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "proximity paper k = 1" in result.stdout
    assert "proximity path-aware" in result.stdout
    assert "safety against the tracks" in result.stdout
    assert (tmp_path / "r" / "layers.csv").is_file() and (tmp_path / "r" / "safety.csv").is_file()


def test_replay_cli_errors(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from csc.cli import app

    runner = CliRunner()
    _drive_tables(tmp_path / "data" / "d1")
    zones = _zones(tmp_path / "zones.geojson")
    base = ["replay", "--data", str(tmp_path / "data"), "--segments", str(zones)]
    bad = runner.invoke(app, [*base, "--scale", "0"])
    assert bad.exit_code == 1 and "must be > 0" in bad.stderr
    # a built profile lacking the visited road type, no fallback asked for
    (tmp_path / "profiles").mkdir()
    pd.DataFrame(
        {"density_bin": ["0-2", "3-5", "6-8", "9+"], "mean_kph": [20, 19, 18, 18]}
    ).to_parquet(tmp_path / "profiles" / "regular.parquet")
    args = [*base, "--profiles", str(tmp_path / "profiles"), "--out", str(tmp_path / "r")]
    bad = runner.invoke(app, [*args, "--scale", "3"])
    assert bad.exit_code == 1 and "no speed profile for road type shared" in bad.stderr
    # no profiles built (DATA/../profiles is the default, so name an empty folder): the paper's
    none = ["--profiles", str(tmp_path / "none")]
    ok = runner.invoke(app, [*base, *none, "--scale", "3", "--out", str(tmp_path / "r2")])
    assert ok.exit_code == 0, ok.output
    assert "shared from paper" in ok.stdout


def test_replay_drops_matches_the_sanity_check_rejects(tmp_path: Path) -> None:
    """Matches on the law h = 900 / r are kept; a 'pole' far taller than its range allows is not."""
    from csc.controller.replay import load_inputs, replay
    from csc.sanity import SANITY_JSON, all_matches, read_sanity, sanity_check
    from csc.segments import load_segments

    folder = tmp_path / "data" / "d1"
    _drive_tables(folder, with_pedestrians=False)
    rng = np.random.default_rng(0)
    ts = np.arange(2.0, 18.0, 0.1)
    r = rng.uniform(4, 25, ts.size)
    h = 900.0 / r * np.exp(rng.normal(0, 0.05, ts.size))
    peds = pd.DataFrame({"t": ts, "x": 25.0, "y": 5.0, "camera_range_m": r, "box_height_px": h})
    pole_t = 15.0
    i = int(np.argmin(np.abs(ts - pole_t)))
    peds.loc[i, ["x", "y", "camera_range_m", "box_height_px"]] = [6.0, 0.0, 6.0, 600.0]
    peds.to_parquet(folder / "pedestrians.parquet")
    config = Config()
    matches = all_matches(tmp_path / "data")
    # csc replay before csc profile: fitted over the replayed drives, not saved
    unsaved = sanity_check(matches, config, tmp_path / "profiles", refit=False)
    assert unsaved.note is not None and not (tmp_path / "profiles" / SANITY_JSON).exists()
    fit = sanity_check(matches, config, tmp_path / "profiles", refit=True).fit
    assert fit is not None and fit == unsaved.fit and fit.n_rejected >= 1
    assert fit.coef[1] == pytest.approx(-1.0, abs=0.05)  # loglog slope: h ∝ 1/r
    assert read_sanity(tmp_path / "profiles") == fit
    seg = load_segments(_zones(tmp_path / "zones.geojson"))
    inputs = load_inputs(tmp_path / "data", tmp_path / "profiles", seg, config)
    assert not any("sanity" in n for n in inputs.notes)  # the saved fit is used
    tl = replay(inputs, config, [3]).timelines["d1"]
    # the pole on the path 6 m ahead would have set proximity; it was rejected
    at = tl[(tl["t"] - pole_t).abs() < 0.01]
    assert at["proximity_kph"].isna().all() or (at["proximity_kph"] > braking_kph(6.0) + 1).all()
    assert (tmp_path / "profiles" / "sanity.png").stat().st_size > 10_000


def test_a_road_types_own_settings_hold_on_its_steps_only() -> None:
    from csc.config import PathConfig, from_mapping
    from csc.controller.roads import path_settings, scale_per_step

    roads = from_mapping(
        {"roads": {"shared": {"scale": 4.5}, "semi-shared": {"lateral_margin_m": 0.2}}}
    ).roads
    road = np.array(["shared", "regular", "semi-shared", "shared", ""])
    assert scale_per_step(road, 2.0, roads).tolist() == [4.5, 2.0, 2.0, 4.5, 2.0]
    settings = path_settings(road, PathConfig(), roads)
    assert len(settings) == 2
    (base, rest), (own, on) = settings
    assert base == PathConfig() and rest.tolist() == [True, True, False, True, True]
    assert own.lateral_margin_m == 0.2 and own.time_margin_s == PathConfig().time_margin_s
    assert on.tolist() == [False, False, True, False, False]


def test_timeline_uses_a_road_types_own_k(tmp_path: Path) -> None:
    """The person of `_drive_tables` 6 m ahead on the path (d = 0) gives the same speed at
    any k; one 2 m beside the corridor does not: [roads.shared] scale = 8 there."""
    from csc.config import from_mapping
    from csc.segments import load_segments

    _drive_tables(tmp_path / "d")
    peds = pd.read_parquet(tmp_path / "d" / "pedestrians.parquet").assign(y=2.9)
    seg = load_segments(_zones(tmp_path / "zones.geojson"))
    odometry = pd.read_parquet(tmp_path / "d" / "odometry.parquet")
    frames = pd.read_parquet(tmp_path / "d" / "frames.parquet")
    drive = DriveInputs("d", odometry, frames, peds)
    own = from_mapping({"roads": {"shared": {"scale": 8.0}}})
    track = track_of(drive, seg, own, "A0")
    context = paper_context(BINS).lookup_kph(track.road_type, track.n_2d)
    tl = timeline(track, context, [1.0], own)
    near = tl[(tl["t"] >= 10.0) & (tl["t"] < 11.95)]
    assert near["proximity_kph"].to_numpy() == pytest.approx(braking_kph(6.0 + 8.0 * 2.0))
    plain = timeline(track, context, [1.0], Config())
    near1 = plain[(plain["t"] >= 10.0) & (plain["t"] < 11.95)]
    assert near1["proximity_kph"].to_numpy() == pytest.approx(braking_kph(6.0 + 1.0 * 2.0))

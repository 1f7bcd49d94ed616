"""`csc synth`: drives read back through csc's readers; geometry, driver and determinism."""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pytest
import shapely
from shapely.geometry import shape
from typer.testing import CliRunner

from csc.bags import open_drive
from csc.bags.records import (
    CameraInfoRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    TransformRecord,
)
from csc.cli import app
from csc.config import Config
from csc.roads import RoadType
from csc.synth import SynthError, SynthParams, SynthResult, synthesize
from csc.synth.cache import marker_path, synthesized
from csc.synth.driver import Driver, DriverParams, person_limit_mps, table_kph

SHARED_START_M = 440.0  # in Science Road, the shared space


@pytest.fixture(scope="module")
def shared_drive(tmp_path_factory: pytest.TempPathFactory) -> SynthResult:
    """12 s through the shared space, USyd layout, ROS1."""
    out = tmp_path_factory.mktemp("shared")
    return synthesize(
        out,
        minutes=0.2,
        seed=7,
        layout="usyd",
        storage="ros1",
        params=SynthParams(start_m=SHARED_START_M),
    )


def _read(path: Path) -> tuple[dict[str, tuple[str, int]], list[object]]:
    with open_drive(path, Config(), required=()) as drive:
        topics = {t: (i.msgtype, i.count) for t, i in drive.topics.items()}
        records = list(drive.records())
        assert not drive.stats.skipped
    return topics, records


def _rate_hz(records: list[object], kind: type) -> float:
    t = np.array([r.stamp_s for r in records if isinstance(r, kind)])  # type: ignore[attr-defined]
    return float(1.0 / np.median(np.diff(t)))


def test_usyd_layout_reads_back(shared_drive: SynthResult) -> None:
    topics, records = _read(shared_drive.bag)
    assert topics["/zio/odometry/rear"] == ("nav_msgs/msg/Odometry", 600)
    assert topics["/ublox_gps/fix"] == ("sensor_msgs/msg/NavSatFix", 120)
    assert topics["/velodyne/front/points"] == ("sensor_msgs/msg/PointCloud2", 120)
    assert topics["/gmsl/A0/frame_info"] == ("gmsl_frame_msg/msg/FrameInfo", 120)
    assert topics["/gmsl/A0/camera_info"][0] == "sensor_msgs/msg/CameraInfo"
    assert topics["/tf_static"] == ("tf2_msgs/msg/TFMessage", 1)
    counts = Counter(type(r).__name__ for r in records)
    assert counts["ImageRecord"] == 120
    assert _rate_hz(records, OdometryRecord) == pytest.approx(50.0, rel=1e-3)
    assert _rate_hz(records, PointCloudRecord) == pytest.approx(10.0, rel=1e-3)
    assert _rate_hz(records, ImageRecord) == pytest.approx(10.0, rel=1e-3)
    images = [r for r in records if isinstance(r, ImageRecord)]
    assert [r.frame_index for r in images] == list(range(120))
    assert images[0].decode().shape == (604, 960, 3)
    truth = pd.read_parquet(shared_drive.truth_frames)
    # the camera clock is corrected back to the capture time the truth tables use
    np.testing.assert_allclose([r.stamp_s for r in images], truth.t, atol=2e-6)
    clouds = [r for r in records if isinstance(r, PointCloudRecord)]
    assert clouds[0].points.dtype.names == ("x", "y", "z", "intensity", "ring", "time")
    sizes = np.array([len(c.points) for c in clouds])
    assert sizes.min() >= 27_000 and sizes.max() <= 16 * 1808
    assert sorted(np.unique(clouds[0].points["ring"])) == list(range(16))
    info = next(r for r in records if isinstance(r, CameraInfoRecord))
    assert info.distortion_model == "equidistant" and (info.width, info.height) == (960, 604)
    tfs = {r.child: r for r in records if isinstance(r, TransformRecord)}
    np.testing.assert_allclose(tfs["velodyne_front_link"].translation_m, [1.2, 0, 1.37])
    assert "gmsl_centre_link" in tfs


@pytest.mark.parametrize(
    ("layout", "storage"),
    [
        ("usyd", "mcap"),
        ("usyd", "sqlite3"),
        ("topics", "ros1"),
        ("topics", "mcap"),
        ("topics", "sqlite3"),
    ],
)
def test_every_layout_and_storage_reads_back(tmp_path: Path, layout: str, storage: str) -> None:
    result = synthesize(tmp_path, minutes=0.04, seed=1, layout=layout, storage=storage)
    topics, records = _read(result.bag)
    image_topic = "/gmsl/A0/frame_info" if layout == "usyd" else "/gmsl/A0/image_color/compressed"
    image_type = (
        "gmsl_frame_msg/msg/FrameInfo" if layout == "usyd" else "sensor_msgs/msg/CompressedImage"
    )
    assert topics[image_topic] == (image_type, 24)
    assert topics["/zio/odometry/rear"] == ("nav_msgs/msg/Odometry", 120)
    assert topics["/velodyne/front/points"][1] == 24
    with open_drive(result.bag, Config(), required=()) as drive:
        assert drive.layout == (
            "usyd"
            if layout == "usyd"
            else {"ros1": "ros1", "mcap": "ros2-mcap", "sqlite3": "ros2-sqlite3"}[storage]
        )
    images = [r for r in records if isinstance(r, ImageRecord)]
    assert len(images) == 24 and images[-1].decode().shape == (604, 960, 3)
    assert (result.video is not None) == (layout == "usyd")


def _fisheye(info: CameraInfoRecord, pts_cam: np.ndarray) -> np.ndarray:
    uv, _ = cv2.fisheye.projectPoints(
        pts_cam.reshape(-1, 1, 3).astype(np.float64),
        np.zeros(3),
        np.zeros(3),
        info.k.reshape(3, 3),
        info.d.reshape(-1)[:4],
    )
    return uv.reshape(-1, 2)


def test_lidar_points_of_a_person_fall_in_their_true_box(shared_drive: SynthResult) -> None:
    _, records = _read(shared_drive.bag)
    tfs = {r.child: r.matrix() for r in records if isinstance(r, TransformRecord)}
    info = next(r for r in records if isinstance(r, CameraInfoRecord))
    clouds = {round(r.stamp_s, 3): r for r in records if isinstance(r, PointCloudRecord)}
    persons = pd.read_parquet(shared_drive.truth_persons)
    cam_from_lidar = np.linalg.inv(tfs["gmsl_centre_link"]) @ tfs["velodyne_front_link"]
    checked = 0
    for t, frame in persons.groupby("t"):
        cloud = clouds[round(float(t), 3)]
        xyz = cloud.xyz().astype(np.float64)
        base = xyz @ tfs["velodyne_front_link"][:3, :3].T + tfs["velodyne_front_link"][:3, 3]
        cam = xyz @ cam_from_lidar[:3, :3].T + cam_from_lidar[:3, 3]
        for row in frame.itertuples():
            others = frame[frame.person_id != row.person_id]
            if (np.hypot(others.x - row.x, others.y - row.y) < 1.5).any() or row.hidden > 0:
                continue
            body = np.hypot(base[:, 0] - row.x, base[:, 1] - row.y) < row.radius_m + 0.05
            near = body & (base[:, 2] > 0.1)
            near &= base[:, 2] < 2 * row.z + 0.05  # not a tree canopy above the person
            if near.sum() < 5:
                continue
            uv = _fisheye(info, cam[near])
            # boxes are clipped to the image: points beyond its edge are not in them
            uv = uv[
                (uv[:, 0] >= 0)
                & (uv[:, 0] < info.width)
                & (uv[:, 1] >= 0)
                & (uv[:, 1] < info.height)
            ]
            if len(uv) < 5:
                continue
            in_box = (
                (uv[:, 0] >= row.x1 - 1)
                & (uv[:, 0] <= row.x2 + 1)
                & (uv[:, 1] >= row.y1 - 1)
                & (uv[:, 1] <= row.y2 + 1)
            )
            assert in_box.mean() > 0.97, (row, in_box.mean(), uv[~in_box])
            checked += 1
    assert checked >= 20


@pytest.mark.parametrize(("ahead_m", "left_m"), [(6.0, 1.5), (12.0, -2.0), (25.0, 3.0)])
def test_true_box_is_where_the_sprite_was_drawn(ahead_m: float, left_m: float) -> None:
    """One person rendered into the scene: the pixels that change are the true box."""
    from csc.synth.camera import Camera
    from csc.synth.lidar import MAX_RANGE_M
    from csc.synth.pedestrians import People
    from csc.synth.raycast import near
    from csc.synth.rig import default_rig
    from csc.synth.sprites import load_sprites
    from csc.synth.world import build_world, campus_route

    route = campus_route()
    world = build_world(route)
    camera = Camera(default_rig(960, 604), world, reduce=4)
    s_car = SHARED_START_M
    x, y, yaw = (float(v) for v in route.pose(s_car))
    px, py = route.to_world(s_car + ahead_m, left_m)

    def people(n: int) -> People:
        one = np.ones(n)
        return People(
            person_id=np.arange(n, dtype=np.int64),
            x_m=np.atleast_1d(px)[:n] * one,
            y_m=np.atleast_1d(py)[:n] * one,
            s_m=(s_car + ahead_m) * one,
            d_m=left_m * one,
            height_m=1.75 * one,
            radius_m=0.25 * one,
            sprite=np.zeros(n, dtype=np.int64),
        )

    walls, poles = near(np.array([x, y, 0.0], np.float32), world.walls, world.poles, MAX_RANGE_M)
    kind = world.pole_kind[np.hypot(world.poles.x - x, world.poles.y - y) < MAX_RANGE_M]
    scene = {"walls": walls, "poles": poles, "pole_kind": kind, "sprites": load_sprites()}
    empty, none_drawn = camera.render((x, y, yaw), people=people(0), **scene)
    image, drawn = camera.render((x, y, yaw), people=people(1), **scene)
    assert none_drawn == [] and len(drawn) == 1
    changed = np.abs(image.astype(np.int16) - empty.astype(np.int16)).max(axis=2) > 8
    ys, xs = np.nonzero(changed)
    got = (xs.min(), ys.min(), xs.max() + 1, ys.max() + 1)
    x1, y1, x2, y2 = drawn[0].box
    inter = max(0, min(x2, got[2]) - max(x1, got[0])) * max(0, min(y2, got[3]) - max(y1, got[1]))
    union = (x2 - x1) * (y2 - y1) + (got[2] - got[0]) * (got[3] - got[1]) - inter
    assert inter / union > 0.85, (drawn[0].box, got)
    assert changed[y1:y2, x1:x2].sum() == changed.sum()  # nothing drawn outside the box


def test_detector_finds_near_people(shared_drive: SynthResult) -> None:
    from csc.assets import asset_path, is_fetched

    if not is_fetched("yolov3-tiny.weights"):
        pytest.skip("yolov3-tiny not fetched")
    net = cv2.dnn.readNetFromDarknet(
        str(asset_path("yolov3-tiny.cfg")), str(asset_path("yolov3-tiny.weights"))
    )
    _, records = _read(shared_drive.bag)
    images = {r.frame_index: r for r in records if isinstance(r, ImageRecord)}
    persons = pd.read_parquet(shared_drive.truth_persons)
    near = persons[(persons.range_m < 15) & (persons.hidden == 0)]
    frames = sorted(near.frame_index.unique())[::10][:6]
    found = total = 0
    for k in frames:
        image = images[k].decode()
        boxes = _yolo_persons(net, image)
        for row in near[near.frame_index == k].itertuples():
            total += 1
            found += any(
                row.x1 <= (b[0] + b[2]) / 2 <= row.x2
                and row.y1 <= (b[1] + b[3]) / 2 <= row.y2
                and _iou((row.x1, row.y1, row.x2, row.y2), b) > 0.15
                for b in boxes
            )
    assert total >= 6
    assert found / total >= 0.6, (found, total)


def _yolo_persons(net: cv2.dnn.Net, image: np.ndarray) -> list[tuple[float, ...]]:
    h, w = image.shape[:2]
    net.setInput(cv2.dnn.blobFromImage(image, 1 / 255, (416, 416), swapRB=True, crop=False))
    boxes, scores = [], []
    for out in net.forward(net.getUnconnectedOutLayersNames()):
        for det in out:
            if det[5] > 0.25 and np.argmax(det[5:]) == 0:
                cx, cy, bw, bh = det[:4] * [w, h, w, h]
                boxes.append([cx - bw / 2, cy - bh / 2, bw, bh])
                scores.append(float(det[5]))
    keep = np.array(cv2.dnn.NMSBoxes(boxes, scores, 0.25, 0.45)).reshape(-1)
    return [
        (boxes[i][0], boxes[i][1], boxes[i][0] + boxes[i][2], boxes[i][1] + boxes[i][3])
        for i in keep
    ]


def _iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def test_truth_tables_and_segments(shared_drive: SynthResult) -> None:
    frames = pd.read_parquet(shared_drive.truth_frames)
    required = {"t", "frame_index", "n_visible", "road_type", "target_kph", "speed_kph", "settled"}
    assert required <= set(frames.columns)
    assert set(frames.road_type) <= {"shared", "exclude"}
    assert frames.n_visible.max() >= 3
    persons = pd.read_parquet(shared_drive.truth_persons)
    assert (
        persons.groupby("frame_index").size().reindex(frames.frame_index, fill_value=0).to_numpy()
        == frames.n_visible.to_numpy()
    ).all()
    assert ((persons.x2 > persons.x1) & (persons.y2 > persons.y1)).all()
    scans = pd.read_parquet(shared_drive.truth_scans)
    assert {"t", "person_id", "x", "y", "z", "range_m", "n_points"} <= set(scans.columns)
    assert scans.n_points.max() > 50
    data = json.loads(shared_drive.segments.read_text())
    assert data["type"] == "FeatureCollection"
    kinds = Counter(f["properties"]["road_type"] for f in data["features"])
    assert kinds["exclude"] >= 5 and kinds["shared"] == 1 and kinds["regular"] == 1
    zones = [(shape(f["geometry"]), f["properties"]["road_type"]) for f in data["features"]]
    for row in frames.iloc[::10].itertuples():
        labels = {r for z, r in zones if shapely.intersects_xy(z, row.lon, row.lat)}
        expected = "exclude" if "exclude" in labels else row.stretch_road_type
        assert row.road_type == expected, (row, labels)


@pytest.mark.parametrize("road", [RoadType.SHARED, RoadType.REGULAR, RoadType.SEMI_SHARED])
@pytest.mark.parametrize("n_visible", [0, 4, 7, 12])
def test_driver_follows_the_table_for_fixed_counts(road: RoadType, n_visible: int) -> None:
    params = DriverParams()
    driver = Driver(params, np.random.default_rng(5), 0.0)
    dt, speeds = 0.02, []
    for step in range(int(600 / dt)):
        state = driver.step(dt, road=road, n_visible=n_visible)
        if step * dt > 20:  # past the start-up lag
            speeds.append(state.speed_mps * 3.6)
    expected = table_kph(road, n_visible)
    assert np.mean(speeds) == pytest.approx(expected, abs=0.3)
    assert 0.5 < np.std(speeds) < 1.5  # the driver's drift: ±1 kph, smoothed by the lag
    assert expected == {
        (RoadType.SHARED, 0): 14.7,
        (RoadType.SHARED, 4): 13.0,
        (RoadType.SHARED, 7): 11.1,
        (RoadType.SHARED, 12): 8.5,
        (RoadType.REGULAR, 0): 20.0,
        (RoadType.REGULAR, 4): 19.7,
        (RoadType.REGULAR, 7): 18.2,
        (RoadType.REGULAR, 12): 18.8,
    }.get((road, n_visible), table_kph(RoadType.SHARED, n_visible))


def test_driver_lags_behind_a_change_of_target_alike_up_and_down() -> None:
    """The crowd changes the table's speed: the driver follows with one time constant."""
    params = DriverParams(noise_kph=0.0)
    dt = 0.02

    def after(seconds: float, v0_kph: float, n_visible: int) -> float:
        driver = Driver(params, np.random.default_rng(0), v0_kph / 3.6)
        for _ in range(round(seconds / dt)):
            state = driver.step(dt, road=RoadType.SHARED, n_visible=n_visible)
        return state.speed_mps * 3.6

    assert after(dt, 20.0, 12) > 19.0  # not an instantaneous jump to 8.5
    # one time constant: 63 % of the way, down (20 -> 8.5) and up (8.5 -> 14.7) alike
    down = (20.0 - after(params.lag_s, 20.0, 12)) / (20.0 - 8.5)
    up = (after(params.lag_s, 8.5, 0) - 8.5) / (14.7 - 8.5)
    assert down == pytest.approx(1 - math.exp(-1), abs=0.03)
    assert up == pytest.approx(1 - math.exp(-1), abs=0.03)
    assert after(8.0, 20.0, 12) == pytest.approx(8.5, abs=0.2)


def test_driver_brakes_quickly_for_a_person_ahead() -> None:
    """A person in the corridor: the braking-distance cap, followed with the short lag."""
    params = DriverParams(noise_kph=0.0)
    driver = Driver(params, np.random.default_rng(0), 14.7 / 3.6)
    cap = person_limit_mps(params.person_gap_m + 2.0, params)  # sqrt(2·2·2) = 2.83 m/s
    for _ in range(round(params.brake_lag_s / 0.02)):
        state = driver.step(0.02, road=RoadType.SHARED, n_visible=0, limit_mps=cap)
    done = (14.7 / 3.6 - state.speed_mps) / (14.7 / 3.6 - cap)
    assert done == pytest.approx(1 - math.exp(-1), abs=0.05)
    assert person_limit_mps(params.person_gap_m - 1.0, params) == 0.0  # too close: stop


def test_driver_slows_for_the_turn_and_the_bump(tmp_path: Path) -> None:
    result = synthesize(
        tmp_path,
        minutes=0.6,
        seed=2,
        layout="topics",
        storage="mcap",
        params=SynthParams(start_m=110.0, width=320, height=200),
    )
    frames = pd.read_parquet(result.truth_frames)
    s = frames.s_m.to_numpy()
    at_bump = frames[(s > 149) & (s < 151)]
    assert len(at_bump) and at_bump.speed_kph.max() < 10.0
    in_turn = frames[(s > 243) & (s < 255)]
    assert len(in_turn) and in_turn.speed_kph.max() < 13.5
    before = frames[(s > 118) & (s < 128)]
    assert before.speed_kph.mean() > 17.0


def test_same_seed_same_drive_other_seed_other_drive(tmp_path: Path) -> None:
    def run(name: str, seed: int) -> tuple[pd.DataFrame, pd.DataFrame, list[np.ndarray]]:
        result = synthesize(
            tmp_path / name,
            minutes=0.03,
            seed=seed,
            layout="topics",
            storage="ros1",
            params=SynthParams(start_m=SHARED_START_M, width=320, height=200),
        )
        _, records = _read(result.bag)
        clouds = [r.xyz() for r in records if isinstance(r, PointCloudRecord)]
        return pd.read_parquet(result.truth_frames), pd.read_parquet(result.truth_persons), clouds

    a, b, c = run("a", 4), run("b", 4), run("c", 5)
    pd.testing.assert_frame_equal(a[0], b[0])
    pd.testing.assert_frame_equal(a[1], b[1])
    for x, y in zip(a[2], b[2], strict=True):
        np.testing.assert_array_equal(x, y)
    assert not a[1].equals(c[1])


def test_bad_options_and_existing_output(tmp_path: Path) -> None:
    with pytest.raises(SynthError, match="--layout 'video' must be one of usyd, topics"):
        synthesize(tmp_path, minutes=1, layout="video")
    with pytest.raises(SynthError, match="--storage 'zip'"):
        synthesize(tmp_path, minutes=1, storage="zip")
    with pytest.raises(SynthError, match="--minutes -1"):
        synthesize(tmp_path, minutes=-1)
    synthesize(tmp_path, minutes=0.01, params=SynthParams(width=160, height=100))
    with pytest.raises(SynthError, match="already exists"):
        synthesize(tmp_path, minutes=0.01)


def test_a_cached_drive_is_written_once_and_its_marker_last(tmp_path: Path) -> None:
    small = SynthParams(width=160, height=100, stem="drive")
    said: list[str] = []
    first = synthesized(tmp_path, minutes=0.01, seed=1, params=small, say=said.append)
    marker = marker_path(tmp_path, "drive")
    assert not first.reused and marker.is_file() and len(said) == 1
    assert marker.stat().st_mtime_ns >= max(p.stat().st_mtime_ns for p in tmp_path.glob("drive*"))
    again = synthesized(tmp_path, minutes=0.01, seed=1, params=small, say=said.append)
    assert again.reused and again.result == first.result and len(said) == 1
    other = synthesized(tmp_path, minutes=0.01, seed=2, params=small)  # other arguments: anew
    assert not other.reused and other.result.bag == first.result.bag
    marker.unlink()  # an interrupted run: its files are removed and the drive written again
    (tmp_path / "drive.truth.frames.parquet").write_bytes(b"half")
    assert not synthesized(tmp_path, minutes=0.01, seed=2, params=small).reused
    assert synthesized(tmp_path, minutes=0.01, seed=2, params=small).reused


def test_cli_synth(tmp_path: Path) -> None:
    runner = CliRunner()
    result = runner.invoke(app, ["synth", str(tmp_path), "--minutes", "0.01", "--layout", "topics"])
    assert result.exit_code == 0, result.output
    assert "truth" in result.output or "frames" in result.output
    assert (tmp_path / "2018-05-17-14-31-57_Dataset_year.bag").is_file()
    bad = runner.invoke(app, ["synth", str(tmp_path / "x"), "--storage", "tar"])
    assert bad.exit_code == 1
    assert "--storage 'tar' must be one of ros1, mcap, sqlite3" in bad.output
    assert math.isfinite(0.0)


def test_crowd_stays_bounded_over_a_long_drive() -> None:
    from csc.synth.pedestrians import Crowd
    from csc.synth.world import campus_route

    route = campus_route()
    crowd = Crowd(route, seed=3, start_s_m=0.0)
    s, sizes = 0.0, []
    for _ in range(3000):  # 300 s at 5 m/s: almost two laps
        crowd.step(0.1, s_car_m=s, speed_mps=5.0)
        s += 0.5
        sizes.append(len(crowd.people()))
    assert max(sizes) < 400 and min(sizes[100:]) > 0
    assert (np.abs(crowd.people().s_m - s) < 230).all()


def _one_crosser(d_m: float, *, bold: bool) -> Any:
    """A crowd holding one crosser waiting at SHARED_START_M + 100 m, `d_m` left of the path."""
    from csc.synth.pedestrians import Crowd, Kind
    from csc.synth.world import campus_route

    crowd = Crowd(campus_route(), seed=3, start_s_m=SHARED_START_M, density_scale=0.0)
    crowd.a = {k: v[:0] for k, v in crowd.a.items()}
    row = {"id": 7, "s": SHARED_START_M + 100.0, "d": d_m, "kind": Kind.CROSSER, "goal": -d_m}
    row |= {"height": 1.7, "radius": 0.3, "bold": float(bold), "lo": 0.0, "hi": 1e6}
    for key, column in crowd.a.items():
        crowd.a[key] = np.array([row.get(key, 0.0)], dtype=column.dtype)
    crowd.next_cell = 10**6  # nobody else spawns
    return crowd


@pytest.mark.parametrize(
    ("speed_mps", "bold", "starts_at_m"),
    [
        # car arrives in (45 - 6.5) / 4 = 9.6 s > clears in (6 + 1.7) / 1.3 + 1 = 6.9 s: ahead
        (4.0, False, 45.0),
        # at 8 m/s it arrives in 4.8 s: the crosser waits until the car has passed
        (8.0, False, -3.0),
        # a bold crosser steps out when the car is 4·8 = 32 m away, whatever the gap
        (8.0, True, 32.0),
    ],
)
def test_crossers_accept_a_gap_or_wait_for_the_car(
    speed_mps: float, bold: bool, starts_at_m: float
) -> None:
    from csc.synth.pedestrians import Kind

    crowd = _one_crosser(6.0, bold=bold)
    person_s = SHARED_START_M + 100.0
    s_car, dt = SHARED_START_M, 0.1
    started = None
    while s_car < person_s + 10 and started is None:
        crowd.step(dt, s_car_m=s_car, speed_mps=speed_mps)
        if crowd.a["kind"][0] == Kind.CROSSING:
            started = person_s - s_car
        s_car += speed_mps * dt
    assert started is not None
    assert started == pytest.approx(starts_at_m, abs=speed_mps * dt + 0.01)


def test_the_driver_counts_the_people_in_view_within_25_m() -> None:
    """The paper's table is by a detector's count: people beyond its reach do not count."""
    params = DriverParams()
    assert params.count_range_m == 25.0
    assert params.counted([3.0, 12.5, 24.9, 25.0, 25.1, 40.0, 59.0]) == 4
    assert params.counted([]) == 0

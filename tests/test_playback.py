"""csc render and csc export on a 6 s synthetic drive (USyd layout, shared space, the real
detector and fusion): the MP4 decoded back with PyAV, the MCAP read back with `mcap` and
Foxglove's schemas, and one-line errors for bad input.

The drive is written and extracted once for the module (about 20 s of CPU).
"""

from __future__ import annotations

import itertools
import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from csc.cli import app
from csc.config import Config

assets = pytest.importorskip("csc.assets")
av = pytest.importorskip("av")

runner = CliRunner()
STEM = "2018-04-12-10-00-00_Dataset_year"


@dataclass(frozen=True)
class Drive:
    bags: Path
    data: Path
    folder: Path
    video: Path


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Drive]:
    if not assets.is_fetched("yolov3-tiny.weights"):
        pytest.skip("yolov3-tiny not fetched (csc models fetch)")
    from csc.extract import extract_drives
    from csc.synth import SynthParams, synthesize

    root = tmp_path_factory.mktemp("playback")
    result = synthesize(
        root / "bags",
        minutes=0.1,
        seed=5,
        layout="usyd",
        params=SynthParams(start_m=410.0, stem=STEM),
    )
    data = root / "data"
    (done,) = extract_drives([result.bag], out=data, config=Config())
    assert done.status == "done", done.error
    shutil.copyfile(result.segments, data / "segments.geojson")
    assert result.video is not None
    yield Drive(root / "bags", data, data / STEM, result.video)
    shutil.rmtree(root, ignore_errors=True)


def _view(drive: Drive):  # type: ignore[no-untyped-def]
    from csc.playback.inputs import load_drive_view

    return load_drive_view(drive.folder, Config())


def _decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]


# -- render -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def rendered(
    drive: Drive, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, list[np.ndarray]]:
    out = tmp_path_factory.mktemp("render") / "drive.mp4"
    result = runner.invoke(app, ["render", str(drive.folder), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "real time" in result.stdout
    return out, _decode(out)


def test_render_has_one_frame_per_extracted_frame_at_960_wide(
    drive: Drive, rendered: tuple[Path, list[np.ndarray]]
) -> None:
    from csc.playback.render import STRIP_HEIGHT

    frames = pd.read_parquet(drive.folder / "frames.parquet")
    _, video = rendered
    assert len(video) == len(frames) == 30  # 6 s at camera_hz 5
    assert {v.shape for v in video} == {(604 + STRIP_HEIGHT, 960, 3)}
    with av.open(str(rendered[0])) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        assert float(stream.average_rate) == pytest.approx(5.0)


def _edge_colour(image: np.ndarray, box: np.ndarray) -> np.ndarray:
    """The median colour along a box's left edge (inside its height, away from corners)."""
    x1, y1, _, y2 = np.round(box).astype(int)
    return np.median(image[y1 + 3 : y2 - 2, x1], axis=0)


def test_render_draws_the_boxes_where_the_detections_are(
    drive: Drive, rendered: tuple[Path, list[np.ndarray]]
) -> None:
    from csc.playback.draw import UNMATCHED_BGR, match_colour
    from csc.playback.scene import boxes_by_frame, match_views, matches_by_frame

    view = _view(drive)
    _, video = rendered
    with av.open(str(drive.video)) as container:  # the camera's own frames, undrawn
        originals = {
            i: f.to_ndarray(format="bgr24") for i, f in enumerate(container.decode(video=0))
        }
    boxes = boxes_by_frame(view.detections)
    by_frame = matches_by_frame(view.pedestrians, view.camera)
    drawn = bare = checked = 0
    for k, row in enumerate(view.frames.itertuples(index=False)):
        frame_boxes = boxes.get(int(row.frame_index), np.empty((0, 4)))
        rows = view.pedestrians.iloc[by_frame.get(int(row.frame_index), [])]
        matches, box_match = match_views(
            rows, frame_boxes, None, camera=None, base_to_camera=None, min_depth_m=0.2
        )
        for b, box in enumerate(frame_boxes):
            if box[3] - box[1] < 20 or box[0] < 2:
                continue
            m = box_match[b]
            expected = np.array(UNMATCHED_BGR if m < 0 else match_colour(int(m), matches[m].sane))
            checked += 1
            drawn += np.abs(_edge_colour(video[k], box) - expected).mean() < 40
            bare += (
                np.abs(_edge_colour(originals[int(row.frame_index)], box) - expected).mean() < 40
            )
    assert checked >= 50
    assert drawn >= 0.9 * checked  # the outline is there, in the box's colour
    assert bare <= 0.2 * checked  # and it was not in the camera's frame


def test_render_moves_the_cursor_along_the_strip(
    drive: Drive, rendered: tuple[Path, list[np.ndarray]]
) -> None:
    from csc.playback.render import STRIP_HEIGHT
    from csc.playback.strip import StripLayout

    _, video = rendered
    g = StripLayout(960, STRIP_HEIGHT)
    xs = []
    for image in video:
        strip = image[-STRIP_HEIGHT:]
        plot = strip[g.top + 4 : g.bottom - 4, g.left : g.right].astype(int)
        white = (plot.min(axis=2) > 200).mean(axis=0)  # share of white pixels per column
        xs.append(int(np.argmax(white)) + g.left if white.max() > 0.8 else -1)
    assert -1 not in xs
    assert all(b > a for a, b in itertools.pairwise(xs))
    view = _view(drive)  # the whole drive: the chart spans the bag's start to its end
    frac = (view.frames["t"] - view.start_s) / (view.end_s - view.start_s)
    expected = g.left + frac * (g.right - 1 - g.left)
    np.testing.assert_allclose(xs, expected, atol=2)


def test_render_of_a_span_has_the_span_s_frames(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "span.mp4"
    result = runner.invoke(
        app, ["render", str(drive.folder), "-o", str(out), "--from", "2", "--to", "3.5", "-k", "5"]
    )
    assert result.exit_code == 0, result.output
    frames = pd.read_parquet(drive.folder / "frames.parquet")
    start = json.loads((drive.folder / "manifest.json").read_text())["start_s"]
    rel = frames["t"] - start
    assert len(_decode(out)) == int(((rel >= 2) & (rel <= 3.5)).sum()) > 0


def test_render_draws_the_tracks_where_they_are(
    drive: Drive, rendered: tuple[Path, list[np.ndarray]]
) -> None:
    """The replay's confirmed tracks are drawn: a disc at each one's ground point, white when
    the track was measured in that scan, grey when it coasts."""
    from csc.playback.draw import COASTING_BGR, TRACK_BGR
    from csc.playback.render import plan_frames
    from csc.playback.scene import track_views
    from csc.playback.span import ViewCalibration, read_calibration

    view = _view(drive)
    assert view.tracks["confirmed"].sum() > 20  # the replay tracked the synthetic walkers
    calib = read_calibration(view.bag, view.config, ViewCalibration(view.camera), until_s=None)
    ex = calib.extrinsics()
    assert ex is not None
    _, video = rendered
    with av.open(str(drive.video)) as container:
        originals = [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]
    drawn = bare = checked = 0
    for k, frame in enumerate(plan_frames(view, view.frames)):
        views = track_views(
            view.tracks.iloc[frame.tracks], frame.t, frame.pose, camera=calib.model,
            base_to_camera=ex.base_to_camera, min_depth_m=view.config.fusion.min_depth_m,
        )  # fmt: skip
        for tr in views:
            u, v = np.round(tr.uv).astype(int)  # 960 px wide: the original pixels
            checked += 1
            disc = np.array(TRACK_BGR if tr.measured else COASTING_BGR)
            drawn += np.abs(video[k][v, u].astype(int) - disc).mean() < 60
            bare += np.abs(originals[frame.frame_index][v, u].astype(int) - disc).mean() < 60
    assert checked >= 20
    assert drawn >= 0.8 * checked
    assert bare <= 0.2 * checked


# -- tracks: the scene, pure ---------------------------------------------------------------------
def _pinhole_rig():  # type: ignore[no-untyped-def]
    from csc.fusion import CameraModel
    from csc.fusion.camera import DistortionModel
    from csc.synth.rig import default_rig

    rig = default_rig(960, 604)
    cam = rig.camera
    model = CameraModel(DistortionModel.EQUIDISTANT, cam.k_matrix(), np.array(cam.d), 960, 604)
    return model, np.linalg.inv(rig.front.matrix())


def _tracks(**columns: list[object]) -> pd.DataFrame:
    from csc.track import empty_tracks

    n = len(next(iter(columns.values())))
    base = {"t": [10.0] * n, "track_id": list(range(n)), "x": [0.0] * n, "y": [0.0] * n,
            "vx_mps": [0.0] * n, "vy_mps": [0.0] * n, "confirmed": [True] * n,
            "measured": [True] * n}  # fmt: skip
    table = pd.DataFrame({**base, **columns})
    for c in empty_tracks().columns:
        if c not in table:
            table[c] = 0
    return table


def test_a_track_ahead_walking_left_is_an_arrow_pointing_left() -> None:
    from csc.playback.scene import track_views

    camera, base_to_camera = _pinhole_rig()
    # the car at (5, 3) facing +y of the odometry frame: 10 m ahead is (5, 13), and walking
    # to the car's left is walking towards -x; behind the car is (5, -7)
    pose = (5.0, 3.0, np.pi / 2)
    rows = _tracks(
        track_id=[12, 13, 14],
        x=[5.0, 5.0, 5.0],
        y=[13.0, 13.0, -7.0],
        vx_mps=[-1.0, -1.0, -1.0],
        confirmed=[True, False, True],  # 13: tentative, 14: behind the camera
    )
    views = track_views(
        rows, 10.0, pose, camera=camera, base_to_camera=base_to_camera, min_depth_m=0.2
    )
    assert [v.track_id for v in views] == [12]
    (tr,) = views
    assert tr.speed_mps == pytest.approx(1.0)
    assert tr.has_arrow
    assert abs(tr.uv[0] - 480) < 10  # straight ahead: the image's horizontal centre
    assert 302 < tr.uv[1] < 604  # the ground, below the horizon
    du, dv = tr.ahead_uv - tr.uv
    assert du < -10 and abs(dv) < 0.2 * abs(du)  # left, and along the ground

    # 0.1 s after the scan the person has walked on 0.1 m left: further left in the image
    (later,) = track_views(
        rows.iloc[:1], 10.1, pose, camera=camera, base_to_camera=base_to_camera,
        min_depth_m=0.2,
    )  # fmt: skip
    assert later.uv[0] < tr.uv[0] - 1
    # no pose, no calibration: nothing drawn
    assert track_views(rows, 10.0, None, camera=camera, base_to_camera=base_to_camera,
                       min_depth_m=0.2) == ()  # fmt: skip
    assert track_views(rows, 10.0, pose, camera=None, base_to_camera=None, min_depth_m=0.2) == ()


def test_the_vehicle_frame_inverts_the_odometry_frame() -> None:
    from csc.playback.scene import to_vehicle_frame
    from csc.track import to_odometry_frame

    rng = np.random.default_rng(3)
    base = rng.normal(size=(20, 2)) * 10
    odometry = pd.DataFrame({"t": [0.0, 1.0], "x": [4.0, 4.0], "y": [-2.0, -2.0],
                             "yaw": [2.5, 2.5]})  # fmt: skip
    peds = pd.DataFrame({"t": np.full(20, 0.5), "x": base[:, 0], "y": base[:, 1]})
    odo = to_odometry_frame(peds, odometry)[["x", "y"]].to_numpy()
    back, v = to_vehicle_frame(odo, np.array([[1.0, 0.0]]), (4.0, -2.0, 2.5))
    np.testing.assert_allclose(back, base, atol=1e-9)
    np.testing.assert_allclose(v, [[np.cos(2.5), -np.sin(2.5)]], atol=1e-12)


def test_a_frame_shows_the_confirmed_tracks_of_the_latest_scan_within_the_hold() -> None:
    from csc.playback.scene import TRACK_HOLD_S, poses_at, track_rows_at

    tracks = _tracks(
        t=[1.0, 1.0, 1.1, 1.1, 1.1],
        track_id=[0, 1, 0, 1, 2],
        confirmed=[True, False, True, True, False],
    )
    at = track_rows_at(tracks, [0.9, 1.0, 1.05, 1.1, 1.1 + TRACK_HOLD_S - 1e-9, 1.3])
    assert [r.tolist() for r in at] == [[], [0], [0], [2, 3], [2, 3], []]
    assert [r.size for r in track_rows_at(tracks.iloc[:0], [1.0, 2.0])] == [0, 0]
    # poses: interpolated inside the odometry, None outside it or without x, y, yaw
    odometry = pd.DataFrame({"t": [0.0, 2.0], "x": [0.0, 2.0], "y": [0.0, 0.0],
                             "yaw": [0.0, 0.2]})  # fmt: skip
    p, outside = poses_at(odometry, [1.0, 3.0])
    assert p == pytest.approx((1.0, 0.0, 0.1)) and outside is None
    assert poses_at(odometry[["t"]], [1.0]) == [None]


def test_draw_scene_draws_a_track_s_arrow_and_label() -> None:
    from csc.playback.draw import draw_scene, track_label
    from csc.playback.scene import FrameScene, TrackView

    assert track_label(12, 1.26) == "#12 1.3 m/s"
    image = np.zeros((604, 960, 3), dtype=np.uint8)
    arrow = TrackView(12, 1.3, np.array([480.0, 400.0]), np.array([380.0, 400.0]), True)
    behind = TrackView(13, 1.0, np.array([200.0, 300.0]), np.array([np.nan, np.nan]), False)
    scene = FrameScene(
        t_s=1.0, boxes_xyxy=np.empty((0, 4)), box_match=np.empty(0, dtype=np.int64),
        matches=(), speeds=None, tracks=(arrow, behind),
    )  # fmt: skip
    draw_scene(image, scene, 1.0)
    assert image[400, 400:470].min(axis=1).max() > 200  # the shaft, white
    assert image[400, 490:560].max() == 0  # nothing on the other side
    assert image[405:440, 430:530].max() > 200  # the label below the ground point
    assert image[300, 200].max() > 150 and not behind.has_arrow  # a disc, no arrow


# -- export -----------------------------------------------------------------------------------
def _read_mcap(path: Path) -> dict[str, list[tuple[int, object, str]]]:
    """Topic -> (log time, message, schema name): protobuf channels parsed with Foxglove's
    own classes (after checking the file carries their schema), JSON channels as dicts."""
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
    from google.protobuf.descriptor_pb2 import FileDescriptorSet
    from mcap.reader import make_reader

    classes = {c.DESCRIPTOR.full_name: c for c in (ImageAnnotations, SceneUpdate, CompressedImage)}
    out: dict[str, list[tuple[int, object, str]]] = {}
    with path.open("rb") as handle:
        reader = make_reader(handle)
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "json":
                decoded: object = json.loads(message.data)
            else:
                assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                cls = classes[schema.name]
                files = {f.name for f in FileDescriptorSet.FromString(schema.data).file}
                assert cls.DESCRIPTOR.file.name in files
                decoded = cls.FromString(message.data)
            out.setdefault(channel.topic, []).append((message.log_time, decoded, schema.name))
    return out


def test_export_equals_the_tables(drive: Drive, tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from csc.fusion.extrinsics import apply
    from csc.playback.span import ViewCalibration, read_calibration

    out = tmp_path / "view.mcap"
    result = runner.invoke(
        app, ["export", str(drive.folder), "--mcap", str(out), "-k", "2", "--images"]
    )
    assert result.exit_code == 0, result.output
    view = _view(drive)
    topics = _read_mcap(out)
    assert set(topics) == {
        "/gmsl/A0/annotations",
        "/gmsl/A0/csc_frames/compressed",
        "/csc/pedestrians",
        "/csc/tracks",
        "/csc/speeds",
        "/csc/road_type",
    }

    # the camera frames (a USyd drive's bag has none): JPEGs stamped as the annotations
    images = topics["/gmsl/A0/csc_frames/compressed"]
    assert [m.timestamp.ToNanoseconds() for _, m, _ in images] == [  # type: ignore[attr-defined]
        round(t * 1e9) for t in view.frames["t"]
    ]
    jpeg = np.frombuffer(images[0][1].data, np.uint8)  # type: ignore[attr-defined]
    assert cv2.imdecode(jpeg, cv2.IMREAD_COLOR).shape == (604, 960, 3)

    # person boxes: one ImageAnnotations per frame, stamped with the frame's time
    ann = topics["/gmsl/A0/annotations"]
    assert {s for _, _, s in ann} == {"foxglove.ImageAnnotations"}
    assert len(ann) == len(view.frames)
    det = view.detections
    for (log_ns, msg, _), row in zip(ann, view.frames.itertuples(index=False), strict=True):
        assert isinstance(msg, ImageAnnotations)
        assert log_ns == round(row.t_receive * 1e9)
        rows = det[det["frame_index"] == row.frame_index]
        got = [[p.points[0].x, p.points[0].y, p.points[2].x, p.points[2].y] for p in msg.points]
        np.testing.assert_allclose(
            np.reshape(got, (-1, 4)), rows[["x1", "y1", "x2", "y2"]], atol=1e-4
        )
        assert all(p.timestamp.ToNanoseconds() == round(row.t * 1e9) for p in msg.points)

    # 3D pedestrians: one SceneUpdate per scan, in the lidar frame, back in base_link = table
    calib = ViewCalibration(view.camera)
    read_calibration(view.bag, view.config, calib, until_s=None, camera=False)
    to_base = calib.lidar_to_base()
    assert to_base is not None
    peds = topics["/csc/pedestrians"]
    assert len(peds) == len(view.scans)
    entities = [(u, e) for _, u, _ in peds for e in u.entities]  # type: ignore[attr-defined]
    assert len(entities) == len(view.pedestrians) > 50
    table = view.pedestrians.sort_values("t", kind="stable")
    for (update, e), row in zip(entities, table.itertuples(index=False), strict=True):
        assert isinstance(update, SceneUpdate)
        assert e.frame_id == calib.lidar_frame
        assert e.timestamp.ToNanoseconds() == round(row.t * 1e9)
        p = e.cylinders[0].pose.position
        np.testing.assert_allclose(
            apply(to_base, [[p.x, p.y, p.z]])[0], [row.x, row.y, row.z], atol=1e-6
        )
        meta = {kv.key: kv.value for kv in e.metadata}
        assert float(meta["range_m"]) == pytest.approx(row.range)
        assert meta["sane"] == repr(bool(row.sane))

    # tracks: one SceneUpdate per track scan, each confirmed track an arrow in base_link at
    # the scan's time, back in the odometry frame = table
    from csc.playback.scene import poses_at

    tracks = topics["/csc/tracks"]
    scans_t = np.unique(view.tracks["t"])
    assert len(tracks) == len(scans_t)
    confirmed = view.tracks[view.tracks["confirmed"]]
    arrows = [(u, e) for _, u, _ in tracks for e in u.entities]  # type: ignore[attr-defined]
    assert len(arrows) == len(confirmed) > 20
    for (update, e), row in zip(arrows, confirmed.itertuples(index=False), strict=True):
        assert isinstance(update, SceneUpdate)
        assert e.frame_id == "base_link" and e.id == f"track/{row.track_id}"
        assert e.timestamp.ToNanoseconds() == round(row.t * 1e9)
        (pose,) = poses_at(view.odometry, [row.t])
        assert pose is not None
        x, y, yaw = pose
        p = e.arrows[0].pose.position
        c, s = np.cos(yaw), np.sin(yaw)
        np.testing.assert_allclose(
            [x + c * p.x - s * p.y, y + s * p.x + c * p.y], [row.x, row.y], atol=1e-6
        )
        assert e.texts[0].text == f"#{row.track_id} {row.speed_mps:.1f} m/s"

    # speeds: one JSON row per replay step at k = 2, NaN as null
    speeds = topics["/csc/speeds"]
    tl = _view_k(drive, 2.0).timeline
    assert len(speeds) == len(tl)
    for (log_ns, row, _), step in zip(speeds, tl.itertuples(index=False), strict=True):
        assert isinstance(row, dict)
        assert log_ns == round(step.t * 1e9)
        assert row["scale"] == 2.0 and row["binding"] == str(step.binding)
        for name in ("driver_kph", "legal_kph", "context_kph", "proximity_kph", "final_kph"):
            want = getattr(step, name)
            assert (row[name] is None) if np.isnan(want) else row[name] == pytest.approx(want)
    assert topics["/csc/road_type"], "the zone is shown"


def _view_k(drive: Drive, k: float):  # type: ignore[no-untyped-def]
    from csc.playback.inputs import load_drive_view

    return load_drive_view(drive.folder, Config(), k)


# -- bad input: one line, exit 1 -----------------------------------------------------------------
def _one_line_error(result: object, *needles: str) -> None:
    exit_code, stderr, output = (getattr(result, a) for a in ("exit_code", "stderr", "output"))
    assert exit_code == 1, output
    lines = [line for line in stderr.splitlines() if not line.startswith("note: ")]
    assert len(lines) == 1 and lines[0].startswith("csc: error: "), stderr
    assert "Traceback" not in output
    for needle in needles:
        assert needle in stderr, stderr


def test_a_drive_whose_bag_moved_names_the_recorded_path(drive: Drive, tmp_path: Path) -> None:
    folder = tmp_path / STEM
    shutil.copytree(drive.folder, folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    manifest["path"] = str(tmp_path / "gone" / f"{STEM}.bag")
    (folder / "manifest.json").write_text(json.dumps(manifest))
    for command in (["render", str(folder), "-o", str(tmp_path / "a.mp4")],
                    ["export", str(folder), "--mcap", str(tmp_path / "a.mcap")]):  # fmt: skip
        _one_line_error(runner.invoke(app, command), manifest["path"])


def test_an_empty_span_says_what_the_drive_spans(drive: Drive, tmp_path: Path) -> None:
    out = tmp_path / "a.mp4"
    result = runner.invoke(
        app, ["render", str(drive.folder), "-o", str(out), "--from", "100", "--to", "110"]
    )
    _one_line_error(result, "no camera frames", "--from/--to")
    result = runner.invoke(
        app, ["render", str(drive.folder), "-o", str(out), "--from", "3", "--to", "2"]
    )
    _one_line_error(result, "span is empty")
    assert not out.exists()


def test_an_unwritable_output_is_one_line(drive: Drive, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for command in (["render", str(drive.folder), "-o", str(blocker / "x.mp4")],
                    ["export", str(drive.folder), "--mcap", str(blocker / "x.mcap")]):  # fmt: skip
        _one_line_error(runner.invoke(app, command), "cannot write")


def test_a_folder_that_is_not_an_extracted_drive(tmp_path: Path) -> None:
    result = runner.invoke(app, ["render", str(tmp_path), "-o", str(tmp_path / "x.mp4")])
    _one_line_error(result, "not an extracted drive")


def test_playback_settings_follow_the_drive_by_the_rule_of_csc_profile(
    drive: Drive, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import dataclasses

    from csc.config import discover
    from csc.settings import follow_drive
    from csc.workspace import read

    manifest = read(drive.folder)
    assert manifest is not None
    # a setting the config leaves unset follows the drive; one extraction did not read is
    # the config's
    (tmp_path / "csc.toml").write_text("[controller]\nscale = 5.0\n")
    loaded = discover(None, environ={}, cwd=tmp_path)
    loaded = dataclasses.replace(
        loaded, config=dataclasses.replace(loaded.config, fusion=dataclasses.replace(
            loaded.config.fusion, max_range_m=12.0))
    )  # fmt: skip
    cfg = follow_drive(drive.folder, manifest, loaded)
    assert cfg.fusion.max_range_m == manifest.config["fusion"]["max_range_m"] == 40.0
    assert cfg.controller.scale == 5.0
    # a config that sets an extraction setting to another value is an error naming both;
    # render and export find ./csc.toml as every command does
    (tmp_path / "csc.toml").write_text("[detector]\ncamera_hz = 2.0\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("CSC_CONFIG", raising=False)
    for command in (["render", str(drive.folder), "-o", str(tmp_path / "a.mp4")],
                    ["export", str(drive.folder), "--mcap", str(tmp_path / "a.mcap")]):  # fmt: skip
        _one_line_error(
            runner.invoke(app, command),
            f"{STEM}: extracted with detector.camera_hz = 5.0, but csc.toml (./csc.toml) sets "
            "detector.camera_hz = 2.0",
        )

"""csc extract: one drive's pass into tables — known answers, layouts, detector, scan hook."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from csc.bags import open_drive
from csc.bags.image import CompressedPayload
from csc.bags.records import (
    CameraInfoRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.bags.writer import BagWriter, H264Writer
from csc.config import Config, DetectorConfig, ExtractConfig
from csc.controller.path import curvature_from_yaw_rate
from csc.extract import DriveOutput, FrameBoxes, ScanStage, extract_drive
from csc.extract.core import (
    ExtractionCore,
    FramePreparation,
    FrameSampler,
    auto_reduce,
    detecting_with,
)
from csc.extract.odometry import yaw_from_quaternion
from csc.extract.scans import NearestFrames
from csc.tables import TABLES
from csc.timejoin import join_by_time
from tests.factory import T0, camera_info, level, sample_records, write_bag

STEM = "2018-03-08-14-30-00_Dataset_year"
CAMERA_HZ = 10


# -- a deterministic stand-in for the detector ------------------------------------------------
@dataclass(frozen=True)
class FakeDetections:
    boxes_xyxy: np.ndarray
    scores: np.ndarray


class FakeDetector:
    """Boxes from the image: its flat grey level k (tests.factory.level) gives k % 3 boxes.

    Robust to lossy coding (levels are 23 apart), so H.264 and JPEG frames agree.
    """

    def __init__(self) -> None:
        self.calls: list[int] = []

    def detect(self, frames: Sequence[np.ndarray]) -> list[FakeDetections]:
        self.calls.append(len(frames))
        return [self.one(f) for f in frames]

    @staticmethod
    def one(frame: np.ndarray) -> FakeDetections:
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        h, w = frame.shape[:2]
        k = round((float(frame.mean()) - 12) / 23)
        boxes = [[1 + 2 * i, 1 + i, 1 + 2 * i + w / 4, 1 + i + h / 4] for i in range(k % 3)]
        return FakeDetections(
            np.array(boxes, np.float32).reshape(-1, 4), np.full(k % 3, 0.5 + 0.01 * k, np.float32)
        )


@dataclass(frozen=True)
class FakeFactory:
    """Picklable and hashable: builds the fake detector in whichever worker runs a drive."""

    def __call__(self, config: DetectorConfig) -> FakeDetector:
        return FakeDetector()


# -- drives: the same records in the topics layout and the USyd layout --------------------------
def frame_records(seconds: float, camera: str = "A0") -> list[Record]:
    """CameraInfo and 10 Hz flat-grey JPEG frames (frame k has level(k))."""
    records: list[Record] = [camera_info(T0 + 0.005, camera=camera)]
    for k in range(int(seconds * CAMERA_HZ)):
        t = T0 + 0.03 + k / CAMERA_HZ
        ok, jpg = cv2.imencode(".jpg", np.full((48, 64, 3), level(k), np.uint8))
        assert ok
        records.append(
            ImageRecord(
                t,
                t - 0.004,
                f"/gmsl/{camera}/image_color/compressed",
                camera,
                "gmsl_centre_link",
                k,
                CompressedPayload("jpeg", jpg.reshape(-1)),
            )
        )
    return records


def drive_records(seconds: float = 2.0) -> list[Record]:
    records = sample_records(seconds, with_camera=False) + frame_records(seconds)
    return sorted(records, key=lambda r: r.t_s)


def write_topics_drive(folder: Path, seconds: float = 2.0, stem: str = STEM) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return write_bag(folder / stem, drive_records(seconds))


def write_usyd_twin(folder: Path, seconds: float = 2.0, stem: str = STEM) -> Path:
    """The same records, images as frame_info + an H.264 video beside the bag."""
    folder.mkdir(parents=True, exist_ok=True)
    records = drive_records(seconds)
    path = folder / f"{stem}.bag"
    images = [r for r in records if isinstance(r, ImageRecord)]
    with BagWriter(path) as writer:
        tfs = [r for r in records if isinstance(r, TransformRecord)]
        writer.write_tf_static("/tf_static", tfs, t_s=tfs[0].t_s)
        for r in records:
            if isinstance(r, ImageRecord):
                writer.write_frame_info(
                    "/gmsl/A0/frame_info",
                    t_s=r.t_s,
                    stamp_s=r.stamp_s,
                    frame_id=r.frame_id,
                    camera_timestamp_us=0,  # no camera clock: the header stamp is the time
                    frame_counter=r.frame_index,
                    global_counter=r.frame_index,
                )
            elif not isinstance(r, TransformRecord):
                writer.write(r)
    with H264Writer(folder / f"{stem}-A0.h264", width=64, height=48, fps=10) as video:
        for r in images:
            video.write(r.decode())
    return path


def close(a: Sequence[float], b: Sequence[float]) -> None:
    """Times equal to within the bag's nanoseconds and float64 at 1.5e9 s."""
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-6)


def assert_same_table(a: pa.Table, b: pa.Table) -> None:
    """Same schema and values (NaN and null where the other has them)."""
    assert a.schema == b.schema
    assert a.to_pandas().equals(b.to_pandas())


def read(folder: Path, name: str) -> pa.Table:
    return pq.read_table(folder / name)


def run(path: Path, folder: Path, *, scan_stage: ScanStage | None = None) -> DriveOutput:
    return extract_drive(
        path, folder=folder, config=Config(), detector=FakeDetector(), scan_stage=scan_stage
    )


# -- known answers -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def topics_drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("topics")
    bag = write_topics_drive(base / "bags")
    out = base / "data" / STEM
    run(bag, out)
    return bag, out


def test_odometry_is_the_bags(topics_drive: tuple[Path, Path]) -> None:
    _, out = topics_drive
    odo = read(out, "odometry.parquet").to_pydict()
    expected = [r for r in drive_records() if isinstance(r, OdometryRecord)]
    close(odo["t"], [r.stamp_s for r in expected])
    close(odo["t_receive"], [r.t_s for r in expected])
    assert odo["speed_mps"] == [r.speed_mps for r in expected]
    np.testing.assert_allclose(odo["speed_kph"], np.array(odo["speed_mps"]) * 3.6)
    assert odo["yaw_rate"] == [r.angular_radps[2] for r in expected]
    assert "curvature" not in odo  # the replay's (csc.controller.path), not a table column
    np.testing.assert_allclose(odo["yaw"], 2 * math.atan2(0.0998, 0.995), rtol=1e-3)
    assert odo["x"] == [r.position_m[0] for r in expected]


def test_gps_is_joined_by_time(topics_drive: tuple[Path, Path]) -> None:
    _, out = topics_drive
    odo = read(out, "odometry.parquet").to_pydict()
    t, lat = np.array(odo["t"]), np.array(odo["lat"])
    # fix i at T0 + 0.015 + i/10 has lat -33.888 + i·1e-6, lon 151.19: a straight line in t
    first, last = T0 + 0.015, T0 + 0.015 + 19 / 10
    inside = (t >= first) & (t <= last)
    assert inside.sum() > 80 and (~inside).sum() > 0
    np.testing.assert_allclose(lat[inside], -33.888 + (t[inside] - first) * 10 * 1e-6, atol=1e-9)
    assert np.isnan(lat[~inside]).all()
    assert np.allclose(np.array(odo["lon"])[inside], 151.19)


def test_frames_are_subsampled_and_detected(topics_drive: tuple[Path, Path]) -> None:
    bag, out = topics_drive
    frames = read(out, "frames.parquet").to_pydict()
    assert frames["frame_index"] == list(range(0, 20, 2))  # 10 Hz camera at camera_hz 5
    assert set(frames["camera"]) == {"A0"}
    assert set(frames["width"]) == {64} and set(frames["height"]) == {48}
    # the detector run directly on the same frames, decoded from the bag
    with open_drive(bag, Config()) as drive:
        kept = [
            r
            for r in drive.records()
            if isinstance(r, ImageRecord) and r.frame_index in frames["frame_index"]
        ]
    direct = [FakeDetector.one(r.decode()) for r in kept]
    assert frames["n_persons"] == [len(d.scores) for d in direct]
    close(frames["t"], [r.stamp_s for r in kept])
    det = read(out, "detections.parquet")
    boxes = np.concatenate([d.boxes_xyxy for d in direct])
    np.testing.assert_array_equal(
        np.stack([det[c].to_numpy() for c in ("x1", "y1", "x2", "y2")], axis=1), boxes
    )
    np.testing.assert_array_equal(
        det["score"].to_numpy(), np.concatenate([d.scores for d in direct])
    )
    assert det["frame_index"].to_pylist() == [
        r.frame_index for r, d in zip(kept, direct, strict=True) for _ in d.scores
    ]
    assert sum(frames["n_persons"]) == det.num_rows > 0


def test_scans_table(topics_drive: tuple[Path, Path]) -> None:
    _, out = topics_drive
    scans = read(out, "scans.parquet").to_pydict()
    expected = [r for r in drive_records() if isinstance(r, PointCloudRecord)]
    close(scans["t"], [r.stamp_s for r in expected])
    assert scans["n_points"] == [500] * len(expected)


def test_reduced_decoding_gives_boxes_in_original_pixels(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", seconds=1.0)
    config = Config(detector=DetectorConfig(batch_size=8), extract=ExtractConfig(decode_reduce=2))
    detector = FakeDetector()
    extract_drive(bag, folder=tmp_path / "out", config=config, detector=detector)
    det = read(tmp_path / "out", "detections.parquet")
    frames = read(tmp_path / "out", "frames.parquet")
    assert set(frames["width"].to_pylist()) == {64}
    with open_drive(bag, Config()) as drive:
        kept = [
            r
            for r in drive.records()
            if isinstance(r, ImageRecord) and r.frame_index in frames["frame_index"].to_pylist()
        ]
    direct = np.concatenate([FakeDetector.one(r.decode(reduce=2)).boxes_xyxy for r in kept])
    got = np.stack([det[c].to_numpy() for c in ("x1", "y1", "x2", "y2")], axis=1)
    np.testing.assert_array_equal(got, direct * 2)
    assert detector.calls == [5]  # one batch of the 5 kept frames


def test_usyd_and_topics_layouts_give_the_same_tables(
    tmp_path: Path, topics_drive: tuple[Path, Path]
) -> None:
    bag = write_usyd_twin(tmp_path / "usyd")
    with open_drive(bag, Config()) as drive:
        assert drive.layout == "usyd"
    run(bag, tmp_path / "out")
    for name in TABLES:
        assert_same_table(read(tmp_path / "out", name), read(topics_drive[1], name))


def test_no_detect_lists_frames_without_persons(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", seconds=1.0)
    out = extract_drive(bag, folder=tmp_path / "out", config=Config(), detector=None)
    frames = read(tmp_path / "out", "frames.parquet")
    assert frames["frame_index"].to_pylist() == [0, 2, 4, 6, 8]
    assert frames["n_persons"].null_count == 5
    assert read(tmp_path / "out", "detections.parquet").num_rows == 0
    assert out.counts["frames"] == 5 and out.counts["images"] == 10


# -- the real detector ----------------------------------------------------------------------
def test_detections_equal_the_real_detector_on_the_same_frames(tmp_path: Path) -> None:
    assets = pytest.importorskip("csc.assets")
    if not all(assets.is_fetched(n) for n in ("yolov3-tiny.weights", "bus.jpg", "coco.names")):
        pytest.skip("yolov3-tiny or bus.jpg not fetched (csc models fetch)")
    from csc.detect import load_detector

    jpg = np.fromfile(assets.asset_path("bus.jpg"), np.uint8)
    flipped = cv2.imencode(".jpg", cv2.flip(np.asarray(cv2.imdecode(jpg, cv2.IMREAD_COLOR)), 1))[1]
    records: list[Record] = [
        r
        for r in sample_records(0.6, with_camera=False)
        if isinstance(r, OdometryRecord | TransformRecord)
    ]
    for k in range(6):  # 10 Hz: the 3 kept frames alternate the photo and its mirror image
        t = T0 + 0.03 + k / 10
        data = jpg if k % 4 < 2 else flipped.reshape(-1)
        records.append(
            ImageRecord(
                t, t, "/gmsl/A0/image/compressed", "A0", "cam", k, CompressedPayload("jpeg", data)
            )
        )
    bag = write_bag(tmp_path / STEM, sorted(records, key=lambda r: r.t_s))
    config = Config(extract=ExtractConfig(decode_reduce=2))
    detector = load_detector(config.detector)
    extract_drive(bag, folder=tmp_path / "out", config=config, detector=detector)
    frames = read(tmp_path / "out", "frames.parquet")
    det = read(tmp_path / "out", "detections.parquet")
    with open_drive(bag, config) as drive:
        kept = [r for r in drive.records() if isinstance(r, ImageRecord) and r.frame_index % 2 == 0]
    full = kept[0].decode()
    images = [r.decode(reduce=2) for r in kept]
    direct = detector.detect(images)
    scale = np.array(
        [full.shape[1] / images[0].shape[1], full.shape[0] / images[0].shape[0]] * 2, np.float32
    )
    expected = np.concatenate([d.boxes_xyxy.astype(np.float32) * scale for d in direct])
    got = np.stack([det[c].to_numpy() for c in ("x1", "y1", "x2", "y2")], axis=1)
    assert frames["n_persons"].to_pylist() == [len(d.scores) for d in direct]
    assert len(expected) >= 3  # the photo's pedestrians
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(
        det["score"].to_numpy(), np.concatenate([d.scores for d in direct])
    )


# -- the scan hook ---------------------------------------------------------------------------
@dataclass
class RecordingStage:
    calibrations: list[str] = field(default_factory=list)
    seen: list[tuple[float, int | None]] = field(default_factory=list)

    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        self.calibrations.append(type(record).__name__)

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        assert len(scan.points) == 500
        nearest = frames.get("A0")
        self.seen.append((scan.stamp_s, nearest.frame_index if nearest else None))

    def finish(self, folder: Path) -> Mapping[str, int]:
        return {}


def test_each_scan_gets_the_nearest_detected_frame(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", seconds=2.0)
    stage = RecordingStage()
    run(bag, tmp_path / "out", scan_stage=stage)
    frames = read(tmp_path / "out", "frames.parquet").to_pydict()
    frame_t = np.array(frames["t"])
    scans = [r for r in drive_records() if isinstance(r, PointCloudRecord)]
    expected = [frames["frame_index"][int(np.argmin(np.abs(frame_t - s.stamp_s)))] for s in scans]
    close([t for t, _ in stage.seen], [s.stamp_s for s in scans])
    assert [k for _, k in stage.seen] == expected
    assert stage.calibrations.count("TransformRecord") == 2
    assert "CameraInfoRecord" in stage.calibrations


def test_the_serial_core_gives_the_threaded_pass_tables_and_scan_pairs(tmp_path: Path) -> None:
    """`ExtractionCore.run` in one thread and `extract_drive`'s threads route alike."""
    bag = write_topics_drive(tmp_path / "bags", seconds=2.0)
    threaded = RecordingStage()
    run(bag, tmp_path / "out", scan_stage=threaded)
    serial, config = RecordingStage(), Config()
    with open_drive(bag, config) as drive:
        core = ExtractionCore(
            config, [c.camera for c in drive.plan.cameras], detecting=True, stage=serial
        )
        core.run(drive.records(), detecting_with(FakeDetector(), FramePreparation.of(config)))
    for name, table in core.tables().items():
        assert_same_table(table, read(tmp_path / "out", name))
    assert serial == threaded
    assert core.summary(core.skipped)["frames"] == core.frames.rows > 0


def test_nearest_frames_waits_for_a_later_frame_and_gives_up_on_a_silent_camera() -> None:
    stage = RecordingStage()
    matcher = NearestFrames(["A0", "A1"], stage, max_wait_s=1.0)
    pts = np.zeros(500, [("x", "f4")])

    def frame(camera: str, t: float, k: int) -> FrameBoxes:
        return FrameBoxes(
            camera, t, k, 64, 48, np.zeros((0, 4), np.float32), np.zeros(0, np.float32)
        )

    matcher.frame(frame("A0", 10.0, 1))
    matcher.scan(PointCloudRecord(10.15, 10.15, "/l", "l", pts))
    matcher.frame(frame("A0", 10.2, 2))
    assert stage.seen == []  # A1 has not spoken yet
    matcher.frame(frame("A0", 11.3, 3))  # 1 s past the scan: A1 is given up
    assert stage.seen == [(10.15, 2)]


# -- the pure parts ------------------------------------------------------------------------
def test_join_by_time_interpolates_inside_short_gaps_only() -> None:
    fix_t = np.array([1.0, 2.0, 10.0, 11.0])
    values = np.array([10.0, 20.0, 100.0, 110.0])
    t = np.array([0.5, 1.0, 1.5, 2.0, 5.0, 10.5, 11.0, 12.0])
    got = join_by_time(t, fix_t, values, max_gap_s=2.0)
    np.testing.assert_allclose(got, [np.nan, 10, 15, 20, np.nan, 105, 110, np.nan])
    unsorted = join_by_time(t, fix_t[::-1].copy(), values[::-1].copy(), max_gap_s=2.0)
    np.testing.assert_array_equal(np.isnan(unsorted), np.isnan(got))
    assert np.isnan(join_by_time(t, np.zeros(0), np.zeros(0), max_gap_s=1.0)).all()


def test_curvature_yaw_sampler_and_reduce() -> None:
    np.testing.assert_allclose(
        curvature_from_yaw_rate(
            np.array([0.5, 0.5, 0.4]), np.array([5.0, 0.1, -2.0]), min_speed_mps=0.5
        ),
        [0.1, np.nan, -0.2],
    )
    half_turn = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, math.sin(0.25), math.cos(0.25)]])
    np.testing.assert_allclose(yaw_from_quaternion(half_turn), [math.pi, 0.5])
    sampler = FrameSampler(5.0)
    kept = [k for k in range(10) if sampler.keep("A0", 100.0 + k / 10)]
    assert kept == [0, 2, 4, 6, 8]
    assert auto_reduce(1920, 1208, 416, letterbox=True) == 4
    assert auto_reduce(1920, 1208, 416, letterbox=False) == 2  # plain resize: shorter side
    assert auto_reduce(64, 48, 416, letterbox=True) == 1
    assert auto_reduce(810, 1080, 416, letterbox=False) == 1


def test_extract_config_keys_validate() -> None:
    from csc.config import from_mapping
    from csc.errors import ConfigError

    assert from_mapping({"extract": {"detect": False}}).extract.detect is False
    with pytest.raises(ConfigError, match=r"\[extract\] decode_reduce = 3 must be"):
        from_mapping({"extract": {"decode_reduce": 3}})
    assert replace(Config().extract, queue_frames=4).queue_frames == 4

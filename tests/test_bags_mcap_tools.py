"""MCAP as the ecosystem's tools write it (issue 20): `mcap convert` output (ROS1 profile),
Foxglove's ROS2 writer with short type names, and USyd videos beside an MCAP.

The files are written by Foxglove's libraries (tests/mcap_tools.py), never by csc's
writer, and must read exactly as the same content in a ROS1 bag or a rosbag2 MCAP: the
same records in the same order, the same topic plan, the same tables.
"""

from __future__ import annotations

import random
import re
import shutil
import struct
import threading
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from mcap.writer import CompressionType
from typer.testing import CliRunner

from csc.bags import normalise_type, open_drive
from csc.bags.image import CompressedPayload, VideoFramePayload
from csc.bags.records import ImageRecord, OdometryRecord, Record, TransformRecord
from csc.bags.writer import BagWriter, H264Writer
from csc.cli import app
from csc.config import Config, ExtractConfig, TopicsConfig
from csc.errors import BagError, MessageTypeError, MissingTopicError
from csc.extract import ExtractOptions, extract_drives
from tests.factory import (
    T0,
    assert_records_equal,
    camera_info,
    level,
    sample_records,
    write_bag,
)
from tests.mcap_tools import FrameInfo, mcap_convert, write_foxglove_ros1, write_foxglove_ros2
from tests.test_bags_errors import assert_flips_give_bag_error_or_skips, read_all
from tests.test_extract import FakeFactory, assert_same_table, drive_records

STEM = "2018-03-08-14-30-00_Dataset_year"
VIDEO = f"{STEM}-A0.h264"
REREAD_HINT = r"(re-copy|reindex)"


def records_of(path: Path, config: Config | None = None) -> tuple[str, list[Record]]:
    with open_drive(path, config or Config()) as drive:
        return drive.layout, list(drive.records())


def assert_same_records(got: list[Record], want: list[Record]) -> None:
    """The same records in the same (log-time) order; video frames decoded alike."""
    assert len(got) == len(want)
    assert [r.t_s for r in got] == sorted(r.t_s for r in got)
    for record, expected in zip(got, want, strict=True):
        have = record
        if isinstance(record, ImageRecord) and isinstance(record.payload, VideoFramePayload):
            assert isinstance(expected, ImageRecord)
            np.testing.assert_array_equal(record.decode(), expected.decode())
            have = replace(record, payload=expected.payload)
        assert_records_equal(expected, have)


def ros1_bag(folder: Path, records: list[Record]) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    return write_bag(folder / STEM, records, "ros1")


def converted(tmp_path: Path, records: list[Record], **kwargs: object) -> tuple[Path, Path]:
    """A ROS1 bag of `records`, and its `mcap convert` output."""
    bag = ros1_bag(tmp_path / "bag", records)
    return bag, mcap_convert(bag, tmp_path / "mcap" / f"{STEM}.mcap", **kwargs)


# -- the type names ---------------------------------------------------------------------------
def test_short_and_long_type_names_are_one_name() -> None:
    assert normalise_type("nav_msgs/Odometry") == "nav_msgs/msg/Odometry"
    assert normalise_type("nav_msgs/msg/Odometry") == "nav_msgs/msg/Odometry"
    for name in ("example_interfaces/action/Fibonacci", "?", "", "Header", "a//b"):
        assert normalise_type(name) == name


# -- `mcap convert` output: ROS1 profile --------------------------------------------------------
@pytest.mark.parametrize(
    "compression", [CompressionType.LZ4, CompressionType.ZSTD, CompressionType.NONE]
)
def test_mcap_convert_output_reads_as_its_bag(tmp_path: Path, compression: CompressionType) -> None:
    records = sample_records(1.0)
    bag, mcap = converted(tmp_path, records, compression=compression)
    with open_drive(bag, Config()) as a, open_drive(mcap, Config()) as b:
        assert (a.layout, b.layout) == ("ros1", "ros1-mcap")
        assert b.name == a.name == STEM
        assert b.topics == a.topics
        assert b.topics["/zio/odometry/rear"].msgtype == "nav_msgs/msg/Odometry"
        assert b.plan == a.plan
        assert (b.start_s, b.end_s) == (a.start_s, a.end_s)
        want = list(a.records())
        assert_same_records(list(b.records()), want)
        assert b.stats == a.stats
    assert_same_records(want, records)


def test_messages_out_of_log_time_order_come_out_in_order(tmp_path: Path) -> None:
    """Overlapping chunks, and messages out of order inside them: merged by log time."""

    def scramble(messages: list[tuple[int, int, bytes]]) -> list[tuple[int, int, bytes]]:
        rng = random.Random(5)
        out = list(messages)
        for i in range(0, len(out) - 8, 6):  # local shuffles: neighbouring chunks overlap
            window = out[i : i + 8]
            rng.shuffle(window)
            out[i : i + 8] = window
        return out

    records = sample_records(1.0)
    bag, mcap = converted(tmp_path, records, order=scramble, chunk_size=8 << 10)
    _, want = records_of(bag)
    layout, got = records_of(mcap)
    assert layout == "ros1-mcap"
    assert_same_records(got, want)


@pytest.mark.timeout(30)
def test_a_pass_left_early_stops_its_reading_threads(tmp_path: Path) -> None:
    _, mcap = converted(tmp_path, sample_records(1.0), chunk_size=8 << 10)
    for _ in range(3):
        with open_drive(mcap, Config()) as drive:
            records = drive.records()
            first = [next(records) for _ in range(5)]
            assert [r.t_s for r in first] == sorted(r.t_s for r in first)
            records.close()
        with open_drive(mcap, Config()) as drive:  # closed with its pass still open
            records = drive.records()
            next(records)
        assert not [t for t in threading.enumerate() if t.name.startswith("csc-mcap")]
        with pytest.raises(BagError, match="corrupt or truncated"):
            list(records)  # the file is closed: an error, not a hang or a wrong record
    assert not [t for t in threading.enumerate() if t.name.startswith("csc-mcap")]


def test_unchunked_mcap_convert_output(tmp_path: Path) -> None:
    """`mcap convert --chunked=false`: read straight through; out of order is an error."""
    records = sample_records(1.0)
    bag, mcap = converted(tmp_path, records, chunked=False)
    with open_drive(bag, Config()) as a, open_drive(mcap, Config()) as b:
        assert b.layout == "ros1-mcap" and b.topics == a.topics
        assert (b.start_s, b.end_s) == (a.start_s, a.end_s)
        assert_same_records(list(b.records()), list(a.records()))
    swapped = mcap_convert(
        bag, tmp_path / "swapped.mcap", chunked=False, order=lambda m: [m[0], m[2], m[1], *m[3:]]
    )
    with (
        open_drive(swapped, Config()) as drive,
        pytest.raises(BagError, match=r"out of log-time order; `mcap recover`"),
    ):
        list(drive.records())


def test_mcap_convert_of_an_lz4_bag(tmp_path: Path) -> None:
    bag = tmp_path / "bag" / f"{STEM}.bag"
    records = sample_records(0.6)
    with BagWriter(bag, storage="ros1", lz4=True) as writer:
        tfs = [r for r in records if isinstance(r, TransformRecord)]
        writer.write_tf_static("/tf_static", tfs, t_s=tfs[0].t_s)
        for record in records:
            if not isinstance(record, TransformRecord):
                writer.write(record)
    mcap = mcap_convert(bag, tmp_path / f"{STEM}.mcap")
    assert_same_records(records_of(mcap)[1], records_of(bag)[1])


# -- Foxglove's ROS2 writer: short type names ---------------------------------------------------
def test_foxglove_ros2_mcap_with_short_names_reads_as_the_bags(tmp_path: Path) -> None:
    records = sample_records(1.0)
    mcap = write_foxglove_ros2(tmp_path / f"{STEM}.mcap", records)
    rosbag2 = write_bag(tmp_path / "rosbag2" / STEM, records, "mcap")
    with open_drive(mcap, Config()) as a, open_drive(rosbag2, Config()) as b:
        assert (a.layout, b.layout) == ("ros2-mcap", "ros2-mcap")
        assert a.topics == b.topics
        assert a.topics["/ublox_gps/fix"].msgtype == "sensor_msgs/msg/NavSatFix"
        assert a.plan == b.plan
        got = list(a.records())
        assert not a.stats.skipped
    assert_same_records(got, records)


def test_foxglove_ros1_mcap_reads_as_the_bag(tmp_path: Path) -> None:
    """mcap-ros1-support's own ROS1 serialiser, short names, lz4: the bag's records."""
    records = sample_records(1.0)
    mcap = write_foxglove_ros1(tmp_path / f"{STEM}.mcap", records)
    bag = ros1_bag(tmp_path / "bag", records)
    with open_drive(mcap, Config()) as a, open_drive(bag, Config()) as b:
        assert a.layout == "ros1-mcap"
        assert a.topics == b.topics and a.plan == b.plan
        assert_same_records(list(a.records()), list(b.records()))
        assert not a.stats.skipped


def test_short_names_in_the_errors(tmp_path: Path) -> None:
    records = [r for r in sample_records(0.4) if not isinstance(r, OdometryRecord)]
    mcap = write_foxglove_ros2(tmp_path / f"{STEM}.mcap", records)
    with pytest.raises(MissingTopicError) as info:
        open_drive(mcap, Config())
    assert "/ublox_gps/fix (sensor_msgs/NavSatFix)" in str(info.value)
    wrong = Config(topics=TopicsConfig(odometry="/ublox_gps/fix"))
    pattern = (
        r"topic /ublox_gps/fix is sensor_msgs/msg/NavSatFix, csc expects "
        r"nav_msgs/msg/Odometry or geometry_msgs/msg/TwistStamped"
    )
    with pytest.raises(MessageTypeError, match=pattern):
        open_drive(mcap, wrong)
    _, convert = converted(tmp_path / "ros1", records)
    with pytest.raises(MessageTypeError, match=pattern):
        open_drive(convert, wrong)


def test_inspect_shows_the_layout_and_one_spelling_of_types(tmp_path: Path) -> None:
    records = sample_records(0.2)
    converted(tmp_path / "a", records)
    write_foxglove_ros2(tmp_path / "b.mcap", records)
    result = CliRunner().invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "layout=ros1-mcap" in result.stdout and "layout=ros2-mcap" in result.stdout
    assert "layout=ros1 " in result.stdout
    odometry = [line.split() for line in result.stdout.splitlines() if "/zio/odometry" in line]
    odometry = [words for words in odometry if len(words) == 3]  # the topic lines
    assert [w[1] for w in odometry] == ["nav_msgs/msg/Odometry"] * 3


# -- USyd layout: `<stem>.mcap` with `<stem>-<cam>.h264` beside it -------------------------------
def usyd_content(n_frames: int = 10) -> list[Record | FrameInfo]:
    """Odometry, camera_info and frame_info of a USyd drive; frame k of the video is level(k).

    The camera clock runs an hour behind ROS time, so the bias correction is exercised.
    """
    rng = np.random.default_rng(2)
    content: list[Record | FrameInfo] = list(sample_records(n_frames / 10, with_camera=False))
    content.append(camera_info(T0 + 0.001))
    for k in range(n_frames):
        capture_s = T0 + 0.03 + k / 10
        header_s = capture_s + float(rng.uniform(0.0, 0.03))
        content.append(
            FrameInfo(
                "/gmsl/A0/frame_info",
                header_s + 0.001,
                header_s,
                "gmsl_centre_link",
                round((capture_s - 3600.0) * 1e6),
                k,
                k,
            )
        )
    return sorted(content, key=lambda r: r.t_s)


def write_usyd_bag(folder: Path, content: list[Record | FrameInfo]) -> Path:
    """The USyd `.bag` (csc's writer) and the camera's video beside it."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{STEM}.bag"
    with BagWriter(path) as writer:
        tfs = [r for r in content if isinstance(r, TransformRecord)]
        writer.write_tf_static("/tf_static", tfs, t_s=tfs[0].t_s)
        for r in content:
            if isinstance(r, FrameInfo):
                writer.write_frame_info(
                    r.topic,
                    t_s=r.t_s,
                    stamp_s=r.stamp_s,
                    frame_id=r.frame_id,
                    camera_timestamp_us=r.camera_timestamp_us,
                    frame_counter=r.frame_counter,
                    global_counter=r.global_counter,
                )
            elif not isinstance(r, TransformRecord):
                writer.write(r)
    n = sum(isinstance(r, FrameInfo) for r in content)
    with H264Writer(folder / VIDEO, width=64, height=48, fps=10) as video:
        for k in range(n):
            video.write(np.full((48, 64, 3), level(k), np.uint8))
    return path


def usyd_variants(tmp_path: Path, content: list[Record | FrameInfo]) -> dict[str, Path]:
    """The same USyd drive as `.bag`, as its `mcap convert` output and as Foxglove's ROS1
    and ROS2 MCAP, each `<stem>.mcap` with the video beside it."""
    bag = write_usyd_bag(tmp_path / "bag", content)
    paths = {
        "bag": bag,
        "ros1-mcap": mcap_convert(bag, tmp_path / "ros1-mcap" / f"{STEM}.mcap"),
        "ros1-foxglove": write_foxglove_ros1(tmp_path / "ros1-foxglove" / f"{STEM}.mcap", content),
        "ros2-mcap": write_foxglove_ros2(tmp_path / "ros2-mcap" / f"{STEM}.mcap", content),
    }
    for path in list(paths.values())[1:]:
        shutil.copy(bag.parent / VIDEO, path.parent / VIDEO)
    return paths


def test_usyd_layout_beside_an_mcap(tmp_path: Path) -> None:
    paths = usyd_variants(tmp_path, usyd_content(10))
    read = {}
    for name, path in paths.items():
        with open_drive(path, Config()) as drive:
            assert drive.layout == "usyd", name
            (cam,) = drive.plan.cameras
            assert (cam.kind, cam.video_path) == ("video", path.parent / VIDEO)
            read[name] = list(drive.records())
            assert not drive.stats.skipped
    for name in ("ros1-mcap", "ros1-foxglove", "ros2-mcap"):
        assert_same_records(read[name], read["bag"])
    frames = [r for r in read["ros1-mcap"] if isinstance(r, ImageRecord)]
    assert [f.frame_index for f in frames] == list(range(10))
    stamps = np.array([f.stamp_s for f in frames])
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-5)  # the camera clock's spacing
    for frame in frames:
        assert abs(float(frame.decode().mean()) - level(frame.frame_index)) < 4


def test_mcap_without_its_video_names_the_expected_file(tmp_path: Path) -> None:
    paths = usyd_variants(tmp_path, usyd_content(3))
    for name in ("ros1-mcap", "ros1-foxglove", "ros2-mcap"):
        (paths[name].parent / VIDEO).unlink()
        pattern = rf"{re.escape(str(paths[name]))}: .*{re.escape(VIDEO)} is not beside the bag"
        with pytest.raises(BagError, match=pattern):
            open_drive(paths[name], Config())


# -- the tables: one drive, seven files ---------------------------------------------------------
def tables(folder: Path) -> dict[str, pa.Table]:
    return {p.name: pq.read_table(p) for p in sorted(folder.glob("*.parquet"))}


def extract_one(
    path: Path, out: Path, config: Config, options: ExtractOptions
) -> dict[str, pa.Table]:
    (result,) = extract_drives([path], out=out, config=config, options=options)
    assert result.status == "done", result.error
    return tables(out / STEM)


def test_every_layout_gives_the_same_tables(tmp_path: Path) -> None:
    """ROS1 bag, its `mcap convert` output, Foxglove's ROS1 and ROS2 MCAP with short
    names, and a rosbag2 MCAP: identical odometry, frames, detections and scans (the fake
    detector sees each frame's grey level; fusion runs on every scan)."""
    records = drive_records(2.0)
    bag, convert = converted(tmp_path / "topics", records)
    drives = {
        "ros1": bag,
        "ros1-mcap": convert,
        "ros1-foxglove": write_foxglove_ros1(tmp_path / "ros1-fox" / f"{STEM}.mcap", records),
        "ros2-foxglove": write_foxglove_ros2(tmp_path / "ros2-fox" / f"{STEM}.mcap", records),
        "rosbag2-mcap": write_bag(tmp_path / "rosbag2" / STEM, records, "mcap"),
    }
    options = ExtractOptions(detector=FakeFactory())
    out = {
        name: extract_one(path, tmp_path / "out" / name, Config(), options)
        for name, path in drives.items()
    }
    want = out["ros1"]
    assert {"odometry.parquet", "frames.parquet", "detections.parquet", "scans.parquet"} <= set(
        want
    )
    assert want["detections.parquet"].num_rows > 0
    for name, got in out.items():
        assert got.keys() == want.keys(), name
        for table, value in got.items():
            assert_same_table(value, want[table])


def test_usyd_mcaps_give_the_same_tables_as_the_usyd_bag(tmp_path: Path) -> None:
    paths = usyd_variants(tmp_path, usyd_content(12))
    options = ExtractOptions(detector=FakeFactory())
    out = {
        name: extract_one(path, tmp_path / "out" / name, Config(), options)
        for name, path in paths.items()
    }
    want = out["bag"]
    assert len(out) == 4 and want["frames.parquet"].num_rows == 6
    for name, got in out.items():
        assert got.keys() == want.keys(), name
        for table, value in got.items():
            assert_same_table(value, want[table])


def test_real_detector_finds_the_same_persons_in_every_layout(tmp_path: Path) -> None:
    assets = pytest.importorskip("csc.assets")
    if not all(assets.is_fetched(n) for n in ("yolov3-tiny.weights", "bus.jpg", "coco.names")):
        pytest.skip("yolov3-tiny or bus.jpg not fetched (csc models fetch)")
    jpg = np.fromfile(assets.asset_path("bus.jpg"), np.uint8)
    flipped = cv2.imencode(".jpg", cv2.flip(np.asarray(cv2.imdecode(jpg, cv2.IMREAD_COLOR)), 1))[1]
    records: list[Record] = [
        r
        for r in sample_records(0.6, with_camera=False)
        if isinstance(r, OdometryRecord | TransformRecord)
    ]
    for k in range(6):
        t = T0 + 0.03 + k / 10
        data = jpg if k % 4 < 2 else flipped.reshape(-1)
        records.append(
            ImageRecord(
                t,
                t,
                "/gmsl/A0/image/compressed",
                "A0",
                "cam",
                k,
                CompressedPayload("jpeg", data),
            )
        )
    records.sort(key=lambda r: r.t_s)
    bag, convert = converted(tmp_path / "topics", records)
    foxglove = write_foxglove_ros2(tmp_path / "foxglove" / f"{STEM}.mcap", records)
    config = Config(extract=ExtractConfig(decode_reduce=2))
    out = {
        name: extract_one(path, tmp_path / "out" / name, config, ExtractOptions())
        for name, path in {"ros1": bag, "ros1-mcap": convert, "ros2": foxglove}.items()
    }
    detections = out["ros1"]["detections.parquet"]
    assert detections.num_rows >= 3  # the photo's pedestrians
    for got in out.values():
        assert got.keys() == out["ros1"].keys()
        for table, value in got.items():
            assert_same_table(value, out["ros1"][table])


# -- damaged ROS1-profile MCAP: the errors of the other layouts --------------------------------
def small_convert(tmp_path: Path, **kwargs: object) -> Path:
    return converted(tmp_path, sample_records(0.4), **kwargs)[1]


@pytest.mark.timeout(30)
@pytest.mark.parametrize("cut", ["empty", "header", 0.1, 0.5, 0.9])
def test_truncated_mcap_is_a_bag_error(tmp_path: Path, cut: str | float) -> None:
    path = small_convert(tmp_path)
    data = path.read_bytes()
    if cut == "empty":
        size = 0
    elif cut == "header":
        (length,) = struct.unpack_from("<Q", data, 9)
        size = 8 + 9 + length
    else:
        size = int(len(data) * float(cut))
    path.write_bytes(data[:size])
    if cut == 0.9:  # the chunks before the cut are read, and that is said
        records, stats = read_all(path)
        assert records and any(note.startswith("recovered: ") for note in stats.notes)
        return
    with pytest.raises(BagError, match=rf"{re.escape(str(path))}: .*{REREAD_HINT}"):
        read_all(path)


@pytest.mark.timeout(60)
def test_truncated_anywhere_only_bag_error_escapes(tmp_path: Path) -> None:
    path = small_convert(tmp_path)
    expected = len(read_all(path)[0])
    data = path.read_bytes()
    sizes = [*range(1, 64, 7), *(len(data) * k // 20 for k in range(1, 20)), len(data) - 1]
    for size in sizes:
        path.write_bytes(data[:size])
        try:
            records, _ = read_all(path)
        except BagError as err:
            assert str(path) in str(err)
        else:
            assert len(records) == expected, f"cut at {size}: records lost without an error"


@pytest.mark.timeout(60)
@pytest.mark.parametrize("compression", [CompressionType.LZ4, CompressionType.NONE])
def test_flipped_bytes_give_bag_error_or_skips(
    tmp_path: Path, compression: CompressionType
) -> None:
    path = small_convert(tmp_path, compression=compression)
    assert_flips_give_bag_error_or_skips(path, path, random.Random(str(compression)))


def test_corrupt_chunk_is_a_bag_error_while_reading(tmp_path: Path) -> None:
    """The chunk's CRC catches damage the message itself would not show."""
    path = small_convert(tmp_path, compression=CompressionType.NONE)
    data = path.read_bytes()
    at = data.index(b"velodyne_front_link") + 200  # inside a point cloud's data
    path.write_bytes(data[:at] + bytes([data[at] ^ 0x55]) + data[at + 1 :])
    drive = open_drive(path, Config())  # the summary is intact: the damage shows when reading
    with drive, pytest.raises(BagError, match=rf"{re.escape(str(path))}: corrupt or truncated"):
        list(drive.records())


def test_mcap_without_a_summary_is_read_by_a_scan(tmp_path: Path) -> None:
    path = small_convert(tmp_path)
    whole, _ = read_all(path)
    data = bytearray(path.read_bytes())
    footer = len(data) - 8 - 20  # Footer: summary_start, summary_offset_start, summary_crc
    assert data[footer - 9] == 0x02
    data[footer : footer + 20] = bytes(20)
    path.write_bytes(bytes(data))
    records, stats = read_all(path)
    assert len(records) == len(whole)
    assert any(note.startswith("recovered: ") for note in stats.notes)


def _open_files() -> int:
    return sum(1 for _ in Path("/proc/self/fd").iterdir())


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="counts open files via /proc")
def test_failed_open_closes_the_file(tmp_path: Path) -> None:
    records = [r for r in sample_records(0.4) if not isinstance(r, OdometryRecord)]
    _, path = converted(tmp_path, records)
    before = _open_files()
    with pytest.raises(MissingTopicError):
        open_drive(path, Config())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError):
        open_drive(path, Config())
    assert _open_files() == before


def test_only_bags_imports_mcap() -> None:
    from tests.test_layering import CSC, _imports

    for path in CSC.rglob("*.py"):
        if not path.is_relative_to(CSC / "bags"):
            assert "mcap" not in _imports(path), path

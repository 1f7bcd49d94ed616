"""Bad input: a damaged bag, topic or video is one CscError line; a bad single message is a
skipped count. Nothing else escapes, and nothing hangs."""

from __future__ import annotations

import random
import re
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from csc.bags import find_drives, open_drive
from csc.bags.drive import ReadStats
from csc.bags.image import CompressedPayload, RawPayload
from csc.bags.records import ImageRecord, OdometryRecord, PointCloudRecord, Record, Role
from csc.bags.recovery import Recovery
from csc.bags.writer import BagWriter, bag_path
from csc.config import Config, TopicsConfig
from csc.errors import (
    BagError,
    CscError,
    FrameDecodeError,
    MessageTypeError,
    MissingTopicError,
    VideoError,
)
from tests.factory import (
    T0,
    level,
    sample_records,
    velodyne_points,
    write_bag,
    write_usyd_drive,
)

STORAGES = ["ros1", "mcap", "sqlite3"]
STEM = "2018-03-08-14-30-00_Dataset_year"  # the factory's USyd drive name
VIDEO = f"{STEM}-A0.h264"
REREAD_HINT = r"(re-copy|reindex)"


# -- helpers ---------------------------------------------------------------------------------
def assert_one_line(err: BaseException) -> None:
    text = str(err)
    assert text, f"{type(err).__name__} without a message"
    assert "\n" not in text and "\r" not in text, f"message spans lines: {text!r}"


def read_all(path: Path, config: Config | None = None) -> tuple[list[Record], ReadStats]:
    """Open a drive and read every record; only a (one-line) BagError may escape."""
    try:
        with open_drive(path, config or Config()) as drive:
            records = list(drive.records())
            return records, drive.stats
    except BagError as err:
        assert_one_line(err)
        raise
    except Exception as err:  # the failure this file guards against
        pytest.fail(f"{type(err).__name__} escaped instead of a BagError: {err!r}")


def data_file(path: Path) -> Path:
    """The file holding a bag's bytes: the .bag, or the .mcap / .db3 inside a ROS2 folder."""
    if path.is_file():
        return path
    (inner,) = [p for p in path.iterdir() if p.suffix in (".mcap", ".db3")]
    return inner


def header_size(storage: str, data: bytes) -> int:
    """Bytes of the file's magic and header record only (no connections, no messages)."""
    if storage == "ros1":  # "#ROSBAG V2.0\n" + a bag header record padded to 4096 bytes
        (header_len,) = struct.unpack_from("<I", data, 13)
        (data_len,) = struct.unpack_from("<I", data, 17 + header_len)
        return 13 + 8 + header_len + data_len
    if storage == "mcap":  # 8-byte magic + opcode + u64 length + the Header record
        (length,) = struct.unpack_from("<Q", data, 9)
        return 8 + 9 + length
    return 100  # the sqlite3 database header


def small_bag(tmp_path: Path, storage: str = "ros1", seconds: float = 0.4) -> Path:
    return write_bag(tmp_path / "drive", sample_records(seconds), storage)


def flip(data: bytes, start: int, n: int, rng: random.Random) -> bytes:
    out = bytearray(data)
    for i in range(start, min(start + n, len(out))):
        out[i] ^= rng.randrange(1, 256)
    return bytes(out)


# -- damaged bag files -----------------------------------------------------------------------
@pytest.mark.timeout(30)
@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize("cut", ["empty", "header", 0.1, 0.5, 0.9])
def test_truncated_bag_is_a_bag_error(tmp_path: Path, storage: str, cut: str | float) -> None:
    path = small_bag(tmp_path, storage)
    target = data_file(path)
    data = target.read_bytes()
    if cut == "empty":
        size = 0
    elif cut == "header":
        size = header_size(storage, data)
    else:
        size = int(len(data) * float(cut))
    target.write_bytes(data[:size])
    if storage == "sqlite3" and size >= len(data) // 2:  # read by its pages, and said so
        records, recovery = read_recovered(path)
        assert recovery is not None and recovery.messages > 0
        assert 0 < len(records) < len(read_recovered(small_bag(tmp_path / "whole", storage))[0])
        return
    with pytest.raises(BagError, match=rf"{re.escape(str(path))}: .*{REREAD_HINT}"):
        read_all(path)


def read_recovered(path: Path) -> tuple[list[Record], Recovery | None]:
    """Every record of a drive, and what its reader says it recovered (None: whole)."""
    with open_drive(path, Config()) as drive:
        return list(drive.records()), drive.recovery


@pytest.mark.timeout(30)
@pytest.mark.parametrize("storage", STORAGES)
def test_truncated_anywhere_only_bag_error_escapes(tmp_path: Path, storage: str) -> None:
    """Cut at many offsets (down to the last byte): a BagError, or every record read."""
    path = small_bag(tmp_path, storage)
    expected = len(read_all(path)[0])
    target = data_file(path)
    data = target.read_bytes()
    sizes = [*range(1, 64, 7), *(len(data) * k // 20 for k in range(1, 20)), len(data) - 1]
    for size in sizes:
        target.write_bytes(data[:size])
        try:
            read_all(path)
            records, recovery = read_recovered(path)
        except BagError as err:
            assert str(path) in str(err)
        else:  # a sqlite3 file cut short is read by its pages: what it lost is said
            said = recovery is not None and recovery.messages < expected
            assert len(records) == expected or said, f"cut at {size}: records lost, unsaid"


@pytest.mark.timeout(30)
@pytest.mark.parametrize("storage", STORAGES)
def test_flipped_bytes_give_bag_error_or_skips(tmp_path: Path, storage: str) -> None:
    path = small_bag(tmp_path, storage)
    assert_flips_give_bag_error_or_skips(path, data_file(path), random.Random(storage))


def assert_flips_give_bag_error_or_skips(path: Path, target: Path, rng: random.Random) -> None:
    """Flip 1-64 bytes in the middle half of TARGET (the bag PATH's data) 16 times: each read
    is a BagError naming PATH, or gives records or counts what it skipped."""
    data = target.read_bytes()
    outcomes = set()
    for _ in range(16):
        start = rng.randrange(len(data) // 4, 3 * len(data) // 4)  # the data section
        target.write_bytes(flip(data, start, rng.choice([1, 4, 16, 64]), rng))
        try:
            records, stats = read_all(path)
        except BagError as err:
            assert str(path) in str(err)
            outcomes.add("error")
        else:
            assert records or stats.skipped
            outcomes.add("skipped" if stats.skipped else "read")
    assert outcomes


def test_damaged_message_is_skipped_and_counted(tmp_path: Path) -> None:
    """A string length that runs past the message: that message is skipped, the rest read."""
    path = small_bag(tmp_path, "ros1")
    good, _ = read_all(path)
    data = path.read_bytes()
    child = b"\x09\x00\x00\x00base_link"  # odometry child_frame_id (and tf_static frames)
    assert data.count(child) > 3
    path.write_bytes(data.replace(child, b"\xf0\xff\xff\x00base_link", 3))
    records, stats = read_all(path)
    assert sum(stats.skipped.values()) >= 2
    assert all("undeserialisable message" in key for key in stats.skipped)
    assert "/zio/odometry/rear: undeserialisable message" in stats.skipped
    assert len(good) > len(records) >= len(good) - 4


@pytest.mark.timeout(30)
def test_corrupt_compressed_chunk_is_a_bag_error_while_reading(tmp_path: Path) -> None:
    path = tmp_path / "drive.bag"
    with BagWriter(path, storage="ros1", lz4=True) as writer:
        for record in sample_records(0.4):
            if isinstance(record, OdometryRecord):
                writer.write(record)
    data = path.read_bytes()
    chunk = data.index(b"compression=lz4")
    path.write_bytes(flip(data, chunk + 200, 16, random.Random(0)))
    drive = open_drive(path, Config())  # the index is intact: the damage shows when reading
    with drive, pytest.raises(BagError, match=rf"{re.escape(str(path))}: corrupt or truncated"):
        list(drive.records())


def test_unindexed_ros1_bag_is_read_without_rosbag_reindex(tmp_path: Path) -> None:
    path = small_bag(tmp_path, "ros1")
    whole, _ = read_all(path)
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = struct.pack("<Q", 0)  # what a recorder killed mid-drive leaves
    path.write_bytes(bytes(data))
    records, stats = read_all(path)
    assert len(records) == len(whole)
    assert any(note.startswith("recovered: ") for note in stats.notes)


def test_corrupt_message_definition_is_one_line(tmp_path: Path) -> None:
    """rosbags quotes the whole (multi-line) definition; the error stays one line."""
    path = small_bag(tmp_path, "ros1")
    data = path.read_bytes()
    path.write_bytes(data.replace(b"float64[36] covariance", b"float64[36] covar!ance"))
    with pytest.raises(BagError, match=rf"{re.escape(str(path))}: cannot open bag") as info:
        read_all(path)
    assert len(str(info.value)) < 400


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_corrupt_ros2_metadata_is_read_from_the_files(tmp_path: Path, storage: str) -> None:
    path = small_bag(tmp_path, storage)
    whole, _ = read_all(path)
    (path / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: [9\n  - x\n")
    records, stats = read_all(path)
    assert len(records) == len(whole)
    assert any(note.startswith("recovered: ") for note in stats.notes)


# -- topics ------------------------------------------------------------------------------------
@pytest.mark.parametrize("storage", STORAGES)
def test_missing_odometry_lists_the_bags_topics(tmp_path: Path, storage: str) -> None:
    records = [r for r in sample_records(0.4) if not isinstance(r, OdometryRecord)]
    path = write_bag(tmp_path / "drive", records, storage)
    with pytest.raises(MissingTopicError) as info:
        read_all(path)
    text = str(info.value)
    assert text.startswith(f"{path}: topic /zio/odometry/rear (odometry) not found")
    assert "set [topics] odometry in the config" in text
    for have in ("/ublox_gps/fix (sensor_msgs/NavSatFix)", "/tf_static", "/gmsl/A0/camera_info"):
        assert have in text
    assert_one_line(info.value)


def test_missing_odometry_is_fine_when_not_required(tmp_path: Path) -> None:
    records = [r for r in sample_records(0.4) if not isinstance(r, OdometryRecord)]
    path = write_bag(tmp_path / "drive", records)
    with open_drive(path, Config(), required=()) as drive:
        assert drive.plan.odometry is None
        assert len(list(drive.records())) == len(records)


def _open_files() -> int:
    return sum(1 for _ in Path("/proc/self/fd").iterdir())


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="counts open files via /proc")
def test_failed_open_closes_the_bag(tmp_path: Path) -> None:
    records = [r for r in sample_records(0.4) if not isinstance(r, OdometryRecord)]
    path = write_bag(tmp_path / "drive", records)
    before = _open_files()
    with pytest.raises(MissingTopicError):
        open_drive(path, Config())
    assert _open_files() == before


@pytest.mark.parametrize(
    ("topics", "topic", "msgtype"),
    [
        (TopicsConfig(odometry="/ublox_gps/fix"), "/ublox_gps/fix", "sensor_msgs/msg/NavSatFix"),
        (
            TopicsConfig(lidar="/zio/odometry/rear"),
            "/zio/odometry/rear",
            "nav_msgs/msg/Odometry",
        ),
    ],
)
def test_wrong_message_type_for_a_role(
    tmp_path: Path, topics: TopicsConfig, topic: str, msgtype: str
) -> None:
    path = small_bag(tmp_path)
    pattern = rf"{re.escape(str(path))}: topic {topic} is {msgtype}, .*point the config"
    with pytest.raises(MessageTypeError, match=pattern):
        read_all(path, Config(topics=topics))


# -- paths -----------------------------------------------------------------------------------
def test_empty_folder_has_no_bags(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("not a bag")
    with pytest.raises(BagError, match=rf"{re.escape(str(tmp_path))}: no bags found"):
        find_drives([tmp_path])


def test_nonexistent_path(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.bag"
    with pytest.raises(BagError, match=rf"{re.escape(str(missing))}: no such file or folder"):
        open_drive(missing, Config())
    with pytest.raises(BagError, match=rf"{re.escape(str(missing))}: no such file or folder"):
        find_drives([missing])


def test_file_that_is_not_a_bag(tmp_path: Path) -> None:
    path = tmp_path / "drive.txt"
    path.write_text("hello")
    with pytest.raises(BagError, match=rf"{re.escape(str(path))}: not a bag csc can read"):
        open_drive(path, Config())


# -- USyd layout: frame_info + video -----------------------------------------------------------
@pytest.mark.timeout(30)
def test_video_shorter_than_frame_info_is_recovered(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=12, video_frames=8)
    with open_drive(path, Config()) as drive:
        frames = [r.frame_index for r in drive.records() if isinstance(r, ImageRecord)]
        (lack,) = drive.video_recovery()
    assert frames == list(range(8))  # every frame the video has
    assert lack.missing == {"past the end": 4} and lack.missing_counters == ((8, 11),)
    assert lack.missing_from_s is not None and lack.frames_kept == 8


@pytest.mark.timeout(30)
def test_repeated_and_backward_frame_counters_are_skipped(tmp_path: Path) -> None:
    counters = [0, 1, 2, 2, 3, 1, 4, 5, 5, 7]
    path = write_usyd_drive(tmp_path, counters=counters, video_frames=8)
    records, stats = read_all(path)
    frames = [r for r in records if isinstance(r, ImageRecord)]
    assert [f.frame_index for f in frames] == [0, 1, 2, 3, 4, 5, 7]
    for frame in frames:
        assert abs(float(frame.decode().mean()) - level(frame.frame_index)) < 4
    (key,) = [k for k in stats.skipped if "frame_counter" in k]
    assert key.startswith("/gmsl/A0/frame_info")
    assert stats.skipped[key] == 3
    assert stats.messages["/gmsl/A0/frame_info"] == len(counters)


def test_frame_info_without_video_names_the_expected_file(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=4)
    (tmp_path / VIDEO).unlink()
    pattern = rf"{re.escape(str(path))}: .*{re.escape(VIDEO)} is not beside the bag; copy"
    with pytest.raises(BagError, match=pattern):
        read_all(path)


@pytest.mark.timeout(30)
@pytest.mark.parametrize(
    "garbage",
    [
        b"this is not a video\n" * 200,
        bytes(range(256)) * 64,
        b"\x00\x00\x00\x01\x65" + random.Random(1).randbytes(4000),  # a start code, then noise
    ],
    ids=["text", "bytes", "start-code-noise"],
)
def test_garbage_video_is_a_video_error(tmp_path: Path, garbage: bytes) -> None:
    path = write_usyd_drive(tmp_path, n_frames=4)
    video = tmp_path / VIDEO
    video.write_bytes(garbage)
    with pytest.raises(VideoError, match=rf"{re.escape(str(video))}: .*re-copy") as info:
        read_all(path)
    assert_one_line(info.value)


def test_empty_video_is_a_camera_missing_from_the_start(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=4)
    (tmp_path / VIDEO).write_bytes(b"")
    with open_drive(path, Config()) as drive:
        assert not [r for r in drive.records() if isinstance(r, ImageRecord)]
        (lack,) = drive.video_recovery()
    assert lack.missing == {"past the end": 4} and lack.missing_from_s is not None


@pytest.mark.timeout(30)
def test_damaged_video_gives_video_error_or_skips(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=12)
    video = tmp_path / VIDEO
    data = video.read_bytes()
    rng = random.Random(3)
    for _ in range(8):
        video.write_bytes(flip(data, rng.randrange(len(data) // 4, len(data)), 32, rng))
        try:
            records, _ = read_all(path)
        except VideoError as err:
            assert str(video) in str(err)
        else:
            frames = [r for r in records if isinstance(r, ImageRecord)]
            assert [f.frame_index for f in frames] == sorted({f.frame_index for f in frames})
            for frame in frames:
                assert frame.decode().shape == (48, 64, 3)


@pytest.mark.parametrize("video_name", [f"{STEM}-A0_.h264", f"{STEM}_-A0.h264"])
def test_week1_video_spelling_is_found(tmp_path: Path, video_name: str) -> None:
    path = write_usyd_drive(tmp_path, n_frames=5, video_name=video_name)
    with open_drive(path, Config()) as drive:
        assert drive.layout == "usyd"
        assert drive.plan.cameras[0].video_path == tmp_path / video_name
        frames = [r for r in drive.records() if isinstance(r, ImageRecord)]
    assert [f.frame_index for f in frames] == list(range(5))


# -- single images and clouds: records come out, decoding fails alone --------------------------
def _image_bag(tmp_path: Path, storage: str, images: list[ImageRecord]) -> Path:
    path = bag_path(tmp_path / "drive", storage)
    with BagWriter(path, storage=storage) as writer:
        for record in sample_records(0.2, with_camera=False):
            if isinstance(record, OdometryRecord):
                writer.write(record)
        for image in images:
            writer.write(image)
    return path


def _image(index: int, payload: CompressedPayload | RawPayload, topic: str) -> ImageRecord:
    t = T0 + 0.05 + index / 10
    return ImageRecord(t, t, topic, "A0", "gmsl_centre_link", index, payload)


@pytest.mark.parametrize("storage", STORAGES)
def test_garbage_compressed_image_fails_only_on_decode(tmp_path: Path, storage: str) -> None:
    topic = "/gmsl/A0/image_color/compressed"
    payloads = [
        CompressedPayload("jpeg", np.frombuffer(b"\xff\xd8\xff not really a jpeg", np.uint8)),
        CompressedPayload("png", np.zeros(0, np.uint8)),
    ]
    path = _image_bag(tmp_path, storage, [_image(i, p, topic) for i, p in enumerate(payloads)])
    records, stats = read_all(path)
    images = [r for r in records if isinstance(r, ImageRecord)]
    assert [i.frame_index for i in images] == [0, 1]
    assert not stats.skipped
    with pytest.raises(FrameDecodeError, match=r"undecodable CompressedImage \(format 'jpeg'\)"):
        images[0].decode()
    with pytest.raises(FrameDecodeError, match="empty CompressedImage"):
        images[1].decode(reduce=2)
    assert issubclass(FrameDecodeError, CscError)


def _raw(encoding: str, width: int, height: int, step: int, size: int) -> RawPayload:
    return RawPayload(encoding, height, width, step, False, np.zeros(size, np.uint8))


@pytest.mark.parametrize("storage", STORAGES)
@pytest.mark.parametrize(
    ("payload", "message"),
    [
        (_raw("yuv422", 4, 2, 8, 16), r"unsupported Image encoding 'yuv422'; csc reads .*bgr8"),
        (_raw("bgr8", 0, 0, 0, 0), r"zero-size Image \(0x0\)"),
        (_raw("rgb8", 4, 2, 12, 20), r"Image of 4x2 rgb8 holds 20 bytes with step 12"),
        (_raw("mono16", 4, 2, 4, 8), r"Image of 4x2 mono16 holds 8 bytes with step 4"),
    ],
    ids=["encoding", "zero-size", "short-data", "short-step"],
)
def test_bad_raw_image_fails_only_on_decode(
    tmp_path: Path, storage: str, payload: RawPayload, message: str
) -> None:
    topic = "/gmsl/A0/image_raw"
    good = _raw("mono8", 4, 2, 4, 8)
    path = _image_bag(tmp_path, storage, [_image(0, payload, topic), _image(1, good, topic)])
    with open_drive(path, Config()) as drive:
        assert drive.plan.cameras[0].kind == "raw"
        records = list(drive.records())
        assert not drive.stats.skipped
    bad, fine = (r for r in records if isinstance(r, ImageRecord))
    with pytest.raises(FrameDecodeError, match=message):
        bad.decode()
    assert fine.decode().shape == (2, 4, 3)


def _cloud_msg(
    writer: BagWriter, t_s: float, *, width: int, height: int, row_step: int, size: int
) -> Any:
    """A PointCloud2 of x, y, z float32 at point_step 16 over `size` bytes."""
    t = writer.t
    fields = [
        t["sensor_msgs/msg/PointField"](name=name, offset=4 * i, datatype=7, count=1)
        for i, name in enumerate("xyz")
    ]
    return t["sensor_msgs/msg/PointCloud2"](
        header=writer._header(t_s, "velodyne_front_link"),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=16,
        row_step=row_step,
        data=np.zeros(size, np.uint8),
        is_dense=True,
    )


@pytest.mark.parametrize("storage", STORAGES)
def test_short_point_cloud_is_skipped_and_counted(tmp_path: Path, storage: str) -> None:
    topic, msgtype = "/velodyne/front/points", "sensor_msgs/msg/PointCloud2"
    path = bag_path(tmp_path / "drive", storage)
    with BagWriter(path, storage=storage) as writer:
        for record in sample_records(0.2, with_camera=False):
            if isinstance(record, OdometryRecord):
                writer.write(record)
        short = _cloud_msg(writer, T0 + 0.05, width=100, height=1, row_step=1600, size=1599)
        writer.write_msg(topic, msgtype, T0 + 0.05, short)
        padded = _cloud_msg(writer, T0 + 0.06, width=10, height=4, row_step=176, size=176 * 3)
        writer.write_msg(topic, msgtype, T0 + 0.06, padded)
        writer.write(PointCloudRecord(T0 + 0.07, T0 + 0.07, topic, "velo", velodyne_points(50)))
    records, stats = read_all(path)
    clouds = [r for r in records if isinstance(r, PointCloudRecord)]
    assert [len(c.points) for c in clouds] == [50]
    assert stats.skipped == {
        f"{topic}: PointCloud2 holds 1599 bytes, its header says 1600": 1,
        f"{topic}: PointCloud2 holds 528 bytes, its header says 704": 1,
    }
    assert stats.messages[topic] == 3
    assert sum(isinstance(r, OdometryRecord) for r in records) == 10


def test_required_roles_are_enforced_for_images(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "drive", sample_records(0.2, with_camera=False))
    pattern = r"topic /gmsl/A0/<image topic> \(cameras\) not found; set \[topics\] cameras"
    with pytest.raises(MissingTopicError, match=pattern):
        open_drive(path, Config(), required=(Role.ODOMETRY, Role.IMAGE))

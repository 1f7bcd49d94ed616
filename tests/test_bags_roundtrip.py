"""Every adapter reads back exactly what the writer wrote, in one pass, in time order."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from csc.bags import find_drives, open_drive
from csc.bags.image import RawPayload
from csc.bags.records import ImageRecord, OdometryRecord, PointCloudRecord, Role
from csc.bags.writer import BagWriter
from csc.config import Config, TopicsConfig
from csc.errors import MissingTopicError
from tests.factory import assert_records_equal, sample_records, write_bag

STORAGES = ["ros1", "mcap", "sqlite3"]
LAYOUTS = {"ros1": "ros1", "mcap": "ros2-mcap", "sqlite3": "ros2-sqlite3"}


@pytest.mark.parametrize("storage", STORAGES)
def test_every_record_reads_back_exactly(tmp_path: Path, storage: str) -> None:
    records = sample_records(1.0)
    path = write_bag(tmp_path / "drive", records, storage)
    with open_drive(path, Config()) as drive:
        assert drive.layout == LAYOUTS[storage]
        assert drive.name == "drive"
        got = list(drive.records())
    assert len(got) == len(records)
    assert [r.t_s for r in got] == sorted(r.t_s for r in got)
    key = lambda r: (r.t_s, r.topic, getattr(r, "child", ""))  # noqa: E731
    for want, have in zip(sorted(records, key=key), sorted(got, key=key), strict=True):
        assert_records_equal(want, have)


@pytest.mark.parametrize("storage", STORAGES)
def test_plan_resolves_usyd_topic_names(tmp_path: Path, storage: str) -> None:
    path = write_bag(tmp_path / "drive", sample_records(0.4), storage)
    with open_drive(path, Config()) as drive:
        plan = drive.plan
        assert plan.odometry == "/zio/odometry/rear"
        assert plan.gps == "/ublox_gps/fix"
        assert plan.lidar == "/velodyne/front/points"
        assert plan.tf_static == "/tf_static"
        (cam,) = plan.cameras
        assert (cam.camera, cam.kind, cam.info_topic) == (
            "A0",
            "compressed",
            "/gmsl/A0/camera_info",
        )
        assert drive.topics["/zio/odometry/rear"].count == 20


def test_point_cloud_is_a_zero_copy_view(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "drive", sample_records(0.2))
    with open_drive(path, Config()) as drive:
        clouds = [r for r in drive.records() if isinstance(r, PointCloudRecord)]
    assert clouds
    cloud = clouds[0]
    assert not cloud.points.flags.owndata
    assert cloud.points.dtype.names == ("x", "y", "z", "intensity", "ring", "time")
    assert cloud.xyz().shape == (500, 3)


def test_compressed_images_decode_at_full_and_reduced_size(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "drive", sample_records(1.0))
    with open_drive(path, Config()) as drive:
        images = [r for r in drive.records() if isinstance(r, ImageRecord)]
    assert [im.frame_index for im in images] == [0, 1, 2, 3, 4]
    full, half = images[2].decode(), images[2].decode(reduce=2)
    assert full.shape == (48, 64, 3) and half.shape == (24, 32, 3)
    assert abs(float(full.mean()) - 40) < 2


def test_twist_stamped_odometry(tmp_path: Path) -> None:
    records = [r for r in sample_records(0.2, with_camera=False) if r.topic != "/zio/odometry/rear"]
    nan3, nan4 = np.full(3, np.nan), np.full(4, np.nan)
    twist = OdometryRecord(
        1.5,
        1.5,
        "/vel",
        "base_link",
        "base_link",
        nan3,
        nan4,
        np.array([3.0, 0, 0]),
        np.array([0, 0, 0.2]),
    )
    path = write_bag(tmp_path / "drive", [*records, twist])
    cfg = Config(topics=TopicsConfig(odometry="/vel"))
    with open_drive(path, cfg) as drive:
        (got,) = [r for r in drive.records() if r.topic == "/vel"]
    assert isinstance(got, OdometryRecord)
    assert got.speed_mps == 3.0 and got.yaw_rate_radps == pytest.approx(0.2)
    assert np.isnan(got.position_m).all()


def _bgr_pattern() -> np.ndarray:
    rng = np.random.default_rng(3)
    return rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)


def _raw(encoding: str, pixels: np.ndarray, pad: int = 0) -> RawPayload:
    h, w = pixels.shape[:2]
    rows = (
        pixels.reshape(h, -1).view(np.uint8) if pixels.dtype != np.uint8 else pixels.reshape(h, -1)
    )
    step = rows.shape[1] + pad
    data = np.zeros((h, step), np.uint8)
    data[:, : rows.shape[1]] = rows
    return RawPayload(encoding, h, w, step, False, data.reshape(-1))


@pytest.mark.parametrize("pad", [0, 4])
def test_raw_image_encodings(pad: int) -> None:
    bgr = _bgr_pattern()
    np.testing.assert_array_equal(_raw("bgr8", bgr, pad).decode(), bgr)
    np.testing.assert_array_equal(_raw("rgb8", bgr[:, :, ::-1].copy(), pad).decode(), bgr)
    rgba = np.dstack([bgr[:, :, ::-1], np.full(bgr.shape[:2], 255, np.uint8)])
    np.testing.assert_array_equal(_raw("rgba8", rgba, pad).decode(), bgr)
    gray = bgr[:, :, 0].copy()
    np.testing.assert_array_equal(_raw("mono8", gray, pad).decode(), np.dstack([gray] * 3))
    gray16 = gray.astype("<u2") << 8
    np.testing.assert_array_equal(_raw("mono16", gray16, pad).decode(), np.dstack([gray] * 3))


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_demosaic_recovers_a_flat_colour(pattern: str) -> None:
    b, g, r = 30, 120, 210
    value = {"r": r, "g": g, "b": b}
    mosaic = np.zeros((8, 8), np.uint8)
    for i, ch in enumerate(pattern):
        mosaic[i // 2 :: 2, i % 2 :: 2] = value[ch]
    out = _raw(f"bayer_{pattern}8", mosaic).decode()
    np.testing.assert_array_equal(out[2:-2, 2:-2].reshape(-1, 3).min(0), [b, g, r])
    np.testing.assert_array_equal(out[2:-2, 2:-2].reshape(-1, 3).max(0), [b, g, r])


def test_raw_image_round_trips_through_a_bag(tmp_path: Path) -> None:
    bgr = np.ascontiguousarray(
        cv2.resize(_bgr_pattern(), (64, 48), interpolation=cv2.INTER_NEAREST)
    )
    image = ImageRecord(
        2.0,
        2.0,
        "/gmsl/A0/image_raw",
        "A0",
        "gmsl_centre_link",
        0,
        _raw("rgb8", bgr[:, :, ::-1].copy()),
    )
    records = [*sample_records(0.2, with_camera=False), image]
    path = write_bag(tmp_path / "drive", records, "mcap")
    with open_drive(path, Config(), required=(Role.ODOMETRY, Role.IMAGE)) as drive:
        assert drive.plan.cameras[0].kind == "raw"
        (got,) = [r for r in drive.records() if isinstance(r, ImageRecord)]
    np.testing.assert_array_equal(got.decode(), bgr)
    assert got.decode(reduce=2).shape == (24, 32, 3)


def test_find_drives_searches_folders_recursively(tmp_path: Path) -> None:
    recs = sample_records(0.2, with_camera=False)
    a = write_bag(tmp_path / "week1" / "a", recs, "ros1")
    b = write_bag(tmp_path / "week2" / "deep" / "b", recs, "mcap")
    c = write_bag(tmp_path / "week2" / "c", recs, "sqlite3")
    found = find_drives([tmp_path])
    assert found == [a.resolve(), c.resolve(), b.resolve()]
    assert find_drives([a, tmp_path / "week1"]) == [a.resolve()]


def test_find_drives_survives_symlink_loops(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "week1" / "a", sample_records(0.2, with_camera=False))
    (tmp_path / "week1" / "loop").symlink_to(tmp_path, target_is_directory=True)
    (tmp_path / "again").symlink_to(tmp_path / "week1", target_is_directory=True)
    assert find_drives([tmp_path]) == [bag.resolve()]


def test_required_topic_without_messages_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "empty.bag"
    with BagWriter(path) as writer:
        writer._writer.add_connection(
            "/zio/odometry/rear", "nav_msgs/msg/Odometry", typestore=writer.store
        )
        writer.write(sample_records(0.1, with_camera=False)[0])  # one tf_static message
    with pytest.raises(
        MissingTopicError, match=r"empty.bag: topic /zio/odometry/rear .* no messages"
    ):
        open_drive(path, Config())
    with open_drive(path, Config(), required=()) as drive:
        assert "odometry topic /zio/odometry/rear has no messages" in drive.stats.notes
        assert drive.end_s >= drive.start_s > 0

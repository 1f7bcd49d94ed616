"""Small synthetic drives for the tests, written with csc's own bag and video writers."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from csc.bags.image import CompressedPayload, RawPayload
from csc.bags.pointcloud import VELODYNE_POINT_DTYPE
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.bags.writer import BagWriter, H264Writer, bag_path

T0 = 1_530_000_000.0  # a 2018 epoch, like the USyd drives


def velodyne_points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = np.zeros(n, dtype=VELODYNE_POINT_DTYPE)
    for name in ("x", "y", "z", "intensity", "time"):
        pts[name] = rng.normal(size=n).astype(np.float32)
    pts["ring"] = rng.integers(0, 16, n)
    return pts


def tf_static(t_s: float = T0) -> list[TransformRecord]:
    return [
        TransformRecord(
            t_s,
            t_s,
            "/tf_static",
            "base_link",
            "velodyne_front_link",
            np.array([1.2, 0.0, 1.37]),
            np.array([0.0, 0.0609622, 0.0, 0.9981401]),
        ),
        TransformRecord(
            t_s,
            t_s,
            "/tf_static",
            "base_link",
            "gmsl_centre_link",
            np.array([1.6, 0.0, 1.5]),
            np.array([-0.5, 0.5, -0.5, 0.5]),
        ),
    ]


def camera_info(
    t_s: float, width: int = 64, height: int = 48, camera: str = "A0"
) -> CameraInfoRecord:
    k = np.array([[40.0, 0, width / 2], [0, 40.0, height / 2], [0, 0, 1]])
    p = np.hstack([k, np.zeros((3, 1))])
    return CameraInfoRecord(
        t_s,
        t_s,
        f"/gmsl/{camera}/camera_info",
        camera,
        "gmsl_centre_link",
        width,
        height,
        "equidistant",
        np.array([-0.05, 0.01, 0.0, 0.0]),
        k,
        np.eye(3),
        p,
    )


def jpeg_image(t_s: float, index: int, level: int) -> ImageRecord:
    img = np.full((48, 64, 3), level, np.uint8)
    ok, jpg = cv2.imencode(".jpg", img)
    assert ok
    return ImageRecord(
        t_s,
        t_s,
        "/gmsl/A0/image_color/compressed",
        "A0",
        "gmsl_centre_link",
        index,
        CompressedPayload("jpeg", jpg.reshape(-1)),
    )


def sample_records(seconds: float = 1.0, *, with_camera: bool = True) -> list[Record]:
    """A short drive: odometry 50 Hz, GPS 10 Hz, lidar 10 Hz, camera 5 Hz, tf_static once."""
    records: list[Record] = [*tf_static(T0)]
    for i in range(int(seconds * 50)):
        t = T0 + 0.01 + i / 50
        records.append(
            OdometryRecord(
                t,
                t - 0.001,
                "/zio/odometry/rear",
                "odom",
                "base_link",
                np.array([i * 0.1, 0.5, 0.0]),
                np.array([0.0, 0.0, 0.0998, 0.995]),
                np.array([5.0 + i * 0.01, 0.0, 0.0]),
                np.array([0.0, 0.0, 0.1]),
            )
        )
    for i in range(int(seconds * 10)):
        t = T0 + 0.015 + i / 10
        records.append(
            GpsRecord(
                t,
                t,
                "/ublox_gps/fix",
                "gps",
                -33.888 + i * 1e-6,
                151.19,
                40.0,
                0,
                np.diag([1.0, 1.0, 4.0]).reshape(-1),
            )
        )
        records.append(
            PointCloudRecord(
                t + 0.002,
                t,
                "/velodyne/front/points",
                "velodyne_front_link",
                velodyne_points(500, seed=i),
            )
        )
    if with_camera:
        records.append(camera_info(T0 + 0.005))
        for i in range(int(seconds * 5)):
            t = T0 + 0.02 + i / 5
            records.append(jpeg_image(t, i, 20 + 10 * i))
    records.sort(key=lambda r: r.t_s)
    return records


def write_bag(
    stem: Path, records: list[Record], storage: str = "ros1", *, chunk_bytes: int = 0
) -> Path:
    path = bag_path(stem, storage)
    with BagWriter(path, storage=storage, chunk_bytes=chunk_bytes) as writer:
        tfs = [r for r in records if isinstance(r, TransformRecord)]
        if tfs:
            writer.write_tf_static("/tf_static", tfs, t_s=tfs[0].t_s)
        for record in records:
            if not isinstance(record, TransformRecord):
                writer.write(record)
    return path


def level(frame_index: int, camera_index: int = 0) -> int:
    """The flat grey level of frame k of a test video: far apart, so lossy H.264 keeps them."""
    return 12 + (frame_index * 23 + camera_index * 97) % 230


def write_usyd_drive(
    folder: Path,
    *,
    n_frames: int = 12,
    counters: list[int] | None = None,
    video_frames: int | None = None,
    camera_offset_s: float = -3600.0,
    stem: str = "2018-03-08-14-30-00_Dataset_year",
    storage: str = "ros1",
    video_name: str | None = None,
    cameras: tuple[str, ...] = ("A0",),
) -> Path:
    """A USyd-layout drive: bag with odometry, camera_info and frame_info + one video per camera.

    frame_info k (bag time T0 + k/10, header stamp jittered by up to 30 ms) names video
    frame `counters[k]`; the camera clock runs `camera_offset_s` from ROS time. Frame k of
    camera j is a flat grey `level(k, j)`; `video_name` renames the first camera's video.
    """
    folder.mkdir(parents=True, exist_ok=True)
    counters = list(range(n_frames)) if counters is None else counters
    rng = np.random.default_rng(1)
    path = bag_path(folder / stem, storage)
    with BagWriter(path, storage=storage) as writer:
        writer.write_tf_static("/tf_static", tf_static(T0), t_s=T0)
        for camera in cameras:
            writer.write(camera_info(T0 + 0.001, camera=camera))
        for i in range(len(counters) * 5):
            t = T0 + 0.002 + i / 50
            writer.write(
                OdometryRecord(
                    t,
                    t,
                    "/zio/odometry/rear",
                    "odom",
                    "base_link",
                    np.zeros(3),
                    np.array([0, 0, 0, 1.0]),
                    np.array([4.0, 0, 0]),
                    np.zeros(3),
                )
            )
        for k, counter in enumerate(counters):
            capture_s = T0 + 0.01 + k / 10
            header_s = capture_s + float(rng.uniform(0.0, 0.03)) if k else capture_s + 0.02
            for j, camera in enumerate(cameras):
                writer.write_frame_info(
                    f"/gmsl/{camera}/frame_info",
                    t_s=header_s + 0.001 + j * 1e-4,
                    stamp_s=header_s,
                    frame_id="gmsl_centre_link",
                    camera_timestamp_us=round((capture_s + camera_offset_s) * 1e6),
                    frame_counter=counter,
                    global_counter=counter * len(cameras) + j,
                )
    n_video = video_frames if video_frames is not None else max(counters) + 1
    for j, camera in enumerate(cameras):
        name = video_name if video_name and j == 0 else f"{stem}-{camera}.h264"
        with H264Writer(folder / name, width=64, height=48, fps=10) as vw:
            for k in range(n_video):
                vw.write(np.full((48, 64, 3), level(k, j), np.uint8))
    return path


def assert_records_equal(a: Any, b: Any) -> None:
    """Field-by-field equality of two records (numpy arrays compared exactly)."""
    assert type(a) is type(b), (type(a), type(b))
    for f in fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name in ("t_s", "stamp_s"):
            assert abs(x - y) < 1e-6, (f.name, x, y)
        elif isinstance(x, np.ndarray):
            assert x.dtype == y.dtype if x.dtype.names else True
            np.testing.assert_array_equal(x, y)
        elif isinstance(x, CompressedPayload | RawPayload):
            assert x.format == y.format if isinstance(x, CompressedPayload) else True
            np.testing.assert_array_equal(x.data, y.data)
        else:
            assert x == y, (f.name, x, y)

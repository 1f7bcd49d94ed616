"""The USyd layout: frame_info in the bag, frames in an H.264 video beside it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from csc.bags import detect_layout, open_drive
from csc.bags.records import CameraInfoRecord, ImageRecord
from csc.config import Config, ReaderConfig, TopicsConfig
from tests.factory import T0, level, write_usyd_drive


def _frames(path: Path, config: Config | None = None) -> list[ImageRecord]:
    with open_drive(path, config or Config()) as drive:
        assert drive.layout == "usyd"
        return [r for r in drive.records() if isinstance(r, ImageRecord)]


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_frames_match_video_through_frame_counter(tmp_path: Path, storage: str) -> None:
    path = write_usyd_drive(tmp_path, n_frames=12, storage=storage)
    frames = _frames(path)
    assert [f.frame_index for f in frames] == list(range(12))
    for frame in frames:
        image = frame.decode()
        assert image.shape == (48, 64, 3)
        assert abs(float(image.mean()) - level(frame.frame_index)) < 4
        assert frame.decode(reduce=2).shape == (24, 32, 3)
        assert frame.camera == "A0" and frame.topic == "/gmsl/A0/frame_info"


def test_frame_counter_gaps_skip_video_frames(tmp_path: Path) -> None:
    counters = [0, 2, 3, 7, 8, 11]
    path = write_usyd_drive(tmp_path, counters=counters, video_frames=14)
    frames = _frames(path)
    assert [f.frame_index for f in frames] == counters
    for frame in frames:
        assert abs(float(frame.decode().mean()) - level(frame.frame_index)) < 4


def test_camera_clock_bias_is_corrected(tmp_path: Path) -> None:
    """Header stamps jitter by up to 30 ms; corrected times keep the camera's 10 Hz spacing."""
    path = write_usyd_drive(tmp_path, n_frames=10, camera_offset_s=-3600.0)
    stamps = np.array([f.stamp_s for f in _frames(path)])
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-5)
    # bias taken on the first frame, whose header came 20 ms after capture
    np.testing.assert_allclose(stamps - (T0 + 0.01 + np.arange(10) / 10), 0.02, atol=1e-5)


def test_small_bias_means_camera_clock_is_ros_time(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=5, camera_offset_s=0.0)
    stamps = np.array([f.stamp_s for f in _frames(path)])
    np.testing.assert_allclose(stamps, T0 + 0.01 + np.arange(5) / 10, atol=1e-5)
    cfg = Config(reader=ReaderConfig(camera_time_bias_s=0.0))
    stamps = np.array([f.stamp_s for f in _frames(path, cfg)])
    np.testing.assert_allclose(stamps, T0 + 0.03 + np.arange(5) / 10, atol=1e-5)


def test_bag_without_videos_is_plain_ros1(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=3)
    for video in tmp_path.glob("*.h264"):
        video.rename(video.with_suffix(".bak"))
    assert detect_layout(path, Config()).layout == "ros1"


def test_several_cameras_are_read_in_the_same_pass(tmp_path: Path) -> None:
    path = write_usyd_drive(tmp_path, n_frames=6, cameras=("A0", "A1", "B0"))
    cfg = Config(topics=TopicsConfig(cameras=["/gmsl/A0", "/gmsl/A1", "/gmsl/B0"]))
    with open_drive(path, cfg) as drive:
        assert [c.camera for c in drive.plan.cameras] == ["A0", "A1", "B0"]
        assert all(c.kind == "video" for c in drive.plan.cameras)
        records = list(drive.records())
    infos = [r for r in records if isinstance(r, CameraInfoRecord)]
    assert sorted(r.camera for r in infos) == ["A0", "A1", "B0"]
    frames = [r for r in records if isinstance(r, ImageRecord)]
    assert len(frames) == 18
    for j, camera in enumerate(("A0", "A1", "B0")):
        mine = [f for f in frames if f.camera == camera]
        assert [f.frame_index for f in mine] == list(range(6))
        for f in mine:
            assert abs(float(f.decode().mean()) - level(f.frame_index, j)) < 4

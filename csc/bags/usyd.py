"""The USyd Campus Dataset layout: a bag plus one H.264 video per camera beside it.

The bag holds `/gmsl/<cam>/frame_info` (gmsl_frame_msg/FrameInfo, registered from the
bag's own message definition) and `/gmsl/<cam>/camera_info`; frame k of
`<bag stem>-<cam>.h264` is the frame whose `frame_counter` is k. Week 1 of the dataset
has an extra `_` before the camera name or the extension; both spellings are found.

Camera-clock bias correction (as the dataset's own h264_bag_playback tool does it): on a
camera's first frame_info with a non-zero `camera_timestamp` (µs, camera clock), the
bias is `header.stamp - camera_timestamp`; if it exceeds `[reader] camera_time_bias_s`
(0.5 s) in magnitude every frame's time is `camera_timestamp + bias`, otherwise the
camera clock is already ROS time and `camera_timestamp` is used as it is. A frame with
`camera_timestamp == 0` keeps its header stamp.
"""

from __future__ import annotations

import glob
import re
from collections.abc import Collection
from pathlib import Path
from typing import Any

from csc.bags.convert import stamp_s
from csc.bags.drive import CameraSource, Handler, RosbagDrive, drive_name
from csc.bags.image import VideoFramePayload
from csc.bags.records import ImageRecord, Record, Role
from csc.bags.video import VideoCursor
from csc.config import Config


def find_videos(bag: Path, suffix: str = ".h264") -> dict[str, Path]:
    """Camera name → video file beside `bag` (or inside a ROS2 bag folder)."""
    stem = drive_name(bag)
    pattern = re.compile(rf"^{re.escape(stem)}_?-(?P<cam>[A-Za-z0-9]+)_?{re.escape(suffix)}$")
    folders = [bag.parent] + ([bag] if bag.is_dir() else [])
    videos: dict[str, Path] = {}
    for folder in folders:
        for candidate in sorted(folder.glob(f"{glob.escape(stem)}*{suffix}")):
            if match := pattern.match(candidate.name):
                videos.setdefault(match["cam"], candidate)
    return videos


def detect(path: Path, config: Config) -> bool:
    """A bag with at least one camera video beside it is a USyd-layout drive."""
    return bool(find_videos(path, config.reader.video_suffix))


class _FrameInfoHandler:
    """frame_info → the matching decoded video frame, with the camera-clock correction."""

    def __init__(self, drive: UsydDrive, cam: CameraSource, cursor: VideoCursor) -> None:
        self.drive, self.cam, self.cursor = drive, cam, cursor
        self.threshold_s = drive.config.reader.camera_time_bias_s
        self.bias_s: float | None = None

    def frame_time_s(self, msg: Any) -> float:
        header_s = stamp_s(msg.header.stamp)
        camera_us = int(msg.camera_timestamp)
        if camera_us == 0:
            return header_s
        camera_s = camera_us * 1e-6
        if self.bias_s is None:
            self.bias_s = header_s - camera_s
        return camera_s + self.bias_s if abs(self.bias_s) > self.threshold_s else camera_s

    def __call__(self, msg: Any, t_s: float) -> tuple[Record, ...]:
        counter = int(msg.frame_counter)
        decoded = self.cursor.seek(counter)
        if decoded is None:
            self.drive.stats.skip(self.cam.image_topic, "repeated or backward frame_counter")
            return ()
        if decoded.frame is None:
            self.drive.stats.skip(self.cam.image_topic, decoded.error or "undecodable frame")
            return ()
        return (
            ImageRecord(
                t_s=t_s,
                stamp_s=self.frame_time_s(msg),
                topic=self.cam.image_topic,
                camera=self.cam.camera,
                frame_id=msg.header.frame_id,
                frame_index=counter,
                payload=VideoFramePayload(decoded.frame),
            ),
        )


class UsydDrive(RosbagDrive):
    """A bag whose camera frames live in videos beside it, indexed by frame_info."""

    def __init__(
        self, path: Path, config: Config, *, required: Collection[Role] = (Role.ODOMETRY,)
    ) -> None:
        self.videos = find_videos(path, config.reader.video_suffix)
        self._cursors: list[VideoCursor] = []
        super().__init__(path, config, required=required)
        self.layout = "usyd"

    def _image_source(self, camera: str, ns: str, info_topic: str | None) -> CameraSource | None:
        frame_info = f"{ns}/frame_info"
        if frame_info in self.topics and camera in self.videos:
            return CameraSource(camera, ns, info_topic, "video", frame_info, self.videos[camera])
        return super()._image_source(camera, ns, info_topic)

    def _camera_handlers(self, cam: CameraSource) -> dict[str, Handler]:
        if cam.kind != "video" or cam.video_path is None:
            return super()._camera_handlers(cam)
        handlers = super()._camera_handlers(cam)
        cursor = VideoCursor(cam.video_path)
        self._cursors.append(cursor)
        handlers[cam.image_topic] = _FrameInfoHandler(self, cam, cursor)
        return handlers

    def close(self) -> None:
        """Close the camera videos, then the bag."""
        for cursor in self._cursors:
            cursor.close()
        self._cursors.clear()
        super().close()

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

A video cut short or damaged costs its frames, not the drive (csc.bags.video): the frames
frame_info names that the video lacks are counted by reason and counter, and the drive's
`video_recovery` says so (a note, the manifest's `recovered` entry). A video of which no
frame frame_info names decodes at all, though it holds bytes, is refused. A video with
B-frames is read sequentially, without recovery: a note says so, and a damaged frame or a
cut refuses it.
"""

from __future__ import annotations

import glob
import re
from collections import Counter
from collections.abc import Collection, Iterator, Mapping
from pathlib import Path
from typing import Any

from csc.bags.convert import stamp_s
from csc.bags.drive import CameraSource, Handler, RosbagDrive, corrupt_bag, drive_name
from csc.bags.image import VideoFramePayload
from csc.bags.records import ImageRecord, Record, Role
from csc.bags.recovery import VideoRecovery, counter_ranges
from csc.bags.video import PAST_END, REASONS, VideoCursor, survey_video
from csc.config import Config
from csc.errors import VideoError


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


class CameraClock:
    """A frame_info's frame time: the camera clock, corrected by its bias against the
    header stamps when that is over THRESHOLD_S (the first frame's bias)."""

    def __init__(self, threshold_s: float) -> None:
        self.threshold_s = threshold_s
        self.bias_s: float | None = None

    def frame_time_s(self, msg: Any) -> float:
        """MSG's frame time (s)."""
        header_s = stamp_s(msg.header.stamp)
        camera_us = int(msg.camera_timestamp)
        if camera_us == 0:
            return header_s
        camera_s = camera_us * 1e-6
        if self.bias_s is None:
            self.bias_s = header_s - camera_s
        return camera_s + self.bias_s if abs(self.bias_s) > self.threshold_s else camera_s


class _FrameInfoHandler:
    """frame_info → the matching decoded video frame, with the camera-clock correction."""

    def __init__(self, drive: UsydDrive, cam: CameraSource, cursor: VideoCursor) -> None:
        self.drive, self.cam, self.cursor = drive, cam, cursor
        self.clock = CameraClock(drive.config.reader.camera_time_bias_s)
        self.named = 0  # frames frame_info named (once each)
        self.kept = 0
        self.missing: Counter[str] = Counter()
        self.missing_counters: list[int] = []
        self.missing_from_s: float | None = None  # the trailing run of missing frames' start

    def __call__(self, msg: Any, t_s: float) -> tuple[Record, ...]:
        counter = int(msg.frame_counter)
        decoded = self.cursor.seek(counter)
        if decoded is None:
            self.drive.stats.skip(self.cam.image_topic, "repeated or backward frame_counter")
            return ()
        self.named += 1
        if decoded.frame is None:
            reason = decoded.error or REASONS[0]
            self.missing[reason] += 1
            self.missing_counters.append(counter)
            if self.missing_from_s is None:  # the first of a run of missing frames
                self.missing_from_s = self.clock.frame_time_s(msg)
            return ()
        self.kept += 1
        self.missing_from_s = None
        return (
            ImageRecord(
                t_s=t_s,
                stamp_s=self.clock.frame_time_s(msg),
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
        self._video_handlers: list[_FrameInfoHandler] = []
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
        handler = _FrameInfoHandler(self, cam, cursor)
        self._video_handlers.append(handler)
        handlers[cam.image_topic] = handler
        return handlers

    def records(
        self, *, start_s: float | None = None, end_s: float | None = None
    ) -> Iterator[Record]:
        """The bag's records (RosbagDrive.records); once read, what each video lacks is in
        `video_recovery` and the notes. VideoError for a video of bytes of which no frame
        frame_info names decodes."""
        self._video_handlers = []
        yield from super().records(start_s=start_s, end_s=end_s)
        for handler in self._video_handlers:
            cursor = handler.cursor
            if handler.named and not handler.kept and cursor.file_bytes:
                raise VideoError(
                    f"{cursor.path}: no frame of the video decodes ({handler.named} frames "
                    "named by frame_info, all damaged or missing); re-copy the file"
                )
        for handler in self._video_handlers:
            if handler.cursor.reordered:
                self.stats.notes.append(
                    f"video {handler.cam.camera} has B-frames: read sequentially, without "
                    "recovery (a damaged frame or a cut refuses the video)"
                )
        for recovery in self.video_recovery():
            self.stats.notes.append(recovery.line())

    def video_recovery(self) -> list[VideoRecovery]:
        """What each camera's video lacked of the frames frame_info named, in the last
        `records()` pass; only the cameras that lacked some."""
        out = []
        for h in self._video_handlers:
            if h.missing:
                out.append(
                    VideoRecovery(
                        camera=h.cam.camera,
                        video=h.cursor.path.name,
                        frames_named=h.named,
                        frames_kept=h.kept,
                        missing={r: h.missing[r] for r in REASONS if h.missing[r]},
                        missing_counters=counter_ranges(h.missing_counters),
                        missing_from_s=h.missing_from_s,
                    )
                )
        return out

    def survey_videos(self) -> list[str]:
        """`csc inspect`'s lines on the camera videos, without decoding them: each video's
        frames against the frame_info counters that name them (one pass over the bag for
        every camera); a video cut short gives the frames missing past its end and the
        time from which the camera is missing, as `VideoRecovery.line` (damage inside is
        found by decoding: `csc extract`)."""
        cams = {c.image_topic: c for c in self.plan.cameras if c.kind == "video" and c.video_path}
        times = self._frame_times(cams)
        lines = []
        for topic, cam in cams.items():
            assert cam.video_path is not None
            survey = survey_video(cam.video_path)
            named = times[topic]
            past = sorted(c for c in named if c >= survey.frames)
            if past:  # every counter from the first past the end is missing: to the end
                recovery = VideoRecovery(
                    camera=cam.camera,
                    video=cam.video_path.name,
                    frames_named=len(named),
                    frames_kept=len(named) - len(past),
                    missing={PAST_END: len(past)},
                    missing_counters=counter_ranges(past),
                    missing_from_s=named[past[0]],
                )
                lines.append(recovery.line() + " (by frame count, without decoding)")
            if survey.reordered:
                lines.append(f"video {cam.camera} has B-frames: read without recovery")
            elif not survey.intact:
                lines.append(
                    f"video {cam.camera} is damaged: csc extract keeps the frames that decode "
                    "and reports the others"
                )
        return lines

    def _frame_times(self, cams: Mapping[str, CameraSource]) -> dict[str, dict[int, float]]:
        """Per frame_info topic of CAMS, each counter's frame time, in one pass; BagError
        for a bag that cannot be read (a damaged message is skipped, as the full read does)."""
        times: dict[str, dict[int, float]] = {topic: {} for topic in cams}
        clocks = {t: CameraClock(self.config.reader.camera_time_bias_s) for t in cams}
        if not cams:
            return times
        try:
            for topic, msgtype, _, data in self._source.messages(list(cams)):
                try:
                    msg = self._source.deserialize(data, msgtype)
                    counter = int(msg.frame_counter)
                    times[topic].setdefault(counter, clocks[topic].frame_time_s(msg))
                except Exception:  # a damaged message: skipped, as the full read does
                    continue
        except Exception as err:  # corrupt chunk, truncated file, bad compression
            raise corrupt_bag(self.path, err) from None
        return times

    def close(self) -> None:
        """Close the camera videos, then the bag."""
        for cursor in self._cursors:
            cursor.close()
        self._cursors.clear()
        super().close()

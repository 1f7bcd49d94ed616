"""`csc render`: an H.264 MP4 of the front camera over a span of a drive, with the
controller's view drawn over it and the speed strip chart below.

The video has one frame per extracted frame (the extraction's `[detector] camera_hz`),
at that rate. The bag is read again over the span only (plus a short pass from its start
for the calibration); the tables give the boxes, the 3D matches, the pedestrian tracks
(with the odometry that places them in the vehicle frame) and the timeline. A frame
waits for the scan its matches came from (usually within 0.1 s of it in the bag) before
it is drawn, so only a second or so of frames is held in memory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.atomic import atomic_path
from csc.bags import open_drive
from csc.bags.mp4 import Mp4Writer
from csc.bags.records import ImageRecord, PointCloudRecord
from csc.errors import FrameDecodeError
from csc.fusion.scan import Objects
from csc.playback.draw import draw_scene
from csc.playback.inputs import DriveView, PlaybackError
from csc.playback.scene import (
    FrameScene,
    Pose,
    Speeds,
    boxes_by_frame,
    cluster_objects,
    match_views,
    matches_by_frame,
    poses_at,
    speeds_at,
    track_rows_at,
    track_views,
)
from csc.playback.span import (
    ViewCalibration,
    frame_keys,
    read_calibration,
    record_time,
    span_records,
    time_key,
)
from csc.playback.strip import StripChart

U8 = npt.NDArray[np.uint8]
Progress = Callable[[int, int], None]
REDUCES = (8, 4, 2, 1)
WAIT_S = 1.0  # how long past a frame (receive time) the read goes on for its scan
STRIP_HEIGHT = 150


@dataclass(frozen=True)
class RenderResult:
    """What `render_drive` wrote: FRAMES frames of WIDTH x HEIGHT at FPS, in SECONDS."""

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    video_s: float
    seconds: float
    missing_frames: int

    @property
    def realtime(self) -> float:
        """Rendered seconds of drive per second of wall time (x real time)."""
        return self.video_s / self.seconds if self.seconds > 0 else float("inf")


@dataclass
class _Frame:
    """One frame of the video to be: the table's row, and what the read found for it."""

    t: float
    t_receive: float
    frame_index: int
    scan: int | None  # time key of the scan its matches came from
    matches: npt.NDArray[np.intp]  # positions in the pedestrians table
    speeds: Speeds | None
    tracks: npt.NDArray[np.intp]  # positions in the tracks table: the live confirmed ones
    pose: Pose | None  # the vehicle's, in the odometry frame
    image: U8 | None = None


def span_of(view: DriveView, from_s: float | None, to_s: float | None) -> tuple[float, float]:
    """The span [FROM_S, TO_S] (seconds since the drive's start) as absolute times."""
    lo = view.start_s + (from_s if from_s is not None else 0.0)
    hi = view.start_s + to_s if to_s is not None else max(view.end_s, view.start_s)
    if from_s is not None and from_s < 0:
        raise PlaybackError(f"--from {from_s:g}: give seconds since the drive's start (>= 0)")
    if hi <= lo:
        raise PlaybackError(
            f"--from {lo - view.start_s:g} --to {hi - view.start_s:g}: the span is empty "
            "(--to must be after --from)"
        )
    return lo, hi


def frames_in(view: DriveView, lo: float, hi: float) -> pd.DataFrame:
    """The extracted frames of the span; an error where it holds none."""
    t = view.frames["t"].to_numpy(np.float64)
    inside = view.frames[(t >= lo) & (t <= hi)].reset_index(drop=True)
    if inside.empty:
        have = (
            f"its frames span {t.min() - view.start_s:.1f}-{t.max() - view.start_s:.1f} s"
            if t.size
            else "it has no extracted frames"
        )
        raise PlaybackError(
            f"{view.folder}: no camera frames between {lo - view.start_s:.1f} and "
            f"{hi - view.start_s:.1f} s ({have}); choose --from/--to inside that"
        )
    return inside


def output_size(frame_w: int, frame_h: int, width: int) -> tuple[int, int]:
    """The image part's size: WIDTH (made even) and the frame's aspect (even rows)."""
    w = max(16, width - width % 2)
    h = round(frame_h * w / frame_w)
    return w, h + h % 2


def decode_for(record: ImageRecord, size: tuple[int, int], full_width: int) -> U8:
    """The frame (FULL_WIDTH px wide) decoded at the largest reduction that keeps it at
    least as wide as SIZE, then resized to SIZE."""
    reduce = next(r for r in REDUCES if r == 1 or full_width // r >= size[0])
    image = record.decode(reduce)
    if (image.shape[1], image.shape[0]) != size:
        image = np.asarray(cv2.resize(image, size, interpolation=cv2.INTER_AREA), np.uint8)
    return np.ascontiguousarray(image)


def render_drive(
    view: DriveView,
    out: Path,
    *,
    from_s: float | None = None,
    to_s: float | None = None,
    width: int = 960,
    progress: Progress | None = None,
) -> RenderResult:
    """Write the MP4 of the span [FROM_S, TO_S] (seconds since the start) of VIEW to OUT."""
    started = time.perf_counter()
    lo, hi = span_of(view, from_s, to_s)
    table = frames_in(view, lo, hi)
    cfg = view.config
    fps = cfg.detector.camera_hz
    calib = ViewCalibration(view.camera, optical=cfg.fusion.camera_frame_optical)
    receive = table["t_receive"] if "t_receive" in table else table["t"]
    window = (float(receive.min()) - 0.2, float(receive.max()) + WAIT_S)
    read_calibration(view.bag, cfg, calib, until_s=window[0])
    fw, fh = int(table["width"].iloc[0] or 0), int(table["height"].iloc[0] or 0)
    if fw <= 0 and calib.model is not None:  # extracted without detection: no sizes in the table
        fw, fh = calib.model.width, calib.model.height
    size = output_size(fw or 960, fh or 604, width)
    strip = StripChart(
        view.timeline, start_s=lo, end_s=hi, origin_s=view.start_s, width=size[0],
        height=STRIP_HEIGHT,
    )  # fmt: skip
    scale = size[0] / (fw or size[0])
    renderer = _Renderer(view, table, calib, size=size, scale=scale, strip=strip)
    with atomic_path(out) as tmp:
        tmp.write_bytes(b"")  # an unwritable place fails here, before the bag is read
        writer = Mp4Writer(tmp, width=size[0], height=size[1] + STRIP_HEIGHT, fps=fps)
        try:
            renderer.run(writer, window, progress)
        finally:
            writer.close()
    return RenderResult(
        path=out,
        frames=len(renderer.plan),
        width=size[0],
        height=size[1] + STRIP_HEIGHT,
        fps=fps,
        video_s=len(renderer.plan) / fps,
        seconds=time.perf_counter() - started,
        missing_frames=renderer.missing,
    )


def plan_frames(view: DriveView, table: pd.DataFrame) -> list[_Frame]:
    """The video's frames: each table row with its 3D matches, its replay step, its live
    tracks and the vehicle's pose."""
    t = table["t"].to_numpy(np.float64)
    receive = (table["t_receive"] if "t_receive" in table else table["t"]).to_numpy(np.float64)
    index = table["frame_index"].to_numpy(np.int64)
    speeds = speeds_at(view.timeline, t)
    tracks = track_rows_at(view.tracks, t)
    poses = poses_at(view.odometry, t)
    by_frame = matches_by_frame(view.pedestrians, view.camera)
    scan_t = view.pedestrians["t"].to_numpy(np.float64) if len(view.pedestrians) else t
    none = np.empty(0, dtype=np.intp)
    plan = []
    for i in range(len(table)):
        rows = by_frame.get(int(index[i]), none)
        scan = time_key(float(scan_t[rows[0]])) if len(rows) else None
        at = (float(t[i]), float(receive[i]), int(index[i]))
        plan.append(_Frame(*at, scan, rows, speeds[i], tracks=tracks[i], pose=poses[i]))
    return plan


class _Renderer:
    """One render: reads the span, and draws and encodes every planned frame in order."""

    def __init__(
        self,
        view: DriveView,
        table: pd.DataFrame,
        calib: ViewCalibration,
        *,
        size: tuple[int, int],
        scale: float,
        strip: StripChart,
    ) -> None:
        self.view, self.calib, self.size, self.scale, self.strip = view, calib, size, scale, strip
        self.full_width = round(size[0] / scale)
        self.plan = plan_frames(view, table)
        det = view.detections
        wanted = det[np.isin(det["frame_index"].to_numpy(), table["frame_index"].to_numpy())]
        self.boxes = boxes_by_frame(wanted)
        self.scans: dict[int, Objects | None] = {}
        self.wanted_scans = {f.scan for f in self.plan if f.scan is not None}
        self.missing = 0

    def run(
        self, writer: Mp4Writer, window: tuple[float, float], progress: Progress | None
    ) -> None:
        view, cfg = self.view, self.view.config
        pending: deque[_Frame] = deque(self.plan)
        with open_drive(view.bag, cfg, required=()) as drive:
            table = pd.DataFrame(
                {"t": [f.t for f in self.plan], "frame_index": [f.frame_index for f in self.plan]}
            )
            by_key = dict(zip(frame_keys(table, drive, view.camera), self.plan, strict=True))
            for key, record in span_records(drive, view.camera, *window):
                self.calib.add(record)
                frame = by_key.get(key) if key is not None else None
                if frame is not None and frame.image is None and isinstance(record, ImageRecord):
                    with contextlib.suppress(FrameDecodeError):
                        frame.image = decode_for(record, self.size, self.full_width)
                elif isinstance(record, PointCloudRecord):
                    self._scan(record)
                while pending and _ready(pending[0], self.scans, record.t_s):
                    self._emit(pending.popleft(), writer, progress)
                    _forget(self.scans, pending)
            while pending:
                self._emit(pending.popleft(), writer, progress)

    def _scan(self, record: PointCloudRecord) -> None:
        key = time_key(record_time(record))
        if key in self.wanted_scans and key not in self.scans:
            to_base = self.calib.lidar_to_base(record.frame_id)
            self.scans[key] = (
                None
                if to_base is None
                else cluster_objects(record.xyz(), to_base, self.view.config.fusion)
            )

    def _emit(self, frame: _Frame, writer: Mp4Writer, progress: Progress | None) -> None:
        image = frame.image
        if image is None:
            self.missing += 1
            image = np.zeros((self.size[1], self.size[0], 3), dtype=np.uint8)
        scene = self._scene(frame)
        draw_scene(image, scene, self.scale)
        speeds = frame.speeds
        if speeds is not None:  # the counts of what the frame shows
            n_3d = sum(m.sane for m in scene.matches)
            speeds = dataclasses.replace(speeds, n_2d=float(len(scene.boxes_xyxy)), n_3d=n_3d)
        writer.write(np.vstack([image, self.strip.frame(frame.t, speeds)]))
        frame.image = None
        if progress is not None:
            progress(writer.frames, len(self.plan))

    def _scene(self, frame: _Frame) -> FrameScene:
        boxes = self.boxes.get(frame.frame_index, np.empty((0, 4)))
        objects = self.scans.get(frame.scan) if frame.scan is not None else None
        ex = self.calib.extrinsics()
        base_to_camera = None if ex is None else ex.base_to_camera
        min_depth_m = self.view.config.fusion.min_depth_m
        matches, box_match = match_views(
            self.view.pedestrians.iloc[frame.matches],
            boxes,
            objects,
            camera=self.calib.model,
            base_to_camera=base_to_camera,
            min_depth_m=min_depth_m,
        )
        tracks = track_views(
            self.view.tracks.iloc[frame.tracks],
            frame.t,
            frame.pose,
            camera=self.calib.model,
            base_to_camera=base_to_camera,
            min_depth_m=min_depth_m,
        )
        return FrameScene(
            t_s=frame.t - self.view.start_s,
            boxes_xyxy=boxes,
            box_match=box_match,
            matches=matches,
            speeds=frame.speeds,
            tracks=tracks,
        )


def _ready(frame: _Frame, scans: dict[int, Objects | None], now_s: float) -> bool:
    if now_s > frame.t_receive + WAIT_S:
        return True
    return frame.image is not None and (frame.scan is None or frame.scan in scans)


def _forget(scans: dict[int, Objects | None], pending: deque[_Frame]) -> None:
    """Drop the scans no pending frame needs any more."""
    needed = {f.scan for f in pending}
    for key in [k for k in scans if k not in needed]:
        del scans[key]

"""What one rendered frame shows, computed from the tables and the bag (no drawing here).

A frame's person boxes are its rows of the detections table; its 3D matches are the
pedestrians rows fused with it (same `frame_index`), of the one scan nearest to it in
time (`matches_by_frame`, which `csc export` uses too). The matches' lidar points are
found again by running the fusion's camera-independent stage (`detect_objects`,
deterministic) on that scan: the rows' `cluster_id` names the
cluster, and in `points` mode only the cluster's points inside the box count, as in
extraction. Pixels are those of the original image.

A frame's pedestrian tracks are the confirmed rows of the tracks table's latest scan at or
before the frame's time, within `TRACK_HOLD_S` (`track_rows_at`). Each is moved on to the
frame's time along its velocity (the filter's constant-velocity model), taken from the
odometry frame into base_link with the vehicle's pose at the frame's time (the inverse of
`csc.track.to_odometry_frame`), and projected with the camera model the matches use: its
ground point (z = 0 in base_link) and the ground point `ARROW_S` ahead along its velocity
(`track_views`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.config import FusionConfig
from csc.fusion import CameraModel, MatchMode, detect_objects
from csc.fusion.camera import project_points
from csc.fusion.extrinsics import apply
from csc.fusion.scan import Objects
from csc.track.tracker import pose_at

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
TRACK_HOLD_S = 0.15  # a track scan stands for the frames until the next one (10 Hz)
ARROW_S = 1.0  # the velocity arrow: where the person walks in this time
POSE_COLUMNS = ("x", "y", "yaw")
Pose = tuple[float, float, float]  # the vehicle's x, y (m) and yaw (rad) in the odometry frame


@dataclass(frozen=True, slots=True)
class MatchView:
    """One 3D match as drawn: its box (px), its projected lidar points (px), its labels."""

    box_xyxy: F64
    uv: F64
    range_m: float
    zscore: float
    sane: bool


@dataclass(frozen=True, slots=True)
class TrackView:
    """One confirmed track as drawn: its id and speed (m/s), its ground point `uv` (px, in
    the image) and the ground point ARROW_S ahead along its velocity `ahead_uv` (px; NaN
    where that point is behind the camera); `measured`: detected at its latest scan."""

    track_id: int
    speed_mps: float
    uv: F64
    ahead_uv: F64
    measured: bool

    @property
    def has_arrow(self) -> bool:
        """Whether the velocity arrow can be drawn."""
        return bool(np.isfinite(self.ahead_uv).all())


@dataclass(frozen=True, slots=True)
class Speeds:
    """The timeline's step at one frame: the layers' speeds (km/h, NaN: undefined)."""

    driver_kph: float
    legal_kph: float
    context_kph: float
    proximity_kph: float
    final_kph: float
    binding: str
    road_type: str
    n_2d: float
    n_3d: int


@dataclass(frozen=True, slots=True)
class FrameScene:
    """One frame's overlay: every person box, which match each box is (-1: none)."""

    t_s: float  # since the drive's start
    boxes_xyxy: F64
    box_match: I64
    matches: tuple[MatchView, ...]
    speeds: Speeds | None
    tracks: tuple[TrackView, ...] = ()


def groups(table: pd.DataFrame, column: str) -> dict[float, pd.DataFrame]:
    """TABLE's rows by the value of COLUMN (row order kept within each group)."""
    if table.empty:
        return {}
    values = table[column].to_numpy(np.float64)
    order = np.argsort(values, kind="stable")
    keys, first = np.unique(values[order], return_index=True)
    bounds = [*first.tolist(), len(order)]
    return {
        float(k): table.iloc[order[bounds[j] : bounds[j + 1]]] for j, k in enumerate(keys.tolist())
    }


def box_array(rows: pd.DataFrame) -> F64:
    """The rows' boxes (x1, y1, x2, y2 px) as an (N, 4) array."""
    return np.asarray(rows[["x1", "y1", "x2", "y2"]].to_numpy(np.float64), dtype=np.float64)


def boxes_by_frame(detections: pd.DataFrame) -> dict[int, F64]:
    """Each frame's person boxes, in detection order (the order `box_id` counts)."""
    return {int(k): box_array(rows) for k, rows in groups(detections, "frame_index").items()}


def matches_by_frame(pedestrians: pd.DataFrame, camera: str) -> dict[int, npt.NDArray[np.intp]]:
    """Row positions in PEDESTRIANS of each frame's 3D matches (by `frame_index`, CAMERA's
    only): those of the one scan nearest in time to the frame (`frame_t`)."""
    if pedestrians.empty or "frame_index" not in pedestrians:
        return {}
    pos = np.arange(len(pedestrians))
    if "camera" in pedestrians:
        pos = pos[pedestrians["camera"].to_numpy(dtype=object) == camera]
    frame = pedestrians["frame_index"].to_numpy(np.int64)[pos]
    t = pedestrians["t"].to_numpy(np.float64)[pos]
    frame_t = pedestrians["frame_t"].to_numpy(np.float64)[pos] if "frame_t" in pedestrians else t
    order = np.lexsort((t, np.abs(t - frame_t), frame))  # by frame, the nearest scan first
    frame, t, pos = frame[order], t[order], pos[order]
    keys, first = np.unique(frame, return_index=True)
    bounds = [*first.tolist(), len(frame)]
    out = {}
    for j, key in enumerate(keys.tolist()):
        a, b = bounds[j], bounds[j + 1]
        rows = pos[a:b][t[a:b] == t[a]]
        out[int(key)] = np.sort(rows).astype(np.intp)
    return out


def cluster_objects(xyz_lidar: npt.ArrayLike, lidar_to_base: F64, config: FusionConfig) -> Objects:
    """The scan's clusters, as extraction found them."""
    xyz = np.asarray(xyz_lidar, dtype=np.float32).reshape(-1, 3)
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    return detect_objects(xyz, lidar_to_base=lidar_to_base, config=config)


def match_views(
    rows: pd.DataFrame,
    boxes: F64,
    objects: Objects | None,
    *,
    camera: CameraModel | None,
    base_to_camera: F64 | None,
    min_depth_m: float,
) -> tuple[tuple[MatchView, ...], I64]:
    """The matches of ROWS with their projected cluster points (none without a scan or a
    calibration), and for each of BOXES the index of its match (-1: none)."""
    box_match = np.full(len(boxes), -1, dtype=np.int64)
    views: list[MatchView] = []
    box_id = rows["box_id"].to_numpy(np.int64)
    cluster = rows["cluster_id"].to_numpy(np.int64)
    mode = rows["mode"].astype(str).to_numpy()
    rng, z = rows["range"].to_numpy(np.float64), rows["zscore"].to_numpy(np.float64)
    sane = rows["sane"].to_numpy(bool)
    for i in range(len(rows)):
        b = int(box_id[i])
        if not 0 <= b < len(boxes):
            continue
        box = boxes[b]
        uv = np.empty((0, 2))
        if objects is not None and camera is not None and base_to_camera is not None:
            pts = objects.points_base[objects.label == cluster[i]]
            proj = project_points(
                pts, camera=camera, to_camera=base_to_camera, min_depth_m=min_depth_m
            )
            uv = proj.uv
            if mode[i] == MatchMode.POINTS:
                x1, y1, x2, y2 = box
                u, v = uv[:, 0], uv[:, 1]
                uv = uv[(u >= x1) & (u <= x2) & (v >= y1) & (v <= y2)]
        box_match[b] = len(views)
        views.append(MatchView(box, uv, float(rng[i]), float(z[i]), bool(sane[i])))
    return tuple(views), box_match


def speeds_at(timeline: pd.DataFrame, t: npt.ArrayLike) -> list[Speeds | None]:
    """The timeline's latest step at or before each time T (None before the first step)."""
    times = np.atleast_1d(np.asarray(t, dtype=np.float64))
    steps = timeline["t"].to_numpy(np.float64)
    j = np.searchsorted(steps, times, side="right") - 1
    cols = {
        name: timeline[name].to_numpy()
        for name in (
            "driver_kph", "legal_kph", "context_kph", "proximity_kph", "final_kph",
            "n_2d", "n_3d",
        )
    }  # fmt: skip
    binding = timeline["binding"].astype(str).to_numpy()
    road = timeline["road_type"].astype(str).to_numpy()
    out: list[Speeds | None] = []
    for i in j:
        if i < 0:
            out.append(None)
            continue
        out.append(
            Speeds(
                driver_kph=float(cols["driver_kph"][i]),
                legal_kph=float(cols["legal_kph"][i]),
                context_kph=float(cols["context_kph"][i]),
                proximity_kph=float(cols["proximity_kph"][i]),
                final_kph=float(cols["final_kph"][i]),
                binding=str(binding[i]),
                road_type=str(road[i]),
                n_2d=float(cols["n_2d"][i]),
                n_3d=int(cols["n_3d"][i]),
            )
        )
    return out


def track_rows_at(
    tracks: pd.DataFrame, t: npt.ArrayLike, *, hold_s: float = TRACK_HOLD_S
) -> list[npt.NDArray[np.intp]]:
    """For each time T, the row positions in TRACKS (sorted by `t`) of the confirmed tracks
    of the latest scan at or before it, if that scan is at most HOLD_S old (else none)."""
    times = np.atleast_1d(np.asarray(t, dtype=np.float64))
    none = np.empty(0, dtype=np.intp)
    if tracks.empty:
        return [none] * times.size
    scan_t = tracks["t"].to_numpy(np.float64)
    keep = np.flatnonzero(tracks["confirmed"].to_numpy(bool))
    scans = np.unique(scan_t)
    j = np.searchsorted(scans, times, side="right") - 1
    live = (j >= 0) & (times - scans[np.maximum(j, 0)] <= hold_s)
    lo = np.searchsorted(scan_t[keep], scans, side="left")
    hi = np.searchsorted(scan_t[keep], scans, side="right")
    return [
        keep[lo[k] : hi[k]].astype(np.intp) if ok else none
        for k, ok in zip(j.tolist(), live.tolist(), strict=True)
    ]


def poses_at(odometry: pd.DataFrame, t: npt.ArrayLike) -> list[Pose | None]:
    """The vehicle's pose in the odometry frame at each time T (interpolated, as the
    tracker places the matches), None where it is undefined or the odometry has none."""
    times = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if not all(c in odometry for c in ("t", *POSE_COLUMNS)):
        return [None] * times.size
    x, y, yaw, ok = pose_at(odometry, times)
    return [(float(x[i]), float(y[i]), float(yaw[i])) if ok[i] else None for i in range(times.size)]


def to_vehicle_frame(xy_odom: F64, v_odom: F64, pose: Pose) -> tuple[F64, F64]:
    """Positions (N, 2, m) and velocities (N, 2, m/s) in the odometry frame as seen from
    base_link at POSE (x forward, y left): the inverse of `csc.track.to_odometry_frame`."""
    x, y, yaw = pose
    c, s = np.cos(yaw), np.sin(yaw)
    rot_t = np.array([[c, s], [-s, c]])  # odometry -> vehicle: R(yaw) transposed
    xy = (np.asarray(xy_odom, np.float64).reshape(-1, 2) - (x, y)) @ rot_t.T
    v = np.asarray(v_odom, np.float64).reshape(-1, 2) @ rot_t.T
    return np.asarray(xy, np.float64), np.asarray(v, np.float64)


def tracks_in_vehicle_frame(rows: pd.DataFrame, t_s: float, pose: Pose) -> tuple[F64, F64]:
    """The tracks of ROWS (odometry frame) moved on to T_S along their velocities, in
    base_link at POSE: positions (N, 2, m) and velocities (N, 2, m/s)."""
    dt = t_s - rows["t"].to_numpy(np.float64)
    v = rows[["vx_mps", "vy_mps"]].to_numpy(np.float64)
    xy = rows[["x", "y"]].to_numpy(np.float64) + v * dt[:, None]
    return to_vehicle_frame(xy, v, pose)


def track_views(
    rows: pd.DataFrame,
    t_s: float,
    pose: Pose | None,
    *,
    camera: CameraModel | None,
    base_to_camera: F64 | None,
    min_depth_m: float,
    arrow_s: float = ARROW_S,
) -> tuple[TrackView, ...]:
    """The confirmed tracks of ROWS (one scan's, odometry frame) at time T_S, with the
    vehicle at POSE: those whose ground point lies in the image (none without a pose or a
    calibration), in the rows' order."""
    if rows.empty or pose is None or camera is None or base_to_camera is None:
        return ()
    rows = rows[rows["confirmed"].to_numpy(bool)]
    xy_b, v_b = tracks_in_vehicle_frame(rows, t_s, pose)
    v = rows[["vx_mps", "vy_mps"]].to_numpy(np.float64)
    n = len(rows)
    ground = np.column_stack([xy_b, np.zeros(n)])
    ahead = np.column_stack([xy_b + v_b * arrow_s, np.zeros(n)])
    uv, ok = camera.project(apply(base_to_camera, ground), min_depth_m=min_depth_m)
    ok &= camera.in_image(uv)
    uv_ahead, _ = camera.project(apply(base_to_camera, ahead), min_depth_m=min_depth_m)
    ids = rows["track_id"].to_numpy(np.int64)
    speed = np.hypot(v[:, 0], v[:, 1])
    measured = rows["measured"].to_numpy(bool)
    return tuple(
        TrackView(int(ids[i]), float(speed[i]), uv[i].copy(), uv_ahead[i].copy(), bool(measured[i]))
        for i in np.flatnonzero(ok).tolist()
    )

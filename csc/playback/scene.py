"""What one rendered frame shows, computed from the tables and the bag (no drawing here).

A frame's person boxes are its rows of the detections table; its 3D matches are the
pedestrians rows fused with it (same `frame_index`), of the one scan nearest to it in
time (`matches_by_frame`, which `csc export` uses too). The matches' lidar points are
found again by running the fusion's camera-independent stage (`detect_objects`,
deterministic) on that scan: the rows' `cluster_id` names the
cluster, and in `points` mode only the cluster's points inside the box count, as in
extraction. Pixels are those of the original image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.config import FusionConfig
from csc.fusion import CameraModel, MatchMode, detect_objects
from csc.fusion.camera import project_points
from csc.fusion.scan import Objects

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


@dataclass(frozen=True, slots=True)
class MatchView:
    """One 3D match as drawn: its box (px), its projected lidar points (px), its labels."""

    box_xyxy: F64
    uv: F64
    range_m: float
    zscore: float
    sane: bool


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

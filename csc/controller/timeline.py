"""A drive's replay timeline: the three layers and the final speed at every time step.

Time steps are a uniform grid (`[controller] step_s`) over the odometry's span. At each
step:

* `driver_kph`: the odometry speed, interpolated;
* `n_2d`: the person count of the front camera's latest frame (held for at most 1.5
  frame periods, else undefined);
* `n_3d` and the proximity input: the 3D pedestrians of the latest lidar scan, held for
  at most `SCAN_HOLD_S`, in the vehicle frame (base_link, x forward, y left);
* the path's curvature from yaw rate / speed (no steering topic in the USyd bags),
  undefined below `[controller] curvature_min_speed_mps` (the path is then straight ahead);
* `road_type` and the zone's limit from the segments file (by GPS, or by time range).

`track_of` computes what depends on neither the context layer nor the scale (a `Track`);
`timeline` adds the context speed and, for every scale of a sweep, the proximity speed,
the only thing the lateral scaling factor changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.config import Config, ControllerConfig, PathConfig
from csc.controller.conflict import Car, People, judge, path_proximity_kph
from csc.controller.final import (
    BINDING_NAMES,
    binding_codes,
    limit_decrease,
    minimum_of_layers,
)
from csc.controller.legal import legal_kph
from csc.controller.path import along_path, curvature_from_yaw_rate
from csc.controller.proximity import SpeedLaw, proximity_kph
from csc.controller.roads import path_settings, scale_per_step
from csc.controller.route import DriveRoute, OnPath, Paths, future_paths, project
from csc.profile.samples import MAX_GAP_S
from csc.segments import Segments, label_rows
from csc.timejoin import join_by_time
from csc.track import empty_tracks, track_pedestrians
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]
SCAN_HOLD_S = 0.15  # a VLP-16 scan (10 Hz) stands for the steps until the next one
TIMELINE_COLUMNS = (
    "t",
    "scale",
    "road_type",
    "driver_kph",
    "legal_kph",
    "context_kph",
    "proximity_kph",
    "final_kph",
    "n_2d",
    "n_3d",
    "binding",
    "curvature",
    "paper_proximity_kph",
    "paper_final_kph",
    "path_proximity_kph",
    "path_final_kph",
)


@dataclass(frozen=True)
class DriveInputs:
    """What the replay needs of one extracted drive (its tables, already loaded)."""

    name: str
    odometry: pd.DataFrame  # t, speed_kph, yaw_rate; lat, lon where GPS exists
    frames: pd.DataFrame  # t, camera, n_persons
    pedestrians: pd.DataFrame  # t, x, y (vehicle frame), sanity-checked; may be empty
    # the lidar scans' times (scans with and without a match), None: unknown
    scan_times: F64 | None = None


@dataclass(frozen=True)
class Track:
    """A drive on the replay's step grid: everything but the context and proximity speeds.

    Per step: time `t` (s), `driver_kph`, the path's `curvature` (1/m, NaN when too slow),
    `road_type`, `legal_kph`, the front camera's count `n_2d` (NaN when no frame is
    recent) and the 3D count `n_3d`. Per pedestrian row used: its step `ped_step` and its
    place along the path `ped_s_m` and beside it `ped_d_m`.
    """

    t: F64
    driver_kph: F64
    curvature: F64
    road_type: npt.NDArray[np.str_]
    legal_kph: F64
    n_2d: F64
    n_3d: npt.NDArray[np.int64]
    ped_step: npt.NDArray[np.intp]
    ped_s_m: F64
    ped_d_m: F64
    tracks: pd.DataFrame  # csc.track's table: the 3D pedestrians tracked over scans
    paths: Paths  # each step's planned path (the drive's own route, else the arc)
    arc_m: F64  # the car's distance along its route at each step


def step_grid(odometry: pd.DataFrame, step_s: float) -> F64:
    """The replay's time steps (s): every STEP_S over the odometry's span (empty if < 2)."""
    t = odometry["t"].to_numpy(np.float64)
    t = t[np.isfinite(t)]
    if t.size < 2:
        return np.empty(0)
    return np.arange(t.min(), t.max() + 1e-9, step_s)


def latest_within(t_steps: F64, t_events: F64, hold_s: float) -> npt.NDArray[np.intp]:
    """For each step, the index of the latest event at or before it within HOLD_S, or -1."""
    if t_events.size == 0:
        return np.full(t_steps.shape, -1, dtype=np.intp)
    j = np.searchsorted(t_events, t_steps, side="right") - 1
    ok = (j >= 0) & (t_steps - t_events[np.clip(j, 0, None)] <= hold_s)
    return np.where(ok, j, -1).astype(np.intp)


def front_counts(frames: pd.DataFrame, camera: str, t_steps: F64) -> F64:
    """CAMERA's latest person count at each step, held 1.5 frame periods (else NaN)."""
    f = frames[frames["camera"] == camera] if "camera" in frames else frames
    f = f.sort_values("t")
    t_f = f["t"].to_numpy(np.float64)
    if t_f.size == 0:
        return np.full(t_steps.shape, np.nan)
    period = float(np.median(np.diff(t_f))) if t_f.size > 1 else 0.2
    j = latest_within(t_steps, t_f, 1.5 * period)
    counts = f["n_persons"].to_numpy(np.float64)
    return np.where(j >= 0, counts[np.clip(j, 0, None)], np.nan)


def pedestrians_per_step(
    pedestrians: pd.DataFrame, t_steps: F64
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(step, row) pairs: each step gets the pedestrian rows of its latest scan (in step
    order, a scan's rows in the table's order)."""
    if pedestrians.empty:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    t_rows = pedestrians["t"].to_numpy(np.float64)
    order = np.argsort(t_rows, kind="stable")
    scan_t, first, count = np.unique(t_rows[order], return_index=True, return_counts=True)
    j = latest_within(t_steps, scan_t, SCAN_HOLD_S)
    steps = np.flatnonzero(j >= 0)
    n = count[j[steps]]
    step_of_row = np.repeat(steps, n)
    starts = np.repeat(first[j[steps]], n)
    offsets = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    return step_of_row.astype(np.intp), order[starts + offsets].astype(np.intp)


def track_of(drive: DriveInputs, segments: Segments | None, config: Config, camera: str) -> Track:
    """DRIVE on the step grid, labelled by SEGMENTS (None: unlabelled); CAMERA counts."""
    cfg = config.controller
    odo = drive.odometry.sort_values("t")
    t = step_grid(odo, cfg.step_s)
    t_o = odo["t"].to_numpy(np.float64)
    driver = join_by_time(t, t_o, odo["speed_kph"].to_numpy(np.float64), max_gap_s=MAX_GAP_S)
    yaw = join_by_time(t, t_o, odo["yaw_rate"].to_numpy(np.float64), max_gap_s=MAX_GAP_S)
    curvature = curvature_from_yaw_rate(
        yaw, driver / MPS_TO_KPH, min_speed_mps=cfg.curvature_min_speed_mps
    )
    lat = _column(odo, "lat", t)
    lon = _column(odo, "lon", t)
    if segments is not None:
        labels = label_rows(segments, lon, lat, t, drive.name)
        road, zone_limit = labels.road_type, labels.speed_limit_kph
    else:
        road, zone_limit = np.full(t.shape, "").astype(str), np.full(t.shape, np.nan)
    n_2d = front_counts(drive.frames, camera, t)
    step, rows = pedestrians_per_step(drive.pedestrians, t)
    peds = drive.pedestrians
    x = peds["x"].to_numpy(np.float64)[rows] if rows.size else np.empty(0)
    y = peds["y"].to_numpy(np.float64)[rows] if rows.size else np.empty(0)
    s, d = along_path(x, y, curvature[step], cfg.half_width_m)
    if uses_path_layer(cfg):
        tracks = tracks_of(drive, odo, config)
        paths, arc = planned_paths(odo, t, curvature, config)
    else:  # the paper's layer alone: no tracks, no planned paths
        tracks, paths, arc = empty_tracks(), Paths.none(t.size), np.zeros(t.size)
    return Track(
        t=t,
        driver_kph=driver,
        curvature=curvature,
        road_type=road,
        legal_kph=legal_kph(zone_limit, cfg.default_limit_kph),
        n_2d=n_2d,
        n_3d=np.bincount(step, minlength=t.size).astype(np.int64),
        ped_step=step,
        ped_s_m=s,
        ped_d_m=d,
        tracks=tracks,
        paths=paths,
        arc_m=arc,
    )


POSE_COLUMNS = ("x", "y", "yaw")


def uses_path_layer(cfg: ControllerConfig) -> bool:
    """Whether a replay computes the path-aware layer (configured, or for comparison)."""
    return cfg.proximity == "path" or cfg.both_layers


def uses_paper_layer(cfg: ControllerConfig) -> bool:
    """Whether a replay computes the paper's layer (configured, or for comparison)."""
    return cfg.proximity == "paper" or cfg.both_layers


def tracks_of(drive: DriveInputs, odometry: pd.DataFrame, config: Config) -> pd.DataFrame:
    """DRIVE's 3D pedestrians tracked in the odometry frame (none without a pose: odometry
    from a TwistStamped topic has no x, y, yaw)."""
    posed = all(c in odometry for c in POSE_COLUMNS) and bool(
        np.isfinite(odometry["yaw"].to_numpy(np.float64)).any()
    )
    if not posed or drive.pedestrians.empty:
        return empty_tracks()
    return track_pedestrians(
        drive.pedestrians, odometry, config.tracking, scan_times_s=drive.scan_times
    )


def planned_paths(
    odometry: pd.DataFrame, t: F64, curvature: F64, config: Config
) -> tuple[Paths, F64]:
    """Each step's planned path on the drive's route, and the car's arc position on it."""
    t_o = odometry["t"].to_numpy(np.float64)
    nan = np.full(t_o.shape, np.nan)
    x_o, y_o, yaw_o = (
        odometry[c].to_numpy(np.float64) if c in odometry else nan for c in POSE_COLUMNS
    )
    route = DriveRoute.of(t_o, x_o, y_o, max_gap_s=MAX_GAP_S)
    ok = np.isfinite(yaw_o)
    yaw_u = yaw_o.copy()
    yaw_u[ok] = np.unwrap(yaw_o[ok])
    x, y, yaw = (join_by_time(t, t_o, v, max_gap_s=MAX_GAP_S) for v in (x_o, y_o, yaw_u))
    posed = np.isfinite(x) & np.isfinite(y) & np.isfinite(yaw)
    x, y, yaw = np.where(posed, x, 0.0), np.where(posed, y, 0.0), np.where(posed, yaw, 0.0)
    paths = future_paths(
        route,
        np.where(posed, t, np.nan),
        pose_x=x,
        pose_y=y,
        pose_yaw=yaw,
        curvature=curvature,
        lookahead_m=config.path.lookahead_m,
        step_m=config.path.sample_m,
    )
    arc = np.interp(t, route.t, route.arc_m) if route.has_poses else np.zeros(t.shape)
    return paths, arc


@dataclass(frozen=True)
class Placed:
    """A tracks table's rows on each step's planned path: each step's (step, row) pairs and
    their places on its path. It depends on neither the car's speed nor any setting of the
    layer, so a sweep computes it once."""

    tracks: pd.DataFrame
    step: npt.NDArray[np.intp]
    rows: npt.NDArray[np.intp]
    on: OnPath

    @classmethod
    def of(cls, track: Track, tracks: pd.DataFrame) -> Placed:
        """TRACKS (csc.track's table, or the truth as one) on TRACK's planned paths."""
        step, rows = pedestrians_per_step(tracks, track.t)
        carried = People.of_rows(tracks, track.t, step, rows, min_age_s=0.0)  # to step times
        return cls(tracks, step, rows, project(track.paths, step, carried.x, carried.y))

    def people(self, t: F64, min_age_s: float) -> People:
        """The placed rows as the conflict test's people."""
        return People.of_rows(self.tracks, t, self.step, self.rows, min_age_s=min_age_s)


def path_layer_kph(
    track: Track, judged_kph: F64, config: Config, placed: Placed | None = None
) -> F64:
    """The path-aware proximity speed at every step (NaN: nobody slows the car), with the
    car's times along the path from JUDGED_KPH (the speed the other layers allow; NaN: the
    default limit).

    A road type with margins of its own (`[roads.<type>]`) is judged with them on its steps.
    PLACED is the track's own tracks already on the paths (None: placed here).
    """
    placed = placed if placed is not None else Placed.of(track, track.tracks)
    out = np.full(track.t.size, np.nan)
    for path, on in path_settings(track.road_type, config.path, config.roads):
        if on.any():
            out[on] = _path_layer_with(track, judged_kph, config, path, placed)[on]
    return out


def _path_layer_with(
    track: Track, judged_kph: F64, config: Config, path: PathConfig, placed: Placed
) -> F64:
    cfg = config.controller
    people = placed.people(track.t, path.min_track_age_s)
    car = Car(
        step_s=cfg.step_s,
        speed_mps=np.nan_to_num(judged_kph, nan=cfg.default_limit_kph) / MPS_TO_KPH,
        arc_m=track.arc_m,
        half_width_m=cfg.half_width_m,
        front_offset_m=cfg.front_offset_m,
        rear_offset_m=path.rear_offset_m,
    )
    law = SpeedLaw.of(cfg)
    judged = judge(people, track.paths, car, law, path, max_range_m=cfg.max_range_m, on=placed.on)
    return path_proximity_kph(judged, track.t.size)


def final_kph(track: Track, context_kph: F64, proximity: F64, cfg: ControllerConfig) -> F64:
    """The final speed: the lowest of the legal, context and PROXIMITY speeds, its falls
    bounded by `[controller] max_decel_mps2` and `max_jerk_mps3`."""
    lowest = minimum_of_layers(track.legal_kph, context_kph, proximity)
    return limit_decrease(lowest, cfg.step_s, cfg.max_decel_mps2, cfg.max_jerk_mps3)


def paper_layer(
    track: Track, context_kph: F64, scale: float | F64, config: Config
) -> tuple[F64, F64]:
    """The paper's proximity speed at every step and the final speed it gives, at k = SCALE
    (one k, or one per step)."""
    cfg = config.controller
    k = np.asarray(scale, dtype=np.float64)
    p = proximity_kph(
        track.ped_step,
        track.ped_s_m,
        track.ped_d_m,
        n_steps=track.t.size,
        scale=k[track.ped_step] if k.ndim else k,
        law=SpeedLaw.of(cfg),
        max_range_m=cfg.max_range_m,
    )
    prox = drop_short_runs(p, cfg.min_detection_steps)
    return prox, final_kph(track, context_kph, prox, cfg)


def path_layer(
    track: Track, context_kph: F64, config: Config, placed: Placed | None = None
) -> tuple[F64, F64]:
    """The path-aware proximity speed at every step and the final speed it gives (PLACED:
    the track's tracks already on its paths)."""
    cfg = config.controller
    judged_kph = minimum_of_layers(track.legal_kph, context_kph)
    prox = path_layer_kph(track, judged_kph, config, placed)
    prox = drop_short_runs(prox, cfg.min_detection_steps)
    return prox, final_kph(track, context_kph, prox, cfg)


def drop_short_runs(values: F64, min_steps: int) -> F64:
    """VALUES with defined runs shorter than MIN_STEPS set undefined (momentary detections)."""
    if min_steps <= 1:
        return values
    defined = np.isfinite(values).astype(np.int8)
    edges = np.diff(np.concatenate(([0], defined, [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    out = values.copy()
    for a, b in zip(starts, ends, strict=True):  # one iteration per run, not per step
        if b - a < min_steps:
            out[a:b] = np.nan
    return out


def timeline(
    track: Track, context_kph: F64, scales: Sequence[float], config: Config
) -> pd.DataFrame:
    """One row per time step per scale (scales outermost), built in one piece.

    CONTEXT_KPH is the context layer's speed at each step of TRACK (NaN: none).
    """
    cfg = config.controller
    n, m = track.t.size, len(scales)
    path_prox = path_final = np.full(n, np.nan)
    if uses_path_layer(cfg):
        path_prox, path_final = path_layer(track, context_kph, config)
    paper_prox = np.full((m, n), np.nan)
    paper_final = np.full((m, n), np.nan)
    for i, scale in enumerate(scales if uses_paper_layer(cfg) else ()):  # arrays over steps
        k = scale_per_step(track.road_type, scale, config.roads)
        paper_prox[i], paper_final[i] = paper_layer(track, context_kph, k, config)
    if cfg.proximity == "path":
        prox, final = np.tile(path_prox, (m, 1)), np.tile(path_final, (m, 1))
    else:
        prox, final = paper_prox, paper_final
    binding = np.vstack([binding_codes(track.legal_kph, context_kph, p) for p in prox])
    road = pd.Categorical(track.road_type)
    return pd.DataFrame(
        {
            "t": np.tile(track.t, m),
            "scale": np.repeat(np.asarray(scales, dtype=np.float64), n),
            "road_type": pd.Categorical.from_codes(np.tile(road.codes, m), road.categories),
            "driver_kph": np.tile(track.driver_kph, m),
            "legal_kph": np.tile(track.legal_kph, m),
            "context_kph": np.tile(context_kph, m),
            "proximity_kph": prox.ravel(),
            "final_kph": final.ravel(),
            "n_2d": np.tile(track.n_2d, m),
            "n_3d": np.tile(track.n_3d, m),
            "binding": pd.Categorical.from_codes(binding.ravel(), pd.Index(BINDING_NAMES)),
            "curvature": np.tile(track.curvature, m),
            "paper_proximity_kph": paper_prox.ravel(),
            "paper_final_kph": paper_final.ravel(),
            "path_proximity_kph": np.tile(path_prox, m),
            "path_final_kph": np.tile(path_final, m),
        },
        columns=list(TIMELINE_COLUMNS),
    )


def _column(table: pd.DataFrame, name: str, t: F64) -> F64:
    if name not in table:
        return np.full(t.shape, np.nan)
    t_table = table["t"].to_numpy(np.float64)
    return join_by_time(t, t_table, table[name].to_numpy(np.float64), max_gap_s=MAX_GAP_S)

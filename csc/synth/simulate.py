"""`synthesize`: drive the campus loop and write the bag, the video and the ground truth.

The simulation steps at the odometry rate (50 Hz). Every fifth step (10 Hz) the people
move, the lidar sweeps, the camera takes a frame and the GPS reports; the driver sees
the count of people the frame shows. Messages are written as they are made (a short
heap puts them in bag-time order), so memory does not grow with the drive's length.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from csc.bags.image import CompressedPayload
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    TransformRecord,
)
from csc.bags.writer import STORAGES, BagWriter, H264Writer, bag_path
from csc.errors import CscError
from csc.synth.camera import Camera
from csc.synth.driver import Driver, DriverParams, feature_limit_mps, person_limit_mps, table_kph
from csc.synth.geo import ORIGIN_ALT_M, to_lat_lon
from csc.synth.lidar import MAX_RANGE_M, Lidar
from csc.synth.pedestrians import Crowd
from csc.synth.raycast import near
from csc.synth.rig import BASE_FRAME, Rig, default_rig
from csc.synth.sprites import load_sprites
from csc.synth.truth import TruthWriter, write_segments
from csc.synth.world import build_world, campus_route
from csc.units import MPS_TO_KPH

log = logging.getLogger(__name__)

LAYOUTS = ("usyd", "topics")
T0_S = 1_526_531_517.0  # 2018-05-17 04:31:57 UTC: 14:31:57 in Sydney, a USyd dataset week
ODOM_HZ = 50
CAMERA_BOOT_S = 5123.25  # the camera clock counts from its boot, as on the car
TOPIC_ODOM = "/zio/odometry/rear"
TOPIC_GPS = "/ublox_gps/fix"
TOPIC_LIDAR = "/velodyne/front/points"
TOPIC_TF = "/tf_static"
CAMERA = "A0"
TOPIC_INFO = f"/gmsl/{CAMERA}/camera_info"
TOPIC_FRAME_INFO = f"/gmsl/{CAMERA}/frame_info"
TOPIC_IMAGE = f"/gmsl/{CAMERA}/image_color/compressed"
# bag receive latencies after the measurement (seconds)
LATENCY_S = {"odom": 0.001, "gps": 0.004, "lidar": 0.105, "camera": 0.030, "info": 0.031}


class SynthError(CscError):
    """Bad options for `csc synth`, or an output that already exists."""


@dataclass(frozen=True)
class SynthParams:
    """What a synthetic drive looks like beyond the command's options."""

    camera_hz: float = 10.0  # must divide 50
    width: int = 960  # half the USyd camera's 1920 × 1208
    height: int = 604
    reduce: int = 4  # walls and poles are ray cast at 1/reduce of the resolution
    jpeg_quality: int = 85
    start_m: float = 0.0  # where on the loop the drive starts (0: start of Physics Road)
    density_scale: float = 1.0
    gps_noise_m: float = 0.4
    speed_noise_mps: float = 0.02
    stem: str | None = None  # default: the USyd name of T0, "2018-05-17-14-31-57_Dataset_year"
    driver: DriverParams = field(default_factory=DriverParams)


@dataclass(frozen=True, slots=True)
class Caps:
    """What caps the driver's command at one frame (inf: no cap; person_id -1: nobody)."""

    person_id: int
    gap_m: float  # path distance from base_link to the nearest person in the corridor
    person_mps: float  # the speed the braking distance to that person allows
    feature_mps: float  # ... that the turns and bumps ahead allow


@dataclass(frozen=True)
class SynthResult:
    """What `synthesize` wrote."""

    bag: Path
    video: Path | None
    truth_frames: Path
    truth_persons: Path
    truth_scans: Path
    segments: Path
    layout: str
    storage: str
    duration_s: float
    n_frames: int
    n_scans: int
    seconds: float  # wall time it took


def _check(minutes: float, layout: str, storage: str, params: SynthParams) -> None:
    if not (minutes > 0 and math.isfinite(minutes)):
        raise SynthError(f"--minutes {minutes} must be a positive number")
    if layout not in LAYOUTS:
        raise SynthError(f"--layout {layout!r} must be one of {', '.join(LAYOUTS)}")
    if storage not in STORAGES:
        raise SynthError(f"--storage {storage!r} must be one of {', '.join(STORAGES)}")
    ratio = ODOM_HZ / params.camera_hz
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise SynthError(f"camera_hz {params.camera_hz} must divide {ODOM_HZ}")


def default_stem() -> str:
    """A USyd-style bag stem for the fixed start time `T0_S`, in Sydney time (UTC+10).

    `2018-05-17-14-31-57_Dataset_year`: the same for every drive.
    """
    return time.strftime("%Y-%m-%d-%H-%M-%S", time.gmtime(T0_S + 10 * 3600)) + "_Dataset_year"


def _static_transforms(rig: Rig) -> list[TransformRecord]:
    return [
        TransformRecord(
            T0_S,
            T0_S,
            TOPIC_TF,
            BASE_FRAME,
            ext.child,
            np.asarray(ext.translation_m),
            ext.quaternion_xyzw(),
        )
        for ext in (rig.lidar, rig.front)
    ]


def _camera_info(rig: Rig, t_s: float) -> CameraInfoRecord:
    cam = rig.camera
    k = cam.k_matrix()
    return CameraInfoRecord(
        t_s + LATENCY_S["info"],
        t_s,
        TOPIC_INFO,
        CAMERA,
        rig.front.child,
        cam.width,
        cam.height,
        "equidistant",
        np.asarray(cam.d, dtype=np.float64),
        k,
        np.eye(3),
        np.hstack([k, np.zeros((3, 1))]),
    )


class _Ordered:
    """Writes messages in bag-time order; holds only the last fraction of a second."""

    def __init__(self, write: Callable[[Any], None], horizon_s: float = 0.25) -> None:
        self.write, self.horizon_s = write, horizon_s
        self.heap: list[tuple[float, int, Any]] = []
        self.count = itertools.count()

    def push(self, t_s: float, item: Any) -> None:
        heapq.heappush(self.heap, (t_s, next(self.count), item))

    def release(self, now_s: float) -> None:
        while self.heap and self.heap[0][0] < now_s - self.horizon_s:
            self.write(heapq.heappop(self.heap)[2])

    def drain(self) -> None:
        while self.heap:
            self.write(heapq.heappop(self.heap)[2])


def synthesize(
    out_dir: Path,
    *,
    minutes: float = 5.0,
    seed: int = 0,
    layout: str = "usyd",
    storage: str = "ros1",
    params: SynthParams | None = None,
    progress: Callable[[float], None] | None = None,
) -> SynthResult:
    """Write one synthetic drive of `minutes` into `out_dir`; deterministic for `seed`.

    `progress`, if given, is called with the share of the drive done (0..1) now and then.
    """
    params = params or SynthParams()
    _check(minutes, layout, storage, params)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = out_dir / (params.stem or default_stem())
    bag = bag_path(stem, storage)
    video = stem.with_name(f"{stem.name}-{CAMERA}.h264") if layout == "usyd" else None
    truth = [
        stem.with_name(stem.name + s)
        for s in (".truth.frames.parquet", ".truth.persons.parquet", ".truth.scans.parquet")
    ]
    segments = stem.with_name(stem.name + ".segments.geojson")
    outputs = [p for p in (bag, video, *truth, segments) if p is not None]
    for path in outputs:
        if path.exists():
            raise SynthError(f"{path} already exists; remove it or choose another OUT_DIR")
    started = time.perf_counter()
    try:
        n_frames, n_scans = _run(
            bag=bag,
            video=video,
            stem=stem,
            segments=segments,
            minutes=minutes,
            seed=seed,
            layout=layout,
            storage=storage,
            params=params,
            progress=progress,
        )
    except BaseException:
        for path in outputs:
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            elif path.exists():
                path.unlink()
        raise
    return SynthResult(
        bag=bag,
        video=video,
        truth_frames=truth[0],
        truth_persons=truth[1],
        truth_scans=truth[2],
        segments=segments,
        layout=layout,
        storage=storage,
        duration_s=minutes * 60,
        n_frames=n_frames,
        n_scans=n_scans,
        seconds=time.perf_counter() - started,
    )


def _run(
    *,
    bag: Path,
    video: Path | None,
    stem: Path,
    segments: Path,
    minutes: float,
    seed: int,
    layout: str,
    storage: str,
    params: SynthParams,
    progress: Callable[[float], None] | None,
) -> tuple[int, int]:
    route = campus_route()
    world = build_world(route)
    write_segments(segments, route)
    rig = default_rig(params.width, params.height)
    camera = Camera(rig, world, reduce=params.reduce)
    lidar = Lidar(rig)
    sprites = load_sprites()
    rng = np.random.default_rng([seed, 0])
    crowd = Crowd(route, seed=seed, start_s_m=params.start_m, density_scale=params.density_scale)
    s_m = params.start_m
    start_road = route.stretch_at(s_m).road_type
    v0 = min(
        table_kph(start_road, 0) / MPS_TO_KPH, feature_limit_mps(route, s_m, 0.0, params.driver)
    )
    driver = Driver(params.driver, np.random.default_rng([seed, 3]), v0)
    dt = 1.0 / ODOM_HZ
    n_steps = round(minutes * 60 * ODOM_HZ)
    per_frame = round(ODOM_HZ / params.camera_hz)
    gps_bias = np.zeros(2)
    n_visible, limit_mps = 0, math.inf
    frame_k = scan_k = 0
    state = driver.step(0.0, road=start_road, n_visible=0)
    with BagWriter(bag, storage=storage) as writer, TruthWriter(stem) as truth:
        h264 = (
            H264Writer(video, width=params.width, height=params.height, fps=params.camera_hz)
            if video
            else None
        )
        try:

            def emit(item: Any) -> None:
                if isinstance(item, tuple):  # frame_info
                    writer.write_frame_info(TOPIC_FRAME_INFO, **item[1])
                else:
                    writer.write(item)

            queue = _Ordered(emit)
            writer.write_tf_static(TOPIC_TF, _static_transforms(rig), t_s=T0_S)
            for step in range(n_steps):
                t = T0_S + 0.01 + step * dt
                x, y, yaw = (float(v) for v in route.pose(s_m))
                pose = (x, y, yaw)
                road = route.stretch_at(s_m).road_type
                if step % per_frame == 0:
                    crowd.step(
                        per_frame * dt if step else 0.0, s_car_m=s_m, speed_mps=state.speed_mps
                    )
                    people = crowd.people()
                    origin = np.array([x, y, 0.0], dtype=np.float32)
                    walls, poles = near(origin, world.walls, world.poles, MAX_RANGE_M + 10)
                    pole_kind = world.pole_kind[
                        np.hypot(world.poles.x - x, world.poles.y - y) < MAX_RANGE_M + 10
                    ]
                    image, drawn = camera.render(
                        pose,
                        walls=walls,
                        poles=poles,
                        pole_kind=pole_kind,
                        people=people,
                        sprites=sprites,
                    )
                    n_visible = params.driver.counted(r.range_m for r in drawn)
                    scan = lidar.scan(
                        world=world,
                        walls=walls,
                        poles=poles,
                        pole_kind=pole_kind,
                        people=people.cylinders(),
                        pose=pose,
                        rng=rng,
                    )
                    gap_id, gap = crowd.nearest_ahead(s_m, params.driver.corridor_half_width_m)
                    caps = Caps(
                        gap_id,
                        gap,
                        person_limit_mps(gap, params.driver),
                        feature_limit_mps(route, s_m, state.speed_mps, params.driver),
                    )
                    limit_mps = min(caps.person_mps, caps.feature_mps)
                    state = driver.step(dt, road=road, n_visible=n_visible, limit_mps=limit_mps)
                    lat, lon = to_lat_lon(x, y)
                    _frame_out(
                        queue=queue,
                        h264=h264,
                        truth=truth,
                        image=image,
                        drawn=drawn,
                        people=people,
                        t=t,
                        k=frame_k,
                        layout=layout,
                        params=params,
                        rig=rig,
                        route=route,
                        s_m=s_m,
                        pose=pose,
                        state=state,
                        caps=caps,
                        lat=float(lat),
                        lon=float(lon),
                    )
                    _scan_out(
                        queue=queue,
                        truth=truth,
                        scan=scan,
                        people=people,
                        t=t,
                        k=scan_k,
                        x=x,
                        y=y,
                        yaw=yaw,
                        rig=rig,
                    )
                    if frame_k % int(params.camera_hz) == 0:
                        queue.push(t + LATENCY_S["info"], _camera_info(rig, t))
                    gps_bias = _gps_out(
                        queue=queue, rng=rng, t=t, x=x, y=y, bias=gps_bias, params=params
                    )
                    frame_k += 1
                    scan_k += 1
                else:
                    state = driver.step(dt, road=road, n_visible=n_visible, limit_mps=limit_mps)
                yaw_rate = state.speed_mps * route.curvature(s_m)
                queue.push(
                    t + LATENCY_S["odom"],
                    _odometry(
                        t=t,
                        pose=pose,
                        speed_mps=state.speed_mps,
                        yaw_rate=yaw_rate,
                        rng=rng,
                        params=params,
                    ),
                )
                s_m += state.speed_mps * dt
                queue.release(t)
                if progress is not None and step % ODOM_HZ == 0:
                    progress(step / n_steps)
            queue.drain()
        finally:
            if h264 is not None:
                h264.close()
    if progress is not None:
        progress(1.0)
    return frame_k, scan_k


def _odometry(
    *,
    t: float,
    pose: tuple[float, float, float],
    speed_mps: float,
    yaw_rate: float,
    rng: np.random.Generator,
    params: SynthParams,
) -> OdometryRecord:
    x, y, yaw = pose
    noise = rng.normal(0.0, 1.0, 2)
    return OdometryRecord(
        t + LATENCY_S["odom"],
        t,
        TOPIC_ODOM,
        "odom",
        BASE_FRAME,
        np.array([x, y, 0.0]),
        np.array([0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]),
        np.array([speed_mps + params.speed_noise_mps * noise[0] * (speed_mps > 0), 0.0, 0.0]),
        np.array([0.0, 0.0, yaw_rate + 0.002 * noise[1]]),
    )


def _gps_out(
    *,
    queue: _Ordered,
    rng: np.random.Generator,
    t: float,
    x: float,
    y: float,
    bias: np.ndarray,
    params: SynthParams,
) -> np.ndarray:
    """A NavSatFix with a slowly wandering bias plus white noise (metres)."""
    bias = 0.995 * bias + rng.normal(0.0, 0.1, 2)
    noise = bias + rng.normal(0.0, params.gps_noise_m, 2)
    lat, lon = to_lat_lon(x + noise[0], y + noise[1])
    sigma2 = 1.5**2
    queue.push(
        t + LATENCY_S["gps"],
        GpsRecord(
            t + LATENCY_S["gps"],
            t,
            TOPIC_GPS,
            "gps",
            float(lat),
            float(lon),
            ORIGIN_ALT_M + float(rng.normal(0.0, 0.5)),
            0,
            np.diag([sigma2, sigma2, 4 * sigma2]).reshape(-1),
        ),
    )
    return bias


def _frame_out(
    *,
    queue: _Ordered,
    h264: H264Writer | None,
    truth: TruthWriter,
    image: np.ndarray,
    drawn: list[Any],
    people: Any,
    t: float,
    k: int,
    layout: str,
    params: SynthParams,
    rig: Rig,
    route: Any,
    s_m: float,
    pose: tuple[float, float, float],
    state: Any,
    caps: Caps,
    lat: float,
    lon: float,
) -> None:
    t_rx = t + LATENCY_S["camera"]
    if h264 is not None:
        h264.write(image)
        info = {
            "t_s": t_rx,
            "stamp_s": t,
            "frame_id": rig.front.child,
            "camera_timestamp_us": round((t - T0_S + CAMERA_BOOT_S) * 1e6),
            "frame_counter": k,
            "global_counter": k,
        }
        queue.push(t_rx, ("frame_info", info))
    else:
        ok, jpg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, params.jpeg_quality])
        if not ok:
            raise SynthError("OpenCV could not encode a camera frame as JPEG")
        queue.push(
            t_rx,
            ImageRecord(
                t_rx,
                t,
                TOPIC_IMAGE,
                CAMERA,
                rig.front.child,
                k,
                CompressedPayload(
                    "bgr8; jpeg compressed bgr8", np.asarray(jpg, dtype=np.uint8).reshape(-1)
                ),
            ),
        )
    x, y, yaw = pose
    truth.frames.add(
        t=t,
        frame_index=k,
        n_visible=len(drawn),
        n_counted=state.n_counted,
        road_type=str(route.road_type_at(s_m)),
        stretch_road_type=str(route.stretch_at(s_m).road_type),
        target_kph=state.target_kph,
        command_kph=state.command_kph,
        speed_kph=state.speed_mps * MPS_TO_KPH,
        s_m=s_m,
        x_m=x,
        y_m=y,
        yaw=yaw,
        lat=lat,
        lon=lon,
        gap_person_id=caps.person_id,
        gap_m=caps.gap_m,
        person_limit_kph=caps.person_mps * MPS_TO_KPH,
        feature_limit_kph=caps.feature_mps * MPS_TO_KPH,
    )
    for p in drawn:
        x1, y1, x2, y2 = p.box
        cx, cy, cz = p.center_base_m
        truth.persons.add(
            t=t,
            frame_index=k,
            person_id=int(people.person_id[p.index]),
            x1=x1,
            y1=y1,
            x2=x2,
            y2=y2,
            x=cx,
            y=cy,
            z=cz,
            range_m=p.range_m,
            height_m=float(people.height_m[p.index]),
            radius_m=float(people.radius_m[p.index]),
            hidden=p.hidden,
        )


def _scan_out(
    *,
    queue: _Ordered,
    truth: TruthWriter,
    scan: Any,
    people: Any,
    t: float,
    k: int,
    x: float,
    y: float,
    yaw: float,
    rig: Rig,
) -> None:
    t_rx = t + LATENCY_S["lidar"]
    queue.push(t_rx, PointCloudRecord(t_rx, t, TOPIC_LIDAR, rig.lidar.child, scan.points))
    if not len(people):
        return
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = people.x_m - x, people.y_m - y
    bx, by = c * dx + s * dy, -s * dx + c * dy
    lx, ly = rig.lidar_origin_m[:2]
    rng_m = np.hypot(bx, by)
    sel = np.hypot(bx - lx, by - ly) <= MAX_RANGE_M
    n = int(sel.sum())
    truth.scans.extend(
        {
            "t": np.full(n, t),
            "scan_index": np.full(n, k),
            "person_id": people.person_id[sel],
            "x": bx[sel],
            "y": by[sel],
            "z": people.height_m[sel] / 2,
            "range_m": rng_m[sel],
            "n_points": scan.hits_per_person[sel],
        }
    )

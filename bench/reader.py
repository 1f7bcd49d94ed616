"""Benchmark of csc's bag reader against a bare rosbags pass (`make bench`, issue "bag readers").

What it measures, and why:

* Throughput. csc's one pass (`open_drive(path, Config()).records()`: rosbags reads and
  deserialises each message, csc converts it into a numpy record, images stay encoded) is
  timed against the least any rosbags-based reader has to do on the same bag: iterate
  `AnyReader.messages()` over the same topics and `deserialize()` each message. The ratio
  of their throughputs, csc / bare, is the cost of csc's layer on top of rosbags; the
  target is >= 0.7. Both run with the page cache warm (one untimed warm-up read each),
  interleaved, best of `--runs`.
* ROS1-profile MCAP (issue 20). The ROS1 bag converted as `mcap convert --compression
  lz4` does it (profile `ros1`, `ros1msg` schemas, the bag's message bytes, lz4 chunks
  of 8 MiB; written here with Foxglove's `mcap` library) is read by csc's own MCAP
  reader: its one pass is timed against csc's pass over the ROS1 bag itself, the same
  content; the target is >= 0.8 of the bag's throughput (seconds for the bag / for the
  MCAP).
* Recovery scans. Each storage's file is read as csc reads one cut short or never
  indexed, and timed against csc's indexed read of the same file; the target is >= 0.8
  of the indexed read's throughput. The ROS1 bag through a `.bag.active` link to it (csc
  scans its records linearly); an MCAP (the ROS2 twin's, and the `mcap convert` output)
  cut at its data-end record, as a recorder killed mid-drive leaves it (no summary or
  footer: csc scans its records); the sqlite3 twin's `.db3` with the start of one more
  page after it, a file whose last page is cut in the middle (csc reads every page of
  the database itself, csc.bags.sqlite_pages, where the whole file is read by sqlite).
  Both passes read the same messages (checked), of the USyd drive and of the 10-minute
  odometry + GPS drive, where the scans' work per message shows.
* Peak memory. csc's pass runs in a fresh process on a bag and on one of half its
  duration: a streaming reader's peak RSS must not grow with the bag's length. The bare
  pass's peak is printed for reference.

The bags are synthetic USyd-like drives: the default config's topics at the car's rates
(odometry 50 Hz, GPS 10 Hz, a VLP-16 PointCloud2 of 28,800 points at 10 Hz, a 1920x1208
JPEG camera at 10 Hz, its equidistant CameraInfo at 1 Hz, tf_static once), written with
csc's BagWriter into `.bench/` and reused by later runs while their size still matches.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.interfaces import ConnectionExtRosbag1
from rosbags.rosbag1 import Reader as Ros1Reader
from rosbags.typesys import Stores, get_typestore

from csc.bags import open_drive
from csc.bags.image import CompressedPayload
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
from csc.bags.recovery import Recovery
from csc.bags.writer import BagWriter, bag_path
from csc.config import Config

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / ".bench"
SYNTH_VERSION = 1  # bump when the synthetic drive changes, so cached bags are rewritten
TARGET_RATIO = 0.7
TARGET_ROS1_MCAP = 0.8  # ROS1-profile MCAP throughput / the same drive's ROS1 bag's
TARGET_RECOVERY = 0.8  # recovery scan / indexed read, same bag
MCAP_CHUNK_BYTES = 8 << 20  # `mcap convert`'s default chunk size
RECOVERY_CACHE = CACHE / "recovery"  # the cut copies the recovery scans read, while timed
MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_FOOTER = struct.Struct("<BQQQI")  # opcode, length, summary start, summary offsets, crc
MCAP_OP_FOOTER, MCAP_OP_DATA_END = 0x02, b"\x0f"
MCAP_DATA_END_BYTES = 13  # opcode, length, crc
PARTIAL_PAGE_BYTES = 1000  # the start of a last page cut in the middle
MB = 1e6

# -- the synthetic drive ----------------------------------------------------------------
TOPICS = Config().topics
CAMERA_NS = TOPICS.cameras[0].rstrip("/")
CAMERA = CAMERA_NS.rsplit("/", 1)[-1]
INFO_TOPIC = f"{CAMERA_NS}/camera_info"
IMAGE_TOPIC = f"{CAMERA_NS}/image_color/compressed"

T0_S = 1_527_811_200.0  # 2018-06-01, when the USyd dataset was being recorded
ODOM_HZ, GPS_HZ, LIDAR_HZ, IMAGE_HZ, INFO_HZ = 50, 10, 10, 10, 1
IMAGE_W, IMAGE_H = 1920, 1208
RINGS, AZIMUTHS = 16, 1800  # VLP-16 at 10 Hz: 0.2 degree azimuth steps
N_CLOUDS = 8  # distinct clouds, cycled
SPEED_MPS, TURN_RADIUS_M = 5.0, 40.0
CLOUD_DTYPE = VELODYNE_POINT_DTYPE
SMALL_BYTES_PER_S = ODOM_HZ * 760 + GPS_HZ * 200 + INFO_HZ * 480  # serialised + record header

U8 = npt.NDArray[np.uint8]
Cloud = npt.NDArray[np.void]


@dataclass(frozen=True)
class Assets:
    """The big payloads, made once and reused by every message of their topic."""

    jpeg: U8
    clouds: tuple[Cloud, ...]

    def bytes_per_s(self) -> float:
        """About how many bag bytes one second of the drive takes."""
        return self.clouds[0].nbytes * LIDAR_HZ + self.jpeg.size * IMAGE_HZ + SMALL_BYTES_PER_S


def make_jpeg() -> U8:
    """A 1920x1208 colour gradient with smooth texture, JPEG quality 90 (~280 kB)."""
    y, x = np.mgrid[0:IMAGE_H, 0:IMAGE_W].astype(np.float32)
    base = np.stack(
        [x / IMAGE_W * 200 + 20, y / IMAGE_H * 180 + 30, (x + y) / (IMAGE_W + IMAGE_H) * 160 + 50]
    )
    texture = 40 * np.sin(x / 7.0) * np.cos(y / 11.0) + 25 * np.sin((x + 2 * y) / 23.0)
    image = np.clip(base.transpose(1, 2, 0) + texture[..., None], 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    if not ok:
        raise RuntimeError("OpenCV could not encode the benchmark JPEG")
    return np.asarray(buf, dtype=np.uint8).reshape(-1)


def make_cloud(rng: np.random.Generator, k: int) -> Cloud:
    """One VLP-16 sweep, firing order (azimuth-major), of a wavy wall around the car."""
    azimuth = np.linspace(0, 2 * np.pi, AZIMUTHS, endpoint=False)[:, None] + 0.01 * k
    elevation = np.deg2rad(np.linspace(-15.0, 15.0, RINGS))[None, :]
    rng_m = 8 + 4 * np.sin(3 * azimuth) + rng.normal(0, 0.02, (AZIMUTHS, RINGS))
    pts = np.zeros(AZIMUTHS * RINGS, dtype=CLOUD_DTYPE)
    pts["x"] = (rng_m * np.cos(elevation) * np.cos(azimuth)).ravel()
    pts["y"] = (rng_m * np.cos(elevation) * np.sin(azimuth)).ravel()
    pts["z"] = (rng_m * np.sin(elevation)).ravel()
    pts["intensity"] = rng.uniform(0, 255, AZIMUTHS * RINGS)
    pts["ring"] = np.tile(np.arange(RINGS), AZIMUTHS)
    pts["time"] = np.repeat(np.arange(AZIMUTHS) / AZIMUTHS / LIDAR_HZ, RINGS)
    return pts


def make_assets() -> Assets:
    rng = np.random.default_rng(0)
    return Assets(make_jpeg(), tuple(make_cloud(rng, k) for k in range(N_CLOUDS)))


def _yaw(t_s: float) -> float:
    return SPEED_MPS / TURN_RADIUS_M * (t_s - T0_S)


def odometry(t_s: float, i: int, assets: Assets) -> OdometryRecord:
    """The car drives a 40 m circle at 5 m/s."""
    yaw = _yaw(t_s)
    return OdometryRecord(
        t_s=t_s,
        stamp_s=t_s - 0.002,
        topic=TOPICS.odometry,
        frame_id="odom",
        child_frame_id="base_link",
        position_m=TURN_RADIUS_M * np.array([np.sin(yaw), 1 - np.cos(yaw), 0.0]),
        orientation_xyzw=np.array([0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]),
        linear_mps=np.array([SPEED_MPS, 0.0, 0.0]),
        angular_radps=np.array([0.0, 0.0, SPEED_MPS / TURN_RADIUS_M]),
    )


def gps(t_s: float, i: int, assets: Assets) -> GpsRecord:
    yaw = _yaw(t_s)
    return GpsRecord(
        t_s=t_s,
        stamp_s=t_s - 0.05,
        topic=TOPICS.gps,
        frame_id="gps",
        lat_deg=-33.8886 + 3.6e-4 * np.sin(yaw),
        lon_deg=151.1873 + 4.3e-4 * (1 - np.cos(yaw)),
        alt_m=42.0,
        status=0,
        position_covariance=np.diag([1.2, 1.2, 4.0]).reshape(-1),
    )


def lidar(t_s: float, i: int, assets: Assets) -> PointCloudRecord:
    return PointCloudRecord(
        t_s=t_s,
        stamp_s=t_s - 0.1,
        topic=TOPICS.lidar,
        frame_id="velodyne_front_link",
        points=assets.clouds[i % len(assets.clouds)],
    )


def image(t_s: float, i: int, assets: Assets) -> ImageRecord:
    return ImageRecord(
        t_s=t_s,
        stamp_s=t_s - 0.03,
        topic=IMAGE_TOPIC,
        camera=CAMERA,
        frame_id=f"gmsl_{CAMERA}_link",
        frame_index=i,
        payload=CompressedPayload(format="bgr8; jpeg compressed bgr8", data=assets.jpeg),
    )


def camera_info(t_s: float, i: int, assets: Assets) -> CameraInfoRecord:
    k = np.array([[1010.0, 0.0, 960.0], [0.0, 1010.0, 604.0], [0.0, 0.0, 1.0]])
    return CameraInfoRecord(
        t_s=t_s,
        stamp_s=t_s - 0.03,
        topic=INFO_TOPIC,
        camera=CAMERA,
        frame_id=f"gmsl_{CAMERA}_link",
        width=IMAGE_W,
        height=IMAGE_H,
        distortion_model="equidistant",
        d=np.array([-0.052, 0.011, -0.0041, 0.0007]),
        k=k,
        r=np.eye(3),
        p=np.hstack([k, np.zeros((3, 1))]),
    )


def static_transforms() -> list[TransformRecord]:
    """The sensors' extrinsics in base_link, as /tf_static carries them."""
    children = {
        "velodyne_front_link": ([1.2, 0.0, 1.9], [0.0, 0.0, 0.0, 1.0]),
        f"gmsl_{CAMERA}_link": ([1.6, 0.0, 1.5], [-0.5, 0.5, -0.5, 0.5]),
        "gps": ([0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0]),
    }
    return [
        TransformRecord(
            t_s=T0_S,
            stamp_s=T0_S,
            topic=TOPICS.tf_static,
            parent="base_link",
            child=child,
            translation_m=np.array(xyz),
            rotation_xyzw=np.array(xyzw),
        )
        for child, (xyz, xyzw) in children.items()
    ]


Maker = Callable[[float, int, Assets], Record]
# topic maker, rate (Hz), phase (s): phases keep the streams' times apart.
STREAMS: tuple[tuple[Maker, int, float], ...] = (
    (odometry, ODOM_HZ, 0.0),
    (gps, GPS_HZ, 0.004),
    (lidar, LIDAR_HZ, 0.007),
    (image, IMAGE_HZ, 0.013),
    (camera_info, INFO_HZ, 0.017),
)


# The small-message drive: only odometry and GPS, so a long drive (many index entries,
# few bytes) shows whether memory grows with the number of messages.
SMALL_STREAMS = tuple(s for s in STREAMS if s[0] in (odometry, gps))


def schedule(duration_s: float, small: bool = False) -> list[tuple[float, int, Maker]]:
    """Every message of the drive as (bag time, index on its topic, maker), in time order."""
    events = [
        (T0_S + phase + i / hz, i, maker)
        for maker, hz, phase in (SMALL_STREAMS if small else STREAMS)
        for i in range(int(duration_s * hz))
    ]
    return sorted(events, key=lambda e: e[0])


# -- cached bags ------------------------------------------------------------------------
@dataclass(frozen=True)
class BagSpec:
    """One synthetic bag in the cache."""

    name: str
    storage: str
    duration_s: float
    small: bool = False
    compression: str = "lz4"  # the chunks of a ros1-mcap

    @property
    def path(self) -> Path:
        if self.storage == "ros1-mcap":  # `mcap convert` of the ROS1 bag of the same name
            codec = "" if self.compression == "lz4" else f"-{self.compression}"
            return CACHE / f"{self.name}{codec}.mcap"
        if self.storage == "sqlite3":  # a ROS2 folder, as the MCAP twin's is
            return bag_path(CACHE / f"{self.name}-sqlite3", self.storage)
        return bag_path(CACHE / self.name, self.storage)

    @property
    def meta_path(self) -> Path:
        name = self.path.stem if self.storage == "ros1-mcap" else self.name
        return CACHE / f"{name}.{self.storage}.json"

    def meta(self) -> dict[str, Any]:
        meta = {
            "version": SYNTH_VERSION,
            "storage": self.storage,
            "duration_s": self.duration_s,
            "small": self.small,
        }
        if self.storage == "ros1-mcap":
            meta |= {"chunk_bytes": MCAP_CHUNK_BYTES, "compression": self.compression}
        return meta


def disk_bytes(path: Path) -> int:
    """A file's size, or the total size of a ROS2 bag folder's files."""
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()


def is_cached(spec: BagSpec) -> bool:
    """The bag exists, was written for this spec, and has the size it had when written."""
    if not (spec.path.exists() and spec.meta_path.is_file()):
        return False
    meta = json.loads(spec.meta_path.read_text())
    return bool(meta.pop("bytes", -1) == disk_bytes(spec.path) and meta == spec.meta())


def write_bag(spec: BagSpec, assets: Assets) -> None:
    """Write the drive, then its size: the metadata file marks a bag as complete."""
    CACHE.mkdir(exist_ok=True)
    _remove(spec.meta_path)
    _remove(spec.path)
    if spec.storage == "ros1-mcap":
        ros1 = BagSpec(spec.name, "ros1", spec.duration_s, spec.small)
        ensure_bag(ros1, assets)
        mcap_convert(ros1.path, spec.path, spec.compression)
    else:
        with BagWriter(spec.path, storage=spec.storage) as writer:
            writer.write_tf_static(TOPICS.tf_static, static_transforms(), t_s=T0_S)
            for t_s, i, maker in schedule(spec.duration_s, spec.small):
                writer.write(maker(t_s, i, assets))
    spec.meta_path.write_text(json.dumps({**spec.meta(), "bytes": disk_bytes(spec.path)}))


def mcap_convert(bag: Path, out: Path, compression: str = "lz4") -> None:
    """The ROS1 bag as `mcap convert --compression C` writes it: profile ros1, one ros1msg
    schema per type with the bag's own definition, one ros1 channel per connection
    (metadata: the connection header's other fields), the message bytes as they are."""
    codec = CompressionType[compression.upper()]
    with Ros1Reader(bag) as reader, out.open("wb") as f:
        writer = McapWriter(f, chunk_size=MCAP_CHUNK_BYTES, compression=codec)
        writer.start(profile="ros1", library="csc bench.reader (mcap convert)")
        schemas: dict[tuple[str, str], int] = {}
        channels: dict[int, int] = {}
        for conn in reader.connections:
            key = (conn.topic, conn.digest)
            if key not in schemas:
                name = conn.msgtype.replace("/msg/", "/")  # the bag's own spelling
                schemas[key] = writer.register_schema(name, "ros1msg", conn.msgdef.data.encode())
            ext = conn.ext
            metadata = {"md5sum": conn.digest, "topic": conn.topic}
            if isinstance(ext, ConnectionExtRosbag1):
                metadata["callerid"] = ext.callerid or ""
                metadata["latching"] = str(ext.latching or 0)
            channels[conn.id] = writer.register_channel(conn.topic, "ros1", schemas[key], metadata)
        for seq, (conn, t_ns, data) in enumerate(reader.messages()):
            writer.add_message(channels[conn.id], t_ns, data, t_ns, sequence=seq)
        writer.finish()  # type: ignore[no-untyped-call]


def ensure_bag(spec: BagSpec, assets: Assets) -> float:
    """Write the bag unless it is cached; the seconds writing took (0 when reused)."""
    if is_cached(spec):
        return 0.0
    start = time.perf_counter()
    write_bag(spec, assets)
    return time.perf_counter() - start


def synth_drive_in(folder: Path, *, minutes: float, seed: int, stem: str) -> Path:
    """A `csc synth` drive (USyd layout, ROS1: bag + H.264 + frame_info, lidar, GPS) written
    once into FOLDER; its bag."""
    from csc.synth import SynthParams  # noqa: PLC0415
    from csc.synth.cache import synthesized  # noqa: PLC0415

    got = synthesized(
        folder,
        minutes=minutes,
        seed=seed,
        params=SynthParams(stem=stem),
        say=lambda m: print(m, flush=True),
    )
    return got.result.bag


def bag_specs(
    mb: float, assets: Assets, mcap: bool, ros1_mcap: str | None = None, sqlite: bool = False
) -> list[BagSpec]:
    """The full-length ROS1 bag, the half-length one, and optionally an MCAP twin, the
    ROS1 bag's `mcap convert` output (chunks compressed with `ros1_mcap`) and a sqlite3
    twin."""
    duration = round(mb * MB / assets.bytes_per_s(), 1)
    stem = f"usyd-{mb:g}mb"
    specs = [
        BagSpec(stem, "ros1", duration),
        BagSpec(f"{stem}-half", "ros1", round(duration / 2, 1)),
    ]
    if mcap:
        specs.append(BagSpec(stem, "mcap", duration))
    if ros1_mcap:
        specs.append(BagSpec(stem, "ros1-mcap", duration, compression=ros1_mcap))
    if sqlite:
        specs.append(BagSpec(stem, "sqlite3", duration))
    return specs


def small_specs() -> tuple[BagSpec, BagSpec]:
    """Odometry + GPS only, 10 and 40 minutes: 36,000 and 144,000 messages."""
    return (
        BagSpec("odom-gps-10min", "ros1", 600.0, small=True),
        BagSpec("odom-gps-40min", "ros1", 2400.0, small=True),
    )


def small_recovery_specs(mcap: bool, sqlite: bool) -> list[BagSpec]:
    """The 10-minute odometry + GPS drive in each storage timed: 36,000 small messages,
    where a recovery scan's work per message shows (the USyd drive has 80 a second)."""
    storages = ["ros1", *(["mcap"] if mcap else []), *(["sqlite3"] if sqlite else [])]
    return [BagSpec("odom-gps-10min", storage, 600.0, small=True) for storage in storages]


# -- the passes -------------------------------------------------------------------------
def bare_pass(path: Path, topics: Collection[str]) -> int:
    """rosbags alone: read and deserialise every message of `topics`; the message count."""
    store = Stores.ROS1_NOETIC if path.suffix == ".bag" else Stores.LATEST
    count = 0
    with AnyReader([path], default_typestore=get_typestore(store)) as reader:
        conns = [c for c in reader.connections if c.topic in topics]
        for conn, _, raw in reader.messages(connections=conns):
            reader.deserialize(raw, conn.msgtype)
            count += 1
    return count


def csc_pass(path: Path) -> int:
    """csc's one pass over every record (images not decoded); the message count."""
    with open_drive(path, Config()) as drive:
        for _ in drive.records():
            pass
        if drive.stats.skipped:
            raise RuntimeError(f"csc skipped messages of {path}: {dict(drive.stats.skipped)}")
        return sum(drive.stats.messages.values())


def csc_topics(path: Path) -> list[str]:
    """The topics csc's pass reads from the bag."""
    with open_drive(path, Config()) as drive:
        return drive.plan.topics()


@dataclass(frozen=True)
class Timing:
    seconds: float
    messages: int
    bag_bytes: int

    @property
    def mb_per_s(self) -> float:
        return self.bag_bytes / MB / self.seconds

    @property
    def msgs_per_s(self) -> float:
        return self.messages / self.seconds


def _seconds(fn: Callable[[], int]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def best_of(passes: Sequence[Callable[[], int]], runs: int) -> tuple[list[float], list[int]]:
    """Each pass's message count (one untimed warm-up run each: page cache, imports,
    first-use costs) and its best time of `runs`, the passes interleaved."""
    counts = [fn() for fn in passes]
    best = [float("inf")] * len(passes)
    for _ in range(runs):
        for k, fn in enumerate(passes):
            best[k] = min(best[k], _seconds(fn))
    return best, counts


def time_passes(path: Path, runs: int) -> tuple[Timing, Timing]:
    """Best of `runs` of the bare and the csc pass, interleaved, after one warm-up each."""
    topics = csc_topics(path)
    best, counts = best_of([lambda: bare_pass(path, topics), lambda: csc_pass(path)], runs)
    if counts[0] != counts[1]:
        raise RuntimeError(f"{path}: bare pass read {counts[0]} messages, csc {counts[1]}")
    size = disk_bytes(path)
    return Timing(best[0], counts[0], size), Timing(best[1], counts[1], size)


def time_ros1_mcap(bag: Path, mcap: Path, runs: int) -> tuple[Timing, Timing]:
    """Best of `runs` of csc's pass over the ROS1 bag and over its ROS1-profile MCAP."""
    best, counts = best_of([lambda: csc_pass(bag), lambda: csc_pass(mcap)], runs)
    if counts[0] != counts[1]:
        raise RuntimeError(f"{mcap}: csc read {counts[1]} messages, {counts[0]} from {bag}")
    return Timing(best[0], counts[0], disk_bytes(bag)), Timing(best[1], counts[1], disk_bytes(mcap))


# -- peak memory, one fresh process per pass ---------------------------------------------
@dataclass(frozen=True)
class Memory:
    baseline_mb: float
    peak_mb: float

    @property
    def growth_mb(self) -> float:
        return self.peak_mb - self.baseline_mb


def _status_mb(key: str) -> float:
    """A memory line of /proc/self/status (VmRSS, VmHWM), in MB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024 / MB
    raise RuntimeError(f"/proc/self/status has no {key}")


def child_main(mode: str, path: Path, topics: Sequence[str]) -> None:
    """In the fresh process: one pass, then its peak RSS (and the RSS before it) as JSON.

    The kernel's high-water mark is reset after the imports, so the peak is the pass's
    own: `ru_maxrss` would not do, as it keeps the forking parent's RSS across exec.
    """
    Path("/proc/self/clear_refs").write_text("5")  # reset VmHWM to the current RSS
    baseline = _status_mb("VmRSS")
    if mode == "csc":
        csc_pass(path)
    else:
        bare_pass(path, topics)
    print(json.dumps({"baseline_mb": baseline, "peak_mb": _status_mb("VmHWM")}))


def measure_memory(mode: str, path: Path, topics: Sequence[str]) -> Memory:
    cmd = [sys.executable, "-m", "bench.reader", "--child", mode, "--path", str(path)]
    cmd += ["--topics", ",".join(topics)]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    return Memory(float(result["baseline_mb"]), float(result["peak_mb"]))


# -- the report -------------------------------------------------------------------------
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def machine_line() -> str:
    versions = ", ".join(f"{p} {version(p)}" for p in ("rosbags", "numpy"))
    return (
        f"nproc {len(os.sched_getaffinity(0))}, {cpu_model()}; "
        f"{platform.system()} {platform.release()}; "
        f"Python {platform.python_version()}, {versions}"
    )


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def bag_line(spec: BagSpec, messages: int, wrote_s: float) -> str:
    how = f"written in {wrote_s:.1f} s" if wrote_s else "reused"
    return (
        f"  {_rel(spec.path):<30} {spec.storage:<9} {disk_bytes(spec.path) / MB:7.1f} MB"
        f" {spec.duration_s:6.1f} s {messages:7,d} msgs  ({how})"
    )


def timing_lines(storage: str, bare: Timing, csc: Timing) -> list[str]:
    ratio = bare.seconds / csc.seconds
    verdict = "ok" if ratio >= TARGET_RATIO else "BELOW TARGET"
    rows = [(f"{storage} bare rosbags", bare), (f"{storage} csc records()", csc)]
    lines = [
        f"  {name:<22} {t.seconds:8.3f} {t.mb_per_s:9.1f} {t.msgs_per_s:10,.0f}" for name, t in rows
    ]
    lines.append(
        f"  {storage + ' csc / bare':<22} {ratio:8.2f}   (target >= {TARGET_RATIO}: {verdict})"
    )
    return lines


def memory_line(name: str, spec: BagSpec, mem: Memory) -> str:
    return (
        f"  {name:<14} {spec.duration_s:6.1f} s {disk_bytes(spec.path) / MB:7.1f} MB"
        f" {mem.baseline_mb:9.1f} {mem.peak_mb:9.1f} {mem.growth_mb:9.1f}"
    )


def print_bags(specs: Sequence[BagSpec], wrote: Sequence[float]) -> None:
    print("\nbags (synthetic USyd drive, default config topics)")
    for spec, wrote_s in zip(specs, wrote, strict=True):
        print(bag_line(spec, len(schedule(spec.duration_s, spec.small)) + 1, wrote_s))


# -- the recovery scans ------------------------------------------------------------------
def storage_file(path: Path) -> Path:
    """A bag's one storage file: the file itself, or a ROS2 folder's `.mcap` / `.db3`."""
    if path.is_file():
        return path
    files = sorted(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))
    if len(files) != 1:
        raise RuntimeError(f"{path}: {len(files)} storage files, not one")
    return files[0]


def mcap_data_end(path: Path) -> int:
    """Where an MCAP file's data-end record starts: the end of its data section."""
    size = path.stat().st_size
    with path.open("rb") as f:
        f.seek(size - len(MCAP_MAGIC) - MCAP_FOOTER.size)
        tail = f.read()
        op, length, summary_at, _, _ = MCAP_FOOTER.unpack_from(tail)
        data_end = (summary_at or size - len(MCAP_MAGIC) - MCAP_FOOTER.size) - MCAP_DATA_END_BYTES
        f.seek(data_end)
        end_op = f.read(1)
    if op != MCAP_OP_FOOTER or length != MCAP_FOOTER.size - 9 or end_op != MCAP_OP_DATA_END:
        raise RuntimeError(f"{path}: no footer and data-end record where MCAP puts them")
    return data_end


def mcap_without_summary(mcap: Path, out: Path) -> None:
    """MCAP's records up to its data section's end, as a recorder killed mid-drive leaves
    them: no data-end record, summary or footer (every chunk complete)."""
    shutil.copyfile(mcap, out)
    os.truncate(out, mcap_data_end(mcap))


def db3_with_partial_page(db3: Path, out: Path) -> None:
    """The whole database and PARTIAL_PAGE_BYTES more: a file whose last page is cut in
    the middle, so csc reads it by its pages (csc.bags.sqlite_pages), every page of the
    database wholly in it."""
    shutil.copyfile(db3, out)
    with out.open("ab") as f:
        f.write(bytes(PARTIAL_PAGE_BYTES))


def csc_recovery(path: Path) -> Recovery | None:
    """What csc says it recovered of the bag (None: read by its indexed reader)."""
    with open_drive(path, Config()) as drive:
        recovery: Recovery | None = getattr(drive, "recovery", None)  # a RosbagDrive's
        return recovery


def time_recovery(bag: Path, runs: int) -> tuple[Timing, Timing]:
    """Best of `runs` of csc's indexed pass over BAG and of its recovery scan of BAG."""
    active = bag.with_name(bag.name + ".active")  # always scanned: a recording never closed
    active.unlink(missing_ok=True)
    active.symlink_to(bag.name)
    try:
        return time_indexed_and_scan(bag, active, runs)
    finally:
        active.unlink(missing_ok=True)


def time_indexed_and_scan(whole: Path, cut: Path, runs: int) -> tuple[Timing, Timing]:
    """Best of `runs` of csc's indexed read of WHOLE and its recovery read of CUT (the same
    messages without their index); both throughputs count WHOLE's bytes."""
    if csc_recovery(whole) is not None or csc_recovery(cut) is None:
        raise RuntimeError(f"{cut}: not read by a recovery scan, or {whole} not by its index")
    best, counts = best_of([lambda: csc_pass(whole), lambda: csc_pass(cut)], runs)
    if counts[0] != counts[1]:
        raise RuntimeError(f"{cut}: the scan read {counts[1]} messages, the index {counts[0]}")
    size = disk_bytes(whole)
    return Timing(best[0], counts[0], size), Timing(best[1], counts[1], size)


def time_cut_recovery(spec: BagSpec, runs: int) -> tuple[Timing, Timing]:
    """csc's indexed read of the bag's storage file against its recovery read of a copy
    the indexed reader refuses: an MCAP without its summary, a `.db3` cut mid-page."""
    whole = storage_file(spec.path)
    RECOVERY_CACHE.mkdir(parents=True, exist_ok=True)
    cut = RECOVERY_CACHE / f"{spec.storage}-{whole.name}"
    try:
        if spec.storage == "sqlite3":
            db3_with_partial_page(whole, cut)
        else:
            mcap_without_summary(whole, cut)
        os.sync()  # written back now, not during the timed passes
        return time_indexed_and_scan(whole, cut, runs)
    finally:
        cut.unlink(missing_ok=True)


def time_spec_recovery(spec: BagSpec, runs: int) -> tuple[Timing, Timing]:
    """csc's indexed read of the bag against its recovery scan of the same messages."""
    if spec.storage == "ros1":
        return time_recovery(spec.path, runs)
    return time_cut_recovery(spec, runs)


RECOVERY_NOTES = {
    "ros1": "same bag as .bag.active",
    "mcap": "same file without its summary",
    "ros1-mcap": "same file without its summary",
    "sqlite3": "same .db3, a last page cut",
}


def recovery_lines(storage: str, indexed: Timing, scan: Timing) -> list[str]:
    ratio = indexed.seconds / scan.seconds
    verdict = "ok" if ratio >= TARGET_RECOVERY else "BELOW TARGET"
    rows = [(f"{storage} indexed csc", indexed), (f"{storage} recovery", scan)]
    lines = [
        f"  {name:<22} {t.seconds:8.3f} {t.mb_per_s:9.1f} {t.msgs_per_s:10,.0f}" for name, t in rows
    ]
    lines.append(
        f"  {storage + ' scan/indexed':<22} {ratio:8.2f}"
        f"   ({RECOVERY_NOTES[storage]}; target >= {TARGET_RECOVERY}: {verdict})"
    )
    return lines


def ros1_mcap_lines(bag: Timing, mcap: Timing, compression: str) -> list[str]:
    ratio = bag.seconds / mcap.seconds
    verdict = "ok" if ratio >= TARGET_ROS1_MCAP else "BELOW TARGET"
    rows = [("ros1 .bag csc", bag), ("ros1-mcap csc", mcap)]
    lines = [
        f"  {name:<22} {t.seconds:8.3f} {t.mb_per_s:9.1f} {t.msgs_per_s:10,.0f}" for name, t in rows
    ]
    lines.append(
        f"  {'ros1-mcap / .bag':<22} {ratio:8.2f}   (same drive, {compression} MCAP of"
        f" {mcap.bag_bytes / MB:.1f} MB; target >= {TARGET_ROS1_MCAP}: {verdict})"
    )
    return lines


def print_throughput(specs: Sequence[BagSpec], runs: int, recovery: bool = True) -> None:
    print(f"\nthroughput (best of {runs}, page cache warm; MB/s = bag size / seconds)")
    print(f"  {'pass':<22} {'seconds':>8} {'MB/s':>9} {'msgs/s':>10}")
    ros1 = {spec.name: spec for spec in specs if spec.storage == "ros1"}
    for spec in specs:
        if spec.storage == "ros1-mcap":
            timings = time_ros1_mcap(ros1[spec.name].path, spec.path, runs)
            lines = ros1_mcap_lines(*timings, spec.compression)
        else:
            lines = timing_lines(spec.storage, *time_passes(spec.path, runs))
        if recovery:
            lines += recovery_lines(spec.storage, *time_spec_recovery(spec, runs))
        for line in lines:
            print(line)


def print_small_recovery(specs: Sequence[BagSpec], runs: int) -> None:
    print(f"\nrecovery scans, 10-min odometry + GPS drive (36,000 messages; best of {runs})")
    print(f"  {'pass':<22} {'seconds':>8} {'MB/s':>9} {'msgs/s':>10}")
    for spec in specs:
        for line in recovery_lines(spec.storage, *time_spec_recovery(spec, runs)):
            print(line)


def print_memory(
    full: BagSpec, half: BagSpec, short: BagSpec, long: BagSpec, ros1_mcap: BagSpec | None = None
) -> None:
    topics = csc_topics(full.path)
    small_topics = csc_topics(long.path)
    rows = [
        ("csc", full, measure_memory("csc", full.path, topics)),
        ("csc", half, measure_memory("csc", half.path, topics)),
        ("bare rosbags", full, measure_memory("bare", full.path, topics)),
        ("csc odom+gps", long, measure_memory("csc", long.path, small_topics)),
        ("csc odom+gps", short, measure_memory("csc", short.path, small_topics)),
        ("bare odom+gps", long, measure_memory("bare", long.path, small_topics)),
    ]
    if ros1_mcap is not None:  # the full drive's `mcap convert` output
        rows.append(("csc ros1-mcap", ros1_mcap, measure_memory("csc", ros1_mcap.path, topics)))
    print("\npeak RSS (ROS1, one fresh process per pass; baseline = RSS after imports, in MB)")
    print(f"  {'pass':<14} {'drive':>8} {'bag':>10} {'baseline':>9} {'peak':>9} {'growth':>9}")
    for name, spec, mem in rows:
        print(memory_line(name, spec, mem))
    for label, a, b in (("full / half-length bag", 0, 1), ("40 / 10 min odom+gps", 3, 4)):
        pa, pb = rows[a][2].peak_mb, rows[b][2].peak_mb
        print(f"  csc peak, {label}: {pa:.1f} / {pb:.1f} MB = {pa / pb:.2f}")
    extra = len(schedule(long.duration_s, True)) - len(schedule(short.duration_s, True))
    per_msg = (rows[3][2].peak_mb - rows[4][2].peak_mb) * MB / extra
    print(
        f"  growth per message: {per_msg:.0f} B (rosbags' in-memory message index; the bare"
        " pass grows alike; records are not kept)"
    )


def run(
    mb: float,
    runs: int,
    mcap: bool,
    ros1_mcap: str | None = "lz4",
    memory: bool = True,
    *,
    sqlite: bool = True,
    recovery: bool = True,
) -> None:
    """Write (or reuse) the bags, then print the machine, the bags and both tables."""
    start = time.perf_counter()
    print('csc reader benchmark (issue "bag readers")')
    print(f"machine  {machine_line()}")
    assets = make_assets()
    specs = bag_specs(mb, assets, mcap, ros1_mcap, sqlite)
    short, long = small_specs()
    small = small_recovery_specs(mcap, sqlite) if recovery else []
    timed = [*specs]
    if memory:
        specs += [short, long]
    specs += [spec for spec in small if spec not in specs]
    wrote = [ensure_bag(spec, assets) for spec in specs]
    if any(wrote):
        os.sync()  # flush the new bags now, not during the timed passes
    full, half, *others = timed
    print_bags(specs, wrote)
    print_throughput([full, *others], runs, recovery)
    if small:
        print_small_recovery(small, runs)
    if memory:
        converted = next((s for s in others if s.storage == "ros1-mcap"), None)
        print_memory(full, half, short, long, converted)
    print(f"\nbenchmark wall time {time.perf_counter() - start:.1f} s")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m bench.reader", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--mb", type=float, default=300, help="size of the full bag (default 300)")
    parser.add_argument("--runs", type=int, default=3, help="timed runs per pass (default 3)")
    parser.add_argument(
        "--mcap",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time an MCAP copy of the drive (default on)",
    )
    parser.add_argument(
        "--ros1-mcap",
        choices=("lz4", "zstd", "none", "off"),
        default="lz4",
        help="also time the ROS1 bag's `mcap convert` output, chunks compressed so "
        "(default lz4; off: not)",
    )
    parser.add_argument(
        "--memory",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also measure peak memory (default on; the 10/40-minute drives)",
    )
    parser.add_argument(
        "--sqlite",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time a ROS2 sqlite3 copy of the drive (default on)",
    )
    parser.add_argument(
        "--recovery",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also time each storage's recovery scan against its indexed read (default on)",
    )
    parser.add_argument("--child", choices=("csc", "bare"), help=argparse.SUPPRESS)
    parser.add_argument("--path", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--topics", default="", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.child:
        child_main(args.child, args.path, args.topics.split(","))
    else:
        ros1_mcap = None if args.ros1_mcap == "off" else args.ros1_mcap
        run(
            args.mb,
            args.runs,
            args.mcap,
            ros1_mcap,
            args.memory,
            sqlite=args.sqlite,
            recovery=args.recovery,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

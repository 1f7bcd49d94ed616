"""A drive at the USyd car's real data rates, for `python -m bench extract --realistic`.

`ensure_drive(spec)` writes it once into `.bench/` (USyd layout, ROS1 bag + H.264 beside
it) and reuses it while its description matches:

* the front camera A0: an H.264 video at `width` x `height` and `video_hz` (default
  1920 x 1208 at 30 Hz, as the car records), libx264 `veryfast`, no B-frames, at
  `video_mbps`. The pictures are a `csc synth` clip (960 x 604 at 10 Hz: roads, walls,
  poles, people), frames between the clip's blended, upscaled, with sensor noise (a
  cycle of 16 noise fields) so that the encoder spends its bits as on a real camera's
  footage. The clip loops; its CameraInfo is scaled to the video's size;
* `/gmsl/<cam>/frame_info` at `video_hz` and `camera_info` at 1 Hz for A0 and the other
  cameras (A1, A2, A3, B0, B1), whose videos are absent, as when only the front video
  was copied;
* the clip's VLP-16 scans at 10 Hz (about 28.9k points each), its odometry at 50 Hz and
  GPS; an IMU (`/vn100/imu`) at 100 Hz; tf_static once.

Writing a 5-minute drive takes a few minutes (the encoder); later runs reuse it.
"""

from __future__ import annotations

import argparse
import dataclasses
import heapq
import itertools
import json
import resource
import shutil
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.bags import open_drive
from csc.bags.records import (
    CameraInfoRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.bags.writer import BagWriter, H264Writer, bag_path
from csc.config import Config, DetectorConfig
from csc.extract.core import ExtractionCore
from csc.extract.pedestrians import FusionStage
from csc.extract.scans import FrameBoxes
from csc.tables import DETECTIONS, FRAMES, read_table

CACHE = Path(__file__).resolve().parent.parent / ".bench"
STEM = "2018-05-31-10-00-00_Dataset_year"
FRONT = "A0"
OTHER_CAMERAS = ("A1", "A2", "A3", "B0", "B1")
IMU_TOPIC = "/vn100/imu"
IMU_HZ = 100
CLIP_S = 60.0  # the synth clip that loops
NOISE_FIELDS = 16
U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True)
class RealisticSpec:
    """What the realistic drive is: its length and its front camera's size and rate."""

    minutes: float = 5.0
    width: int = 1920
    height: int = 1208
    video_hz: float = 30.0
    video_mbps: float = 8.0

    @property
    def folder(self) -> Path:
        """Where the drive is cached."""
        return CACHE / (
            f"realistic-{self.minutes:g}min-{self.width}x{self.height}-{self.video_hz:g}hz"
        )

    @property
    def bag(self) -> Path:
        """The drive's bag (its video lies beside it)."""
        return bag_path(self.folder / STEM, "ros1")

    @property
    def video(self) -> Path:
        """The front camera's video."""
        return self.folder / f"{STEM}-{FRONT}.h264"

    @property
    def duration_s(self) -> float:
        """The drive's length in seconds."""
        return self.minutes * 60.0


def _meta_path(spec: RealisticSpec) -> Path:
    return spec.folder / "drive.json"


def ensure_drive(spec: RealisticSpec) -> dict[str, float]:
    """Write the drive once (see the module's docstring); its facts (frames, MB, Mbit/s)."""
    meta = _meta_path(spec)
    if meta.is_file() and spec.bag.is_file() and spec.video.is_file():
        facts = json.loads(meta.read_text())
        if facts.get("spec") == dataclasses.asdict(spec):
            return dict(facts["facts"])
    if spec.folder.exists():
        shutil.rmtree(spec.folder)
    spec.folder.mkdir(parents=True)
    clip = _clip()
    print(f"writing the realistic drive into {spec.folder} (once) ...", flush=True)
    start = time.perf_counter()
    frames = _write(spec, clip)
    mb = (spec.bag.stat().st_size + spec.video.stat().st_size) / 1e6
    facts = {
        "frames": float(frames),
        "bag_mb": spec.bag.stat().st_size / 1e6,
        "video_mb": spec.video.stat().st_size / 1e6,
        "video_mbps": spec.video.stat().st_size * 8 / 1e6 / spec.duration_s,
        "write_s": time.perf_counter() - start,
    }
    meta.write_text(json.dumps({"spec": dataclasses.asdict(spec), "facts": facts}))
    print(f"  wrote {mb:.0f} MB in {facts['write_s']:.0f} s", flush=True)
    return facts


def _clip() -> Path:
    """The `csc synth` clip the drive loops over (960 x 604, 10 Hz), cached."""
    from bench.reader import synth_drive_in  # noqa: PLC0415

    folder = CACHE / f"realistic-clip-{CLIP_S:g}s"
    stem = "2018-05-31-09-00-00_Dataset_year"
    return synth_drive_in(folder, minutes=CLIP_S / 60, seed=17, stem=stem)


class _Timeline:
    """Bag writes kept in time order: a heap flushed up to a horizon."""

    def __init__(self) -> None:
        self.heap: list[tuple[float, int, Callable[[], None]]] = []
        self.seq = itertools.count()

    def push(self, t_s: float, write: Callable[[], None]) -> None:
        heapq.heappush(self.heap, (t_s, next(self.seq), write))

    def flush(self, before_s: float = np.inf) -> None:
        while self.heap and self.heap[0][0] < before_s:
            heapq.heappop(self.heap)[2]()


def _noise(spec: RealisticSpec) -> list[tuple[U8, U8]]:
    rng = np.random.default_rng(5)
    shape = (spec.height, spec.width, 3)
    return [
        (
            rng.integers(0, 5, shape, dtype=np.uint8),
            rng.integers(0, 5, shape, dtype=np.uint8),
        )
        for _ in range(NOISE_FIELDS)
    ]


def _scaled_info(r: CameraInfoRecord, spec: RealisticSpec, camera: str) -> CameraInfoRecord:
    """CameraInfo for the upscaled video (OpenCV's resize maps x to s (x + 0.5) - 0.5)."""
    sx, sy = spec.width / r.width, spec.height / r.height
    k = np.asarray(r.k, dtype=np.float64).reshape(3, 3).copy()
    p = np.asarray(r.p, dtype=np.float64).reshape(3, 4).copy()
    for m in (k, p):
        m[0, 0] *= sx
        m[1, 1] *= sy
        m[0, 2] = sx * (m[0, 2] + 0.5) - 0.5
        m[1, 2] = sy * (m[1, 2] + 0.5) - 0.5
    return dataclasses.replace(
        r,
        topic=f"/gmsl/{camera}/camera_info",
        camera=camera,
        width=spec.width,
        height=spec.height,
        k=k,
        p=p,
    )


def _clip_records(clip: Path, loops: int) -> Iterator[tuple[int, Record]]:
    for loop in range(loops):
        with open_drive(clip, Config()) as drive:
            for record in drive.records():
                yield loop, record


def _write(spec: RealisticSpec, clip: Path) -> int:
    """Write bag and video; the number of video frames."""
    loops = int(np.ceil(spec.duration_s / CLIP_S))
    noise = _noise(spec)
    timeline = _Timeline()
    frame_dt = 1.0 / spec.video_hz
    n_frames = round(spec.duration_s * spec.video_hz)
    out = 0  # video frames written
    t0: float | None = None  # the clip's first record time: the drive starts there
    prev: tuple[float, float, str, U8] | None = None  # clip frame: stamp, delay, frame_id, image
    with (
        BagWriter(spec.bag) as bag,
        H264Writer(
            spec.video,
            width=spec.width,
            height=spec.height,
            fps=spec.video_hz,
            preset="veryfast",
            bit_rate=round(spec.video_mbps * 1e6),
        ) as video,
    ):

        def frame_info(k: int, stamp: float, delay: float, frame_id: str) -> None:
            for cam in (FRONT, *OTHER_CAMERAS):
                bag.write_frame_info(
                    f"/gmsl/{cam}/frame_info",
                    t_s=stamp + delay,
                    stamp_s=stamp,
                    frame_id=frame_id if cam == FRONT else f"gmsl_{cam.lower()}_link",
                    camera_timestamp_us=round(stamp * 1e6),
                    frame_counter=k,
                    global_counter=k,
                )

        def imu(odometry: OdometryRecord, dt: float) -> None:
            bag.write_imu(
                IMU_TOPIC,
                t_s=odometry.t_s + dt,
                stamp_s=odometry.stamp_s + dt,
                frame_id="vn100",
                orientation_xyzw=odometry.orientation_xyzw,
                angular_radps=odometry.angular_radps,
                linear_mps2=(0.0, 0.0, 9.81),
            )

        for loop, record in _clip_records(clip, loops):
            shift = loop * CLIP_S
            t0 = record.t_s if t0 is None else t0
            if isinstance(record, TransformRecord):
                if loop == 0:  # tf_static, once
                    bag.write(record)
                continue
            t_s, stamp_s = record.t_s + shift, record.stamp_s + shift
            if t_s > t0 + spec.duration_s + 1.0:
                break
            if isinstance(record, ImageRecord):
                image = record.decode(1)
                stamp = stamp_s
                if prev is not None:  # the video frames in [prev stamp, this stamp)
                    p_stamp, delay, frame_id, p_image = prev
                    while out < n_frames and t0 + out * frame_dt < stamp - 1e-9:
                        when = t0 + out * frame_dt
                        w = float(np.clip((when - p_stamp) / (stamp - p_stamp), 0, 1))
                        blend = cv2.addWeighted(p_image, 1 - w, image, w, 0.0)
                        big = cv2.resize(blend, (spec.width, spec.height))
                        plus, minus = noise[out % NOISE_FIELDS]
                        video.write(np.asarray(cv2.subtract(cv2.add(big, plus), minus), np.uint8))
                        timeline.push(when + delay, partial(frame_info, out, when, delay, frame_id))
                        out += 1
                prev = (stamp, record.t_s - record.stamp_s, record.frame_id, image)
            elif isinstance(record, CameraInfoRecord):
                for cam in (FRONT, *OTHER_CAMERAS):
                    info = _scaled_info(record, spec, cam)
                    info = dataclasses.replace(info, t_s=t_s, stamp_s=stamp_s)
                    timeline.push(t_s, partial(bag.write, info))
            else:
                moved = dataclasses.replace(record, t_s=t_s, stamp_s=stamp_s)
                timeline.push(t_s, partial(bag.write, moved))
                if isinstance(moved, OdometryRecord):
                    for j in range(IMU_HZ // 50):
                        timeline.push(t_s + j / IMU_HZ, partial(imu, moved, j / IMU_HZ))
            timeline.flush(before_s=t_s - 1.0)
        timeline.flush()
    return out


# -- the benchmark ------------------------------------------------------------------------
TARGET_RTF, TARGET_OF_BOUND, TARGET_PEAK_MB = 2.5, 1.2, 1.5 * 1024  # issue 29, at the defaults
CAMERA_HZ = DetectorConfig().camera_hz  # the default a user gets


@dataclass(frozen=True)
class Part:
    """One necessary part of the extraction, timed alone: wall on all cores, work on one."""

    name: str
    wall_s: float
    work_s: float  # the same work on one thread


@dataclass(frozen=True)
class ExtractRun:
    """`csc extract` on the drive: wall time and memory, from the outside."""

    wall_s: float
    peak_mb: float
    peak_first_half_mb: float
    summary: str
    out: Path
    cpu_s: float  # user + system seconds of the csc process, all its threads
    system_s: float  # of which in the kernel
    page_faults: int  # minor faults: pages first written (csc.extract.allocator)


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_extract(spec: RealisticSpec, out: Path, input_size: int, device: str) -> ExtractRun:
    """`csc extract` as a user runs it (fusion on, detector at 5 Hz), its RSS polled."""
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    config = out.parent / f"{out.name}.toml"
    config.write_text(
        f'[detector]\ninput_size = {input_size}\ncamera_hz = {CAMERA_HZ}\ndevice = "{device}"\n'
    )
    cli = Path(sys.executable).with_name("csc")
    cmd = [str(cli), "extract", str(spec.folder), "--out", str(out), "--config", str(config)]
    cmd += ["--force"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    samples: list[tuple[float, float]] = []
    while proc.poll() is None:
        samples.append((time.perf_counter() - start, _rss_mb(proc.pid)))
        time.sleep(0.25)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the reaped child's, added
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    system = after.ru_stime - before.ru_stime
    faults = after.ru_minflt - before.ru_minflt
    text = proc.stdout.read() if proc.stdout else ""
    if proc.returncode != 0:
        raise RuntimeError(f"csc extract failed ({proc.returncode}):\n{text}")
    peak = max(m for _, m in samples)
    first = max((m for t, m in samples if t <= wall / 2), default=0.0)
    return ExtractRun(wall, peak, first, text.strip().splitlines()[-1], out, cpu, system, faults)


def time_startup(input_size: int, device: str) -> float:
    """Seconds a fresh process takes to import what `csc extract` imports before its first
    frame (the CLI, the extraction's modules: pyarrow, pandas, PyAV, rosbags, scipy, shapely,
    OpenCV; torch) and load YOLOv3-tiny (one thread), with the cyclic collector paused as
    `csc extract` pauses it (`csc.collector`). The other parts run in this warm process, so
    their imports are counted here."""
    import subprocess  # noqa: PLC0415
    import sys  # noqa: PLC0415

    code = (
        "import gc; gc.disable()\n"
        "import torch; torch.set_num_threads(1)\n"
        "import cv2\n"
        "from csc.cli import app\n"
        "from csc.extract import ExtractOptions, extract_drives\n"
        "from csc.extract.progress import make_view\n"
        "from csc.config import DetectorConfig\n"
        "from csc.detect import load_detector\n"
        f"load_detector(DetectorConfig(input_size={input_size}, device={device!r}))\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)  # warm: page cache, .pyc
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True)
    return time.perf_counter() - start


def time_decode(video: Path, threads: int) -> float:
    """A bare PyAV sequential decode of every frame (THREADS 0: FFmpeg's choice)."""
    import av  # noqa: PLC0415

    start = time.perf_counter()
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if threads:
            stream.codec_context.thread_count = threads
        for _ in container.decode(stream):
            pass
    return time.perf_counter() - start


def kept_frames(video: Path, every: int, n: int, input_size: int) -> tuple[list[U8], float]:
    """N frames, one in EVERY, as csc hands them to the detector (reduced where exact), and
    the seconds per frame of their conversion to BGR (PyAV's, as csc converts kept frames)."""
    import av  # noqa: PLC0415

    from csc.extract.core import auto_reduce  # noqa: PLC0415

    frames: list[U8] = []
    convert_s = 0.0
    with av.open(str(video)) as container:
        for i, frame in enumerate(container.decode(video=0)):
            if i % every:
                continue
            r = auto_reduce(frame.width, frame.height, input_size, letterbox=False)
            start = time.perf_counter()
            bgr = frame.to_ndarray(format="bgr24", width=frame.width // r, height=frame.height // r)
            convert_s += time.perf_counter() - start
            frames.append(np.asarray(bgr, dtype=np.uint8))
            if len(frames) == n:
                break
    return frames, convert_s / max(len(frames), 1)


def time_detector(frames: list[U8], input_size: int, device: str, threads: int) -> float:
    """Seconds per frame of YOLOv3-tiny (csc's detector, batch 8) on FRAMES."""
    import torch  # noqa: PLC0415

    from csc.detect import load_detector  # noqa: PLC0415

    torch.set_num_threads(threads)
    det = load_detector(DetectorConfig(input_size=input_size, device=device))
    det.detect(frames[:8])  # warm-up
    start = time.perf_counter()
    det.detect(frames)
    return (time.perf_counter() - start) / len(frames)


@dataclass
class _TimedStage:
    """The fusion stage, with the seconds and the number of its `scan` calls."""

    stage: FusionStage
    seconds: float = 0.0
    scans: int = 0

    def calibration(self, record: TransformRecord | CameraInfoRecord) -> None:
        self.stage.calibration(record)

    def scan(self, scan: PointCloudRecord, frames: Mapping[str, FrameBoxes]) -> None:
        start = time.perf_counter()
        self.stage.scan(scan, frames)
        self.seconds += time.perf_counter() - start
        self.scans += 1


def time_fusion(spec: RealisticSpec, extracted: Path) -> tuple[float, int]:
    """Seconds of the fusion stage on every scan (boxes from csc's run), and the scans.

    The drive goes through extraction's serial core without its cameras (no video decode):
    the front camera's detected frames come from csc's tables, its CameraInfo from the bag.
    """
    drive_dir = next(p for p in extracted.iterdir() if p.is_dir())
    frames = read_table(drive_dir / FRAMES, ("t", "t_receive", "camera", "frame_index"), None)
    boxes = _frame_boxes(frames, read_table(drive_dir / DETECTIONS, (), None))
    config = Config()
    no_cameras = dataclasses.replace(config, topics=dataclasses.replace(config.topics, cameras=[]))
    timed = _TimedStage(FusionStage(config))
    core = ExtractionCore(no_cameras, [FRONT], detecting=True, stage=timed)
    core.take(_front_camera_info(spec.bag))
    pending = zip(frames["t_receive"].to_numpy(float), boxes, strict=True)
    nxt = next(pending, None)
    with open_drive(spec.bag, no_cameras) as drive:  # no video decoding
        for record in drive.records():
            while nxt is not None and nxt[1].t <= record.t_s:
                core.frame(nxt[1], t_receive=nxt[0])
                nxt = next(pending, None)
            core.take(record)
    core.finish()
    return timed.seconds, timed.scans


def _front_camera_info(bag: Path) -> CameraInfoRecord:
    from rosbags.highlevel import AnyReader  # noqa: PLC0415
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    from csc.bags.convert import camera_info  # noqa: PLC0415

    topic = f"/gmsl/{FRONT}/camera_info"
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for conn, t_ns, raw in reader.messages(connections=conns):
            return camera_info(reader.deserialize(raw, conn.msgtype), t_ns * 1e-9, topic, FRONT)
    raise RuntimeError(f"{bag}: no {topic}")


def _frame_boxes(frames: pd.DataFrame, dets: pd.DataFrame) -> list[FrameBoxes]:
    """The detected frames of csc's run, as the pipeline hands them to the fusion stage."""
    dets = dets.sort_values("frame_index", kind="stable")
    index = dets["frame_index"].to_numpy()
    xyxy = dets[["x1", "y1", "x2", "y2"]].to_numpy(np.float32)
    scores = dets["score"].to_numpy(np.float32)
    out = []
    for camera, t, k, w, h in zip(
        frames["camera"].astype(str),
        frames["t"].to_numpy(float),
        frames["frame_index"].to_numpy(int),
        frames["width"].to_numpy(int),
        frames["height"].to_numpy(int),
        strict=True,
    ):
        lo, hi = np.searchsorted(index, [k, k + 1])
        out.append(FrameBoxes(camera, float(t), int(k), int(w), int(h), xyxy[lo:hi], scores[lo:hi]))
    return out


def time_bag_pass(spec: RealisticSpec) -> float:
    """A bare rosbags pass (read + deserialise) over the topics csc reads."""
    from bench.reader import bare_pass, csc_topics  # noqa: PLC0415

    topics = csc_topics(spec.bag)
    start = time.perf_counter()
    bare_pass(spec.bag, topics)
    return time.perf_counter() - start


def _verdict(ok: bool) -> str:
    return "ok" if ok else "MISSED"


def report(
    spec: RealisticSpec, facts: dict[str, float], parts: list[Part], run: ExtractRun, cores: int
) -> tuple[float, float]:
    """The table: each part alone, their sum, the critical path, and csc extract; csc's
    real-time factor and its time over the critical path."""
    print(
        f"\nrealistic drive: {spec.minutes:g} min, A0 {spec.width}x{spec.height} H.264 at "
        f"{spec.video_hz:g} Hz ({facts['video_mbps']:.1f} Mbit/s, {facts['frames']:.0f} "
        f"frames), VLP-16 10 Hz, odometry 50 Hz, IMU 100 Hz; bag {facts['bag_mb']:.0f} MB"
    )
    print(f"\n  {'part, alone':<40} {'wall':>8} {'1 thread':>9}")
    for p in parts:
        print(f"  {p.name:<40} {p.wall_s:7.1f}s {p.work_s:8.1f}s")
    total_wall = sum(p.wall_s for p in parts)
    total_work = sum(p.work_s for p in parts)
    bound = max(total_work / cores, *(p.wall_s for p in parts))
    print(f"  {'sum of the parts':<40} {total_wall:7.1f}s {total_work:8.1f}s")
    print(
        f"  critical path on {cores} cores = max(one-thread sum / {cores}, longest part) "
        f"= {bound:.1f} s: at best {spec.duration_s / bound:.2f}x real time on these cores"
    )
    rtf = spec.duration_s / run.wall_s
    of_bound = run.wall_s / bound
    flat = run.peak_mb <= run.peak_first_half_mb * 1.1 + 50
    print(
        f"\n  csc extract {run.wall_s:.1f} s: {rtf:.2f}x real time "
        f"(target >= {TARGET_RTF:g}: {_verdict(rtf >= TARGET_RTF)})"
    )
    print(f"    / sum of the parts (wall)  {run.wall_s / total_wall:.2f}")
    print(
        f"    / critical path            {of_bound:.2f} "
        f"(target <= {TARGET_OF_BOUND:g}: {_verdict(of_bound <= TARGET_OF_BOUND)})"
    )
    print(
        f"    CPU: {run.cpu_s:.1f} s on all threads, {run.cpu_s / total_work:.2f}x the parts'"
        f" one-thread sum; the cores busy {run.cpu_s / run.wall_s / cores:.0%} of the run"
    )
    print(
        f"    of which the kernel {run.system_s:.1f} s; {run.page_faults / 1e6:.2f} M page "
        "faults (pages written for the first time)"
    )
    print(
        f"  peak RSS {run.peak_mb:.0f} MB, {run.peak_first_half_mb:.0f} MB in the run's "
        f"first half ({'flat' if flat else 'GROWING'}; target <= {TARGET_PEAK_MB:.0f} MB: "
        f"{_verdict(run.peak_mb <= TARGET_PEAK_MB and flat)})"
    )
    print(f"  csc extract said: {run.summary}")
    return rtf, of_bound


def measure(spec: RealisticSpec, input_size: int, device: str, sample: int, rounds: int) -> None:
    """Build the drive (once), then ROUNDS times csc extract and each part alone, a table
    each round; then the rounds' medians against the targets (the shared host's speed
    swings by a quarter within minutes: a fixed loop took 0.70 s and 1.1 s a minute apart)."""
    import os  # noqa: PLC0415

    cores = len(os.sched_getaffinity(0))
    facts = ensure_drive(spec)
    results = [
        one_round(spec, facts, input_size=input_size, device=device, sample=sample, cores=cores)
        for _ in range(max(1, rounds))
    ]
    if len(results) > 1:
        rtf = float(np.median([r[0] for r in results]))
        of_bound = float(np.median([r[1] for r in results]))
        each = "; ".join(f"{a:.2f}x real time, {b:.2f}x the critical path" for a, b in results)
        print(f"\n  {len(results)} rounds: {each}")
        print(
            f"  median: {rtf:.2f}x real time (target >= {TARGET_RTF:g}: "
            f"{_verdict(rtf >= TARGET_RTF)}), {of_bound:.2f}x the critical path "
            f"(target <= {TARGET_OF_BOUND:g}: {_verdict(of_bound <= TARGET_OF_BOUND)})"
        )


def one_round(
    spec: RealisticSpec,
    facts: dict[str, float],
    *,
    input_size: int,
    device: str,
    sample: int,
    cores: int,
) -> tuple[float, float]:
    """csc extract, then each part alone; the table, and csc's two ratios."""
    import tempfile  # noqa: PLC0415

    every = round(spec.video_hz / CAMERA_HZ)
    with tempfile.TemporaryDirectory(dir=CACHE) as tmp:
        run = run_extract(spec, Path(tmp) / "out", input_size, device)
        fusion_s, scans = time_fusion(spec, run.out)
    n_kept = int(np.ceil(facts["frames"] / every))
    frames, convert_s = kept_frames(spec.video, every, sample, input_size)
    det2 = (time_detector(frames, input_size, device, cores) + convert_s) * n_kept
    det1 = (
        det2
        if device == "cuda"
        else (time_detector(frames, input_size, device, 1) + convert_s) * n_kept
    )
    bag_s = time_bag_pass(spec)
    startup_s = time_startup(input_size, device)
    parts = [
        Part("start-up: imports, detector load", startup_s, startup_s),
        Part(f"PyAV decode, {facts['frames']:.0f} frames", time_decode(spec.video, 0),
             time_decode(spec.video, 1)),
        Part(f"BGR + YOLOv3-tiny {input_size}, {n_kept} frames ({device})", det2, det1),
        Part(f"fusion, {scans} scans", fusion_s, fusion_s),
        Part("rosbags pass over csc's topics", bag_s, bag_s),
    ]  # fmt: skip
    return report(spec, facts, parts, run, cores)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """The options of `python -m bench realistic` (also `python -m bench extract --realistic`)."""
    parser = argparse.ArgumentParser(
        prog="python -m bench extract --realistic", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--realistic", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--minutes", type=float, default=5.0, help="drive length (default 5)")
    parser.add_argument("--width", type=int, default=1920, help="front video width (1920)")
    parser.add_argument("--height", type=int, default=1208, help="front video height (1208)")
    parser.add_argument("--video-hz", type=float, default=30.0, help="front video rate (30)")
    parser.add_argument("--video-mbps", type=float, default=8.0, help="video bit rate (8)")
    parser.add_argument(
        "--input-size",
        type=int,
        default=DetectorConfig().input_size,
        help="detector input of the headline (default: csc's default, 608)",
    )
    parser.add_argument(
        "--second-size",
        type=int,
        default=416,
        help="detector input of a second, one-round row (default 416; 0: none)",
    )
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument(
        "--sample", type=int, default=64, help="kept frames the detector is timed on (64)"
    )
    parser.add_argument(
        "--rounds", type=int, default=3, help="times csc and the parts are timed (3; median)"
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the realistic-drive benchmark."""
    args = parse_args(argv)
    if args.device == "cuda":
        import torch  # noqa: PLC0415

        if not torch.cuda.is_available():
            print("realistic drive on cuda: skipped (this torch sees no CUDA GPU)")
            return 0
    spec = RealisticSpec(args.minutes, args.width, args.height, args.video_hz, args.video_mbps)
    start = time.perf_counter()
    print(f"csc extract at the car's data rates, the defaults: {args.input_size} px (issue 17)")
    measure(spec, args.input_size, args.device, args.sample, args.rounds)
    if args.second_size and args.second_size != args.input_size:
        print(f"\nsecond row: the detector at {args.second_size} px, one round")
        measure(spec, args.second_size, args.device, args.sample, 1)
    print(f"\nbenchmark wall time {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

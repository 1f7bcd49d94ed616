"""Fault injection for `csc extract`: damaged bags and videos, hostile records, one verdict each.

`python -m tests.fuzz --cases 600` builds that many damaged drives (every storage, ros1,
mcap and sqlite3, and the USyd bag + H.264 layout), extracts each in a worker process
under a time limit, classifies the outcome and prints the reliability figure:

* recovered: the tables were written, and they equal what the valid part of the input
  implies (checked against an independent reference), with the skips in the manifest;
* refused: the drive failed with one clear line (a CscError naming the file);
* traceback: an internal error or an exception other than CscError (must be 0);
* hang: the case ran past its time limit (must be 0);
* wrong table: tables written that differ from the reference, temporary files left,
  or an input modified (must be 0).

Case `i` of seed `s` is deterministic, so a failure is replayed with
`python -m tests.fuzz --only i --seed s -v`. tests/test_faults.py runs a fast subset.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import os
import random
import select
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from csc.bags.image import CompressedPayload, RawPayload
from csc.bags.records import (
    CameraInfoRecord,
    GpsRecord,
    ImageRecord,
    OdometryRecord,
    PointCloudRecord,
    Record,
    TransformRecord,
)
from csc.bags.writer import STORAGES, BagWriter, bag_path
from csc.config import Config, ExtractConfig
from csc.errors import CscError
from csc.extract import ExtractOptions, extract_drives
from csc.tables import INCOMPLETE, MANIFEST
from tests.factory import write_bag, write_usyd_drive
from tests.mcap_tools import rechunk
from tests.test_extract import FakeFactory, drive_records

STEM = "2018-03-08-14-30-00_Dataset_year"
ODO_COLUMNS = ("t", "t_receive", "speed_mps", "yaw_rate", "x", "y")
OUTCOMES = ("recovered", "refused", "traceback", "hang", "wrong")
CAMERA_HZ = 50.0  # above the test drives' 10 Hz cameras: every frame is kept
SECONDS = 0.6  # of recorded drive per case: small bags keep a case well under a second
CHUNK_BYTES = 16 << 10  # ROS1 / MCAP chunks of the truncated drives: many, as recorders'


# -- the cases ---------------------------------------------------------------------------------
@dataclass
class Built:
    """A damaged drive on disk and what a correct extraction of it must give."""

    bag: Path
    # the odometry rows the valid part implies (t, t_receive, speed, yaw_rate, x, y), or
    # None: compute them from the damaged file with a bare rosbags pass
    odometry: list[tuple[float, ...]] | None = None
    # the truncation's clean reference: recovered rows must be a prefix of these
    prefix_of: list[tuple[float, ...]] | None = None
    # rows that must have been skipped (and counted in the manifest)
    min_skipped: int = 0
    # USyd: the frame indices the video and frame_info allow, when known exactly
    frames: list[int] | None = None
    # USyd: frame k must show grey level(k) (the fake detector finds k % 3 persons)
    aligned: bool = False
    # USyd: frames frame_info names; the manifest must account for those not kept
    named: int | None = None
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Case:
    index: int
    family: str
    storage: str
    detect: bool
    seed: int

    @property
    def name(self) -> str:
        mode = "detect" if self.detect else "nodetect"
        return f"{self.index}:{self.family}/{self.storage}/{mode}/{self.seed}"


Builder = Callable[[Path, str, random.Random], Built]
FAMILIES: dict[str, tuple[Builder, tuple[str, ...]]] = {}


def family(*storages: str) -> Callable[[Builder], Builder]:
    def register(fn: Builder) -> Builder:
        FAMILIES[fn.__name__.removeprefix("f_")] = (fn, storages or STORAGES)
        return fn

    return register


def case(index: int, seed: int = 0) -> Case:
    """Case INDEX of SEED: families in turn, storage, detector and damage drawn from the seed."""
    names = sorted(FAMILIES)
    name = names[index % len(names)]
    rng = random.Random(f"{seed}:{index}")
    storages = FAMILIES[name][1]
    return Case(index, name, rng.choice(storages), rng.random() < 0.35, rng.randrange(1 << 30))


def cases(n: int, seed: int = 0) -> list[Case]:
    return [case(i, seed) for i in range(n)]


# -- reference odometry --------------------------------------------------------------------------
def _row(r: OdometryRecord) -> tuple[float, ...]:
    t = r.stamp_s if r.stamp_s > 0 else r.t_s
    return (t, r.t_s, r.speed_mps, r.yaw_rate_radps, float(r.position_m[0]), r.position_m[1])


def expected_odometry(records: list[Record]) -> list[tuple[float, ...]]:
    """What odometry.parquet must hold for these written records: finite rows, sorted by t."""
    rows = [
        _row(r)
        for r in sorted(records, key=lambda r: r.t_s)
        if isinstance(r, OdometryRecord)
        and math.isfinite(r.speed_mps + r.yaw_rate_radps + (r.stamp_s if r.stamp_s > 0 else r.t_s))
    ]
    return sorted(rows, key=lambda row: row[0])  # stable: ties keep the receive order


def bare_odometry(bag: Path) -> list[tuple[float, ...]]:
    """The odometry of a (damaged) bag read with rosbags alone, message by message."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if bag.suffix == ".bag" else Stores.LATEST)
    rows = []
    with AnyReader([bag], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.topic == "/zio/odometry/rear"]
        for conn, t_ns, data in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(data, conn.msgtype)
            except Exception:
                continue
            row = _odometry_row(msg, t_ns)
            if math.isfinite(row[0] + row[2] + row[3]):
                rows.append(row)
    return sorted(rows, key=lambda row: row[0])


def _odometry_row(msg: Any, t_ns: int) -> tuple[float, ...]:
    """(stamp or receive time, receive time, speed, yaw rate, x, y) of an Odometry message."""
    stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
    tw = msg.twist.twist
    t_s = t_ns * 1e-9
    return (
        stamp if stamp > 0 else t_s,
        t_s,
        float(tw.linear.x),
        float(tw.angular.z),
        float(msg.pose.pose.position.x),
        float(msg.pose.pose.position.y),
    )


def _odometry_rows(messages: list[tuple[str, int, Any]], ros1: bool) -> list[tuple[float, ...]]:
    """Odometry rows (as bare_odometry makes them) of raw (topic, time ns, bytes) messages."""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
    deserialize = store.deserialize_ros1 if ros1 else store.deserialize_cdr
    rows = []
    for topic, t_ns, data in messages:
        if topic != "/zio/odometry/rear":
            continue
        try:
            msg = deserialize(bytes(data), "nav_msgs/msg/Odometry")
        except Exception:
            continue
        row = _odometry_row(msg, t_ns)
        if math.isfinite(row[0] + row[2] + row[3]):
            rows.append(row)
    return sorted(rows, key=lambda row: row[0])


def recovered_odometry(bag: Path) -> list[tuple[float, ...]] | str:
    """The odometry an independent recovery reads of a bag rosbags refuses, or why none.

    ROS1: ROS's own `rosbag reindex` (Debian's python3-rosbag); MCAP: Foxglove's stream
    reader up to the first record it cannot read; sqlite3 (a whole file damaged inside;
    a cut one is judged against the clean drive): sqlite's own read of the messages
    table, row by row, up to the first row it cannot read.
    """
    import io

    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    from tests.ros1_bags import recover_with_rosbag, rosbag_missing

    target = data_file(bag)
    messages: list[tuple[str, int, Any]] = []
    if target.suffix == ".bag":
        if (why := rosbag_missing()) is not None:
            return why
        return _odometry_rows(recover_with_rosbag(target) or [], ros1=True)
    if target.suffix == ".mcap":
        topics: dict[int, str] = {}
        try:
            for record in StreamReader(io.BytesIO(target.read_bytes())).records:
                if isinstance(record, Channel):
                    topics[record.id] = record.topic
                elif isinstance(record, Message) and record.channel_id in topics:
                    messages.append((topics[record.channel_id], record.log_time, record.data))
        except Exception:
            pass  # the first record it cannot read ends what it reads
        return _odometry_rows(messages, ros1=False)
    if target.suffix == ".db3":  # a whole file damaged inside: sqlite's own row-by-row read
        import sqlite3

        db = sqlite3.connect(f"file:{target}?mode=ro&immutable=1", uri=True)
        try:
            names = dict(db.execute("SELECT id, name FROM topics"))
            for topic_id, t_ns, data in db.execute(
                "SELECT topic_id, timestamp, data FROM messages ORDER BY id"
            ):
                messages.append((str(names.get(topic_id)), t_ns, data))
        except sqlite3.DatabaseError:
            pass  # the first row it cannot read ends what it reads
        finally:
            db.close()
        return _odometry_rows(messages, ros1=False)
    return "no independent reader for this storage"


# -- damage ------------------------------------------------------------------------------------
def data_file(bag: Path) -> Path:
    if bag.is_file():
        return bag
    return next(p for p in sorted(bag.iterdir()) if p.suffix in (".mcap", ".db3"))


def flip(data: bytes, start: int, n: int, rng: random.Random) -> bytes:
    out = bytearray(data)
    for i in range(max(0, start), min(start + n, len(out))):
        out[i] ^= rng.randrange(1, 256)
    return bytes(out)


def topics_drive(
    folder: Path, storage: str, records: list[Record] | None = None, *, chunk_bytes: int = 0
) -> Built:
    records = drive_records(SECONDS) if records is None else records
    bag = write_bag(folder / STEM, records, storage, chunk_bytes=chunk_bytes)
    if chunk_bytes and storage == "mcap":  # rosbags' MCAP writer makes chunks of 1 MiB
        rechunk(data_file(bag), chunk_bytes)
    return Built(bag, odometry=expected_odometry(records))


def odometry_records(records: list[Record]) -> Iterator[tuple[int, OdometryRecord]]:
    for i, r in enumerate(records):
        if isinstance(r, OdometryRecord):
            yield i, r


@family()
def f_truncate(folder: Path, storage: str, rng: random.Random) -> Built:
    """Cut anywhere: what is before the cut is read (ROS1 bags and MCAP in small chunks, as
    recorders write them; sqlite3 by its pages)."""
    built = topics_drive(folder, storage, chunk_bytes=CHUNK_BYTES)
    target = data_file(built.bag)
    data = target.read_bytes()
    cut = rng.choice([rng.randrange(0, 200), rng.randrange(len(data) // 10, len(data))])
    target.write_bytes(data[:cut])
    return Built(built.bag, prefix_of=built.odometry, notes=[f"cut at {cut}/{len(data)}"])


@family()
def f_flip_header(folder: Path, storage: str, rng: random.Random) -> Built:
    built = topics_drive(folder, storage)
    target = data_file(built.bag)
    data = target.read_bytes()
    start = rng.randrange(0, min(len(data), 4096 if storage == "ros1" else 120))
    target.write_bytes(flip(data, start, rng.choice([1, 2, 8]), rng))
    return Built(built.bag, notes=[f"flipped at {start}"])


@family()
def f_flip_chunk(folder: Path, storage: str, rng: random.Random) -> Built:
    built = topics_drive(folder, storage)
    target = data_file(built.bag)
    data = target.read_bytes()
    start = rng.randrange(len(data) // 8, len(data))
    target.write_bytes(flip(data, start, rng.choice([1, 4, 16, 64, 256]), rng))
    return Built(built.bag, notes=[f"flipped at {start}"])


@family()
def f_flip_message(folder: Path, storage: str, rng: random.Random) -> Built:
    """Bytes flipped inside odometry messages (found by their child frame id)."""
    built = topics_drive(folder, storage)
    target = data_file(built.bag)
    data = target.read_bytes()
    marks = [i for i in range(len(data)) if data.startswith(b"base_link", i)]
    out = data
    for at in rng.sample(marks, min(len(marks), rng.randint(1, 4))):
        out = flip(out, at + rng.randrange(-24, 120), rng.choice([1, 2, 4]), rng)
    target.write_bytes(out)
    return Built(built.bag)


@family()
def f_nonfinite_odometry(folder: Path, storage: str, rng: random.Random) -> Built:
    records = drive_records(SECONDS)
    bad = [np.nan, np.inf, -np.inf]
    n = 0
    for i, r in list(odometry_records(records)):
        if rng.random() < 0.3:
            v, w, p = r.linear_mps.copy(), r.angular_radps.copy(), r.position_m.copy()
            which = rng.randrange(3)
            (v if which == 0 else w if which == 1 else p)[0 if which != 1 else 2] = rng.choice(bad)
            records[i] = dataclasses.replace(r, linear_mps=v, angular_radps=w, position_m=p)
            n += which != 2
    built = topics_drive(folder, storage, records)
    built.min_skipped = n
    return built


@family()
def f_time_backwards(folder: Path, storage: str, rng: random.Random) -> Built:
    """Header stamps that jump back (odometry, images, lidar); receive times stay in order."""
    records = drive_records(SECONDS)
    jump = rng.choice([0.005, 0.3, 5.0, 3600.0])
    for i, r in enumerate(records):
        if rng.random() < 0.25 and isinstance(r, OdometryRecord | ImageRecord | PointCloudRecord):
            records[i] = dataclasses.replace(r, stamp_s=r.stamp_s - jump)
    return topics_drive(folder, storage, records)


@family()
def f_nonfinite_lidar(folder: Path, storage: str, rng: random.Random) -> Built:
    records = drive_records(SECONDS)
    for i, r in enumerate(records):
        if isinstance(r, PointCloudRecord):
            pts = r.points.copy()
            for name in ("x", "y", "z"):
                mask = np.random.default_rng(rng.randrange(1 << 30)).random(len(pts)) < 0.2
                pts[name][mask] = rng.choice([np.nan, np.inf, -np.inf])
            records[i] = dataclasses.replace(r, points=pts)
    return topics_drive(folder, storage, records)


@family()
def f_zero_size_images(folder: Path, storage: str, rng: random.Random) -> Built:
    records = drive_records(SECONDS)
    for i, r in enumerate(records):
        if isinstance(r, ImageRecord) and rng.random() < 0.5:
            payload: Any = (
                CompressedPayload("jpeg", np.zeros(0, np.uint8))
                if rng.random() < 0.5
                else RawPayload("bgr8", 0, 0, 0, False, np.zeros(0, np.uint8))
            )
            topic = r.topic if isinstance(payload, CompressedPayload) else "/gmsl/A0/image_raw"
            records[i] = dataclasses.replace(r, payload=payload, topic=topic)
    return topics_drive(folder, storage, records)


@family()
def f_camera_info(folder: Path, storage: str, rng: random.Random) -> Built:
    """A CameraInfo with zero (or NaN, or negative) focal length, or a zero image size."""
    records = drive_records(SECONDS)
    for i, r in enumerate(records):
        if isinstance(r, CameraInfoRecord):
            k = r.k.copy()
            what = rng.randrange(4)
            if what < 3:
                k[0, 0] = k[1, 1] = [0.0, np.nan, -40.0][what]
                records[i] = dataclasses.replace(r, k=k, p=np.hstack([k, np.zeros((3, 1))]))
            else:
                records[i] = dataclasses.replace(r, width=0, height=0)
    return topics_drive(folder, storage, records)


@family()
def f_missing_topics(folder: Path, storage: str, rng: random.Random) -> Built:
    """No /tf_static, or no GPS, lidar or camera, or several of them."""
    gone = rng.sample(
        [TransformRecord, GpsRecord, PointCloudRecord, ImageRecord, CameraInfoRecord],
        rng.randint(1, 3),
    )
    records = [r for r in drive_records(SECONDS) if not isinstance(r, tuple(gone))]
    return topics_drive(folder, storage, records)


@family()
def f_empty_topics(folder: Path, storage: str, rng: random.Random) -> Built:
    """Topics with a connection but no messages (odometry among them, sometimes)."""
    records = drive_records(SECONDS)
    empty = rng.sample(
        [
            ("/zio/odometry/rear", "nav_msgs/msg/Odometry"),
            ("/ublox_gps/fix", "sensor_msgs/msg/NavSatFix"),
            ("/velodyne/front/points", "sensor_msgs/msg/PointCloud2"),
            ("/gmsl/A0/image_color/compressed", "sensor_msgs/msg/CompressedImage"),
            ("/tf_static", "tf2_msgs/msg/TFMessage"),
        ],
        rng.randint(1, 3),
    )
    topics = {t for t, _ in empty}
    kept = [r for r in records if r.topic not in topics]
    path = bag_path(folder / STEM, storage)
    with BagWriter(path, storage=storage) as writer:
        for topic, msgtype in empty:
            writer._writer.add_connection(topic, msgtype, typestore=writer.store)
        tfs = [r for r in kept if isinstance(r, TransformRecord)]
        if tfs:
            writer.write_tf_static("/tf_static", tfs, t_s=tfs[0].t_s)
        for r in kept:
            if not isinstance(r, TransformRecord):
                writer.write(r)
    return Built(path, odometry=expected_odometry(kept))


@family()
def f_empty_bag(folder: Path, storage: str, rng: random.Random) -> Built:
    """A bag with no messages at all, or a zero-byte file."""
    path = bag_path(folder / STEM, storage)
    with BagWriter(path, storage=storage):
        pass
    if rng.random() < 0.5:
        data_file(path).write_bytes(b"")
    return Built(path, odometry=[])


# -- the USyd layout -----------------------------------------------------------------------------
def video(folder: Path) -> Path:
    return folder / f"{STEM}-A0.h264"


def usyd_reference(folder: Path, bag: Path, counters: list[int], n_video: int) -> Built:
    """Frames the sequential cursor hands out: increasing counters below the video's length
    (those past its end are missing: the drive is recovered, not refused)."""
    frames, last = [], -1
    for c in counters:
        if c > last:
            if c < n_video:
                frames.append(c)
            last = c
    return Built(bag, frames=frames, aligned=True, named=_named(counters))


def _named(counters: list[int]) -> int:
    """Frames a sequential read sees named: the counters that rise above all before them."""
    n, last = 0, -1
    for c in counters:
        if c > last:
            n, last = n + 1, c
    return n


@family("ros1", "mcap")
def f_usyd_counters(folder: Path, storage: str, rng: random.Random) -> Built:
    """frame_info counters that skip, repeat and go backwards."""
    counters, c = [], 0
    for _ in range(rng.randint(3, 9)):
        counters.append(c)
        c = max(0, c + rng.choice([1, 1, 1, 2, 3, 0, -1, -2]))
    n_video = max(counters) + 1
    bag = write_usyd_drive(folder, counters=counters, storage=storage, video_frames=n_video)
    return usyd_reference(folder, bag, counters, n_video)


@family("ros1", "mcap")
def f_usyd_short_video(folder: Path, storage: str, rng: random.Random) -> Built:
    n = rng.randint(3, 9)
    n_video = rng.randint(0, n - 1)
    bag = write_usyd_drive(folder, n_frames=n, storage=storage, video_frames=max(n_video, 1))
    if n_video == 0:
        video(folder).write_bytes(b"")
    return usyd_reference(folder, bag, list(range(n)), n_video)


@family("ros1", "mcap")
def f_usyd_damaged_video(folder: Path, storage: str, rng: random.Random) -> Built:
    """Cut or flipped anywhere: the frames kept are the intact drive's frames with those
    counters (the fake detector's counts follow the grey level), the others are missing."""
    n = rng.randint(3, 9)
    bag = write_usyd_drive(folder, n_frames=n, storage=storage)
    data = video(folder).read_bytes()
    if rng.random() < 0.5:
        cut = rng.randrange(len(data))
        video(folder).write_bytes(data[:cut])
        note = f"video cut at {cut}/{len(data)}"
    else:
        at, size = rng.randrange(len(data)), rng.choice([1, 8, 64])
        video(folder).write_bytes(flip(data, at, size, rng))
        note = f"video flipped at {at} ({size} B of {len(data)})"
    return Built(bag, aligned=True, named=n, notes=[note])


@family("ros1", "mcap")
def f_usyd_damaged_bag(folder: Path, storage: str, rng: random.Random) -> Built:
    n = rng.randint(3, 9)
    bag = write_usyd_drive(folder, n_frames=n, storage=storage)
    target = data_file(bag)
    if rng.random() < 0.5:
        if storage == "mcap":  # in small chunks, as recorders write them
            rechunk(target, CHUNK_BYTES)
        data = target.read_bytes()
        clean = bare_odometry(bag)
        cut = rng.randrange(len(data))
        target.write_bytes(data[:cut])
        return Built(bag, prefix_of=clean, notes=[f"cut at {cut}/{len(data)}"])
    data = target.read_bytes()
    target.write_bytes(flip(data, rng.randrange(len(data)), rng.choice([1, 4, 32]), rng))
    return Built(bag)


@family("ros1", "mcap")
def f_usyd_camera_clock(folder: Path, storage: str, rng: random.Random) -> Built:
    """A camera clock far from ROS time (bias corrected) or jumping back (frames dropped)."""
    n = rng.randint(4, 9)
    bag = write_usyd_drive(
        folder, n_frames=n, storage=storage, camera_offset_s=rng.choice([-3600.0, 0.0, 7200.0])
    )
    return Built(bag, frames=list(range(n)), aligned=True)


# -- running one case ----------------------------------------------------------------------------
@dataclass
class Verdict:
    outcome: str
    detail: str = ""
    seconds: float = 0.0


def tree_hash(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def _rows(table: Any) -> list[tuple[float, ...]]:
    cols = [table[c].to_numpy(zero_copy_only=False) for c in ODO_COLUMNS]
    return [tuple(float(v) for v in row) for row in zip(*cols, strict=True)]


def _same_rows(got: list[tuple[float, ...]], want: list[tuple[float, ...]]) -> bool:
    if len(got) != len(want):
        return False
    if not got:
        return True
    a, b = np.array(got), np.array(want)
    return bool(np.allclose(a, b, rtol=0, atol=1e-6, equal_nan=True))


def check_tables(built: Built, folder: Path, detect: bool) -> str | None:
    """Why the recovered tables are wrong, or None when they are right."""
    manifest = json.loads((folder / MANIFEST).read_text())
    odo = pq.read_table(folder / "odometry.parquet")
    frames = pq.read_table(folder / "frames.parquet").to_pandas()
    t = odo["t"].to_numpy()
    speed = odo["speed_mps"].to_numpy()
    if len(t) > 1 and not (np.diff(t) >= 0).all():
        return "odometry t not sorted"
    if not np.isfinite(speed).all() or not np.isfinite(odo["yaw_rate"].to_numpy()).all():
        return "non-finite speed or yaw rate in odometry"
    if not np.allclose(odo["speed_kph"].to_numpy(), speed * 3.6):
        return "speed_kph != 3.6 speed_mps"
    if manifest["counts"]["odometry"] != odo.num_rows:
        return "manifest odometry count differs from the table"
    if manifest["counts"]["frames"] != len(frames):
        return "manifest frame count differs from the table"
    if sum(manifest["skipped"].values()) < built.min_skipped:
        return f"manifest counts {manifest['skipped']} skips, expected >= {built.min_skipped}"
    rows = _rows(odo)
    if built.odometry is not None and not _same_rows(rows, built.odometry):
        return f"odometry: {len(rows)} rows, the written records imply {len(built.odometry)}"
    if built.prefix_of is not None and not _same_rows(rows, built.prefix_of[: len(rows)]):
        return "odometry rows are not a prefix of the clean drive's"
    if built.odometry is None and built.prefix_of is None:
        try:
            reference = bare_odometry(built.bag)
        except Exception as err:  # read by csc's recovery scan: an independent recovery
            recovered = recovered_odometry(built.bag)
            if isinstance(recovered, str):
                return f"csc recovered a drive a bare reader cannot read ({err!r}; {recovered})"
            reference = recovered
        if not _same_rows(rows, reference):
            return f"odometry: {len(rows)} rows, a bare reader gives {len(reference)}"
    for _cam, group in frames.groupby("camera"):
        if not (np.diff(group["t"].to_numpy()) > 0).all():
            return "frames of a camera not in increasing time"
        if group["frame_index"].duplicated().any():
            return "a frame index repeats"
    if built.frames is not None and frames["frame_index"].tolist() != built.frames:
        return f"frames {frames['frame_index'].tolist()}, expected {built.frames}"
    if built.named is not None:
        videos = (manifest.get("recovered") or {}).get("videos", {})
        missing = sum(v["frames_missing"] for v in videos.values())
        if len(frames) + missing != built.named:
            return f"{len(frames)} frames kept and {missing} missing of {built.named} named"
    if built.aligned and detect:
        want = [k % 10 % 3 for k in frames["frame_index"]]  # level() repeats every 10
        if frames["n_persons"].tolist() != want:
            return "video frames out of step with frame_info (wrong images detected)"
    return None


def run_case(c: Case, root: Path) -> Verdict:
    """Build case C under ROOT, extract it, and judge the outcome (never raises)."""
    start = time.perf_counter()
    builder = FAMILIES[c.family][0]
    inputs, out = root / "bags", root / "data"
    shutil.rmtree(root, ignore_errors=True)
    inputs.mkdir(parents=True)
    built = builder(inputs, c.storage, random.Random(c.seed))
    before = tree_hash(inputs)
    config = Config(
        extract=ExtractConfig(detect=c.detect),
        detector=dataclasses.replace(Config().detector, camera_hz=CAMERA_HZ),
    )
    options = ExtractOptions(detector=FakeFactory()) if c.detect else None
    try:
        (result,) = extract_drives([built.bag], out=out, config=config, options=options)
    except CscError as err:
        verdict = _refused(str(err), built)
    except Exception as err:
        verdict = Verdict("traceback", f"{type(err).__name__}: {err}")
    else:
        if result.status == "done":
            why = check_tables(built, out / result.drive, c.detect)
            verdict = Verdict("wrong", why) if why else Verdict("recovered")
        elif result.error.startswith("internal error"):
            verdict = Verdict("traceback", result.error)
        else:
            verdict = _refused(result.error, built)
    leftovers = [p.name for p in out.rglob("*") if p.name.endswith(".tmp") or p.name == INCOMPLETE]
    if verdict.outcome in ("recovered", "refused") and leftovers:
        verdict = Verdict("wrong", f"left behind {leftovers}")
    if verdict.outcome in ("recovered", "refused") and tree_hash(inputs) != before:
        verdict = Verdict("wrong", "an input file was modified")
    if built.notes and verdict.detail:
        verdict.detail += f" ({'; '.join(built.notes)})"
    verdict.seconds = time.perf_counter() - start
    return verdict


def _refused(error: str, built: Built) -> Verdict:
    named = str(built.bag) in error or str(built.bag.parent) in error
    if "\n" in error or not named:
        return Verdict("traceback", f"unclear refusal: {error!r}")
    return Verdict("refused", error)


# -- the worker process and the figure ---------------------------------------------------------
def _worker() -> None:
    """Run cases named on stdin (JSON lines), one verdict line each on the real stdout."""
    channel = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # anything printed by a library goes to stderr, not into the protocol
    root = Path(tempfile.mkdtemp(prefix="csc-fuzz-"))
    try:
        for line in sys.stdin:
            job = json.loads(line)
            c = case(job["index"], job["seed"])
            verdict = run_case(c, root / "case")
            channel.write(json.dumps({"index": c.index, **dataclasses.asdict(verdict)}) + "\n")
    finally:
        shutil.rmtree(root, ignore_errors=True)


class Pool:
    """One worker process; a case past its time limit kills it (a hang) and starts another."""

    def __init__(self, log: Path | None) -> None:
        self.log = log
        self.proc: subprocess.Popen[str] | None = None

    def _start(self) -> subprocess.Popen[str]:
        if self.proc is None or self.proc.poll() is not None:
            err = self.log.open("a") if self.log else subprocess.DEVNULL
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "tests.fuzz", "--worker"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err,
                text=True,
                cwd=Path(__file__).resolve().parents[1],
            )
        return self.proc

    def run(self, c: Case, seed: int, timeout_s: float) -> Verdict:
        proc = self._start()
        assert proc.stdin is not None and proc.stdout is not None
        proc.stdin.write(json.dumps({"index": c.index, "seed": seed}) + "\n")
        proc.stdin.flush()
        ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
        line = proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            if not ready:
                return Verdict("hang", f"no verdict within {timeout_s:g} s", timeout_s)
            return Verdict("traceback", "the worker process died")
        data = json.loads(line)
        return Verdict(data["outcome"], data["detail"], data["seconds"])

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


def figure(verdicts: dict[Case, Verdict]) -> str:
    tally = Counter(v.outcome for v in verdicts.values())
    layouts = Counter("usyd" if c.family.startswith("usyd") else c.storage for c in verdicts)
    lines = [
        f"fuzzed inputs tried: {len(verdicts)} "
        f"({', '.join(f'{k} {v}' for k, v in sorted(layouts.items()))}; "
        f"{sum(c.detect for c in verdicts)} with the fake detector and fusion)",
        f"  recovered (tables equal the reference, skips counted): {tally['recovered']}",
        f"  refused cleanly (one line naming the file):             {tally['refused']}",
        f"  tracebacks (must be 0):                                 {tally['traceback']}",
        f"  hangs (must be 0):                                      {tally['hang']}",
        f"  tables differing from the reference (must be 0):        {tally['wrong']}",
    ]
    by_family: dict[str, Counter[str]] = {}
    for c, v in verdicts.items():
        by_family.setdefault(c.family, Counter())[v.outcome] += 1
    lines.append(
        "  per family: " + "; ".join(f"{f} {dict(n)}" for f, n in sorted(by_family.items()))
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tests.fuzz", description=__doc__)
    parser.add_argument("--cases", type=int, default=600)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=30.0, help="seconds per case")
    parser.add_argument("--only", type=int, action="append", help="run only case N")
    parser.add_argument(
        "--family", action="append", choices=sorted(FAMILIES), help="run only this family's cases"
    )
    parser.add_argument("--log", type=Path, help="append the workers' stderr here")
    parser.add_argument("-v", "--verbose", action="store_true", help="print every verdict")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.worker:
        _worker()
        return 0
    todo = [case(i, args.seed) for i in args.only] if args.only else cases(args.cases, args.seed)
    todo = [c for c in todo if not args.family or c.family in args.family]
    pool = Pool(args.log)
    verdicts: dict[Case, Verdict] = {}
    start = time.monotonic()
    try:
        for n, c in enumerate(todo, 1):
            v = verdicts[c] = pool.run(c, args.seed, args.timeout)
            bad = v.outcome in ("traceback", "hang", "wrong")
            if bad or args.verbose:
                print(f"{v.outcome:9} {c.name}  {v.detail}", flush=True)
            if n % 50 == 0:
                print(f"... {n}/{len(todo)} cases, {time.monotonic() - start:.0f} s", flush=True)
    finally:
        pool.stop()
    print(figure(verdicts))
    print(f"({time.monotonic() - start:.0f} s, seed {args.seed})")
    failed = sum(v.outcome in ("traceback", "hang", "wrong") for v in verdicts.values())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

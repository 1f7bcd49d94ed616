"""`csc repair IN OUT`: an indexed copy of everything a bag's recovery scan can read.

What `rosbag reindex` does, without ROS, and never in place: IN is only read; OUT is
written beside itself under a temporary name and renamed when complete. OUT is of IN's
storage: a ROS1 bag (rosbags' writer: connection headers and message bytes as IN has
them, IN's chunk compression), an MCAP (Foxglove's writer: IN's profile, schemas,
channels and chunk compression), a sqlite3 database (a fresh one: IN's tables and
indexes, every row that can be read, csc.bags.sqlite_pages where sqlite cannot), or a
ROS2 folder (each storage file so repaired, and a fresh metadata.yaml listing what they
hold). The messages are copied in log-time order, a few chunks in memory at a time.
"""

from __future__ import annotations

import shutil
import sqlite3
from collections import Counter
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Ros1Writer
from ruamel.yaml import YAML

from csc.atomic import atomic_path
from csc.bags.drive import is_ros1_bag
from csc.bags.mcap_scan import McapScanSource
from csc.bags.ros1_scan import Ros1ScanSource
from csc.bags.scan import ACTIVE, SqliteScanSource, data_files
from csc.bags.source import normalise_type
from csc.errors import BagError


@dataclass(frozen=True)
class Repaired:
    """What `repair` wrote: messages copied, and IN's bytes that no complete record held."""

    out: Path
    messages: int
    lost_bytes: int
    # (topic, type) → messages written, and the log-time span written (ROS2 storages)
    topics: dict[tuple[str, str], int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0

    def line(self) -> str:
        """The one line `csc repair` prints."""
        return (
            f"{self.out}: {self.messages} messages written, "
            f"≈ {self.lost_bytes} bytes of the input lost"
        )


def repair(src: Path, out: Path) -> Repaired:
    """Write OUT, an indexed copy of what can be read of SRC (which is never modified)."""
    if not src.is_file() and not src.is_dir():
        raise BagError(
            f"{src}: no such bag (csc repair takes a .bag, .bag.active, .mcap, .db3 "
            "or a ROS2 folder)"
        )
    if out.exists() or (src.resolve() == out.resolve()):
        raise BagError(f"{out}: already exists; csc repair never overwrites, give a new name")
    try:
        if src.is_dir():
            return _folder(src, out)
        if is_ros1_bag(src):
            return _ros1(src, out)
        if src.suffix == ".mcap":
            return _mcap(src, out)
        if src.suffix == ".db3":
            return _sqlite(src, out)
    except BagError:
        raise
    except Exception as err:  # the scans raise several types for what they cannot read
        text = " ".join(str(err).split())[:200] or type(err).__name__
        raise BagError(f"{src}: cannot repair ({text}); re-copy the file") from None
    raise BagError(f"{src}: not a bag file csc can repair (.bag, {ACTIVE}, .mcap or .db3)")


def _ros1(src: Path, out: Path) -> Repaired:
    source = Ros1ScanSource(src)
    try:
        compressions = Counter(c.compression for c in source.chunks)
        written = 0
        with atomic_path(out) as tmp:
            writer = Ros1Writer(tmp)
            kind = compressions.most_common(1)[0][0] if compressions else "none"
            if kind in ("bz2", "lz4"):
                writer.set_compression(Ros1Writer.CompressionFormat[kind.upper()])
            with writer:
                conns = {}
                for cid, conn in sorted(source.connections.items()):
                    latching = conn.header.get("latching")
                    callerid = conn.header.get("callerid")
                    conns[cid] = writer.add_connection(
                        conn.topic,
                        conn.msgtype,
                        msgdef=conn.msgdef,
                        md5sum=conn.md5sum,
                        callerid=callerid.decode() if callerid is not None else None,
                        latching=int(latching.decode() or 0) if latching is not None else None,
                    )
                for conn, t_ns, data in source.raw_messages(conns):
                    writer.write(conns[conn.id], t_ns, bytes(data))
                    written += 1
        return Repaired(out, written, source.recovery.lost_bytes)
    finally:
        source.close()


_MCAP_COMPRESSION = {"": CompressionType.NONE, "lz4": CompressionType.LZ4}


def _mcap(src: Path, out: Path) -> Repaired:
    source = McapScanSource(src)
    try:
        kinds = Counter(s.compression for s in source.segments if s.compression is not None)
        kind = kinds.most_common(1)[0][0] if kinds else "zstd"
        written = 0
        with atomic_path(out) as tmp, tmp.open("wb") as f:
            writer = McapWriter(f, compression=_MCAP_COMPRESSION.get(kind, CompressionType.ZSTD))
            writer.start(profile=source.profile, library="csc repair")
            schemas = {
                sid: writer.register_schema(s.name, s.encoding, s.data)
                for sid, s in sorted(source.schemas.items())
            }
            channels = {
                cid: writer.register_channel(
                    c.topic, c.message_encoding, schemas.get(c.schema_id, 0), c.metadata
                )
                for cid, c in sorted(source.channels.items())
            }
            counts: Counter[tuple[str, str]] = Counter()
            span = [2**63, 0]
            for channel, log_time, publish_time, data in source.raw_messages(channels):
                writer.add_message(channels[channel.id], log_time, bytes(data), publish_time)
                schema = source.schemas.get(channel.schema_id)
                counts[channel.topic, schema.name if schema is not None else ""] += 1
                span = [min(span[0], log_time), max(span[1], log_time)]
                written += 1
            writer.finish()  # type: ignore[no-untyped-call]
        start = span[0] if written else 0
        return Repaired(out, written, source.recovery.lost_bytes, dict(counts), start, span[1])
    finally:
        source.close()


def _sqlite(src: Path, out: Path) -> Repaired:
    source = SqliteScanSource(src)
    try:
        declared = source.schema()
        tables = [(n, q) for t, n, q in declared if t == "table" and not n.startswith("sqlite_")]
        if "messages" not in {n for n, _ in tables}:
            raise BagError(f"{src}: no messages table can be read; re-copy the file")
        written = 0
        topics: dict[int, tuple[str, str]] = {}
        with atomic_path(out) as tmp:
            copy = sqlite3.connect(tmp)
            try:
                for name, sql in tables:
                    copy.execute(sql)
                    if name == "messages":
                        continue
                    rows = source.table_rows(name)
                    if name == "topics":
                        topics = {int(r[0]): (str(r[1]), str(r[2])) for r in rows}
                    if rows:
                        marks = ",".join("?" * len(rows[0]))
                        copy.executemany(f'INSERT INTO "{name}" VALUES ({marks})', rows)
                counts: Counter[int] = Counter()
                span = [2**63, 0]
                for row in source.message_rows():  # (id, topic id, time, data), time order
                    copy.execute("INSERT INTO messages VALUES (?, ?, ?, ?)", row)
                    counts[row[1]] += 1
                    span = [min(span[0], row[2]), max(span[1], row[2])]
                    written += 1
                for kind, _, sql in declared:
                    if kind == "index":
                        copy.execute(sql)
                copy.commit()
            finally:
                copy.close()
        lost = source.recovery.lost_bytes if source.recovery is not None else 0
        listed = {topics[t]: n for t, n in counts.items() if t in topics}
        return Repaired(out, written, lost, listed, span[0] if written else 0, span[1])
    finally:
        source.close()


def _folder(src: Path, out: Path) -> Repaired:
    """A ROS2 folder: each of its storage files repaired into OUT, and a metadata.yaml that
    lists what they hold (IN's own may be missing, or disagree with its files)."""
    files = data_files(src)
    if not files:
        raise BagError(f"{src}: no .db3 or .mcap files in the folder; nothing to repair")
    done: list[Repaired] = []
    with atomic_path(out) as tmp:
        try:
            tmp.mkdir()
            for file in files:
                done.append(repair(file, tmp / file.name))
            (tmp / "metadata.yaml").write_text(_metadata(files, done))
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return Repaired(out, sum(d.messages for d in done), sum(d.lost_bytes for d in done))


def _metadata(files: list[Path], done: list[Repaired]) -> str:
    """rosbag2's metadata.yaml (version 9, as rosbags' writer writes it) of the repaired
    files DONE (of storage files FILES)."""
    storage = "mcap" if any(f.suffix == ".mcap" for f in files) else "sqlite3"
    counts: Counter[tuple[str, str]] = Counter()
    for d in done:
        counts.update(d.topics)
    timed = [d for d in done if d.messages]
    start = min((d.start_ns for d in timed), default=0)
    end = max((d.end_ns for d in timed), default=0)
    info = {
        "version": 9,
        "storage_identifier": storage,
        "relative_file_paths": [f.name for f in files],
        "duration": {"nanoseconds": max(0, end - start)},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(d.messages for d in done),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": name,
                    "type": normalise_type(msgtype),
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [],
                    "type_description_hash": "",
                },
                "message_count": n,
            }
            for (name, msgtype), n in sorted(counts.items())
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [
            {
                "path": f.name,
                "starting_time": {"nanoseconds_since_epoch": d.start_ns},
                "duration": {"nanoseconds": max(0, d.end_ns - d.start_ns)},
                "message_count": d.messages,
            }
            for f, d in zip(files, done, strict=True)
        ],
        "custom_data": None,
        "ros_distro": "csc repair",
    }
    writer = YAML(typ="safe")  # as rosbags' writer writes it
    writer.default_flow_style = False
    text = StringIO()
    writer.dump({"rosbag2_bagfile_information": info}, text)
    return text.getvalue()

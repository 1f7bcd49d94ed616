"""`csc repair IN OUT`: an indexed copy of everything a bag's recovery scan can read.

What `rosbag reindex` does, without ROS, and never in place: IN is only read; OUT is
written beside itself under a temporary name and renamed when complete. OUT is of IN's
storage: a ROS1 bag (rosbags' writer: connection headers and message bytes as IN has
them, IN's chunk compression), an MCAP (Foxglove's writer: IN's profile, schemas,
channels and chunk compression), or a sqlite3 database (IN's tables, the rows sqlite can
read). The messages are copied in log-time order, a few chunks in memory at a time.
"""

from __future__ import annotations

import sqlite3
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.rosbag1 import Writer as Ros1Writer

from csc.atomic import atomic_path
from csc.bags.drive import is_ros1_bag
from csc.bags.mcap_scan import McapScanSource
from csc.bags.ros1_scan import Ros1ScanSource
from csc.bags.scan import ACTIVE
from csc.errors import BagError


@dataclass(frozen=True)
class Repaired:
    """What `repair` wrote: messages copied, and IN's bytes that no complete record held."""

    out: Path
    messages: int
    lost_bytes: int

    def line(self) -> str:
        """The one line `csc repair` prints."""
        return (
            f"{self.out}: {self.messages} messages written, "
            f"≈ {self.lost_bytes} bytes of the input lost"
        )


def repair(src: Path, out: Path) -> Repaired:
    """Write OUT, an indexed copy of what can be read of SRC (which is never modified)."""
    if not src.is_file():
        raise BagError(
            f"{src}: no such bag file (csc repair takes a .bag, .bag.active, .mcap or .db3)"
        )
    if out.exists() or (src.resolve() == out.resolve()):
        raise BagError(f"{out}: already exists; csc repair never overwrites, give a new name")
    try:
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
            for channel, log_time, publish_time, data in source.raw_messages(channels):
                writer.add_message(channels[channel.id], log_time, bytes(data), publish_time)
                written += 1
            writer.finish()  # type: ignore[no-untyped-call]
        return Repaired(out, written, source.recovery.lost_bytes)
    finally:
        source.close()


def _sqlite(src: Path, out: Path) -> Repaired:
    db = sqlite3.connect(f"file:{src}?mode=ro&immutable=1", uri=True)
    written = 0
    try:
        tables = db.execute(
            "SELECT name, sql FROM sqlite_master WHERE type = 'table' AND sql IS NOT NULL"
        ).fetchall()
        indexes = db.execute(
            "SELECT sql FROM sqlite_master WHERE type = 'index' AND sql IS NOT NULL"
        ).fetchall()
        with atomic_path(out) as tmp:
            copy = sqlite3.connect(tmp)
            try:
                for name, sql in tables:
                    copy.execute(sql)
                    if name == "messages":
                        continue
                    try:
                        rows = db.execute(f'SELECT * FROM "{name}"').fetchall()
                    except sqlite3.DatabaseError:
                        continue
                    if rows:
                        marks = ",".join("?" * len(rows[0]))
                        copy.executemany(f'INSERT INTO "{name}" VALUES ({marks})', rows)
                try:
                    for row in db.execute(
                        "SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"
                    ):
                        copy.execute("INSERT INTO messages VALUES (?, ?, ?, ?)", row)
                        written += 1
                except sqlite3.DatabaseError:
                    pass  # the first row sqlite cannot read ends the copy
                for (sql,) in indexes:
                    copy.execute(sql)
                copy.commit()
            finally:
                copy.close()
    finally:
        db.close()
    return Repaired(out, written, 0)

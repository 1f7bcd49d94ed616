"""ROS1 bags without their index, or cut short, read by a linear scan of their records.

A recorder killed mid-drive leaves a bag (often still named `.bag.active`) whose header
says `index_pos=0`, with no connection or chunk-info records at its end; a copy cut short
loses its end. Bag format 2.0 is a sequence of records (header length, header fields
`name=value`, data length, data): the bag header, then chunks (none, bz2 or lz4), each
followed by one index-data record per connection it holds; the index (connections, chunk
infos) at the end. Connection records (topic, type, md5sum, message definition) and
message-data records (connection id, time) live inside the chunks.

The scan keeps a chunk when the chunk and the index-data records written after it are
complete, which is what ROS's own `rosbag reindex` keeps: only an incomplete last chunk
(and what follows it) is lost. Opening walks the top-level records only: the index-data
records give each chunk's connections, message counts and time span, and a chunk is
decompressed at open only where it introduces a connection (its connection records) or
its index records are missing. The messages are then read chunk by chunk in log-time
order (csc.bags.recovery.merge_chunks), deserialised with a typestore built from the
definitions the bag carries, as rosbags' AnyReader does for an indexed bag.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from typing import Any

import lz4.frame
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from csc.bags.recovery import Recovery, in_span, merge_chunks
from csc.bags.source import FileSource, RawMessage, TopicInfo, normalise_type

MAGIC = b"#ROSBAG V2.0\n"
OP_MSG_DATA, OP_BAG_HEADER, OP_INDEX_DATA, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = range(2, 8)
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<II")
_INDEX_ENTRY = struct.Struct("<III")  # sec, nsec, offset in the chunk
_PEEK = 4096  # bytes read at a record's start: its header, usually all of it


class Ros1FormatError(ValueError):
    """The file breaks bag format 2.0 where csc reads it."""


def parse_fields(header: bytes | memoryview) -> dict[str, bytes]:
    """A record header's `name=value` fields (values raw bytes)."""
    fields: dict[str, bytes] = {}
    pos, end = 0, len(header)
    while pos < end:
        if pos + 4 > end:
            raise Ros1FormatError("record header field cut short")
        (size,) = _U32.unpack_from(header, pos)
        pos += 4
        if pos + size > end:
            raise Ros1FormatError("record header field runs past the header")
        item = bytes(header[pos : pos + size])
        pos += size
        name, sep, value = item.partition(b"=")
        if not sep:
            raise Ros1FormatError("record header field without '='")
        fields[name.decode("ascii", "replace")] = value
    return fields


def _u32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name)
    if value is None or len(value) != 4:
        raise Ros1FormatError(f"record header lacks a 4-byte {name!r}")
    return int(_U32.unpack(value)[0])


def _time_ns(value: bytes) -> int:
    sec, nsec = _TIME.unpack(value)
    return int(sec) * 1_000_000_000 + int(nsec)


@dataclass(frozen=True)
class Connection:
    """One connection of a bag: its topic, (normalised) type and the header it was recorded with."""

    id: int
    topic: str
    msgtype: str
    md5sum: str
    msgdef: str
    header: dict[str, bytes]


@dataclass(frozen=True)
class _Record:
    """A top-level record's header, where its data starts and how long it is (None: cut)."""

    pos: int
    op: int
    fields: dict[str, bytes]
    data_pos: int
    data_len: int | None


@dataclass
class Chunk:
    """One complete chunk: where its data is and what its index-data records say."""

    pos: int
    compression: str
    size: int  # uncompressed bytes
    data_pos: int
    data_len: int  # stored bytes
    counts: Counter[int] = field(default_factory=Counter)  # messages per connection
    start_ns: int = 0
    end_ns: int = 0
    indexed: bool = False  # its index-data records were found


def decompress(compression: str, data: bytes, size: int) -> bytes:
    """A chunk's records from its stored bytes."""
    if compression == "none":
        out = data
    elif compression == "lz4":
        out = lz4.frame.decompress(data)
    elif compression == "bz2":
        out = bz2.decompress(data)
    else:
        raise Ros1FormatError(f"unsupported chunk compression {compression!r}")
    if len(out) != size:
        raise Ros1FormatError(f"chunk decompressed to {len(out)} bytes, its header says {size}")
    return out


def chunk_records(data: bytes) -> Iterator[tuple[int, dict[str, bytes], int, int]]:
    """The records of a decompressed chunk as (op, header fields, data start, data end)."""
    pos, end = 0, len(data)
    while pos < end:
        if pos + 4 > end:
            raise Ros1FormatError("record cut short inside a chunk")
        (hlen,) = _U32.unpack_from(data, pos)
        hstart = pos + 4
        dpos = hstart + hlen + 4
        if dpos > end:
            raise Ros1FormatError("record header runs past its chunk")
        fields = parse_fields(memoryview(data)[hstart : hstart + hlen])
        (dlen,) = _U32.unpack_from(data, dpos - 4)
        pos = dpos + dlen
        if pos > end:
            raise Ros1FormatError("record data runs past its chunk")
        op = fields.get("op", b"")
        yield (op[0] if len(op) == 1 else -1), fields, dpos, pos


def connection_from(fields: dict[str, bytes], data: bytes | memoryview) -> Connection:
    """A connection record (header: conn, topic; data: the connection header)."""
    conn = _u32(fields, "conn")
    header = parse_fields(data)
    topic = fields.get("topic", header.get("topic", b"")).decode("utf-8", "replace")
    msgtype = header.get("type", b"").decode("utf-8", "replace")
    return Connection(
        conn,
        topic,
        normalise_type(msgtype),
        header.get("md5sum", b"").decode("ascii", "replace"),
        header.get("message_definition", b"").decode("utf-8", "replace"),
        header,
    )


class Ros1ScanSource(FileSource):
    """One ROS1 bag read without its index: topics, time span and messages in one pass.

    `recovery` says how much was read and how many bytes at the end were lost.
    """

    # -- the walk over the top-level records -------------------------------------------------
    def _record(self, pos: int) -> _Record | None:
        """The record at `pos`, None when its header is not all there."""
        head = os.pread(self._fd, _PEEK, pos)
        if len(head) < 4:
            return None
        (hlen,) = _U32.unpack_from(head, 0)
        if hlen > self.size:
            raise Ros1FormatError(f"record at {pos} has a {hlen}-byte header")
        if len(head) < 8 + hlen:
            head = os.pread(self._fd, 8 + hlen, pos)
        if len(head) < 4 + hlen:
            return None
        fields = parse_fields(memoryview(head)[4 : 4 + hlen])
        op = fields.get("op", b"")
        if len(op) != 1:
            raise Ros1FormatError(f"record at {pos} has no op")
        data_len = _U32.unpack_from(head, 4 + hlen)[0] if len(head) >= 8 + hlen else None
        return _Record(pos, op[0], fields, pos + 8 + hlen, data_len)

    def _open(self) -> None:
        self._fd = self._file.fileno()
        self.size = os.fstat(self._fd).st_size
        if os.pread(self._fd, len(MAGIC), 0) != MAGIC:
            raise Ros1FormatError("not a ROS1 bag (format 2.0)")
        header = self._record(len(MAGIC))
        if header is None or header.op != OP_BAG_HEADER or header.data_len is None:
            raise Ros1FormatError("the bag header record is cut short")
        self.connections: dict[int, Connection] = {}
        self.chunks: list[Chunk] = []
        pos = header.data_pos + header.data_len
        valid_end = pos
        while pos < self.size:
            record = self._record(pos)
            if record is None or record.op != OP_CHUNK or record.data_len is None:
                break  # what follows the last complete chunk is not another chunk
            chunk = Chunk(
                pos,
                record.fields.get("compression", b"").decode("ascii", "replace"),
                _u32(record.fields, "size"),
                record.data_pos,
                record.data_len,
            )
            end = self._follow(chunk, record.data_pos + record.data_len)
            if end is None:
                break
            self.chunks.append(chunk)
            pos = valid_end = end
        self._survey()
        messages = sum(sum(c.counts.values()) for c in self.chunks)
        self.recovery = Recovery(messages, self.end_s, max(0, self.size - valid_end), self.size)

    def _follow(self, chunk: Chunk, pos: int) -> int | None:
        """Read the records after a chunk's data up to the next chunk; None if cut short.

        As `rosbag reindex` does: index-data records give the chunk's messages; other
        records (the index at the end) are skipped; where the file ends after them, the
        chunk counts only if its index records list all its messages.
        """
        if pos > self.size:
            return None
        record = self._record(pos)
        in_index = False  # past the chunk's index records, into the bag's index at the end
        while True:
            if record is not None and record.op == OP_CHUNK:
                return record.pos  # its header is all there: the chunk before it is complete
            if record is None or record.data_len is None:
                # A cut inside the index at the end loses none of the chunks before it
                # (`rosbag reindex` then loses them all: csc does not follow it there).
                return pos if in_index and self._complete(chunk) else None
            if record.op == OP_INDEX_DATA:
                if not self._index(chunk, record):
                    return None
                pos = record.data_pos + 12 * _u32(record.fields, "count")
            else:
                in_index = in_index or record.op in (OP_CONNECTION, OP_CHUNK_INFO)
                if record.op == OP_CONNECTION and record.data_pos + record.data_len <= self.size:
                    data = os.pread(self._fd, record.data_len, record.data_pos)
                    conn = connection_from(record.fields, data)
                    self.connections.setdefault(conn.id, conn)
                pos = record.data_pos + record.data_len
            if pos >= self.size:
                return pos if self._complete(chunk) else None
            record = self._record(pos)

    def _index(self, chunk: Chunk, record: _Record) -> bool:
        """Add an index-data record's entries to the chunk; False if it is cut short."""
        if _u32(record.fields, "ver") != 1:
            raise Ros1FormatError(f"index record at {record.pos} is not version 1")
        conn, count = _u32(record.fields, "conn"), _u32(record.fields, "count")
        data = os.pread(self._fd, 12 * count, record.data_pos)
        if len(data) != 12 * count:
            return False
        if count:
            times = [s * 1_000_000_000 + n for s, n, _ in _INDEX_ENTRY.iter_unpack(data)]
            lo, hi = min(times), max(times)
            if chunk.indexed:
                chunk.start_ns, chunk.end_ns = min(chunk.start_ns, lo), max(chunk.end_ns, hi)
            else:
                chunk.start_ns, chunk.end_ns = lo, hi
            chunk.indexed = True
        chunk.counts[conn] += count
        return True

    def _complete(self, chunk: Chunk) -> bool:
        """Whether the chunk holds exactly the messages its index records list."""
        listed = sum(chunk.counts.values())
        return listed == sum(1 for op, *_ in chunk_records(self._read(chunk)) if op == OP_MSG_DATA)

    def _survey(self) -> None:
        """Connections, message counts and time spans (chunks opened only where needed)."""
        for chunk in self.chunks:
            if not chunk.indexed or any(c not in self.connections for c in chunk.counts):
                self._summarise(chunk, self._read(chunk))
        self.chunks.sort(key=lambda c: c.start_ns)
        counts: Counter[int] = Counter()
        for chunk in self.chunks:
            counts.update(chunk.counts)
        by_topic: dict[str, list[Connection]] = {}
        for conn in self.connections.values():
            by_topic.setdefault(conn.topic, []).append(conn)
        self.topics = {}
        for topic, conns in sorted(by_topic.items()):
            types = {c.msgtype for c in conns}
            msgtype = types.pop() if len(types) == 1 else "?"
            self.topics[topic] = TopicInfo(topic, msgtype, sum(counts[c.id] for c in conns))
        timed = [c for c in self.chunks if sum(c.counts.values())]
        self.start_s = min(c.start_ns for c in timed) * 1e-9 if timed else 0.0
        self.end_s = max(c.end_ns for c in timed) * 1e-9 if timed else 0.0
        typestore = get_typestore(Stores.EMPTY)
        defs: dict[str, Any] = {}
        for conn in self.connections.values():
            if conn.msgdef:
                defs.update(get_types_from_msg(conn.msgdef, conn.msgtype))
        typestore.register(defs)
        self._deserialize = typestore.deserialize_ros1

    def _summarise(self, chunk: Chunk, data: bytes) -> None:
        """Connections, counts and times from the chunk's own records."""
        counts: Counter[int] = Counter()
        times: list[int] = []
        view = memoryview(data)
        for op, fields, start, end in chunk_records(data):
            if op == OP_CONNECTION:
                conn = connection_from(fields, view[start:end])
                self.connections.setdefault(conn.id, conn)
            elif op == OP_MSG_DATA:
                counts[_u32(fields, "conn")] += 1
                times.append(_time_ns(fields["time"]))
        if not chunk.indexed:
            chunk.counts = counts
            chunk.start_ns = min(times, default=0)
            chunk.end_ns = max(times, default=0)

    def _read(self, chunk: Chunk) -> bytes:
        """The chunk's records, decompressed (positional reads: runs on reading threads)."""
        stored = os.pread(self._fd, chunk.data_len, chunk.data_pos)
        if len(stored) != chunk.data_len:
            raise Ros1FormatError(f"chunk at {chunk.pos} is cut short")
        return decompress(chunk.compression, stored, chunk.size)

    # -- the one pass ------------------------------------------------------------------------
    def raw_messages(self, conns: Collection[int]) -> Iterator[tuple[Connection, int, Any]]:
        """(connection, log time in ns, serialised message) of `conns`, in log-time order."""
        wanted = set(conns)
        chunks = [c for c in self.chunks if wanted & c.counts.keys()]
        connections = self.connections

        def messages(chunk: Chunk, data: bytes) -> list[tuple[int, Any]]:
            view = memoryview(data)
            out: list[tuple[int, Any]] = []
            for op, fields, start, end in chunk_records(data):
                if op != OP_MSG_DATA:
                    continue
                conn = _u32(fields, "conn")
                if conn in wanted and conn in connections:
                    t_ns = _time_ns(fields["time"])
                    out.append((t_ns, (connections[conn], t_ns, view[start:end])))
            return out

        yield from merge_chunks(chunks, lambda c: c.start_ns, self._read, messages)

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The raw messages of TOPICS in time order: (topic, type, time in ns, bytes); with
        START_NS / STOP_NS only those in that span of log time."""
        conns = [c.id for c in self.connections.values() if c.topic in topics]
        if not conns:
            return
        every = (
            (conn.topic, conn.msgtype, t_ns, data) for conn, t_ns, data in self.raw_messages(conns)
        )
        yield from in_span(every, start_ns, stop_ns)

"""MCAP files without their summary, or cut short, read by a linear scan of their records.

A recorder killed mid-drive leaves an MCAP without its summary section (and footer); a
copy cut short loses its end. The data section is a sequence of records (opcode, u64
length, body): schemas, channels, chunks (each followed by its message indexes) or bare
messages, then a data-end record. The scan walks them in order and keeps every complete
chunk and every complete message record: only an incomplete last record is lost.

Opening walks the top-level records only: a chunk's header gives its time span, its
message indexes its messages per channel; a chunk is decompressed at open only where it
introduces a channel (the schema and channel records inside it) or has no message
indexes. The messages are then read chunk by chunk in log-time order
(csc.bags.recovery.merge_chunks). Both profiles are read: `ros2` (CDR, definitions
`ros2msg` or `ros2idl`) and `ros1` (`mcap convert` output, `ros1msg`).
"""

from __future__ import annotations

import os
import struct
from collections import Counter
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from csc.bags.mcap_ros1 import MAGIC, McapFormatError, _decompress
from csc.bags.recovery import Recovery, in_span, merge_chunks
from csc.bags.source import FileSource, RawMessage, normalise_type, topics_of

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX = range(1, 8)
OP_DATA_END = 0x0F
_RECORD = struct.Struct("<BQ")  # opcode, body length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
PROFILES = ("ros1", "ros2")  # `mcap convert` of a ROS1 bag; rosbag2 (and rosbags)
SEGMENT_BYTES = 4 << 20  # bare messages are read in runs of at most this many bytes


def _string(body: bytes | memoryview, pos: int) -> tuple[str, int]:
    (size,) = _U32.unpack_from(body, pos)
    end = pos + 4 + size
    if end > len(body):
        raise McapFormatError("string runs past its record")
    return bytes(body[pos + 4 : end]).decode("utf-8", "replace"), end


@dataclass(frozen=True)
class Schema:
    """A message type's definition as the file carries it."""

    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class Channel:
    """One channel: its topic, message encoding and schema."""

    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


def parse_schema(body: bytes | memoryview) -> Schema:
    """An MCAP Schema record from its body (id, name, encoding, data)."""
    (sid,) = _U16.unpack_from(body, 0)
    name, pos = _string(body, 2)
    encoding, pos = _string(body, pos)
    (size,) = _U32.unpack_from(body, pos)
    return Schema(sid, name, encoding, bytes(body[pos + 4 : pos + 4 + size]))


def parse_channel(body: bytes | memoryview) -> Channel:
    """An MCAP Channel record from its body (id, schema id, topic, encoding, metadata)."""
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, pos = _string(body, 4)
    encoding, pos = _string(body, pos)
    (size,) = _U32.unpack_from(body, pos)
    pos += 4
    end = pos + size
    metadata: dict[str, str] = {}
    while pos < end:
        key, pos = _string(body, pos)
        metadata[key], pos = _string(body, pos)
    return Channel(cid, sid, topic, encoding, metadata)


def records(data: bytes | memoryview) -> Iterator[tuple[int, int, int]]:
    """The records of a decompressed chunk (or a run of bare records) as (op, start, end)."""
    pos, end = 0, len(data)
    while pos < end:
        if pos + _RECORD.size > end:
            raise McapFormatError("record cut short inside a chunk")
        op, length = _RECORD.unpack_from(data, pos)
        start = pos + _RECORD.size
        pos = start + length
        if pos > end:
            raise McapFormatError("record runs past its chunk")
        yield op, start, pos


@dataclass
class Segment:
    """A complete chunk, or a run of bare message records, and what its indexes say."""

    pos: int  # of its first record
    data_pos: int  # where the stored records (or the compressed bytes) start
    data_len: int
    compression: str | None  # None: bare records, read as they are
    size: int  # uncompressed bytes
    start_ns: int = 0
    end_ns: int = 0
    counts: Counter[int] = field(default_factory=Counter)
    indexed: bool = False


class McapScanSource(FileSource):
    """One MCAP file read without its summary: topics, time span and messages in one pass.

    `recovery` says how much was read and how many bytes at the end were lost.
    """

    def _head(self, pos: int) -> tuple[int, int] | None:
        head = os.pread(self._fd, _RECORD.size, pos)
        if len(head) < _RECORD.size:
            return None
        op, length = _RECORD.unpack(head)
        return int(op), int(length)

    def _open(self) -> None:
        self._fd = self._file.fileno()
        self.size = os.fstat(self._fd).st_size
        if os.pread(self._fd, len(MAGIC), 0) != MAGIC:
            raise McapFormatError("not an MCAP file")
        head = self._head(len(MAGIC))
        if head is None or head[0] != OP_HEADER:
            raise McapFormatError("no header record")
        body = os.pread(self._fd, head[1], len(MAGIC) + _RECORD.size)
        if len(body) != head[1]:
            raise McapFormatError("the header record is cut short")
        self.profile, _ = _string(body, 0)
        if self.profile not in PROFILES:  # as rosbags' reader refuses it
            raise McapFormatError(
                f"its header names the profile {self.profile!r}; csc reads MCAP of the "
                f"profiles {' and '.join(PROFILES)}"
            )
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.segments: list[Segment] = []
        pos = valid_end = len(MAGIC) + _RECORD.size + head[1]
        bare: Segment | None = None
        while pos < self.size:
            head = self._head(pos)
            if head is None or pos + _RECORD.size + head[1] > self.size:
                break  # an incomplete last record
            op, length = head
            body_pos, end = pos + _RECORD.size, pos + _RECORD.size + length
            if op != OP_MESSAGE:
                bare = None
            if op == OP_DATA_END:
                valid_end = self.size  # the summary after it is not needed
                break
            if op == OP_CHUNK:
                self.segments.append(self._chunk(pos, body_pos, length))
            elif op == OP_MESSAGE_INDEX and self.segments:
                self._message_index(self.segments[-1], os.pread(self._fd, length, body_pos))
            elif op == OP_SCHEMA:
                schema = parse_schema(os.pread(self._fd, length, body_pos))
                self.schemas.setdefault(schema.id, schema)
            elif op == OP_CHANNEL:
                channel = parse_channel(os.pread(self._fd, length, body_pos))
                self.channels.setdefault(channel.id, channel)
            elif op == OP_MESSAGE:
                if length < _MESSAGE.size:
                    raise McapFormatError(f"message record at {pos} is {length} bytes")
                cid, _, log_time, _ = _MESSAGE.unpack(os.pread(self._fd, _MESSAGE.size, body_pos))
                if bare is None or bare.size + end - pos > SEGMENT_BYTES:
                    bare = Segment(pos, pos, 0, None, 0, log_time, log_time, indexed=True)
                    self.segments.append(bare)
                bare.data_len = bare.size = end - bare.pos
                bare.start_ns, bare.end_ns = (
                    min(bare.start_ns, log_time),
                    max(bare.end_ns, log_time),
                )
                bare.counts[cid] += 1
            pos = valid_end = end
        self._survey()
        self.recovery = Recovery(
            sum(sum(s.counts.values()) for s in self.segments),
            self.end_s,
            max(0, self.size - valid_end),
            self.size,
        )

    def _chunk(self, pos: int, body_pos: int, length: int) -> Segment:
        head = os.pread(self._fd, _CHUNK_HEAD.size + 4 + 64, body_pos)
        start, end, size, _ = _CHUNK_HEAD.unpack_from(head, 0)
        (name_len,) = _U32.unpack_from(head, _CHUNK_HEAD.size)
        at = body_pos + _CHUNK_HEAD.size + 4
        tail = os.pread(self._fd, name_len + 8, at)
        compression = tail[:name_len].decode("utf-8", "replace")
        (stored,) = _U64.unpack_from(tail, name_len)
        data_pos = at + name_len + 8
        if data_pos + stored > body_pos + length:
            raise McapFormatError(f"chunk at {pos} holds more than its record")
        return Segment(pos, data_pos, stored, compression, size, start, end)

    @staticmethod
    def _message_index(segment: Segment, body: bytes) -> None:
        (cid,) = _U16.unpack_from(body, 0)
        (size,) = _U32.unpack_from(body, 2)
        segment.counts[cid] += size // 16
        segment.indexed = True

    def _survey(self) -> None:
        for segment in self.segments:
            if not segment.indexed or any(c not in self.channels for c in segment.counts):
                self._summarise(segment, self._read(segment))
        self.segments.sort(key=lambda s: s.start_ns)
        counts: Counter[int] = Counter()
        for segment in self.segments:
            counts.update(segment.counts)
        self._types: dict[int, str] = {}
        ros1 = self.profile == "ros1"
        encoding = "ros1" if ros1 else "cdr"
        defs: dict[str, Any] = {}
        for cid, channel in self.channels.items():
            schema = self.schemas.get(channel.schema_id)
            name = normalise_type(schema.name) if schema else "?"
            text = schema.data.decode("utf-8", "replace") if schema else ""
            if schema is not None and schema.encoding in ("ros1msg", "ros2msg"):
                defs.update(get_types_from_msg(text, name))
            elif schema is not None and schema.encoding == "ros2idl":
                defs.update(get_types_from_idl(text))
            known = schema is not None and channel.message_encoding == encoding
            # no type of the typestore: its messages are skipped as undeserialisable
            self._types[cid] = name if known else f"{channel.message_encoding}:{name}"
        typestore = get_typestore(Stores.EMPTY)
        typestore.register(defs)
        self._deserialize = typestore.deserialize_ros1 if ros1 else typestore.deserialize_cdr
        channel_topics = {cid: ch.topic for cid, ch in self.channels.items()}
        self.topics = topics_of(channel_topics, self._types, counts)
        timed = [s for s in self.segments if sum(s.counts.values())]
        self.start_s = min(s.start_ns for s in timed) * 1e-9 if timed else 0.0
        self.end_s = max(s.end_ns for s in timed) * 1e-9 if timed else 0.0

    def _summarise(self, segment: Segment, data: bytes) -> None:
        counts: Counter[int] = Counter()
        times: list[int] = []
        view = memoryview(data)
        for op, start, end in records(view):
            if op == OP_SCHEMA:
                schema = parse_schema(view[start:end])
                self.schemas.setdefault(schema.id, schema)
            elif op == OP_CHANNEL:
                channel = parse_channel(view[start:end])
                self.channels.setdefault(channel.id, channel)
            elif op == OP_MESSAGE:
                cid, _, log_time, _ = _MESSAGE.unpack_from(view, start)
                counts[cid] += 1
                times.append(log_time)
        if not segment.indexed:
            segment.counts = counts
            segment.start_ns = min(times, default=0)
            segment.end_ns = max(times, default=0)

    def _read(self, segment: Segment) -> bytes:
        stored = os.pread(self._fd, segment.data_len, segment.data_pos)
        if len(stored) != segment.data_len:
            raise McapFormatError(f"chunk at {segment.pos} is cut short")
        if segment.compression is None:
            return stored
        return bytes(_decompress(segment.compression, stored, segment.size))

    # -- the one pass ------------------------------------------------------------------------
    def raw_messages(self, cids: Collection[int]) -> Iterator[tuple[Channel, int, int, Any]]:
        """(channel, log time, publish time in ns, serialised message) in log-time order."""
        wanted = set(cids)
        segments = [s for s in self.segments if wanted & s.counts.keys()]
        channels = self.channels

        def messages(segment: Segment, data: bytes) -> list[tuple[int, Any]]:
            view = memoryview(data)
            out: list[tuple[int, Any]] = []
            for op, start, end in records(view):
                if op != OP_MESSAGE:
                    continue
                if end - start < _MESSAGE.size:
                    raise McapFormatError("message record shorter than its fields")
                cid, _, log_time, publish_time = _MESSAGE.unpack_from(view, start)
                if cid in wanted and cid in channels:
                    item = (
                        channels[cid],
                        log_time,
                        publish_time,
                        view[start + _MESSAGE.size : end],
                    )
                    out.append((log_time, item))
            return out

        yield from merge_chunks(segments, lambda s: s.start_ns, self._read, messages)

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The raw messages of TOPICS in time order: (topic, type, time in ns, bytes); with
        START_NS / STOP_NS only those in that span of log time."""
        cids = [cid for cid, ch in self.channels.items() if ch.topic in topics]
        if not cids:
            return
        types = self._types
        every = (
            (channel.topic, types[channel.id], log_time, data)
            for channel, log_time, _, data in self.raw_messages(cids)
        )
        yield from in_span(every, start_ns, stop_ns)

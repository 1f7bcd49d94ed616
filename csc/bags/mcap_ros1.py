"""ROS1-profile MCAP: what `mcap convert` (Foxglove's CLI) makes of a ROS1 `.bag`.

The file's header names the `ros1` profile; each schema is `ros1msg`, the bag's own
message definition (dependencies concatenated as in a bag's connection header), and each
message is ROS1-serialised, its log time the bag's receive time. rosbags' AnyReader reads
only the `ros2` profile, so csc reads these itself: the summary (schemas, channels,
statistics, chunk index) with Foxglove's `mcap` library, the definitions registered in a
rosbags typestore (`get_types_from_msg`) and the messages deserialised with its ROS1
deserialiser, as AnyReader does for a `.bag`.

The messages come from the chunks in log-time order (chunks that overlap in time are
merged), a few chunks in memory at a time: each chunk is read and decompressed once, by
one of two threads working ahead of the chunk being read out (the codecs release the
GIL, so the decompressing goes to whichever cores are free), and its messages are
handed out as views of the decompressed chunk. An uncompressed chunk's CRC is checked; a compressed
one is checked by its codec and its size. An unchunked file (`mcap convert
--chunked=false`) is read straight through, its messages in file order, which must be
log-time order. A file without a summary (cut short, or written unindexed) is refused at
open, as rosbags refuses a `.bag` without its index.
"""

from __future__ import annotations

import heapq
import os
import struct
import threading
import zlib
from collections import Counter, deque
from collections.abc import Callable, Collection, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from mcap.reader import SeekingReader
from mcap.records import ChunkIndex
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from csc.bags.source import FileSource, RawMessage, normalise_type, topics_of

MAGIC = b"\x89MCAP0\r\n"
READERS = 2  # threads reading and decompressing the chunks ahead of the one read out
_HEADER_OP, _CHUNK_OP, _MESSAGE_OP, _DATA_END_OP = 0x01, 0x06, 0x05, 0x0F
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc


class McapFormatError(ValueError):
    """The file breaks the MCAP format where csc reads it."""


def mcap_profile(path: Path) -> str | None:
    """The profile an MCAP file's header names (`ros1`, `ros2`, ...); None if not MCAP."""
    try:
        with path.open("rb") as f:
            head = f.read(len(MAGIC) + _RECORD.size + _U32.size + 64)
    except OSError:
        return None
    start = len(MAGIC) + _RECORD.size
    if not head.startswith(MAGIC) or len(head) < start + _U32.size or head[8] != _HEADER_OP:
        return None
    (size,) = _U32.unpack_from(head, start)
    profile = head[start + _U32.size : start + _U32.size + size]
    if len(profile) != size:
        return None
    return profile.decode("utf-8", "replace")


def _decompress(compression: str, data: Any, size: int) -> Any:
    """A chunk's records (bytes, or `data` itself when stored uncompressed)."""
    if compression == "":
        return data
    if compression == "lz4":
        if lz4.frame.get_frame_info(data)["content_size"]:
            out: bytes = lz4.frame.decompress(data)
        else:  # no size in the frame: give the index's, so the output is not regrown
            decompressor = lz4.frame.LZ4FrameDecompressor()
            out = decompressor.decompress(data, max_length=size)
            if not decompressor.eof:
                raise McapFormatError(f"chunk holds more than the {size} bytes its index says")
    elif compression == "zstd":
        out = zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    else:
        raise McapFormatError(f"unsupported chunk compression {compression!r}")
    if len(out) != size:
        raise McapFormatError(f"chunk decompressed to {len(out)} bytes, its index says {size}")
    return out


class Ros1McapSource(FileSource):
    """One ROS1-profile MCAP file, open: topics, time span and its messages in one pass."""

    def __init__(self, path: Path) -> None:
        self._buffers = threading.local()  # each reading thread's buffer
        self._pools: set[ThreadPoolExecutor] = set()  # the reading threads of open passes
        super().__init__(path)

    def _open(self) -> None:
        reader = SeekingReader(self._file)  # checks the magic
        if (profile := reader.get_header().profile) != "ros1":
            raise McapFormatError(f"profile is {profile!r}, not ros1")
        summary = reader.get_summary()
        if summary is None:
            raise McapFormatError("no summary section (unindexed); `mcap recover` rebuilds it")
        self._chunks = sorted(summary.chunk_indexes, key=lambda c: c.message_start_time)
        self._data = self._data_section()
        if not self._chunks and summary.statistics is None:
            raise McapFormatError("neither chunks nor statistics; `mcap recover` rebuilds them")
        self._channels = summary.channels
        self._types: dict[int, str] = {}
        typestore = get_typestore(Stores.EMPTY)
        defs: dict[str, Any] = {}
        for definition in summary.schemas.values():
            if definition.encoding == "ros1msg":
                name = normalise_type(definition.name)
                defs.update(get_types_from_msg(definition.data.decode(), name))
        typestore.register(defs)
        self._deserialize = typestore.deserialize_ros1
        for cid, channel in self._channels.items():
            schema = summary.schemas.get(channel.schema_id)
            name = normalise_type(schema.name) if schema else "?"
            ros1 = schema is not None and schema.encoding == "ros1msg"
            if ros1 and channel.message_encoding == "ros1":
                self._types[cid] = name
            else:  # no type of the typestore: its messages are skipped as undeserialisable
                self._types[cid] = f"{channel.message_encoding}:{name}"
        counts = self._counts(summary.statistics, self._chunks)
        channel_topics = {cid: ch.topic for cid, ch in self._channels.items()}
        self.topics = topics_of(channel_topics, self._types, counts)
        stats = summary.statistics
        if stats is not None and stats.message_count:
            self.start_s = stats.message_start_time * 1e-9
            self.end_s = (stats.message_end_time + 1) * 1e-9
        elif stats is None and self._chunks and sum(counts.values()):
            self.start_s = min(c.message_start_time for c in self._chunks) * 1e-9
            self.end_s = (max(c.message_end_time for c in self._chunks) + 1) * 1e-9
        else:
            self.start_s = self.end_s = 0.0

    def _data_section(self) -> tuple[int, int]:
        """Where the data section's records start and end (the header and footer tell)."""
        f = self._file
        f.seek(len(MAGIC))
        head = f.read(_RECORD.size)
        size = f.seek(0, 2)
        f.seek(size - len(MAGIC) - _RECORD.size - 20)
        footer = f.read(_RECORD.size + 8)
        if len(head) != _RECORD.size or len(footer) != _RECORD.size + 8:
            raise McapFormatError("no header or footer record")
        start = len(MAGIC) + _RECORD.size + _RECORD.unpack(head)[1]
        (summary_start,) = _U64.unpack_from(footer, _RECORD.size)
        return start, summary_start or size - len(MAGIC) - _RECORD.size - 20

    @staticmethod
    def _counts(stats: Any, chunks: Iterable[ChunkIndex]) -> Counter[int]:
        """Messages per channel: the statistics', else counted from the message indexes."""
        if stats is not None:
            return Counter(stats.channel_message_counts)
        counts: Counter[int] = Counter()
        for chunk in chunks:
            ends = sorted(chunk.message_index_offsets.values())
            ends.append(chunk.chunk_start_offset + chunk.chunk_length + chunk.message_index_length)
            for cid, offset in chunk.message_index_offsets.items():
                following = next(e for e in ends if e > offset)
                # opcode, length, channel id, array length, then 16 bytes per message
                counts[cid] += (following - offset - 15) // 16
        return counts

    # -- the one pass ---------------------------------------------------------------------
    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The messages of `topics`, in log-time order, in one pass (with `start_ns` /
        `stop_ns`, only those in that span of log time).

        Chunks are decompressed ahead by reader threads while one is read out. Raises
        McapFormatError for a chunk that is cut short, fails its CRC or does not decompress.
        """
        wanted = {cid for cid, ch in self._channels.items() if ch.topic in topics}
        if not wanted:
            return
        if start_ns is not None or stop_ns is not None:
            lo, hi = start_ns or 0, stop_ns if stop_ns is not None else 1 << 64
            for message in self._messages(wanted, lo, hi):
                if lo <= message[2] < hi:
                    yield message
            return
        yield from self._messages(wanted, 0, 1 << 64)

    def _messages(self, wanted: set[int], lo_ns: int, hi_ns: int) -> Iterator[RawMessage]:
        """The wanted channels' messages from the chunks that overlap [LO_NS, HI_NS)."""
        if not self._chunks:  # `mcap convert --chunked=false`: messages in the data section
            yield from self._scan(wanted)
            return
        chunks = [
            chunk
            for chunk in self._chunks
            # a chunk without message indexes may hold any channel
            if (not chunk.message_index_offsets or wanted & chunk.message_index_offsets.keys())
            and chunk.message_end_time >= lo_ns
            and chunk.message_start_time < hi_ns
        ]
        # The merge opens the chunks in this order (by start time): while one is read out,
        # the reading threads decompress the next ones (the codecs release the GIL).
        pool = ThreadPoolExecutor(READERS, thread_name_prefix="csc-mcap")
        self._pools.add(pool)
        queued: deque[tuple[ChunkIndex, Future[Any]]] = deque()
        upcoming = iter(chunks)

        def chunk_records(chunk: ChunkIndex) -> Any:
            while len(queued) <= READERS and (following := next(upcoming, None)) is not None:
                queued.append((following, pool.submit(self._read_chunk, following)))
            expected, future = queued.popleft()
            if expected is not chunk:  # pragma: no cover - the merge's order is the list's
                raise RuntimeError("MCAP chunks opened out of order")
            return future.result()

        try:
            sources = [
                self._chunk_messages(k, chunk, wanted, chunk_records)
                for k, chunk in enumerate(chunks)
            ]
            for _, _, _, message in heapq.merge(*sources):
                if message is not None:
                    yield message
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
            self._pools.discard(pool)

    def _chunk_messages(
        self,
        k: int,
        chunk: ChunkIndex,
        wanted: set[int],
        chunk_records: Callable[[ChunkIndex], Any],
    ) -> Iterator[tuple[int, int, int, RawMessage | None]]:
        """One chunk's messages sorted by log time, as (time, chunk, position, message).

        The first item is a placeholder at the chunk's start time, so the merge opens a
        chunk only when its messages are due.
        """
        yield chunk.message_start_time, k, -1, None
        data = memoryview(chunk_records(chunk))
        channels, types = self._channels, self._types
        out: list[tuple[int, int, int, RawMessage | None]] = []
        pos, end = 0, len(data)
        while pos < end:
            op, length = _RECORD.unpack_from(data, pos)
            body = pos + _RECORD.size
            pos = body + length
            if pos > end:
                raise McapFormatError(f"record at {body} of a chunk runs past the chunk's end")
            if op != _MESSAGE_OP:
                continue
            if length < _MESSAGE.size:
                raise McapFormatError(f"message record at {body} of a chunk is {length} bytes")
            cid, _, log_time, _ = _MESSAGE.unpack_from(data, body)
            if cid in wanted:
                raw = (channels[cid].topic, types[cid], log_time, data[body + _MESSAGE.size : pos])
                out.append((log_time, k, len(out), raw))
        out.sort(key=lambda m: m[0])
        yield from out

    def _scan(self, wanted: set[int]) -> Iterator[RawMessage]:
        """An unchunked file's messages in file order, which must be log-time order."""
        f = self._file
        pos, end = self._data
        f.seek(pos)
        previous = -1
        while pos < end:
            head = f.read(_RECORD.size)
            if len(head) != _RECORD.size:
                raise McapFormatError(f"record at {pos} is cut short")
            op, length = _RECORD.unpack(head)
            body, pos = pos + _RECORD.size, pos + _RECORD.size + length
            if pos > end:
                raise McapFormatError(f"record at {body} runs past the data section")
            if op == _DATA_END_OP:
                return
            if op != _MESSAGE_OP:
                f.seek(pos)
                continue
            record = f.read(length)
            if len(record) != length or length < _MESSAGE.size:
                raise McapFormatError(f"message record at {body} is cut short")
            cid, _, log_time, _ = _MESSAGE.unpack_from(record)
            if cid not in wanted:
                continue
            if log_time < previous:
                raise McapFormatError(
                    "unchunked file with messages out of log-time order; "
                    "`mcap recover` on a copy rewrites it in chunks"
                )
            previous = log_time
            channel = self._channels[cid]
            yield channel.topic, self._types[cid], log_time, memoryview(record)[_MESSAGE.size :]

    def _read_chunk(self, chunk: ChunkIndex) -> Any:
        """The chunk's records, decompressed and checked (positional reads: this runs on
        the reading threads, side by side)."""
        fd, offset = self._file.fileno(), chunk.chunk_start_offset
        head = os.pread(fd, _RECORD.size + _CHUNK_HEAD.size + _U32.size, offset)
        if len(head) != _RECORD.size + _CHUNK_HEAD.size + _U32.size or head[0] != _CHUNK_OP:
            raise McapFormatError(f"no chunk at offset {offset}")
        _, _, size, crc = _CHUNK_HEAD.unpack_from(head, _RECORD.size)
        (name_len,) = _U32.unpack_from(head, _RECORD.size + _CHUNK_HEAD.size)
        at = offset + len(head)
        tail = os.pread(fd, name_len + _U64.size, at)
        if len(tail) != name_len + _U64.size:
            raise McapFormatError(f"chunk at {offset} is cut short")
        compression = tail[:name_len].decode("utf-8", "replace")
        (stored,) = _U64.unpack_from(tail, name_len)
        if stored != chunk.compressed_size or size != chunk.uncompressed_size:
            raise McapFormatError(f"chunk at {offset} disagrees with its index")
        at += len(tail)
        if compression:  # into the thread's reused buffer: the codec copies out of it
            buffer = getattr(self._buffers, "buffer", b"")
            if len(buffer) < stored:
                buffer = self._buffers.buffer = bytearray(stored)
            compressed: Any = memoryview(buffer)[:stored]
            got = os.preadv(fd, [compressed], at)
        else:  # the records are handed out as views: a buffer of their own
            compressed = os.pread(fd, stored, at)
            got = len(compressed)
        if got != stored:
            raise McapFormatError(f"chunk at {offset} is cut short")
        records = _decompress(compression, compressed, size)
        # A compressed chunk is checked by its codec (the zstd or lz4 frame's own content
        # checksum where the writer included one, and the decompressed size); its CRC
        # would cost nearly as much again as decompressing, so the CRC is checked where
        # it is the only check: on a chunk stored uncompressed.
        if crc and not compression and zlib.crc32(records) != crc:
            raise McapFormatError(f"chunk at {offset} fails its CRC")
        return records

    def close(self) -> None:
        """Stop the reader threads of any unfinished pass, then close the file."""
        for pool in list(self._pools):  # a pass left unfinished: its threads stop reading first
            pool.shutdown(wait=True, cancel_futures=True)
        super().close()

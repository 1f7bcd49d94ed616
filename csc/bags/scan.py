"""Which reader opens a bag, and the readers of what the indexed readers refuse.

Every bag is first opened by its indexed reader (rosbags' AnyReader, or csc's reader of
ROS1-profile MCAP). Where that reader refuses the file — a ROS1 bag without its index or
cut short, an MCAP without its summary or cut short, a sqlite3 database with a damaged
tail, a ROS2 folder whose `metadata.yaml` is missing or disagrees with its files — the
file is read by a scan of what is there instead, as far as it is valid, and the source
says so (`recovery`). A `.bag.active` (a recording never closed) is always scanned.
"""

from __future__ import annotations

import heapq
import sqlite3
from collections import Counter
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

from csc.bags.mcap_ros1 import McapFormatError, Ros1McapSource, mcap_profile
from csc.bags.mcap_scan import McapScanSource
from csc.bags.recovery import NothingRecoveredError, Recovery
from csc.bags.ros1_scan import Ros1FormatError, Ros1ScanSource
from csc.bags.source import MessageSource, RawMessage, RosbagsSource, TopicInfo, normalise_type
from csc.bags.sqlite_pages import SqlitePages, SqlitePagesError, declared_bytes

ACTIVE = ".bag.active"
DATA_SUFFIXES = (".mcap", ".db3")
_FORMAT_ERRORS = (Ros1FormatError, McapFormatError, sqlite3.DatabaseError, SqlitePagesError)


def open_source(path: Path) -> MessageSource:
    """The bag's messages, from its indexed reader or, where it refuses, a scan."""
    if path.is_dir():
        return _folder(path)
    if path.name.endswith(ACTIVE):
        return Ros1ScanSource(path)
    if path.suffix == ".bag":
        return _indexed_or(path, RosbagsSource, Ros1ScanSource)
    if path.suffix == ".mcap":
        indexed = Ros1McapSource if mcap_profile(path) == "ros1" else RosbagsSource
        return _indexed_or(path, indexed, McapScanSource)
    if path.suffix == ".db3":  # sqlite finds damage only where it reads: read it row by row
        return SqliteScanSource(path)
    return RosbagsSource(path)


def _indexed_or(
    path: Path, indexed: Callable[[Path], MessageSource], scan: Callable[[Path], MessageSource]
) -> MessageSource:
    try:
        return indexed(path)
    except Exception as err:  # the indexed readers raise several types for damaged files
        refused = err
    try:
        source = scan(path)
    except _FORMAT_ERRORS as err:  # not even a scan reads it: its reason says more
        raise err from None
    except Exception:  # e.g. a damaged message definition: the indexed reader's reason
        raise refused from None
    if not sum(i.count for i in source.topics.values()):
        source.close()
        raise NothingRecoveredError(
            f"its index is missing or cut, and no complete chunk or record is before its end "
            f"at byte {path.stat().st_size}"
        ) from None
    return source


# -- sqlite3 ---------------------------------------------------------------------------------
class SqliteScanSource:
    """A ROS2 sqlite3 bag (`.db3`), also one whose tail is damaged or cut: every row that
    can still be read.

    sqlite reads a whole file (as long as its header says): the messages table in row
    order, keeping (time, row id, topic) of each, up to the first row it cannot read (a
    file damaged inside); the messages are then fetched by row id in log-time order. A
    file cut short is read by its pages instead (csc.bags.sqlite_pages): every complete
    row of every page in the file; sqlite would read the missing pages as zeros.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self._pages: SqlitePages | None = None
        self._lost: int | None = None  # None: whole; else ≈ bytes lost at the end
        # opened here, read by the extraction's reader thread: one thread at a time uses it
        self._db = sqlite3.connect(
            f"file:{path}?mode=ro&immutable=1", uri=True, check_same_thread=False
        )
        try:
            size = path.stat().st_size
            declared = declared_bytes(path)
            partial = size % declared[0] if declared is not None else 0
            if declared is not None and (declared[1] > size or partial):
                # cut short (the header, on page 1, says how long the file was): sqlite
                # would read the missing pages as zeros (the last page of a blob's
                # overflow chain so, unnoticed), so the pages are read instead
                self._read_pages()
            if self._pages is None or not (partial or self._pages.refers_past_end):
                # whole (no page refers past its end: a wrong page count in the header)
                self._discard_pages()
                self._read_with_sqlite()
                if declared is not None and declared[1] > size and self._lost is None:
                    self._lost = 0  # shorter than its header says, but every row is there
            self._finish()
        except BaseException:
            self.close()
            raise

    def _read_with_sqlite(self) -> None:
        db = self._db
        self._lost = None
        topics = db.execute("SELECT id, name, type FROM topics").fetchall()
        self._topics = {int(i): (str(name), normalise_type(str(t))) for i, name, t in topics}
        ids: list[int] = []
        times: list[int] = []
        topic_ids: list[int] = []
        # the data too: sqlite reads a row's overflow pages only where its blob is read
        try:
            for row_id, topic_id, t_ns, _ in db.execute(
                "SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"
            ):
                ids.append(row_id)
                topic_ids.append(topic_id)
                times.append(t_ns)
        except sqlite3.DatabaseError:
            self._lost = 0  # damaged inside: the first row sqlite cannot read ends the read
        order = np.lexsort((np.array(ids, np.int64), np.array(times, np.int64)))
        self._ids = np.array(ids, np.int64)[order]
        self._times = np.array(times, np.int64)[order]
        self._topic_ids = np.array(topic_ids, np.int64)[order]
        try:
            self._definitions = db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ).fetchall()
        except sqlite3.OperationalError:
            self._definitions = []  # an older bag (no definitions): the store's own types

    def _read_pages(self) -> None:
        pages = self._pages = SqlitePages(self.path)
        self._topics = {
            int(row[0]): (str(row[1]), normalise_type(str(row[2])))
            for row in pages.rows("topics")
            if isinstance(row[0], int) and len(row) >= 3
        }
        self._definitions = [row[1:4] for row in pages.rows("message_definitions")]
        index = pages.messages()
        known = np.isin(index.topic_ids, list(self._topics))  # a row of a topic cut off
        self._ids, self._times = index.ids[known], index.times[known]
        self._topic_ids = index.topic_ids[known]
        where = (index.pages, index.offsets, index.blob_at, index.blob_bytes)
        self._where = np.stack([column[known] for column in where], axis=1)
        self._lost = index.lost_bytes

    def _discard_pages(self) -> None:
        if self._pages is not None:
            self._pages.close()
            self._pages = None

    def _finish(self) -> None:
        counts = Counter(int(t) for t in self._topic_ids)
        self.topics = {
            name: TopicInfo(name, msgtype, counts[tid])
            for tid, (name, msgtype) in sorted(self._topics.items(), key=lambda kv: kv[1])
        }
        n = len(self._ids)
        self.start_s = float(self._times[0]) * 1e-9 if n else 0.0
        self.end_s = float(self._times[-1]) * 1e-9 if n else 0.0
        size = self.path.stat().st_size
        self.recovery = (
            Recovery(n, self.end_s, self._lost, size) if self._lost is not None else None
        )
        if self.recovery is not None and not n:
            raise NothingRecoveredError(
                f"the database is cut or damaged, and no complete row of its messages is "
                f"before its end at byte {size}"
            )
        self._typestore = get_typestore(Stores.LATEST)
        defs: dict[str, Any] = {}
        for msgtype, encoding, text in self._definitions:
            try:
                if encoding == "ros2msg" and text:
                    defs.update(get_types_from_msg(str(text), normalise_type(str(msgtype))))
                elif encoding == "ros2idl" and text:
                    defs.update(get_types_from_idl(str(text)))
            except Exception:  # a damaged definition: the store's own type, if it has one
                continue
        self._typestore.register({k: v for k, v in defs.items() if k not in self._typestore.types})

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The raw messages of TOPICS in time order: (topic, type, time in ns, bytes); with
        START_NS / STOP_NS only those in that span of log time."""
        wanted = [tid for tid, (name, _) in self._topics.items() if name in topics]
        keep = np.isin(self._topic_ids, wanted)
        if start_ns is not None:
            keep &= self._times >= start_ns
        if stop_ns is not None:
            keep &= self._times < stop_ns
        for _row_id, t_ns, tid, data in self._rows(keep):
            name, msgtype = self._topics[tid]
            yield name, msgtype, t_ns, data

    def _rows(self, keep: Any) -> Iterator[tuple[int, int, int, bytes]]:
        """(row id, time, topic id, data) of the rows KEEP selects, in time order."""
        ids, times, tids = self._ids[keep], self._times[keep], self._topic_ids[keep]
        if self._pages is not None:
            pages = self._pages
            for row_id, t_ns, tid, (page, offset, blob_at, blob_bytes) in zip(
                ids.tolist(), times.tolist(), tids.tolist(), self._where[keep].tolist(), strict=True
            ):
                if blob_at >= 0:  # the row is wholly on its leaf page
                    yield row_id, t_ns, tid, pages.blob(blob_at, blob_bytes)
                else:
                    yield row_id, t_ns, tid, pages.data(page, offset)
            return
        batch = 512
        for k in range(0, len(ids), batch):
            chunk = ids[k : k + batch].tolist()
            marks = ",".join("?" * len(chunk))
            rows = dict(
                self._db.execute(f"SELECT id, data FROM messages WHERE id IN ({marks})", chunk)
            )
            for row_id, t_ns, tid in zip(
                chunk, times[k : k + batch].tolist(), tids[k : k + batch].tolist(), strict=True
            ):
                yield row_id, t_ns, tid, rows[row_id]

    def message_rows(self) -> Iterator[tuple[int, int, int, bytes]]:
        """Every readable row of the messages table, (id, topic id, time, data), in time order."""
        for row_id, t_ns, tid, data in self._rows(np.ones(len(self._ids), bool)):
            yield row_id, tid, t_ns, data

    def schema(self) -> list[tuple[str, str, str]]:
        """(type, name, CREATE statement) of every table and index the file declares."""
        if self._pages is None:
            rows = self._db.execute(
                "SELECT type, name, sql FROM sqlite_master WHERE sql IS NOT NULL"
            ).fetchall()
            return [(str(t), str(n), str(q)) for t, n, q in rows]
        return self._pages.schema()

    def table_rows(self, name: str) -> list[tuple[Any, ...]]:
        """The readable rows of table NAME (not `messages`), in row id order."""
        if self._pages is not None:
            return self._pages.rows(name)
        try:
            return self._db.execute(f'SELECT * FROM "{name}" ORDER BY rowid').fetchall()
        except sqlite3.DatabaseError:  # damaged where the messages are not: read its pages
            pages = SqlitePages(self.path)
            try:
                return pages.rows(name)
            finally:
                pages.close()

    def deserialize(self, data: Any, msgtype: str) -> Any:
        """The message object of one raw message DATA of type MSGTYPE."""
        return self._typestore.deserialize_cdr(data, msgtype)

    def close(self) -> None:
        """Close the file(s) read."""
        self._db.close()
        if self._pages is not None:
            self._pages.close()


# -- ROS2 folders ------------------------------------------------------------------------------
def data_files(folder: Path) -> list[Path]:
    """A ROS2 bag folder's storage files, in name order."""
    return sorted(p for p in folder.iterdir() if p.suffix in DATA_SUFFIXES and p.is_file())


def _folder(path: Path) -> MessageSource:
    """A ROS2 bag folder: by its metadata, else (missing, or disagreeing) from its files."""
    files = data_files(path)
    agrees = False
    if (path / "metadata.yaml").is_file():
        try:
            indexed = RosbagsSource(path)
        except Exception as err:
            refused: Exception = err
        else:
            if not all(f.suffix == ".db3" for f in files):
                return indexed
            indexed.close()  # sqlite3: read row by row, as a bare .db3 is
            agrees = True
    else:
        refused = FileNotFoundError(f"no metadata.yaml in {path}")
    if not files:
        raise refused
    sources: list[MessageSource] = []
    try:
        for file in files:
            sources.append(open_source(file))
    except BaseException:
        for source in sources:
            source.close()
        raise
    return FilesSource(sources, recovered=not agrees)


class FilesSource:
    """The storage files of one ROS2 folder read as one bag, merged in log-time order."""

    def __init__(self, sources: list[MessageSource], *, recovered: bool) -> None:
        self._sources = sources
        topics: dict[str, TopicInfo] = {}
        for source in sources:
            for name, info in source.topics.items():
                have = topics.get(name)
                msgtype = info.msgtype if have is None or have.msgtype == info.msgtype else "?"
                topics[name] = TopicInfo(name, msgtype, info.count + (have.count if have else 0))
        self.topics = dict(sorted(topics.items()))
        timed = [s for s in sources if any(i.count for i in s.topics.values())]
        self.start_s = min((s.start_s for s in timed), default=0.0)
        self.end_s = max((s.end_s for s in timed), default=0.0)
        parts = [getattr(s, "recovery", None) for s in sources]
        self.recovery: Recovery | None = None
        if not recovered and all(p is None for p in parts):
            return
        self.recovery = Recovery(
            sum(i.count for i in self.topics.values()),
            self.end_s,
            sum(p.lost_bytes for p in parts if p is not None),
            sum(p.file_bytes for p in parts if p is not None),
        )

    def messages(
        self, topics: Collection[str], *, start_ns: int | None = None, stop_ns: int | None = None
    ) -> Iterator[RawMessage]:
        """The raw messages of TOPICS in time order: (topic, type, time in ns, bytes); with
        START_NS / STOP_NS only those in that span of log time."""

        def tagged(k: int, source: MessageSource) -> Iterator[RawMessage]:
            for topic, msgtype, t_ns, data in source.messages(
                topics, start_ns=start_ns, stop_ns=stop_ns
            ):
                yield topic, msgtype, t_ns, (k, data)

        streams = [tagged(k, s) for k, s in enumerate(self._sources)]
        yield from heapq.merge(*streams, key=lambda m: m[2])

    def deserialize(self, data: Any, msgtype: str) -> Any:
        """The message object of one raw message DATA of type MSGTYPE."""
        k, raw = data
        return self._sources[k].deserialize(raw, msgtype)

    def close(self) -> None:
        """Close the file(s) read."""
        for source in self._sources:
            source.close()

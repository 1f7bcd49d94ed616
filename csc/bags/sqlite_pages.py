"""A page-level reader of a SQLite database file: the rows of a `.db3` that sqlite refuses.

sqlite stops at the first page it cannot read ("database disk image is malformed"), and a
`.db3` cut before its end has pages missing all over its B-trees (rosbag2 inserts into the
messages table and its timestamp index in turn, so their pages interleave). This reader
follows the file format (https://www.sqlite.org/fileformat2.html) instead:

* the header on page 1 gives the page size (offset 16, 1 meaning 65536) and the bytes
  reserved at each page's end (offset 20); a page is read only when wholly in the file;
* sqlite_master (the table B-tree rooted at page 1) names the tables and their root pages;
  each table's B-tree is walked from its root through the interior pages (0x05) that are
  in the file, which assigns its leaf pages (0x0D) to it;
* a leaf page no walk reaches (its interior page is missing) is still read, and its rows
  are assigned by their shape: `messages(id, topic_id, timestamp, data)` is
  (NULL, integer, integer, blob); `topics` is NULL and four or five texts;
* a row whose payload spills onto overflow pages is kept only when its whole overflow
  chain is in the file: never a partial row; rows are deduplicated by row id.

Index pages (0x0A, 0x02) are not needed. The messages are found in a first pass that keeps
(time, row id, topic id, page, cell offset, where its blob is) per row, a few numbers each;
their bytes are read on demand from the memory-mapped file, so memory stays flat in the
file's size. The first pass decodes the rows wholly on their leaf page (small messages)
with numpy, a few thousand pages' cells at once, and reads any other cell (a row on
overflow pages, a damaged cell) one by one; a row wholly on its page is then one slice of
the file.
"""

from __future__ import annotations

import mmap
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

MAGIC = b"SQLite format 3\x00"
TABLE_LEAF, TABLE_INTERIOR = 0x0D, 0x05
MAX_DEPTH = 32  # a B-tree deeper than this is corrupt (sqlite's own limit is 20)
BATCH_PAGES = 4096  # leaf pages whose cells are decoded at once (memory: a few MB)

Value = int | float | str | bytes | None


class SqlitePagesError(ValueError):
    """Not a SQLite database, or too little of one to name its tables."""


@dataclass(frozen=True)
class Table:
    """One table of sqlite_master: its name, root page and CREATE statement."""

    name: str
    root: int
    sql: str


def varint(buf: bytes, pos: int) -> tuple[int, int]:
    """The SQLite varint at POS of BUF (1 to 9 bytes, big-endian) and the position after it."""
    value = 0
    for i in range(8):
        byte = buf[pos + i]
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, pos + i + 1
    return (value << 8) | buf[pos + 8], pos + 9


def _signed(value: int) -> int:
    return value - (1 << 64) if value >= 1 << 63 else value


_INT_SIZES = {1: 1, 2: 2, 3: 3, 4: 4, 5: 6, 6: 8}
# the serial types (of a byte) of an integer column: 1 to 6, and 8, 9 (the constants 0, 1)
_INT_SERIAL = tuple(1 <= s <= 6 or s in (8, 9) for s in range(256))


def serial_size(serial: int) -> int:
    """Bytes of a record column's value of serial type SERIAL."""
    if serial in _INT_SIZES:
        return _INT_SIZES[serial]
    if serial == 7:
        return 8
    if serial >= 12:
        return (serial - 12) // 2 if serial % 2 == 0 else (serial - 13) // 2
    if serial in (10, 11):
        raise ValueError("reserved serial type")
    return 0


def record_types(payload: bytes) -> tuple[list[int], int]:
    """A record's column serial types and where its body starts."""
    size, pos = varint(payload, 0)
    if size > len(payload) or size < pos:
        raise ValueError("record header past the payload")
    types = []
    while pos < size:
        serial, pos = varint(payload, pos)
        types.append(serial)
    if pos != size:
        raise ValueError("record header overruns its size")
    return types, size


def decode_record(payload: bytes, encoding: str = "utf-8") -> list[Value]:
    """The column values of one record (the record format's serial types)."""
    types, pos = record_types(payload)
    values: list[Value] = []
    for serial in types:
        n = serial_size(serial)
        if pos + n > len(payload):
            raise ValueError("record body past the payload")
        raw = payload[pos : pos + n]
        pos += n
        if serial == 0:
            values.append(None)
        elif serial <= 6:
            values.append(int.from_bytes(raw, "big", signed=True))
        elif serial == 7:
            values.append(struct.unpack(">d", raw)[0])
        elif serial in (8, 9):
            values.append(serial - 8)
        elif serial % 2 == 0:
            values.append(bytes(raw))
        else:
            values.append(bytes(raw).decode(encoding, "replace"))
    return values


_ENCODINGS = {1: "utf-8", 2: "utf-16-le", 3: "utf-16-be"}
_ROWID_ALIAS = re.compile(r"\(\s*\"?(\w+)\"?\s+INTEGER\s+PRIMARY\s+KEY", re.IGNORECASE)


def declared_bytes(path: Path) -> tuple[int, int] | None:
    """(page size, size in bytes) a SQLite file's header gives it, where it vouches for it."""
    with path.open("rb") as f:
        head = f.read(100)
    if len(head) < 100 or head[:16] != MAGIC:
        return None
    size, changes, pages, valid_for = (
        struct.unpack_from(">H", head, 16)[0],
        *(struct.unpack_from(">I", head, k)[0] for k in (24, 28, 92)),
    )
    page_size = 65536 if size == 1 else size
    if not pages or valid_for != changes or page_size < 512:
        return None
    return page_size, pages * page_size


class SqlitePages:
    """The pages of a SQLite file that are wholly in it, and the rows they hold."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._owners: tuple[dict[int, str], list[int]] | None = None
        self.refers_past_end = False  # a B-tree or overflow pointer to a page past the end
        self.file_bytes = path.stat().st_size
        if self.file_bytes < 100:
            raise SqlitePagesError(f"{self.file_bytes} bytes: shorter than a SQLite header")
        with path.open("rb") as f:
            self._mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            self._read_header()
            self.tables = self._schema()
        except BaseException:
            self._mm.close()
            raise

    def _read_header(self) -> None:
        head = self._mm[:100]
        if head[:16] != MAGIC:
            raise SqlitePagesError("not a SQLite database (no SQLite header)")
        (size,) = struct.unpack_from(">H", head, 16)
        self.page_size = 65536 if size == 1 else size
        if self.page_size < 512 or self.page_size & (self.page_size - 1):
            raise SqlitePagesError(f"page size {self.page_size} in its header")
        self.usable = self.page_size - head[20]
        if self.usable < 480:
            raise SqlitePagesError(f"{head[20]} reserved bytes per page in its header")
        self.pages = self.file_bytes // self.page_size  # those wholly in the file
        if self.pages < 1:
            raise SqlitePagesError(f"{self.file_bytes} bytes: less than its first page")
        self.encoding = _ENCODINGS.get(struct.unpack_from(">I", head, 56)[0], "utf-8")

    def close(self) -> None:
        """Unmap the file."""
        self._mm.close()

    # -- pages and cells ---------------------------------------------------------------------
    def page(self, number: int) -> bytes | None:
        """Page NUMBER (from 1), or None where it is not wholly in the file."""
        if not 1 <= number <= self.pages:
            return None
        start = (number - 1) * self.page_size
        return self._mm[start : start + self.page_size]

    def _cells(self, number: int, page: bytes) -> tuple[int, list[int]]:
        """A B-tree page's type and its cells' offsets."""
        at = 100 if number == 1 else 0
        kind = page[at]
        ncells = struct.unpack_from(">H", page, at + 3)[0]
        first = at + (12 if kind in (TABLE_INTERIOR, 0x02) else 8)
        if first + 2 * ncells > self.usable:
            raise ValueError("cell pointer array past the page")
        return kind, list(struct.unpack_from(f">{ncells}H", page, first))

    def _local(self, payload: int) -> int:
        """Bytes of a table leaf cell's payload of PAYLOAD bytes stored on its own page."""
        u = self.usable
        x = u - 35
        if payload <= x:
            return payload
        m = ((u - 12) * 32 // 255) - 23
        k = m + ((payload - m) % (u - 4))
        return k if k <= x else m

    def _leaf_cell(self, page: bytes, offset: int) -> tuple[int, int, int, int]:
        """(row id, payload size, local part's offset, local size) of a table leaf cell."""
        if not 0 < offset < self.usable:
            raise ValueError("cell offset outside the page")
        size, pos = varint(page, offset)
        rowid, pos = varint(page, pos)
        local = self._local(size)
        end = pos + local + (4 if local < size else 0)
        if end > self.usable:
            raise ValueError("cell past the page")
        return _signed(rowid), size, pos, local

    def _overflow(self, page: bytes, pos: int, size: int, local: int) -> tuple[list[int], bool]:
        """The overflow pages of a payload that are in the file, in order, and whether that
        is the whole chain."""
        if local == size:
            return [], True
        need = -(-(size - local) // (self.usable - 4))
        (number,) = struct.unpack_from(">I", page, pos + local)
        chain: list[int] = []
        seen: set[int] = set()
        for _ in range(need):
            if not 1 <= number <= self.pages or number in seen:  # past the end, or a loop
                self.refers_past_end |= number > self.pages
                return chain, False
            chain.append(number)
            seen.add(number)
            (number,) = struct.unpack_from(">I", self._mm, (number - 1) * self.page_size)
        return chain, True

    def payload(self, number: int, offset: int) -> bytes | None:
        """The whole payload of the table leaf cell at OFFSET of page NUMBER, or None."""
        page = self.page(number)
        if page is None:
            return None
        try:
            _, size, pos, local = self._leaf_cell(page, offset)
            chain, whole = self._overflow(page, pos, size, local)
        except (ValueError, IndexError, struct.error):
            return None
        if not whole:
            return None
        parts = [page[pos : pos + local]]
        left = size - local
        for over in chain:
            start = (over - 1) * self.page_size + 4
            take = min(left, self.usable - 4)
            parts.append(self._mm[start : start + take])
            left -= take
        return b"".join(parts)

    def _walk(self, root: int) -> set[int]:
        """The leaf pages of the table B-tree at ROOT that are reachable through its pages
        in the file."""
        leaves: set[int] = set()
        seen: set[int] = set()
        todo = [(root, 0)]
        while todo:
            number, depth = todo.pop()
            page = self.page(number)
            if page is None or number in seen or depth > MAX_DEPTH:
                self.refers_past_end |= number > self.pages
                continue
            seen.add(number)
            try:
                kind, offsets = self._cells(number, page)
                if kind == TABLE_LEAF:
                    leaves.add(number)
                elif kind == TABLE_INTERIOR:
                    at = 100 if number == 1 else 0
                    children = [struct.unpack_from(">I", page, o)[0] for o in offsets]
                    children.append(struct.unpack_from(">I", page, at + 8)[0])
                    todo.extend((c, depth + 1) for c in children)
            except (ValueError, IndexError, struct.error):
                continue
        return leaves

    def leaf_cells(self, number: int) -> Iterator[tuple[int, int, bytes]]:
        """(row id, cell offset, local payload) of every readable cell of table leaf NUMBER."""
        page = self.page(number)
        if page is None:
            return
        try:
            kind, offsets = self._cells(number, page)
        except (ValueError, IndexError, struct.error):
            return
        if kind != TABLE_LEAF:
            return
        for offset in offsets:
            try:
                rowid, _size, pos, local = self._leaf_cell(page, offset)
            except (ValueError, IndexError, struct.error):
                continue
            yield rowid, offset, page[pos : pos + local]

    # -- tables ------------------------------------------------------------------------------
    def schema(self) -> list[tuple[str, str, str]]:
        """(type, name, CREATE statement) of every table and index sqlite_master declares."""
        return list(self._declared)

    def _schema(self) -> dict[str, Table]:
        tables: dict[str, Table] = {}
        self._declared: list[tuple[str, str, str]] = []
        for leaf in sorted(self._walk(1)):
            for _, offset, _ in self.leaf_cells(leaf):
                payload = self.payload(leaf, offset)
                try:
                    row = decode_record(payload or b"", self.encoding)
                except (ValueError, IndexError, struct.error):
                    continue
                if len(row) == 5 and row[0] in ("table", "index") and isinstance(row[4], str):
                    self._declared.append((str(row[0]), str(row[1]), row[4]))
                if len(row) == 5 and row[0] == "table" and isinstance(row[3], int):
                    tables[str(row[1])] = Table(str(row[1]), row[3], str(row[4] or ""))
        if not tables:
            raise SqlitePagesError("its schema (page 1) names no table")
        return tables

    def _leaves(self) -> tuple[dict[int, str], list[int]]:
        """Leaf pages by the table whose walk reaches them, and the leaves none reaches."""
        if self._owners is not None:
            return self._owners
        owner: dict[int, str] = dict.fromkeys(self._walk(1), "sqlite_master")
        for table in self.tables.values():
            for leaf in self._walk(table.root):
                owner.setdefault(leaf, table.name)
        numbers = np.arange(2, self.pages + 1, dtype=np.int64)
        buf = np.frombuffer(self._mm, np.uint8)
        try:
            leaves = numbers[buf[(numbers - 1) * self.page_size] == TABLE_LEAF].tolist()
        finally:
            del buf  # the mmap closes only with no array on it
        orphans = [number for number in leaves if number not in owner]
        self._owners = owner, orphans
        return self._owners

    def rows(self, name: str) -> list[tuple[Value, ...]]:
        """The readable rows of table NAME (not `messages`), in row id order; its INTEGER
        PRIMARY KEY column holds the row id. Orphan rows of `topics` are found by shape."""
        table = self.tables.get(name)
        if table is None:
            return []
        owner, orphans = self._leaves()
        alias = _ROWID_ALIAS.search(table.sql)
        columns = _columns(table.sql)
        key = columns.index(alias.group(1)) if alias and alias.group(1) in columns else None
        found: dict[int, tuple[Value, ...]] = {}
        leaves = [n for n, t in sorted(owner.items()) if t == name]
        for number, orphan in [(n, False) for n in leaves] + [(n, True) for n in orphans]:
            for rowid, offset, _ in self.leaf_cells(number):
                payload = self.payload(number, offset)
                if payload is None or rowid in found:
                    continue
                try:
                    values = decode_record(payload, self.encoding)
                except (ValueError, IndexError, struct.error):
                    continue
                if orphan and not (name == "topics" and _topic_shaped(values)):
                    continue
                if key is not None and key < len(values) and values[key] is None:
                    values[key] = rowid
                found[rowid] = tuple(values)
        return [found[k] for k in sorted(found)]

    def messages(self) -> MessageIndex:
        """Where every complete row of rosbag2's messages table is, in (time, id) order."""
        owner, orphans = self._leaves()
        leaves = [n for n, t in sorted(owner.items()) if t == "messages"] + orphans
        parts = [np.zeros((0, 8), np.int64)]
        dropped = 0  # pages in the file holding parts of rows cut at the end
        cells = 0  # of the batches before
        for k in range(0, len(leaves), BATCH_PAGES):
            rows, lost, batch_cells = self._message_rows(
                np.array(leaves[k : k + BATCH_PAGES], np.int64), cells
            )
            parts.append(rows)
            dropped += lost
            cells += batch_cells
        rows = np.concatenate(parts)
        rows = rows[np.argsort(rows[:, 7], kind="stable")]
        # the first of each row id: rows reached from the table's root come before orphans
        _, first = np.unique(rows[:, 0], return_index=True)
        rows = rows[first]
        rows = rows[np.lexsort((rows[:, 0], rows[:, 2]))]
        partial = self.file_bytes - self.pages * self.page_size
        ids, topic_ids, times, pages, offsets, blob_at, blob_bytes = (
            np.ascontiguousarray(rows[:, k]) for k in range(7)
        )
        return MessageIndex(
            ids,
            topic_ids,
            times,
            pages,
            offsets,
            blob_at,
            blob_bytes,
            partial + dropped * self.page_size,
        )

    def _message_rows(
        self, leaves: npt.NDArray[np.int64], first_cell: int
    ) -> tuple[npt.NDArray[np.int64], int, int]:
        """The messages rows of the table leaf pages LEAVES as (row id, topic id, time, page,
        cell offset, blob's offset in the file or -1, blob bytes, the cell's place in
        page and cell order, from FIRST_CELL); the pages in the file holding parts of
        rows whose overflow chain is cut off; and how many cells the pages have. A row
        wholly on its page is decoded for all the cells at once (`_on_page_messages`),
        any other cell one by one (`_message_cell`)."""
        numbers, offsets = self._cell_offsets(leaves)
        order = np.arange(len(numbers), dtype=np.int64) + first_cell
        buf = np.frombuffer(self._mm, np.uint8)
        try:
            fast, columns = _on_page_messages(
                buf, (numbers - 1) * self.page_size, offsets, self.usable
            )
        finally:
            del buf  # the mmap closes only with no array on it
        found = [
            np.stack(
                [*columns[:3], numbers[fast], offsets[fast], *columns[3:], order[fast]], axis=1
            )
        ]
        slow: list[tuple[int, ...]] = []
        dropped = 0
        page, page_number = b"", 0
        for number, offset, k in zip(
            numbers[~fast].tolist(), offsets[~fast].tolist(), order[~fast].tolist(), strict=True
        ):
            if number != page_number:
                page, page_number = self.page(number) or b"", number
            head, lost = self._message_cell(page, number, offset)
            dropped += lost
            if head is not None:
                slow.append((*head, number, offset, -1, 0, k))
        found.append(np.array(slow, np.int64).reshape(-1, 8))
        return np.concatenate(found), dropped, len(numbers)

    def _cell_offsets(
        self, leaves: npt.NDArray[np.int64]
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """(page number, cell offset) of every cell of the table leaf pages LEAVES, in page
        and cell order; a page that is no table leaf, or whose cell pointer array runs
        past its usable bytes, has none (as `_cells` says)."""
        buf = np.frombuffer(self._mm, np.uint8)
        try:
            header = (leaves - 1) * self.page_size + np.where(leaves == 1, 100, 0)
            kind = buf[header]
            ncells = buf[header + 3].astype(np.int64) << 8 | buf[header + 4]
            first = np.where(leaves == 1, 100, 0) + 8
            keep = (kind == TABLE_LEAF) & (first + 2 * ncells <= self.usable)
            leaves, header, ncells = leaves[keep], header[keep], ncells[keep]
            numbers = np.repeat(leaves, ncells)
            pointer = np.repeat(header + 8 - 2 * _cumulative(ncells), ncells)
            pointer += 2 * np.arange(len(numbers), dtype=np.int64)
            offsets = buf[pointer].astype(np.int64) << 8 | buf[pointer + 1]
        finally:
            del buf
        return numbers, offsets

    def _message_cell(
        self, page: bytes, number: int, offset: int
    ) -> tuple[tuple[int, int, int] | None, int]:
        """(row id, topic id, time) of the messages row at OFFSET of leaf NUMBER, or None
        (not a messages row, or not a readable one), and the pages in the file of its
        parts where its overflow chain is cut off (else 0)."""
        try:
            rowid, size, pos, n_local = self._leaf_cell(page, offset)
            head = _message_head(page[pos : pos + n_local])  # ValueError: another shape
            chain, whole = self._overflow(page, pos, size, n_local)
            if head is None and whole:  # its first columns spill onto overflow pages
                head = _message_head(self.payload(number, offset) or b"")
        except (ValueError, IndexError, struct.error):
            return None, 0
        if not whole:  # its overflow chain runs past the end of the file
            return None, 1 + len(chain)
        return (None if head is None else (rowid, *head)), 0

    def data(self, number: int, offset: int) -> bytes:
        """The `data` blob of the messages row at OFFSET of page NUMBER (found by `messages`)."""
        payload = self.payload(number, offset)
        if payload is None:  # pragma: no cover - `messages` checked its overflow chain
            raise ValueError(f"page {number}: the row at {offset} cannot be read")
        types, pos = record_types(payload)
        pos += sum(serial_size(s) for s in types[:3])
        return payload[pos : pos + serial_size(types[3])]

    def blob(self, at: int, size: int) -> bytes:
        """SIZE bytes at byte AT of the file: a `data` blob `messages` found on its leaf page."""
        return self._mm[at : at + size]


@dataclass(frozen=True)
class MessageIndex:
    """The complete rows of a messages table, in (time, id) order, and where they are.

    A row wholly on its leaf page has its `data` blob at byte `blob_at` of the file,
    `blob_bytes` long (read by `SqlitePages.blob`); one on overflow pages has `blob_at` -1
    (read by `SqlitePages.data` from its page and cell offset).
    """

    ids: npt.NDArray[np.int64]
    topic_ids: npt.NDArray[np.int64]
    times: npt.NDArray[np.int64]
    pages: npt.NDArray[np.int64]
    offsets: npt.NDArray[np.int64]
    blob_at: npt.NDArray[np.int64]
    blob_bytes: npt.NDArray[np.int64]
    lost_bytes: int  # ≈ of the file: a last page cut in the middle, pages of rows cut off


def _columns(sql: str) -> list[str]:
    """The column names of a CREATE TABLE statement (rosbag2's plain ones)."""
    body = sql[sql.find("(") + 1 : sql.rfind(")")]
    names = []
    for part in body.split(","):
        words = part.split()
        if words and words[0].upper() not in ("PRIMARY", "UNIQUE", "CHECK", "FOREIGN"):
            names.append(words[0].strip('"`[]'))
    return names


def _topic_shaped(values: list[Value]) -> bool:
    """A `topics` row: id (NULL), name, type, serialization format, QoS[, type hash]."""
    return (
        len(values) in (5, 6) and values[0] is None and all(isinstance(v, str) for v in values[1:])
    )


def _cumulative(counts: npt.NDArray[np.int64]) -> npt.NDArray[np.int64]:
    """Each count's sum of the counts before it."""
    return np.cumsum(counts) - counts


def _varints(
    buf: npt.NDArray[np.uint8], at: npt.NDArray[np.int64], most: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """The SQLite varints at AT of BUF and their lengths in bytes; length 0 where one is
    longer than MOST bytes (at most 8), for the caller to read otherwise."""
    last = len(buf) - 1
    value = np.zeros(len(at), np.int64)
    length = np.zeros(len(at), np.int64)
    for i in range(most):
        byte = buf[np.minimum(at + i, last)].astype(np.int64)
        going = length == 0
        value = np.where(going, value << 7 | byte & 0x7F, value)
        length[going & (byte < 0x80)] = i + 1
    return value, length


def _big_endian(
    buf: npt.NDArray[np.uint8], at: npt.NDArray[np.int64], nbytes: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """The big-endian signed integers of NBYTES (0 to 8) bytes at AT of BUF."""
    slot = np.arange(8)
    lead = 8 - nbytes[:, None]  # the integer fills the last NBYTES of 8 bytes
    inside = slot >= lead
    index = np.clip(at[:, None] + slot - lead, 0, len(buf) - 1)
    negative = (nbytes > 0) & (buf[np.minimum(at, len(buf) - 1)] >= 0x80)
    fill = np.where(negative, 0xFF, 0).astype(np.uint8)[:, None]
    raw = np.where(inside, buf[index], fill).astype(np.uint8)
    return np.ascontiguousarray(raw).view(">i8")[:, 0].astype(np.int64)


_INT_SERIALS = np.array(_INT_SERIAL, bool)
_INT_BYTES = np.array([_INT_SIZES.get(s, 0) for s in range(256)], np.int64)


def _on_page_messages(
    buf: npt.NDArray[np.uint8],
    page_at: npt.NDArray[np.int64],
    offsets: npt.NDArray[np.int64],
    usable: int,
) -> tuple[npt.NDArray[np.bool_], list[npt.NDArray[np.int64]]]:
    """Which of the table leaf cells at OFFSETS of the pages at PAGE_AT (file offsets) are
    `messages` rows wholly on their page, with short varints and a one-byte record header
    size, and for those (row id, topic id, time, blob's offset in the file, blob bytes).
    Every other cell is for `_message_cell` to read or reject, so a cell taken here is
    one it would read alike."""
    last = len(buf) - 1
    cell = page_at + offsets
    size, size_len = _varints(buf, cell, 2)  # at most usable - 35 bytes: two bytes
    rowid, rowid_len = _varints(buf, cell + size_len, 4)
    pos = cell + size_len + rowid_len
    end = pos + size
    header = buf[np.minimum(pos, last)].astype(np.int64)
    body = pos + header
    topic_serial = buf[np.minimum(pos + 2, last)]
    time_serial = buf[np.minimum(pos + 3, last)]
    blob_serial, blob_len = _varints(buf, pos + 4, 3)
    topic_bytes, time_bytes = _INT_BYTES[topic_serial], _INT_BYTES[time_serial]
    blob = body + topic_bytes + time_bytes
    ok = (offsets > 0) & (offsets < usable) & (size_len > 0) & (rowid_len > 0)
    ok &= (size <= usable - 35) & (end <= page_at + usable)
    ok &= (header < 0x80) & (header <= size) & (buf[np.minimum(pos + 1, last)] == 0)
    ok &= _INT_SERIALS[topic_serial] & _INT_SERIALS[time_serial]
    ok &= (blob_len > 0) & (pos + 4 + blob_len == body)
    ok &= (blob_serial >= 12) & (blob_serial % 2 == 0) & (blob <= end)
    topic_serial, time_serial = topic_serial[ok].astype(np.int64), time_serial[ok].astype(np.int64)
    body, topic_bytes = body[ok], topic_bytes[ok]
    topic_id = np.where(topic_serial >= 8, topic_serial - 8, _big_endian(buf, body, topic_bytes))
    t_ns = np.where(
        time_serial >= 8, time_serial - 8, _big_endian(buf, body + topic_bytes, time_bytes[ok])
    )
    blob_bytes = np.minimum((blob_serial[ok] - 12) // 2, end[ok] - blob[ok])
    return ok, [rowid[ok], topic_id, t_ns, blob[ok], blob_bytes]


def _message_head(local: bytes) -> tuple[int, int] | None:
    """(topic id, time) of a `messages` row from its payload's start: None where the start
    does not hold them; ValueError where the row is not shaped as (NULL, int, int, blob)."""
    try:
        size, _ = varint(local, 0)
        if size > len(local):
            return None
        types, pos = record_types(local)
    except IndexError:
        return None
    if len(types) != 4 or types[0] != 0 or not all(1 <= s <= 6 or s in (8, 9) for s in types[1:3]):
        raise ValueError("not a messages row")
    if types[3] < 12 or types[3] % 2:
        raise ValueError("not a messages row")
    n1, n2 = serial_size(types[1]), serial_size(types[2])
    if pos + n1 + n2 > len(local):
        return None
    values = []
    for serial, n in ((types[1], n1), (types[2], n2)):
        raw = local[pos : pos + n]
        pos += n
        values.append(serial - 8 if serial in (8, 9) else int.from_bytes(raw, "big", signed=True))
    return values[0], values[1]

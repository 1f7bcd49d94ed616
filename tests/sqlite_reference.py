"""References for reading a cut `.db3`, independent of csc's page reader.

* `PageReference`: sqlite's own `dbstat` virtual table of the complete file says which
  pages hold each row of the messages table (its leaf page and its overflow chain) and
  each row of the topics table. A cut file keeps the pages wholly before the cut, so a
  row is readable from the cut file exactly when all its pages are (and the topics rows
  naming it, and page 1 with the schema).
* `recover_with_cli`: what the sqlite3 CLI's `.recover` recovers of the messages table
  (its rows, and its orphan rows of the messages' shape put into `lost_and_found`).
"""

from __future__ import annotations

import hashlib
import random
import shutil
import sqlite3
import subprocess
import tempfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

Key = tuple[str, int, str]  # topic, time in ns, sha256 of the data


def write_db3(folder: Path, n: int = 1600, seed: int = 1) -> Path:
    """A rosbag2 sqlite3 bag written by rosbags' writer: four topics, N messages of 100 B
    to 20 KB (most spill onto overflow pages), deep enough for two levels of interior pages."""
    store = get_typestore(Stores.LATEST)
    rng = random.Random(seed)
    with Writer(folder, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = [
            writer.add_connection(f"/sensor/{k}", "std_msgs/msg/String", typestore=store)
            for k in range(4)
        ]
        for i in range(n):
            size = rng.choice([100, 700, 900, 3000, 20000]) if i % 10 else rng.randrange(100, 20001)
            t_ns = 1_700_000_000_000_000_000 + i * 1_000_000 + rng.randrange(0, 1_500_000)
            writer.write(conns[rng.randrange(4)], t_ns, rng.randbytes(size))
    return next(folder.glob("*.db3"))


@dataclass(frozen=True)
class Row:
    """One row of the messages table of the complete file and the last page it needs."""

    id: int
    key: Key
    last_page: int


class PageReference:
    """The rows of a complete `.db3`, and which of them a cut of it keeps."""

    def __init__(self, path: Path) -> None:
        db = sqlite3.connect(path)
        try:
            self.page_size = int(db.execute("PRAGMA page_size").fetchone()[0])
            names = dict(db.execute("SELECT id, name FROM topics"))
            messages = db.execute(
                "SELECT id, topic_id, timestamp, data FROM messages ORDER BY id"
            ).fetchall()
            pages = db.execute(
                "SELECT name, path, pageno, pagetype, ncell FROM dbstat "
                "WHERE name IN ('messages', 'topics', 'sqlite_schema') ORDER BY path"
            ).fetchall()
        finally:
            db.close()
        # the topics rows (and the schema) must be read to name any message
        self.needs = max(p for name, _, p, _, _ in pages if name in ("topics", "sqlite_schema"))
        leaves = [
            (path, p, n)
            for name, path, p, kind, n in pages
            if name == "messages" and kind == "leaf"
        ]
        overflow: dict[str, int] = {}  # a leaf's path + cell index → its last overflow page
        for name, where, p, kind, _ in pages:
            if name == "messages" and kind == "overflow":
                cell = where.partition("+")[0]
                overflow[cell] = max(overflow.get(cell, 0), p)
        self.overflow_pages = sum(kind == "overflow" for _, _, _, kind, _ in pages)
        # the leaves in path order hold the rows in id order
        located = [
            max(p, overflow.get(f"{path}{k:03x}", 0)) for path, p, n in leaves for k in range(n)
        ]
        assert len(located) == len(messages)
        self.rows = [
            Row(i, (names[t], ns, hashlib.sha256(d).hexdigest()), last)
            for (i, t, ns, d), last in zip(messages, located, strict=True)
        ]
        self.by_id = {r.id: r for r in self.rows}

    def expected(self, cut: int) -> list[Key]:
        """The messages readable from the file cut at byte CUT, in (time, id) order."""
        whole = cut // self.page_size
        if whole < self.needs:
            return []
        kept = [r for r in self.rows if r.last_page <= whole]
        return [r.key for r in sorted(kept, key=lambda r: (r.key[1], r.id))]


@cache
def recover_cli_missing() -> str | None:
    """Why the sqlite3 CLI's `.recover` cannot be the reference here, or None."""
    cli = shutil.which("sqlite3")
    if cli is None:
        return "no sqlite3 CLI (apt-get install sqlite3)"
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp) / "probe.db"
        db = sqlite3.connect(probe)
        db.execute("CREATE TABLE t(x)")
        db.execute("INSERT INTO t VALUES (42)")
        db.commit()
        db.close()
        out = subprocess.run(
            [cli, str(probe), ".recover"], check=False, capture_output=True, text=True
        )
    if "INSERT" not in out.stdout:
        error = " ".join((out.stderr or out.stdout).split())[:120]
        return (
            f"the sqlite3 CLI's .recover does not work here ({error}): Debian's sqlite3 3.40 "
            f"is linked to a libsqlite3 built without the sqlite_dbpage table it reads"
        )
    return None


def recover_with_cli(cut: Path, work: Path) -> dict[int, tuple[int, int, bytes]]:
    """The messages rows `sqlite3 CUT .recover | sqlite3 OUT` recovers: id → (topic id,
    time, data), from the messages table and the orphan rows of its shape."""
    script = subprocess.run(["sqlite3", str(cut), ".recover"], capture_output=True, check=True)
    out = work / "recovered.db3"
    out.unlink(missing_ok=True)
    subprocess.run(["sqlite3", str(out)], input=script.stdout, capture_output=True, check=True)
    db = sqlite3.connect(out)
    try:
        rows = {
            int(i): (int(t), int(ns), bytes(d))
            for i, t, ns, d in db.execute("SELECT id, topic_id, timestamp, data FROM messages")
        }
        tables = {n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if "lost_and_found" in tables:
            for i, t, ns, d in db.execute(
                "SELECT id, c1, c2, c3 FROM lost_and_found WHERE nfield = 4 AND c0 IS NULL "
                "AND typeof(c1) = 'integer' AND typeof(c2) = 'integer' AND typeof(c3) = 'blob'"
            ):
                rows.setdefault(int(i), (int(t), int(ns), bytes(d)))
    finally:
        db.close()
    return rows

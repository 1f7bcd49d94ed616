"""Recordings cut off mid-drive: read as far as they are valid, said so, and repaired.

ROS1 bags are written by ROS's own rosbag library (Debian's python3-rosbag) and the
reference for every cut is what ROS's `rosbag reindex` recovers; MCAP's reference is
Foxglove's stream reader; sqlite3's is sqlite's own dbstat table of the whole file
(which pages hold each row) and, where it works, the sqlite3 CLI's `.recover`.
"""

from __future__ import annotations

import hashlib
import json
import random
import re
import shutil
import sqlite3
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from csc.bags import find_drives, open_drive, sqlite_pages
from csc.bags.repair import repair
from csc.bags.scan import open_source
from csc.bags.sqlite_pages import SqlitePages, SqlitePagesError
from csc.cli import app
from csc.config import Config, ExtractConfig
from csc.errors import BagError
from csc.extract import extract_drives
from tests.factory import write_usyd_drive
from tests.ros1_bags import (
    COMPRESSIONS,
    Reference,
    drive_spec,
    reindex_with_rosbag,
    rosbag_missing,
    write_with_rosbag,
)
from tests.sqlite_reference import PageReference, recover_cli_missing, recover_with_cli, write_db3

CUTS = 220  # offsets per storage and compression
NO_DETECT = Config(extract=ExtractConfig(detect=False))
needs_rosbag = pytest.mark.skipif(rosbag_missing() is not None, reason=str(rosbag_missing()))

Key = tuple[str, int, str]


def offsets(size: int, n: int = CUTS) -> list[int]:
    """N cuts spread over the file, from 0 to its last byte."""
    return sorted(set(np.linspace(0, size - 1, n).astype(int).tolist()))


def keys(messages: Iterator[tuple[str, Any, int, Any]]) -> list[Key]:
    """(topic, time, digest) of raw messages (a folder's are (file, bytes) pairs)."""
    return [
        (t, ns, hashlib.sha256(bytes(d[1] if isinstance(d, tuple) else d)).hexdigest())
        for t, _, ns, d in messages
    ]


def read_keys(path: Path) -> list[Key] | None:
    """What csc reads of the file (topic, time, digest), in its order; None: refused."""
    try:
        source = open_source(path)
    except Exception:
        return None
    try:
        return keys(source.messages(set(source.topics)))
    finally:
        source.close()


def assert_time_ordered(got: list[Key]) -> None:
    times = [t for _, t, _ in got]
    assert times == sorted(times)


# -- ROS1: the reference is ROS's own reindex ----------------------------------------------------
class Ros1Case:
    """A bag written by ROS's rosbag, and ROS's reindex of it cut at CUTS offsets."""

    def __init__(self, folder: Path, compression: str) -> None:
        spec = drive_spec(folder, compression, n_frames=80)
        self.bag = write_with_rosbag(spec, folder / f"{compression}.bag")
        self.data = self.bag.read_bytes()
        at = self.data.index(b"index_pos=") + len(b"index_pos=")
        (self.index_pos,) = struct.unpack_from("<Q", self.data, at)
        self.cuts = offsets(len(self.data))
        # A cut inside the index at the end of the bag (every chunk complete): ROS's
        # reindex loses chunks there (all of them when the cut falls in a connection
        # record); csc keeps them all, what ROS recovers of the cut at the index's start.
        self.extra = [int(len(self.data) * 0.6), int(len(self.data) * 0.7)]  # used below
        self.reference: Reference = reindex_with_rosbag(
            self.bag, sorted({*self.cuts, *self.extra, self.index_pos})
        )
        self.complete = [(t, ns, hashlib.sha256(d).hexdigest()) for t, ns, d in spec["messages"]]

    def expected(self, cut: int) -> list[Key]:
        return self.reference[min(cut, self.index_pos)] or []


@pytest.fixture(scope="session")
def ros1_cases(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Ros1Case]:
    if (why := rosbag_missing()) is not None:
        pytest.skip(why)
    root = tmp_path_factory.mktemp("ros1-reference")
    return {c: Ros1Case(root / c, c) for c in COMPRESSIONS if (root / c).mkdir() is None}


@needs_rosbag
@pytest.mark.timeout(120)
@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_ros1_truncated_anywhere_gives_what_rosbag_reindex_recovers(
    ros1_cases: dict[str, Ros1Case], compression: str, tmp_path: Path
) -> None:
    case = ros1_cases[compression]
    assert len(case.cuts) >= 200
    path = tmp_path / "drive.bag"
    recovered_some = 0
    for cut in case.cuts:
        path.write_bytes(case.data[:cut])
        got = read_keys(path)
        want = case.expected(cut)
        assert sorted(got or []) == sorted(want), f"cut at {cut}/{len(case.data)}"
        if got:
            assert_time_ordered(got)
            assert set(got) <= set(case.complete)  # never a partial message
            recovered_some += 1
    assert recovered_some > len(case.cuts) * 0.6
    assert read_keys(case.bag) == sorted(case.complete, key=lambda k: k[1])


@needs_rosbag
def test_ros1_cut_at_70_percent_recovers_what_ros_does(
    ros1_cases: dict[str, Ros1Case], tmp_path: Path
) -> None:
    """The lz4 USyd bag of ROS's rosbag cut at 70 % of its bytes, as `csc inspect` shows it."""
    case = ros1_cases["lz4"]
    folder = tmp_path / "drives"
    shutil.copytree(case.bag.parent / "csc", folder)  # the H.264 video beside the bag
    stem = next(folder.glob("*.bag")).stem
    next(folder.glob("*.bag")).unlink()
    cut = int(len(case.data) * 0.7)
    active = folder / f"{stem}.bag.active"
    active.write_bytes(case.data[:cut])
    want = len(case.expected(cut))
    assert 0.5 * len(case.complete) < want < len(case.complete)
    assert find_drives([tmp_path]) == [active.resolve()]
    result = CliRunner().invoke(app, ["inspect", str(tmp_path)])
    assert result.exit_code == 0, result.output
    assert "layout=usyd" in result.stdout and f"drive={stem}" in result.stdout
    assert f"recovered: {want} messages up to t = " in result.stdout
    assert "bytes lost at the end" in result.stdout
    with open_drive(active, Config(), required=()) as drive:
        assert drive.recovery is not None and drive.recovery.messages == want
        assert drive.recovery.lost_bytes == len(case.data[:cut]) - _valid_end(case, cut)


def _valid_end(case: Ros1Case, cut: int) -> int:
    """Where the last chunk ROS keeps (and its index records) ends."""
    path = Path(case.bag.parent / "probe.bag")
    path.write_bytes(case.data[:cut])
    source = open_source(path)
    try:
        return len(case.data[:cut]) - source.recovery.lost_bytes  # type: ignore[attr-defined]
    finally:
        source.close()


@needs_rosbag
@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_ros1_repair_round_trip(
    ros1_cases: dict[str, Ros1Case], compression: str, tmp_path: Path
) -> None:
    """`csc repair` output, read by rosbags' indexed reader, equals the recovered records."""
    case = ros1_cases[compression]
    cut = int(len(case.data) * 0.6)
    src = tmp_path / "cut.bag.active"
    src.write_bytes(case.data[:cut])
    before = src.read_bytes()
    out = tmp_path / "repaired.bag"
    result = CliRunner().invoke(app, ["repair", str(src), str(out)])
    assert result.exit_code == 0, result.output
    assert src.read_bytes() == before
    recovered = read_keys(src)
    assert recovered and recovered == sorted(case.expected(cut), key=lambda k: k[1])
    with AnyReader([out], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        indexed = [
            (c.topic, ns, hashlib.sha256(bytes(d)).hexdigest()) for c, ns, d in reader.messages()
        ]
        store = reader.typestore
        for conn, _, data in reader.messages():
            store.deserialize_ros1(data, conn.msgtype)  # the definitions came along
    assert indexed == recovered
    source = open_source(out)
    assert getattr(source, "recovery", None) is None  # indexed now: rosbags' own reader
    source.close()
    assert CliRunner().invoke(app, ["repair", str(src), str(out)]).exit_code == 1


# -- ROS1 without ROS: index lost, .bag.active, extract -----------------------------------------
def unindexed(bag: Path) -> bytes:
    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = struct.pack("<Q", 0)  # what a recorder killed mid-drive leaves
    return bytes(data)


def test_unindexed_bag_is_read_whole_and_said_so(tmp_path: Path) -> None:
    bag = write_usyd_drive(tmp_path / "d", n_frames=6)
    with open_drive(bag, Config()) as drive:
        whole = [(type(r).__name__, r.t_s) for r in drive.records()]
        assert drive.recovery is None
    bag.write_bytes(unindexed(bag))
    with open_drive(bag, Config()) as drive:
        assert [(type(r).__name__, r.t_s) for r in drive.records()] == whole
        assert drive.recovery is not None and drive.recovery.lost_bytes == 0
        assert drive.layout == "usyd"


def test_extract_marks_a_recovered_drive(tmp_path: Path) -> None:
    bag = write_usyd_drive(tmp_path / "bags", n_frames=6)
    data = unindexed(bag)
    active = bag.with_name(bag.name + ".active")
    bag.unlink()
    active.write_bytes(data[: len(data) - 10])
    (result,) = extract_drives([tmp_path / "bags"], out=tmp_path / "data", config=NO_DETECT)
    assert result.status == "done" and result.recovered, result.error
    manifest = json.loads((tmp_path / "data" / result.drive / "manifest.json").read_text())
    assert manifest["recovered"]["messages"] > 0
    assert manifest["layout"] == "usyd"
    from io import StringIO

    from csc.extract.progress import print_summary

    text = StringIO()
    print_summary([result], text)
    assert "done (recovered)" in text.getvalue()


def test_a_bag_with_no_complete_chunk_is_one_clear_line(tmp_path: Path) -> None:
    bag = write_usyd_drive(tmp_path / "d", n_frames=3)
    data = unindexed(bag)
    bag.write_bytes(data[:5000])
    with pytest.raises(BagError, match=rf"{bag}: cannot open bag .*re-copy") as info:
        open_drive(bag, Config(), required=())
    assert "\n" not in str(info.value) and "reindex" not in str(info.value)


# -- MCAP: the reference is Foxglove's stream reader ------------------------------------------
def small_chunk_mcap(folder: Path, compression: CompressionType, *, chunked: bool = True) -> Path:
    """A ROS2 drive re-written with Foxglove's writer in small chunks (or none)."""
    bag = write_usyd_drive(folder / "ros2", n_frames=40, storage="mcap")
    out = folder / "drive.mcap"
    with AnyReader([bag]) as reader, out.open("wb") as f:
        writer = McapWriter(f, chunk_size=4096, compression=compression, use_chunking=chunked)
        writer.start(profile="ros2", library="test")
        channels = {}
        for conn in reader.connections:
            schema = writer.register_schema(conn.msgtype, "ros2msg", conn.msgdef.data.encode())
            channels[conn.id] = writer.register_channel(conn.topic, "cdr", schema)
        for conn, t_ns, data in reader.messages():
            writer.add_message(channels[conn.id], t_ns, bytes(data), t_ns)
        writer.finish()
    return out


def stream_reference(data: bytes) -> list[Key]:
    """The messages Foxglove's stream reader reads before the cut stops it."""
    import io

    channels: dict[int, str] = {}
    out: list[Key] = []
    try:
        for record in StreamReader(io.BytesIO(data), skip_magic=False).records:
            if hasattr(record, "topic") and hasattr(record, "message_encoding"):
                channels[record.id] = record.topic
            if isinstance(record, Message):
                digest = hashlib.sha256(record.data).hexdigest()
                out.append((channels[record.channel_id], record.log_time, digest))
    except (McapError, EOFError, struct.error, ValueError):
        pass
    return out


@pytest.mark.parametrize("cut", [False, True])
def test_mcap_of_an_unknown_profile_is_one_clear_line(tmp_path: Path, cut: bool) -> None:
    """A header naming a profile other than ros1 / ros2 (a flipped byte: fuzz case 361) is
    refused, naming the file and the profile, as rosbags' reader refuses it; so is such a
    file cut short (read by the scan). (Foxglove's stream reader does not look at the
    profile: it reads the records.)"""
    mcap = small_chunk_mcap(tmp_path, CompressionType.NONE)
    data = bytearray(mcap.read_bytes())
    assert data[21:25] == b"ros2"  # magic, opcode, record length, the profile's length
    data[23] ^= 0x1F  # "ros2" -> "rol2"
    mcap.write_bytes(data[: len(data) * 2 // 3] if cut else data)
    if not cut:
        with pytest.raises(Exception, match="ros2"), AnyReader([mcap]):
            pass
    pattern = rf"{re.escape(str(mcap))}: cannot open bag \(its header names the profile 'rol2'"
    with pytest.raises(BagError, match=pattern) as info:
        open_drive(mcap, Config(), required=())
    assert "\n" not in str(info.value)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(
    ("compression", "chunked"),
    [(CompressionType.ZSTD, True), (CompressionType.LZ4, True), (CompressionType.NONE, False)],
    ids=["zstd", "lz4", "unchunked"],
)
def test_mcap_truncated_anywhere_gives_the_complete_records(
    tmp_path: Path, compression: CompressionType, chunked: bool
) -> None:
    path = small_chunk_mcap(tmp_path, compression, chunked=chunked)
    data = path.read_bytes()
    with path.open("rb") as f:
        assert make_reader(f).get_summary() is not None
    cut_path = tmp_path / "cut.mcap"
    recovered = 0
    for cut in offsets(len(data)):
        cut_path.write_bytes(data[:cut])
        got = read_keys(cut_path)
        want = stream_reference(data[:cut])
        assert sorted(got or []) == sorted(want), f"cut at {cut}/{len(data)}"
        if got:
            assert_time_ordered(got)
            recovered += 1
    assert recovered > 150


def test_mcap_repair_round_trip(tmp_path: Path) -> None:
    path = small_chunk_mcap(tmp_path, CompressionType.ZSTD)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "repaired.mcap"
    done = repair(cut, out)
    recovered = read_keys(cut)
    assert recovered and done.messages == len(recovered)
    with AnyReader([out]) as reader:  # rosbags' indexed MCAP reader: the summary is back
        indexed = [
            (c.topic, ns, hashlib.sha256(bytes(d)).hexdigest()) for c, ns, d in reader.messages()
        ]
    assert indexed == recovered


# -- ROS2 folders and sqlite3 -----------------------------------------------------------------
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_ros2_folder_without_metadata_is_read_from_its_files(tmp_path: Path, storage: str) -> None:
    bag = write_usyd_drive(tmp_path / "bags", n_frames=6, storage=storage)
    with open_drive(bag, Config()) as drive:
        whole = [(type(r).__name__, r.t_s) for r in drive.records()]
    (bag / "metadata.yaml").unlink()
    assert find_drives([tmp_path / "bags"]) == [bag.resolve()]
    with open_drive(bag, Config()) as drive:
        assert [(type(r).__name__, r.t_s) for r in drive.records()] == whole
        assert drive.recovery is not None
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    with open_drive(bag, Config()) as drive:  # disagrees with its files
        assert [(type(r).__name__, r.t_s) for r in drive.records()] == whole


@pytest.fixture(scope="module")
def db3(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, PageReference]:
    path = write_db3(tmp_path_factory.mktemp("sqlite") / "bag")
    return path, PageReference(path)


@pytest.mark.timeout(180)
def test_sqlite_truncated_anywhere_gives_every_complete_row(
    db3: tuple[Path, PageReference], tmp_path: Path
) -> None:
    """Cut anywhere, csc reads exactly the rows whose pages (leaf and overflow chain, as
    sqlite's own dbstat table of the whole file places them) are all before the cut."""
    path, reference = db3
    data = path.read_bytes()
    cuts = [*offsets(len(data)), len(data)]
    assert len(cuts) >= 200
    assert reference.overflow_pages > len(reference.rows) // 2  # most rows spill
    cut_path = tmp_path / "cut.db3"
    complete = {r.key for r in reference.rows}
    previous = 0
    for cut in cuts:
        cut_path.write_bytes(data[:cut])
        got = read_keys(cut_path) or []
        assert got == reference.expected(cut), f"cut at {cut}/{len(data)}"
        assert set(got) <= complete  # never a partial or wrong row
        assert len(got) >= previous, f"cut at {cut}: fewer rows than a shorter cut"
        previous = len(got)
    assert previous == len(reference.rows)  # the whole file: every row
    cut = len(data) // 2
    cut_path.write_bytes(data[:cut])
    source = open_source(cut_path)
    try:
        assert source.recovery is not None  # type: ignore[attr-defined]
        assert source.recovery.messages == len(reference.expected(cut))  # type: ignore[attr-defined]
    finally:
        source.close()
    source = open_source(path)
    assert getattr(source, "recovery", None) is None  # a whole file: sqlite's own read
    source.close()


def page_rows(path: Path) -> tuple[list[Any], list[bytes]] | None:
    """The messages index csc's page reader makes of PATH (all but where the blobs are)
    and each row's blob; None where it refuses the file."""
    try:
        pages = SqlitePages(path)
    except SqlitePagesError:
        return None
    try:
        index = pages.messages()
        at = zip(index.pages, index.offsets, index.blob_at, index.blob_bytes, strict=True)
        blobs = [pages.blob(a, n) if a >= 0 else pages.data(p, o) for p, o, a, n in at]
        columns = (index.ids, index.topic_ids, index.times, index.pages, index.offsets)
        return [*(c.tolist() for c in columns), index.lost_bytes], blobs
    finally:
        pages.close()


def damaged(data: bytes, rng: random.Random, page_size: int) -> bytes:
    """DATA with a few pages' bytes flipped here and there, and its end cut."""
    out = bytearray(data)
    for _ in range(rng.randint(1, 12)):
        page = rng.randrange(1, len(data) // page_size)
        for _ in range(rng.randint(1, 200)):
            out[page * page_size + rng.randrange(page_size)] ^= 1 << rng.randrange(8)
    return bytes(out[: len(data) - rng.randrange(0, 3 * page_size)])


@pytest.mark.timeout(180)
def test_sqlite_rows_on_their_page_read_at_once_as_cell_by_cell(
    db3: tuple[Path, PageReference], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The messages rows wholly on their leaf page are decoded for all cells at once; read
    cell by cell instead (that decoding turned off), every cut and every damaged copy
    gives the same rows, places and blobs."""
    path, reference = db3
    data = path.read_bytes()
    rng = random.Random(16)
    copies = [data[:cut] for cut in offsets(len(data), 30)]
    copies += [damaged(data, rng, reference.page_size) for _ in range(30)]
    for k, copy in enumerate(copies):
        (tmp_path / f"{k}.db3").write_bytes(copy)
    at_once = [page_rows(tmp_path / f"{k}.db3") for k in range(len(copies))]
    assert sum(rows is not None and len(rows[1]) > 100 for rows in at_once) > 50

    def none_at_once(_buf: Any, _at: Any, cells: Any, _usable: int) -> Any:
        return np.zeros(len(cells), bool), [np.zeros(0, np.int64)] * 5

    monkeypatch.setattr(sqlite_pages, "_on_page_messages", none_at_once)
    for k, rows in enumerate(at_once):
        assert page_rows(tmp_path / f"{k}.db3") == rows, f"copy {k}"


@pytest.mark.skipif(recover_cli_missing() is not None, reason=str(recover_cli_missing()))
@pytest.mark.timeout(300)
def test_sqlite_truncated_gives_what_sqlite3_recover_recovers(
    db3: tuple[Path, PageReference], tmp_path: Path
) -> None:
    """`sqlite3 cut.db3 .recover | sqlite3 out.db3`: its messages rows (and the orphan rows
    of their shape it files under lost_and_found) are csc's rows, less any whose blob it
    recovers cut short (its overflow chain past the end), which csc never returns."""
    path, reference = db3
    data = path.read_bytes()
    cut_path = tmp_path / "cut.db3"
    for cut in offsets(len(data)):
        cut_path.write_bytes(data[:cut])
        got = read_keys(cut_path) or []
        recovered = recover_with_cli(cut_path, tmp_path)
        whole = {
            i
            for i, (_, _, d) in recovered.items()
            if i in reference.by_id and hashlib.sha256(d).hexdigest() == reference.by_id[i].key[2]
        }
        named = cut // reference.page_size >= reference.needs  # the topics rows are there
        want = {reference.by_id[i].key for i in whole} if named else set()
        assert set(got) == want, f"cut at {cut}/{len(data)}"


def test_sqlite_cut_is_said_and_extracted(tmp_path: Path) -> None:
    """A USyd-topics sqlite3 drive cut at 70 %: `csc inspect` says what was recovered,
    `csc extract` marks the drive recovered."""
    bag = write_usyd_drive(tmp_path / "bags", n_frames=40, storage="sqlite3")
    db3_file = next(bag.glob("*.db3"))
    data = db3_file.read_bytes()
    db3_file.write_bytes(data[: int(len(data) * 0.7)])
    result = CliRunner().invoke(app, ["inspect", str(bag)])
    assert result.exit_code == 0, result.output
    assert "recovered: " in result.stdout and "bytes lost at the end" in result.stdout
    (done,) = extract_drives([bag], out=tmp_path / "data", config=NO_DETECT)
    assert done.status == "done" and done.recovered, done.error
    manifest = json.loads((tmp_path / "data" / done.drive / "manifest.json").read_text())
    assert manifest["recovered"]["messages"] > 0


def test_sqlite_repair_round_trip(db3: tuple[Path, PageReference], tmp_path: Path) -> None:
    """`csc repair cut.db3 out.db3`: a whole sqlite3 file that rosbags' reader reads, equal
    to the recovered rows; the schema, topics and definitions tables come along."""
    path, reference = db3
    data = path.read_bytes()
    src = tmp_path / "cut.db3"
    cut = int(len(data) * 0.6)
    src.write_bytes(data[:cut])
    out = tmp_path / "repaired.db3"
    result = CliRunner().invoke(app, ["repair", str(src), str(out)])
    assert result.exit_code == 0, result.output
    assert src.read_bytes() == data[:cut]
    want = reference.expected(cut)
    assert want and read_keys(src) == want
    with AnyReader([out]) as reader:
        indexed = [
            (c.topic, ns, hashlib.sha256(bytes(d)).hexdigest()) for c, ns, d in reader.messages()
        ]
        assert {c.msgtype for c in reader.connections} == {"std_msgs/msg/String"}
    assert indexed == want
    db = sqlite3.connect(out)
    assert db.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    assert db.execute("SELECT COUNT(*) FROM message_definitions").fetchone() == (1,)
    db.close()


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_folder_repair_round_trip(
    db3: tuple[Path, PageReference], tmp_path: Path, storage: str
) -> None:
    """`csc repair IN OUT` on a ROS2 folder whose metadata.yaml disagrees with its files
    (or is missing) and whose files are cut: OUT is a folder rosbags' indexed reader
    reads, equal to what csc recovers of IN, and IN is untouched."""
    src = tmp_path / "in"
    src.mkdir()
    if storage == "sqlite3":
        path, _ = db3
        data = path.read_bytes()
        (src / "drive_0.db3").write_bytes(data)
        (src / "drive_1.db3").write_bytes(data[: int(len(data) * 0.4)])
    else:
        data = small_chunk_mcap(tmp_path, CompressionType.ZSTD).read_bytes()
        (src / "drive_0.mcap").write_bytes(data[: int(len(data) * 0.6)])
        (src / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    recovered = read_keys(src)
    assert recovered
    out = tmp_path / "out"
    result = CliRunner().invoke(app, ["repair", str(src), str(out)])
    assert result.exit_code == 0, result.output
    assert f"{len(recovered)} messages written" in result.stdout
    assert {p.name: p.read_bytes() for p in src.iterdir()} == before
    assert sorted(p.name for p in out.iterdir()) == sorted(
        {*(n for n in before if n != "metadata.yaml"), "metadata.yaml"}
    )
    with AnyReader([out]) as reader:  # by its metadata.yaml, indexed
        indexed = [
            (c.topic, ns, hashlib.sha256(bytes(d)).hexdigest()) for c, ns, d in reader.messages()
        ]
        assert reader.message_count == len(recovered)
    assert sorted(indexed) == sorted(recovered)  # rosbags reads a folder's files in turn
    whole = open_source(out)
    assert getattr(whole, "recovery", None) is None  # whole again
    whole.close()

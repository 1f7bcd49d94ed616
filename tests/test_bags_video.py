"""A USyd video cut short or damaged costs its frames, not the drive; matching stays exact.

The video of a synthetic USyd drive (24 frames of 64x48, an IDR every 6, SPS / PPS before
each; encoded and decoded once for the module) is cut and damaged at many offsets: inside
a frame, between frames (on a start code), in the SPS, at a P frame's start and at an
IDR's. Each time every frame csc's VideoCursor hands out must be the intact video's frame
with that index, pixel for pixel (decoded by PyAV's own demuxer), the others must be
reported missing with a reason, and no frame may carry a wrong index; one damage and one
cut go through the whole drive too (frame_info's counters, `video_recovery`). A video
with B-frames is read by PyAV's plain sequential decode: the same frames as PyAV's own.
"""

from __future__ import annotations

import random
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import av
import numpy as np
import pytest

from csc.bags import open_drive
from csc.bags.annexb import IDR, SLICE, SPS, access_units, nal_units
from csc.bags.records import ImageRecord
from csc.bags.video import (
    DAMAGED,
    PAST_END,
    PROBE_UNITS,
    REASONS,
    REFERENCE_LOST,
    VideoCursor,
)
from csc.bags.writer import H264Writer
from csc.config import Config
from csc.errors import VideoError
from tests.factory import level, write_usyd_drive

N_FRAMES, GOP = 24, 6
STEM = "2018-03-08-14-30-00_Dataset_year"


def encode(path: Path, n: int = N_FRAMES, gop: int = GOP, bframes: int = 0) -> None:
    """Flat grey frames with a moving bright block, an IDR every GOP frames (libx264);
    BFRAMES > 0: that many B-frames between the P frames (decoding order ≠ display order)."""
    with H264Writer(path, width=64, height=48, fps=10, gop=gop, bframes=bframes) as video:
        for k in range(n):
            image = np.full((48, 64, 3), level(k), np.uint8)
            image[(3 * k) % 40 : (3 * k) % 40 + 8, 4 + k : 20 + k] = 230
            video.write(image)


def pixels(path: Path) -> list[np.ndarray]:
    """Every frame of an intact video, decoded by PyAV's own demuxer (the reference)."""
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="bgr24") for f in container.decode(video=0)]


@dataclass(frozen=True)
class Layout:
    """Byte offsets of the intact video's NAL units, by kind."""

    size: int
    sps: list[int]
    idr: list[int]
    p: list[int]


def layout(path: Path) -> Layout:
    with path.open("rb") as handle:
        nals = [(o, n[0] & 31) for o, n in nal_units(handle) if o >= 0]
    return Layout(
        path.stat().st_size,
        [o for o, t in nals if t == SPS],
        [o for o, t in nals if t == IDR],
        [o for o, t in nals if t == SLICE],
    )


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bytes, list[np.ndarray]]:
    folder = tmp_path_factory.mktemp("usyd")
    bag = write_usyd_drive(folder, n_frames=N_FRAMES)
    video = folder / f"{STEM}-A0.h264"
    encode(video)
    return bag, video.read_bytes(), pixels(video)


def read(bag: Path) -> tuple[dict[int, np.ndarray], list[dict[str, object]]]:
    """Frame counter → decoded pixels of the frames csc keeps, and its video recovery."""
    with open_drive(bag, Config()) as usyd:
        kept = {r.frame_index: r.decode() for r in usyd.records() if isinstance(r, ImageRecord)}
        return kept, [v.as_dict() for v in usyd.video_recovery()]


def check(kept: dict[int, np.ndarray], lacks: list[dict[str, object]], ref: list[np.ndarray]):
    for counter, image in kept.items():  # the right frame, pixel for pixel
        assert np.array_equal(image, ref[counter]), f"frame {counter} is not the intact one"
    missing = sum(int(v["frames_missing"]) for v in lacks)  # type: ignore[call-overload]
    assert len(kept) + missing == N_FRAMES
    ranges = [r for v in lacks for r in v["missing_counters"]]  # type: ignore[attr-defined]
    gone = {c for a, b in ranges for c in range(a, b + 1)}
    assert gone.isdisjoint(kept) and gone | set(kept) == set(range(N_FRAMES))


def damage(data: bytes, at: int, size: int, seed: int) -> bytes:
    rng = random.Random(seed)
    out = bytearray(data)
    for i in range(at, min(at + size, len(out))):
        out[i] ^= rng.randrange(1, 256)
    return bytes(out)


def places(lay: Layout) -> dict[str, list[int]]:
    """Where to damage: in the SPS, at IDRs and P frames, inside frames, on start codes."""
    starts = sorted(lay.idr + lay.p)
    return {
        "sps": [o + 5 for o in lay.sps[1:3]],
        "idr start": lay.idr[1:3],
        "inside idr": [o + 40 for o in lay.idr[1:3]],
        "p start": [lay.p[2], lay.p[9], lay.p[-1]],
        "inside p": [(a + b) // 2 for a, b in zip(starts[3:17:4], starts[4:18:4], strict=True)],
        "between frames": [o - 1 for o in starts[5:20:5]],
    }


def cursor_read(video: Path) -> tuple[dict[int, np.ndarray], dict[int, str]]:
    """Frame index → pixels of the frames VideoCursor hands out, and → reason of the
    others, asking for every frame in turn (as frame_info does in an intact drive)."""
    kept: dict[int, np.ndarray] = {}
    missing: dict[int, str] = {}
    cursor = VideoCursor(video)
    try:
        for k in range(N_FRAMES):
            decoded = cursor.seek(k)
            assert decoded is not None and decoded.index == k
            if decoded.frame is None:
                assert decoded.error in REASONS
                missing[k] = decoded.error
            else:
                kept[k] = decoded.frame.to_ndarray(format="bgr24")
    finally:
        cursor.close()
    return kept, missing


def check_cursor(kept: dict[int, np.ndarray], ref: list[np.ndarray]) -> None:
    for k, image in kept.items():  # the right frame, pixel for pixel
        assert np.array_equal(image, ref[k]), f"frame {k} is not the intact one"


@pytest.mark.timeout(60)
def test_damaged_video_keeps_exact_frames(
    drive: tuple[Path, bytes, list[np.ndarray]], tmp_path: Path
) -> None:
    """Every damage place and size through VideoCursor; one of them through the drive."""
    bag, data, ref = drive
    lay = layout(bag.parent / f"{STEM}-A0.h264")
    assert len(lay.idr) == N_FRAMES // GOP and len(lay.sps) == N_FRAMES // GOP
    video = tmp_path / "damaged.h264"
    resynced = 0
    for where, offsets in places(lay).items():
        for at in offsets:
            for size in (16, 64):
                video.write_bytes(damage(data, at, size, at))
                kept, missing = cursor_read(video)
                check_cursor(kept, ref)
                assert missing, f"{where} at {at}: nothing reported missing"
                resynced += any(k > min(missing) for k in kept)
    # decoding resumed at the next IDR wherever the count to it can be checked (19 of 32
    # here: not after damage in the last GOP, nor where it may hide a frame before an IDR
    # that the GOP length seen so far cannot confirm: then the rest is unlocated)
    assert resynced >= 16
    at = places(lay)["inside p"][0]  # the drive: frame_info's counters, video_recovery
    with on_drive(bag, damage(data, at, 64, at)):
        kept_drive, lacks = read(bag)
    check(kept_drive, lacks, ref)
    assert lacks and sorted(kept_drive) == sorted(cursor_read_bytes(damage(data, at, 64, at)))


@pytest.mark.timeout(60)
def test_cut_video_keeps_the_frames_before_the_cut(
    drive: tuple[Path, bytes, list[np.ndarray]], tmp_path: Path
) -> None:
    """Many cut offsets through VideoCursor (at and inside frames); one through the drive."""
    bag, data, ref = drive
    lay = layout(bag.parent / f"{STEM}-A0.h264")
    starts = sorted(lay.idr + lay.p)
    video = tmp_path / "cut.h264"
    for cut in [*starts[1::3], *(s + 7 for s in starts[2::3]), len(data) - 3]:
        video.write_bytes(data[:cut])
        kept, missing = cursor_read(video)
        check_cursor(kept, ref)
        assert sorted(kept) == list(range(len(kept)))  # a prefix
        assert missing and set(missing.values()) <= {PAST_END, DAMAGED}
    with on_drive(bag, data[: starts[10] + 7]):
        kept_drive, lacks = read(bag)
    check(kept_drive, lacks, ref)
    assert sorted(kept_drive) == list(range(len(kept_drive)))
    (lack,) = lacks
    assert lack["missing_from_s"] is not None
    assert set(lack["missing"]) <= {PAST_END, DAMAGED}  # type: ignore[arg-type]


@contextmanager
def on_drive(bag: Path, data: bytes) -> Iterator[None]:
    """The drive's video holds DATA for a while."""
    video = bag.parent / f"{STEM}-A0.h264"
    intact = video.read_bytes()
    video.write_bytes(data)
    try:
        yield
    finally:
        video.write_bytes(intact)


def cursor_read_bytes(data: bytes) -> dict[int, np.ndarray]:
    with tempfile.TemporaryDirectory() as tmp:
        video = Path(tmp) / "v.h264"
        video.write_bytes(data)
        return cursor_read(video)[0]


def test_frame_num_locates_frames_after_a_lost_start_code(
    drive: tuple[Path, bytes, list[np.ndarray]], tmp_path: Path
) -> None:
    """A start code destroyed merges two frames into one NAL unit: counting access units
    would shift every later frame by one; frame_num puts them back."""
    bag, data, ref = drive
    lay = layout(bag.parent / f"{STEM}-A0.h264")
    video = tmp_path / "v.h264"
    at = lay.p[1] + 2  # the `01` of frame 2's start code
    video.write_bytes(data[:at] + b"\x07" + data[at + 1 :])
    with video.open("rb") as handle:
        assert len(list(access_units(nal_units(handle)))) == N_FRAMES - 1
    cursor = VideoCursor(video)
    try:
        got = {k: cursor.seek(k) for k in range(N_FRAMES)}
    finally:
        cursor.close()
    for k, decoded in got.items():
        assert decoded is not None
        if decoded.frame is not None:
            assert np.array_equal(decoded.frame.to_ndarray(format="bgr24"), ref[k])
    assert got[2].error == DAMAGED and got[3].error == REFERENCE_LOST
    assert all(got[k].frame is not None for k in range(GOP, N_FRAMES))


def test_video_with_no_decodable_frame_is_refused_in_one_line(tmp_path: Path) -> None:
    bag = write_usyd_drive(tmp_path, n_frames=4)
    video = tmp_path / f"{STEM}-A0.h264"
    video.write_bytes(video.read_bytes()[:40])  # inside the first frame
    with open_drive(bag, Config()) as usyd, pytest.raises(VideoError) as info:
        list(usyd.records())
    text = str(info.value)
    assert text.startswith(f"{video}: no frame of the video decodes") and "\n" not in text


def b_frame_drive(folder: Path, n: int = 14) -> tuple[Path, Path, bytes]:
    """A USyd drive whose video has B-frames (libx264, 2 between P frames, pyramid)."""
    bag = write_usyd_drive(folder, n_frames=n)
    video = folder / f"{STEM}-A0.h264"
    encode(video, n=n, gop=GOP, bframes=2)
    with video.open("rb") as handle:
        types = {u.header.slice_type % 5 for u in access_units(nal_units(handle)) if u.header}
    assert 1 in types  # B slices: the stream is reordered
    return bag, video, video.read_bytes()


def test_video_with_b_frames_gives_pyav_sequential_frames(tmp_path: Path) -> None:
    """Frame k of a video with B-frames is PyAV's k-th decoded frame (display order)."""
    bag, video, _ = b_frame_drive(tmp_path)
    ref = pixels(video)
    assert len(ref) == 14
    with open_drive(bag, Config()) as usyd:
        kept = {r.frame_index: r.decode() for r in usyd.records() if isinstance(r, ImageRecord)}
        assert not usyd.video_recovery()
        notes = list(usyd.stats.notes)
    assert sorted(kept) == list(range(14))
    for counter, image in kept.items():
        assert np.array_equal(image, ref[counter]), f"frame {counter} is not PyAV's"
    assert any(n.startswith("video A0 has B-frames: read sequentially") for n in notes)


def test_video_with_b_frames_cut_short_is_refused_in_one_line(tmp_path: Path) -> None:
    bag, video, data = b_frame_drive(tmp_path)
    video.write_bytes(data[: len(data) // 2])
    with open_drive(bag, Config()) as usyd, pytest.raises(VideoError) as info:
        list(usyd.records())
    text = str(info.value)
    assert text.startswith(f"{video}: ") and "B-frames" in text and "\n" not in text


def test_b_frames_found_late_switch_to_sequential_decoding(tmp_path: Path) -> None:
    """B-frames past the first PROBE_UNITS access units (an IP stream, then one with
    B-frames): the frames before and after are PyAV's, none under a wrong index."""
    first, second, video = tmp_path / "ip.h264", tmp_path / "b.h264", tmp_path / "v.h264"
    encode(first, n=PROBE_UNITS + 8)
    encode(second, n=14, bframes=2)
    video.write_bytes(first.read_bytes() + second.read_bytes())
    ref = pixels(video)
    cursor = VideoCursor(video)
    try:
        assert not cursor.reordered
        got = [cursor.seek(k) for k in range(len(ref))]
        assert cursor.reordered
    finally:
        cursor.close()
    for k, decoded in enumerate(got):
        assert decoded is not None and decoded.frame is not None, k
        assert np.array_equal(decoded.frame.to_ndarray(format="bgr24"), ref[k]), k

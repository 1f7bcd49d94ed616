"""The access units of a raw H.264 (Annex-B) stream, and the frame index of each, found
without decoding, so that frames after damage keep their index.

A USyd camera video is a raw Annex-B stream: NAL units behind `00 00 01` start codes, one
access unit (picture: optional SPS / PPS / SEI, then one or more slices) per camera frame.
In a stream without B-frames (IP only, as libx264's `zerolatency` writes it) the access
units come in display order: frame k of the video is its k-th access unit. A stream with
B-frames is decoded in another order than it is shown; `locate` says so (`Reordered`) as
soon as it finds B slices in two intact access units, and stops there: such a video is
read by plain sequential decoding (csc.bags.video), without recovery.

Damage (a bad block, flipped bytes, a cut) can destroy start codes and headers, so that
counting access units alone would shift every later frame by one. Each slice header
carries `frame_num`, which an IP stream raises by one per picture from 0 at each IDR
(modulo `MaxFrameNum`, from the SPS). `locate` counts access units where the stream is
intact, and across damage takes the gap from the next P picture's `frame_num` instead.
Where neither can tell (damage right before an IDR, where the count cannot be checked
against the group-of-pictures length seen so far, or a `frame_num` that goes back without
an IDR), the rest of the stream is left unlocated: csc never guesses a frame's index.

Reading is streamed in blocks (start codes found with numpy: emulation prevention keeps
`00 00 01` out of a NAL's payload), so memory stays at one block and one access unit
whatever the file's size. Each NAL's bytes are copied once out of the block, and once
more into the decoder's packet.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

BLOCK_BYTES = 4 << 20
START = b"\x00\x00\x01"
HEADER_BYTES = 64  # of a NAL: enough for an SPS, a PPS or a slice header's first fields

SLICE, IDR, SEI, SPS, PPS, AUD, END_SEQ, END_STREAM, FILLER = 1, 5, 6, 7, 8, 9, 10, 11, 12
# NAL types that begin a new access unit when they follow a slice (H.264 7.4.1.2.3)
AU_OPENERS = frozenset((SEI, SPS, PPS, AUD, 14, 15, 16, 17, 18))
# NAL types an IP stream may carry besides slices and the openers; anything else is damage
HARMLESS = frozenset((END_SEQ, END_STREAM, FILLER, 13, 19, 20))
HIGH_PROFILES = frozenset((100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135))


class BitstreamError(ValueError):
    """A header that does not parse: its bytes are damaged."""


def unescape(data: bytes) -> bytes:
    """A NAL's bytes without its emulation-prevention bytes (`00 00 03` → `00 00`)."""
    if b"\x00\x00\x03" not in data:
        return data
    out = bytearray()
    zeros = 0
    for byte in data:
        if zeros >= 2 and byte == 3:
            zeros = 0
            continue
        out.append(byte)
        zeros = zeros + 1 if byte == 0 else 0
    return bytes(out)


class BitReader:
    """Big-endian bits of a header, with Exp-Golomb codes (H.264 9.1)."""

    def __init__(self, data: bytes) -> None:
        self.value = int.from_bytes(data, "big")
        self.size = len(data) * 8
        self.pos = 0

    def u(self, n: int) -> int:
        """The next N bits as an unsigned integer."""
        if self.pos + n > self.size:
            raise BitstreamError("header cut short")
        self.pos += n
        return (self.value >> (self.size - self.pos)) & ((1 << n) - 1)

    def ue(self) -> int:
        """An unsigned Exp-Golomb code."""
        zeros = 0
        while self.u(1) == 0:
            zeros += 1
            if zeros > 31:
                raise BitstreamError("Exp-Golomb code too long")
        return (1 << zeros) - 1 + self.u(zeros)

    def se(self) -> int:
        """A signed Exp-Golomb code."""
        k = self.ue()
        return (k + 1) // 2 if k % 2 else -(k // 2)


@dataclass(frozen=True, slots=True)
class Sps:
    """What a slice header's parse needs of a sequence parameter set."""

    log2_max_frame_num: int
    frame_mbs_only: bool
    separate_colour_plane: bool
    mbs: int  # macroblocks per picture
    poc_type: int = 0  # pic_order_cnt_type; 2: pictures are shown in decoding order


@dataclass(frozen=True, slots=True)
class SliceHeader:
    """The first fields of a slice header."""

    first_mb: int
    slice_type: int  # 0-4 (P, B, I, SP, SI), +5 when every slice of the picture has it
    pps_id: int
    frame_num: int
    idr: bool
    idr_pic_id: int
    reference: bool  # nal_ref_idc != 0
    max_frame_num: int  # MaxFrameNum of its SPS: frame_num counts modulo it


def _skip_scaling_list(bits: BitReader, size: int) -> None:
    last, following = 8, 8
    for _ in range(size):
        if following:
            following = (last + bits.se() + 256) % 256
        last = following or last


def parse_sps(rbsp: bytes) -> tuple[int, Sps]:
    """(seq_parameter_set_id, Sps) of an SPS's payload (after the NAL header byte)."""
    bits = BitReader(rbsp)
    profile = bits.u(8)
    bits.u(16)  # constraint flags, level
    sps_id = bits.ue()
    separate = False
    if profile in HIGH_PROFILES:
        chroma = bits.ue()
        if chroma == 3:
            separate = bool(bits.u(1))
        bits.ue(), bits.ue(), bits.u(1)  # bit depths, qpprime_y_zero_transform_bypass
        if bits.u(1):  # seq_scaling_matrix_present
            for i in range(12 if chroma == 3 else 8):
                if bits.u(1):
                    _skip_scaling_list(bits, 16 if i < 6 else 64)
    log2_max_frame_num = bits.ue() + 4
    poc_type = bits.ue()
    if poc_type == 0:
        bits.ue()
    elif poc_type == 1:
        bits.u(1), bits.se(), bits.se()
        for _ in range(bits.ue()):
            bits.se()
    elif poc_type != 2:
        raise BitstreamError("bad pic_order_cnt_type")
    bits.ue(), bits.u(1)  # max_num_ref_frames, gaps_in_frame_num_allowed
    width_mbs, height_units = bits.ue() + 1, bits.ue() + 1
    frame_mbs_only = bool(bits.u(1))
    if sps_id > 31 or log2_max_frame_num > 16:
        raise BitstreamError("SPS out of range")
    mbs = width_mbs * height_units * (1 if frame_mbs_only else 2)
    return sps_id, Sps(log2_max_frame_num, frame_mbs_only, separate, mbs, poc_type)


def parse_pps(rbsp: bytes) -> tuple[int, int]:
    """(pic_parameter_set_id, seq_parameter_set_id) of a PPS's payload."""
    bits = BitReader(rbsp)
    pps_id, sps_id = bits.ue(), bits.ue()
    if pps_id > 255 or sps_id > 31:
        raise BitstreamError("PPS out of range")
    return pps_id, sps_id


def parse_slice(
    nal_type: int, ref_idc: int, rbsp: bytes, pps: dict[int, int], sps: dict[int, Sps]
) -> SliceHeader:
    """The first fields of a slice header, checked against the parameter sets seen."""
    bits = BitReader(rbsp)
    first_mb, slice_type, pps_id = bits.ue(), bits.ue(), bits.ue()
    if slice_type > 9 or pps_id not in pps or pps[pps_id] not in sps:
        raise BitstreamError("slice header out of range")
    seq = sps[pps[pps_id]]
    if first_mb >= seq.mbs:
        raise BitstreamError("first_mb_in_slice past the picture")
    if seq.separate_colour_plane:
        bits.u(2)
    frame_num = bits.u(seq.log2_max_frame_num)
    if not seq.frame_mbs_only and bits.u(1):
        raise BitstreamError("field pictures are not read")
    idr = nal_type == IDR
    idr_pic_id = bits.ue() if idr else 0
    if idr and (slice_type % 5 not in (2, 4) or ref_idc == 0 or frame_num != 0):
        raise BitstreamError("IDR slice that is not an I slice")
    if slice_type % 5 == 1 and seq.poc_type == 2:
        raise BitstreamError("B slice in a stream shown in decoding order")
    return SliceHeader(
        first_mb,
        slice_type,
        pps_id,
        frame_num,
        idr,
        idr_pic_id,
        ref_idc != 0,
        1 << seq.log2_max_frame_num,
    )


# -- NAL units, streamed --------------------------------------------------------------------
def start_codes(data: bytes | bytearray, lo: int = 0) -> list[int]:
    """Offsets of the `00 00 01` start codes in DATA from LO on: the `01` bytes (one in 256
    of a payload's), kept where two zeros come before them."""
    a = np.frombuffer(data, np.uint8)  # a view: gone when this returns (DATA may grow)
    ones = np.flatnonzero(a[lo + 2 :] == 1) + (lo + 2)
    ones = ones[(a[ones - 1] == 0) & (a[ones - 2] == 0)]
    return (ones - 2).tolist()  # type: ignore[no-any-return]


def nal_units(handle: BinaryIO, block_bytes: int = BLOCK_BYTES) -> Iterator[tuple[int, bytes]]:
    """(file offset of its start code, bytes after the start code) of every NAL unit.

    Bytes before the first start code come as units at offset -1 (damage, or a file that
    is not Annex-B); trailing zero bytes stay with the unit before them.
    """
    buffer = bytearray()
    base = 0  # file offset of buffer[0]
    current: int | None = None  # buffer offset of the open unit's start code
    while True:
        block = handle.read(block_bytes)
        if block:
            lo = max(0, len(buffer) - 2)  # a start code may straddle the blocks
            buffer += block
            hits = start_codes(buffer, lo)
        else:
            hits = [len(buffer)]  # the end closes the last unit
        view = memoryview(buffer)  # slices of it are copied once, into bytes
        for hit in hits:
            if current is None:
                if hit > 0:
                    yield -1, bytes(view[:hit])
            else:
                yield base + current, bytes(view[current + 3 : hit])
            current = hit
        view.release()  # the buffer is resized below: no view may stay
        if not block:
            return
        keep = current if current is not None else max(0, len(buffer) - 2)
        if current is None and keep:
            yield -1, bytes(buffer[:keep])
        del buffer[:keep]
        base += keep
        if current is not None:
            current -= keep


# -- access units ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class AccessUnit:
    """One picture's NAL units (without start codes) and its first slice's header.

    `header` None: no slice of it parsed (its slices are damaged or gone); `damaged`: a NAL
    of it did not parse, or its first slice is missing.
    """

    offset: int  # file offset of its first NAL's start code
    nals: tuple[bytes, ...]
    header: SliceHeader | None
    damaged: bool
    damaged_before: bool = False  # damage came before its first slice (it may be a picture)
    bframe: bool = False  # a slice of it is a B slice (the stream may be reordered)

    def packet(self) -> bytes:
        """Its bytes as the decoder takes them: each NAL behind a start code."""
        parts = [START] * (2 * len(self.nals))
        parts[1::2] = self.nals
        return b"".join(parts)


class _Builder:
    """Groups NAL units into access units (H.264 7.4.1.2.3), parsing SPS, PPS and slices."""

    def __init__(self) -> None:
        self.sps: dict[int, Sps] = {}
        self.pps: dict[int, int] = {}
        self._reset(-1)

    def _reset(self, offset: int) -> None:
        self.offset = offset
        self.nals: list[bytes] = []
        self.header: SliceHeader | None = None
        self.last_mb = -1
        self.damaged = False
        self.damaged_before = False
        self.bframe = False

    def _emit(self, offset: int) -> AccessUnit | None:
        unit = None
        if self.nals or self.damaged:
            unit = AccessUnit(
                self.offset,
                tuple(self.nals),
                self.header,
                self.damaged,
                self.damaged_before,
                self.bframe,
            )
        self._reset(offset)
        return unit

    def _starts_picture(self, sh: SliceHeader) -> bool:
        cur = self.header
        return cur is not None and (
            sh.first_mb <= self.last_mb
            or sh.frame_num != cur.frame_num
            or sh.idr != cur.idr
            or sh.idr_pic_id != cur.idr_pic_id
        )

    def push(self, offset: int, nal: bytes) -> AccessUnit | None:
        """Add a NAL unit; the access unit it closes, if any."""
        if offset < 0 and not nal.strip(b"\0"):
            return None  # leading_zero_8bits before the first start code
        if offset < 0 or not nal or nal[0] & 0x80:
            self.damaged = True
            return None
        ref_idc, kind = (nal[0] >> 5) & 3, nal[0] & 31
        out = None
        if kind in (SLICE, IDR):
            try:
                sh = parse_slice(kind, ref_idc, unescape(nal[1:HEADER_BYTES]), self.pps, self.sps)
            except BitstreamError:
                self.damaged = True
                return None
            if self._starts_picture(sh):
                out = self._emit(offset)
            self.bframe |= sh.slice_type % 5 == 1
            if self.header is None:
                self.header = sh
                self.damaged |= sh.first_mb != 0  # its first slice is gone
                self.damaged_before = self.damaged
                if not self.nals:
                    self.offset = offset
            self.last_mb = sh.first_mb
        elif kind in AU_OPENERS:
            if self.header is not None:
                out = self._emit(offset)
            if not self.nals:
                self.offset = offset
            try:
                if kind == SPS:
                    sps_id, sps = parse_sps(unescape(nal[1:HEADER_BYTES]))
                    self.sps[sps_id] = sps
                elif kind == PPS:
                    pps_id, sps_id = parse_pps(unescape(nal[1:HEADER_BYTES]))
                    self.pps[pps_id] = sps_id
            except BitstreamError:
                self.damaged = True
                return out
        elif kind not in HARMLESS:
            self.damaged = True
            return None
        self.nals.append(nal)
        return out

    def close(self) -> AccessUnit | None:
        """The last access unit, at the end of the stream."""
        return self._emit(-1)


def access_units(nals: Iterator[tuple[int, bytes]]) -> Iterator[AccessUnit]:
    """The access units of a stream of (offset, NAL unit) pairs, in order."""
    builder = _Builder()
    for offset, nal in nals:
        if (unit := builder.push(offset, nal)) is not None:
            yield unit
    if (unit := builder.close()) is not None:
        yield unit


# -- where each picture is --------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Located:
    """Access unit `unit` is frame `index`.

    `usable`: it and every picture it refers back to (since its IDR) parsed intact;
    `lost_before`: frames index-n .. index-1 are gone (found from frame_num across damage);
    `unsure` (an IDR): damage lies between it and the picture before, so its index by
    count holds only where the GOP length confirms it.
    """

    index: int
    unit: AccessUnit
    usable: bool
    lost_before: int = 0
    unsure: bool = False


@dataclass(frozen=True, slots=True)
class Reordered:
    """The stream has B-frames (B slices in two intact access units, the second at file
    `offset`): frames are not in decoding order, so no frame is located by this module."""

    offset: int


@dataclass(frozen=True, slots=True)
class LockLost:
    """From frame `index` on, no frame can be located: damage hides how many it spans."""

    index: int
    offset: int


class Locator:
    """Gives each access unit its frame index: by count, and by frame_num across damage."""

    def __init__(self) -> None:
        self.last_index = -1
        self.last_ref_fn = -1  # before the first picture: an IDR (frame_num 0) is next
        self.suspect = False  # damage since the last located picture: the count is unsure
        self.chain_ok = False  # every picture since the last IDR parsed intact
        self.non_reference = False  # a non-reference picture was seen: frame_num cannot count
        self.b_units = 0  # intact access units with a B slice seen

    def _idr(self, unit: AccessUnit) -> Located:
        index = self.last_index + 1
        unsure = self.suspect
        self.last_index, self.last_ref_fn = index, 0
        self.suspect, self.chain_ok = unit.damaged, not unit.damaged
        return Located(index, unit, self.chain_ok, unsure=unsure)

    def _picture(self, unit: AccessUnit, sh: SliceHeader) -> Located | LockLost:
        gap = (sh.frame_num - self.last_ref_fn) % sh.max_frame_num
        self.non_reference |= not sh.reference
        if not self.suspect and gap == 1:
            lost = 0
        elif 1 <= gap <= sh.max_frame_num // 2 and not self.non_reference:
            lost = gap - 1  # frame_num says how many pictures the damage took
            self.chain_ok = False
        else:
            return LockLost(self.last_index + 1, unit.offset)
        index = self.last_index + 1 + lost
        self.last_index, self.suspect = index, unit.damaged
        if sh.reference:
            self.last_ref_fn = sh.frame_num
        self.chain_ok = self.chain_ok and not unit.damaged
        return Located(index, unit, self.chain_ok, lost)

    def push(self, unit: AccessUnit) -> Located | LockLost | Reordered | None:
        """Where UNIT is; None for a unit without a slice (the count after it is unsure);
        Reordered at the second intact unit with a B slice (one alone may be damage)."""
        sh = unit.header
        if unit.bframe and not unit.damaged:
            self.b_units += 1
            if self.b_units >= 2:
                return Reordered(unit.offset)
            sh = None  # taken for damage, as long as it is the only one
        if sh is None:
            self.suspect = True
            return None
        if unit.damaged_before:
            self.suspect = True
        return self._idr(unit) if sh.idr else self._picture(unit, sh)


def locate(units: Iterator[AccessUnit]) -> Iterator[Located | LockLost | Reordered]:
    """Each access unit's frame index, in order, until the first LockLost or Reordered
    (the last item)."""
    locator = Locator()
    for unit in units:
        where = locator.push(unit)
        if where is not None:
            yield where
        if isinstance(where, LockLost | Reordered):
            return


def open_units(path: Path) -> Iterator[Located | LockLost | Reordered]:
    """The located access units of the video at PATH, streamed (OSError if unreadable)."""
    with path.open("rb") as handle:
        yield from locate(access_units(nal_units(handle)))

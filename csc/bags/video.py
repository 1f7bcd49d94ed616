"""Sequential decoding of the USyd per-camera H.264 videos with PyAV, frame by frame index.

Seeking by frame number is unreliable on these raw streams, so a `VideoCursor` decodes
every frame in order and hands out the one whose index the bag's frame_info names. The
stream is split into access units by csc itself (csc.bags.annexb), which gives each its
frame index without decoding: by count where the stream is intact, by `frame_num` across
damage. Each access unit goes to the decoder tagged with its index, so a frame that comes
out is known by its index whatever was lost before it.

Damage costs frames, not the video: a frame that does not decode (or decodes with errors
concealed), and every frame after it up to the next IDR (they refer back to it), is
missing; decoding resynchronises at the next IDR. A frame past the end of a video cut
short is missing too. Each missing frame has a reason (one of `REASONS`); the cursor never
hands out a frame under a wrong index, and gives up locating (the rest is `UNLOCATED`)
rather than guess.

A stream with B-frames is shown in another order than it is decoded, so its access units
do not count its frames. The cursor looks at the first `PROBE_UNITS` access units before
it decodes any; where they have B slices (or where B slices turn up later), it reads the
video as csc did before recovery: PyAV's demuxer and decoder from the start, frame k is
the k-th frame out (display order), and a frame that does not decode or frame_info naming
a frame past the end refuses the video in one line (`reordered` says so).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Generator, Iterator
from dataclasses import dataclass
from itertools import islice
from pathlib import Path
from typing import Any, BinaryIO

import av

from csc.bags.annexb import (
    Located,
    LockLost,
    Reordered,
    access_units,
    locate,
    nal_units,
    open_units,
)
from csc.errors import VideoError

# why a frame frame_info names is not handed out
DAMAGED = "damaged"  # its bytes are damaged or gone
REFERENCE_LOST = "after damage"  # it refers back to a damaged frame (until the next IDR)
PAST_END = "past the end"  # the video is cut short before it
UNLOCATED = "unlocated"  # after damage that hides how many frames it spans
REASONS = (DAMAGED, REFERENCE_LOST, PAST_END, UNLOCATED)

DECODER_OPTIONS = {"err_detect": "aggressive"}  # flag a slice with bytes after its end
PROBE_UNITS = 32  # access units looked at for B slices before the first is decoded
NO_RECOVERY = "the video has B-frames, so csc cannot recover its frames: re-copy the file"


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """Frame `index` of a video; `frame` is a PyAV VideoFrame, or None with `error` its
    reason (one of REASONS)."""

    index: int
    frame: Any
    error: str | None = None


_VIDEO_DECODE_THREADS = [0]  # 0: FFmpeg picks (as many as the machine's cores)


def set_video_decode_threads(threads: int) -> None:
    """Decode videos opened from now on in this process with THREADS threads (0: FFmpeg's
    choice); csc.extract.threads sets it from the drive's thread budget."""
    _VIDEO_DECODE_THREADS[0] = max(0, int(threads))


def _decoder() -> Any:
    codec = av.CodecContext.create("h264", "r")
    codec.options = dict(DECODER_OPTIONS)
    codec.thread_type = "AUTO"
    if _VIDEO_DECODE_THREADS[0]:
        codec.thread_count = _VIDEO_DECODE_THREADS[0]
    return codec


class _Gop:
    """IDR positions accepted so far: checks an IDR's index where the count to it is unsure."""

    def __init__(self) -> None:
        self.last: int | None = None
        self.length: int | None = None  # IDR to IDR, while constant; 0: not constant

    def confirms(self, index: int) -> bool:
        """Whether a constant GOP length puts an IDR at INDEX."""
        if not self.length or self.last is None:
            return False
        return (index - self.last) % self.length == 0

    def accept(self, index: int, *, sure: bool) -> None:
        """An IDR at INDEX; SURE: its index was counted across intact frames only."""
        if sure and self.last is not None and self.length != 0:
            step = index - self.last
            self.length = step if self.length in (None, step) else 0
        self.last = index


class _Sequential:
    """A video with B-frames, read as csc did before recovery: PyAV's demuxer and decoder
    from the start, frame k the k-th frame out; a frame that does not decode is VideoError."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._container: Any = av.open(str(path), mode="r")
        except (av.FFmpegError, OSError) as err:
            raise VideoError(f"{path}: cannot open video ({err}); re-copy the file") from None
        if not self._container.streams.video:
            self._container.close()
            raise VideoError(f"{path}: holds no video stream")
        stream = self._container.streams.video[0]
        stream.thread_type = "AUTO"
        stream.codec_context.options = dict(DECODER_OPTIONS)
        if _VIDEO_DECODE_THREADS[0]:
            stream.codec_context.thread_count = _VIDEO_DECODE_THREADS[0]
        self.count = 0  # frames decoded
        self._frames = self._decode(stream)

    def _damaged(self, why: object) -> VideoError:
        return VideoError(f"{self.path}: frame {self.count} is damaged ({why}); {NO_RECOVERY}")

    def _decode(self, stream: Any) -> Generator[Any, None, None]:
        packets = self._container.demux(stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                return
            except av.FFmpegError as err:
                raise self._damaged(err) from None
            try:
                frames = packet.decode()
            except (av.FFmpegError, ValueError) as err:
                raise self._damaged(err) from None
            for frame in frames:
                if frame.is_corrupt:
                    raise self._damaged("decoded with errors")
                yield frame

    def frame(self, index: int) -> Any:
        """Frame INDEX (above every index asked before)."""
        for frame in self._frames:
            self.count += 1
            if self.count - 1 == index:
                return frame
        raise VideoError(
            f"{self.path}: video has {self.count} frames but frame_info refers to frame "
            f"{index}; it is cut short, and {NO_RECOVERY}"
        )

    def close(self) -> None:
        self._frames.close()
        self._container.close()


class VideoCursor:
    """Hands out frames of one video by index, decoding forward only."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self._handle: BinaryIO = path.open("rb")
            self.file_bytes = path.stat().st_size
        except OSError as err:
            raise VideoError(
                f"{path}: cannot read video ({err.strerror or err}); re-copy the file"
            ) from None
        self._units: Iterator[Located | LockLost | Reordered] = locate(
            access_units(nal_units(self._handle))
        )
        self._sequential: _Sequential | None = None
        self.reordered = False  # the video has B-frames: read by _Sequential, no recovery
        self._codec = _decoder()
        self._pending: deque[Located] = deque()  # sent to the decoder, not yet out
        self._ready: dict[int, DecodedFrame] = {}
        self._want = 0  # frames below this index are no longer needed
        self._last = -1
        self._gop = _Gop()
        self._chain_ok = False  # every frame since the last accepted IDR decoded
        self._prev_ok = True  # the frame before decoded cleanly (its bytes are intact)
        self._lost = False  # a frame_num or GOP check failed: nothing more is located
        self.end: int | None = None  # frames located in the video, once its end is reached
        self.frames_decoded = 0  # frames that came out of the decoder clean and were usable
        self.located = 0  # access units given an index
        self._ahead = deque(islice(self._units, PROBE_UNITS))
        if self._ahead and isinstance(self._ahead[-1], Reordered):
            self._reorder()

    def _reorder(self) -> None:
        """From now on read the video sequentially (it has B-frames)."""
        self.reordered = True
        self._ahead.clear()
        self._pending.clear()
        self._ready.clear()
        self._handle.close()
        self._sequential = _Sequential(self.path)

    # -- the pipeline ---------------------------------------------------------------------
    def _store(self, decoded: DecodedFrame) -> None:
        if decoded.frame is not None:
            self.frames_decoded += 1
        if decoded.index >= self._want:
            self._ready[decoded.index] = decoded

    def _stop(self, index: int, *, lost: bool) -> None:
        """No frame from INDEX on is located (LOST) or in the video (the end)."""
        if self.end is None:
            self.end = index
            self._lost = lost
        self._pending.clear()

    def _judge(self, entry: Located, frame: Any) -> None:
        """ENTRY's verdict, with FRAME what the decoder gave for it (None: nothing)."""
        if self.end is not None:
            return
        index, unit = entry.index, entry.unit
        ok = frame is not None and not frame.is_corrupt and not unit.damaged
        assert unit.header is not None
        if unit.header.idr:
            sure = not entry.unsure and self._prev_ok
            if not sure and not self._gop.confirms(index):
                self._stop(index, lost=True)
                return
            self._gop.accept(index, sure=sure)
            self._chain_ok = True
        for k in range(index - entry.lost_before, index):
            self._store(DecodedFrame(k, None, DAMAGED))
        if entry.lost_before:
            self._chain_ok = False
        if ok and self._chain_ok and entry.usable:
            self._store(DecodedFrame(index, frame))
        else:
            self._store(DecodedFrame(index, None, REFERENCE_LOST if ok else DAMAGED))
        self._chain_ok = self._chain_ok and ok
        self._prev_ok = ok

    def _take(self, frames: list[Any]) -> None:
        for frame in frames:
            while self._pending and self._pending[0].index < frame.pts:
                self._judge(self._pending.popleft(), None)  # no frame came out for it
            if self._pending and self._pending[0].index == frame.pts:
                self._judge(self._pending.popleft(), frame)

    def _decode(self, packet: Any) -> None:
        try:
            frames = self._codec.decode(packet)
        except (av.FFmpegError, ValueError):  # that frame is judged by its absence
            frames = []
        self._take(frames)

    def _step(self) -> bool:
        """Locate, send and judge the next access unit; False at the end of the video."""
        if self.end is not None or self._sequential is not None:
            return False
        item = self._ahead.popleft() if self._ahead else next(self._units, None)
        if isinstance(item, Reordered):
            self._reorder()
            return False
        if item is None or isinstance(item, LockLost):
            self._decode(None)
            while self._pending:
                self._judge(self._pending.popleft(), None)
            index = self.located if item is None else item.index
            self._stop(index, lost=item is not None)
            return False
        self.located = item.index + 1
        packet = av.Packet(item.unit.packet())
        packet.pts = packet.dts = item.index
        self._pending.append(item)
        self._decode(packet)
        return True

    # -- what callers see ------------------------------------------------------------------
    def seek(self, index: int) -> DecodedFrame | None:
        """Frame `index` (its `frame` None, with the reason, when it is missing), or None if
        it was already passed (a repeated or backward counter)."""
        if index <= self._last:
            return None
        self._last = index
        self._want = index
        for k in [k for k in self._ready if k < index]:
            del self._ready[k]
        while index not in self._ready and self._step():
            pass
        if self._sequential is not None:
            frame = self._sequential.frame(index)
            self.frames_decoded += 1
            return DecodedFrame(index, frame)
        decoded = self._ready.pop(index, None)
        if decoded is not None:
            return decoded
        assert self.end is not None
        return DecodedFrame(index, None, UNLOCATED if self._lost else PAST_END)

    @property
    def lost_from(self) -> int | None:
        """The first frame no longer located (damage hid how many frames it spans), if any."""
        return self.end if self._lost else None

    def close(self) -> None:
        """Stop decoding and close the video file."""
        self._ready.clear()
        self._pending.clear()
        self._ahead.clear()
        self._handle.close()
        if self._sequential is not None:
            self._sequential.close()


@dataclass(frozen=True, slots=True)
class VideoSurvey:
    """What a video holds, found without decoding it (`survey_video`).

    `frames`: the frames located from its start (by count, and by frame_num across damage);
    `intact`: no damage was seen in its bytes (a damaged frame can still parse: only
    decoding tells); `reordered`: it has B-frames (then `frames` counts access units)."""

    frames: int
    intact: bool
    reordered: bool


def survey_video(path: Path) -> VideoSurvey:
    """Count the frames of the Annex-B video at PATH without decoding (`csc inspect`);
    VideoError if it cannot be read."""
    frames, intact, reordered, units = 0, True, False, 0
    try:
        for item in open_units(path):
            if isinstance(item, Located):
                frames = item.index + 1
                intact = intact and item.usable and not item.lost_before and not item.unsure
            elif isinstance(item, LockLost):
                intact = False
                break
            else:
                reordered = True
                break
        if reordered:
            with path.open("rb") as handle:
                units = sum(1 for _ in access_units(nal_units(handle)))
    except OSError as err:
        raise VideoError(f"{path}: cannot read the video ({err.strerror or err})") from None
    return VideoSurvey(units if reordered else frames, intact, reordered)

"""Sequential decoding of the USyd per-camera H.264 videos with PyAV.

Seeking by frame number is unreliable on these raw streams, so a `VideoCursor` decodes
every frame in order and hands out the one whose index the bag's frame_info names.
A packet that fails to decode still takes its frame index, so later frames stay aligned.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import av

from csc.errors import VideoError


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """Frame `index` of a video; `frame` is a PyAV VideoFrame, or None if it did not decode."""

    index: int
    frame: Any
    error: str | None = None


_DECODER_THREADS = [0]  # 0: FFmpeg picks (as many as the machine's cores)


def set_decoder_threads(threads: int) -> None:
    """Decode videos opened from now on in this process with THREADS threads (0: FFmpeg's
    choice); csc.extract.threads sets it from the drive's thread budget."""
    _DECODER_THREADS[0] = max(0, int(threads))


def _frames(path: Path) -> Generator[DecodedFrame, None, None]:
    try:
        container = av.open(str(path), mode="r")
    except (av.FFmpegError, OSError) as err:
        raise VideoError(f"{path}: cannot open video ({err}); re-copy the file") from None
    try:
        if not container.streams.video:
            raise VideoError(f"{path}: holds no video stream")
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if _DECODER_THREADS[0]:
            stream.codec_context.thread_count = _DECODER_THREADS[0]
        index = 0
        packets = container.demux(stream)
        while True:
            try:
                packet = next(packets)
            except StopIteration:
                break
            except av.FFmpegError as err:  # the demuxer lost sync: the rest is unreadable
                raise VideoError(f"{path}: unreadable after frame {index} ({err})") from None
            try:
                frames = packet.decode()
            except av.FFmpegError as err:
                if packet.size:
                    yield DecodedFrame(index, None, f"undecodable frame ({err})")
                    index += 1
                continue
            for frame in frames:
                yield DecodedFrame(index, frame)
                index += 1
    finally:
        container.close()


class VideoCursor:
    """Hands out frames of one video by index, decoding forward only."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._frames = _frames(path)
        self._last = -1
        self.frames_decoded = 0

    def seek(self, index: int) -> DecodedFrame | None:
        """Frame `index`, or None if it was already passed (a repeated or backward counter).

        Raises VideoError when the video ends before `index`.
        """
        if index <= self._last:
            return None
        for decoded in self._frames:
            self._last = decoded.index
            self.frames_decoded += 1
            if decoded.index == index:
                return decoded
        raise VideoError(
            f"{self.path}: video has {self.frames_decoded} frames but frame_info refers to "
            f"frame {index}; the video is cut short: re-copy it or leave this drive out"
        )

    def close(self) -> None:
        """Stop decoding and close the video file."""
        self._frames.close()

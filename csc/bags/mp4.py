"""H.264 MP4 files of BGR frames, written with PyAV (what `csc render` writes)."""

from __future__ import annotations

import queue
import threading
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]


class Mp4Writer:
    """H.264 (libx264) MP4 of BGR frames at a fixed rate, written through PyAV.

    Frames are converted and encoded on a thread of their own (the codec releases the GIL),
    so drawing the next frame overlaps encoding this one.
    """

    def __init__(self, path: Path, *, width: int, height: int, fps: float) -> None:
        self._container: Any = av.open(str(path), mode="w", format="mp4")
        codec = "libx264" if "libx264" in av.codecs_available else "h264"
        stream: Any = self._container.add_stream(codec, rate=Fraction(fps).limit_denominator(1000))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        if codec == "libx264":
            stream.options = {"preset": "superfast", "crf": "23"}
        self._stream = stream
        self.frames = 0
        self._queue: queue.Queue[U8 | None] = queue.Queue(maxsize=4)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._encode, name="csc-encode", daemon=True)
        self._thread.start()

    def _encode(self) -> None:
        pts = 0
        try:
            while (bgr := self._queue.get()) is not None:
                frame = av.VideoFrame.from_ndarray(bgr, format="bgr24")
                frame.pts = pts
                pts += 1
                for packet in self._stream.encode(frame):
                    self._container.mux(packet)
            for packet in self._stream.encode(None):
                self._container.mux(packet)
        except BaseException as err:  # handed to the caller by write() or close()
            self._error = err
            while self._queue.get() is not None:  # let the caller's puts through
                pass

    def write(self, bgr: U8) -> None:
        """Queue one frame (H x W x 3 BGR, the stream's size)."""
        if self._error is not None:
            raise self._error
        self._queue.put(bgr)
        self.frames += 1

    def close(self) -> None:
        """Encode what is queued, finish the file; raises what the encoder raised."""
        self._queue.put(None)
        self._thread.join()
        self._container.close()
        if self._error is not None:
            raise self._error

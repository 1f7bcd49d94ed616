"""Image payloads: CompressedImage bytes, raw sensor_msgs/Image buffers and decoded frames.

Decoding is deferred (`ImagePayload.decode`) so extraction decodes only the frames it
feeds to the detector, at reduced size where that is enough.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from csc.errors import FrameDecodeError

U8 = npt.NDArray[np.uint8]

_REDUCED_FLAGS = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}

# ROS Bayer names give the top-left 2×2 pattern; OpenCV names the pattern one pixel in,
# hence the apparent swap (the same table cv_bridge uses).
_BAYER_CODES = {
    "bayer_rggb8": cv2.COLOR_BayerBG2BGR,
    "bayer_bggr8": cv2.COLOR_BayerRG2BGR,
    "bayer_gbrg8": cv2.COLOR_BayerGR2BGR,
    "bayer_grbg8": cv2.COLOR_BayerGB2BGR,
}
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "mono16": 1}
RAW_ENCODINGS = tuple(sorted([*_CHANNELS, *_BAYER_CODES]))


def _check_reduce(reduce: int) -> None:
    if reduce not in _REDUCED_FLAGS:
        raise ValueError(f"reduce must be 1, 2, 4 or 8, not {reduce}")


def shrink(image: U8, reduce: int) -> U8:
    """Downscale by an integer factor with area averaging."""
    _check_reduce(reduce)
    if reduce == 1:
        return image
    h, w = image.shape[:2]
    return np.asarray(
        cv2.resize(image, (max(1, w // reduce), max(1, h // reduce)), interpolation=cv2.INTER_AREA)
    )


@dataclass(frozen=True, slots=True)
class CompressedPayload:
    """sensor_msgs/CompressedImage: JPEG or PNG bytes."""

    format: str
    data: U8 = field(repr=False)

    def decode(self, reduce: int = 1) -> U8:
        """The image as BGR uint8 (H/reduce, W/reduce, 3); FrameDecodeError if undecodable."""
        _check_reduce(reduce)
        if self.data.size == 0:
            raise FrameDecodeError("empty CompressedImage")
        image = cv2.imdecode(self.data, _REDUCED_FLAGS[reduce])
        if image is None:
            raise FrameDecodeError(f"undecodable CompressedImage (format {self.format!r})")
        return np.asarray(image)


@dataclass(frozen=True, slots=True)
class RawPayload:
    """sensor_msgs/Image in one of `RAW_ENCODINGS`."""

    encoding: str
    height: int
    width: int
    step: int
    big_endian: bool
    data: U8 = field(repr=False)

    def _pixels(self) -> npt.NDArray[Any]:
        enc = self.encoding.lower()
        if enc not in _CHANNELS and enc not in _BAYER_CODES:
            raise FrameDecodeError(
                f"unsupported Image encoding {self.encoding!r}; "
                f"csc reads {', '.join(RAW_ENCODINGS)}"
            )
        if self.height <= 0 or self.width <= 0:
            raise FrameDecodeError(f"zero-size Image ({self.width}x{self.height})")
        channels = _CHANNELS.get(enc, 1)
        itemsize = 2 if enc == "mono16" else 1
        row_bytes = self.width * channels * itemsize
        if self.step < row_bytes or self.data.size < self.step * self.height:
            raise FrameDecodeError(
                f"Image of {self.width}x{self.height} {self.encoding} holds {self.data.size} "
                f"bytes with step {self.step}"
            )
        rows = self.data[: self.step * self.height].reshape(self.height, self.step)
        rows = rows[:, :row_bytes]
        if itemsize == 2:
            dtype = np.dtype(">u2" if self.big_endian else "<u2")
            return np.ascontiguousarray(rows).view(dtype).reshape(self.height, self.width)
        return rows.reshape(self.height, self.width, channels)

    def decode(self, reduce: int = 1) -> U8:
        """The image as BGR uint8 (H/reduce, W/reduce, 3); FrameDecodeError if unreadable.

        mono16 keeps its high byte; Bayer images are demosaiced at full size, then shrunk.
        """
        enc = self.encoding.lower()
        pixels = self._pixels()
        if enc == "bgr8":
            bgr = np.ascontiguousarray(pixels)
        elif enc == "rgb8":
            bgr = cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_RGB2BGR)
        elif enc == "rgba8":
            bgr = cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_RGBA2BGR)
        elif enc == "bgra8":
            bgr = cv2.cvtColor(np.ascontiguousarray(pixels), cv2.COLOR_BGRA2BGR)
        elif enc == "mono8":
            bgr = cv2.cvtColor(np.ascontiguousarray(pixels[:, :, 0]), cv2.COLOR_GRAY2BGR)
        elif enc == "mono16":
            gray = (pixels >> 8).astype(np.uint8)
            bgr = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
        else:
            bgr = cv2.cvtColor(np.ascontiguousarray(pixels[:, :, 0]), _BAYER_CODES[enc])
        return shrink(np.asarray(bgr), reduce)


@dataclass(frozen=True, slots=True)
class VideoFramePayload:
    """A decoded frame of a USyd camera video (a PyAV VideoFrame), converted on demand."""

    frame: Any = field(repr=False)

    def decode(self, reduce: int = 1) -> U8:
        """The frame as BGR uint8 (H/reduce, W/reduce, 3), scaled by PyAV."""
        _check_reduce(reduce)
        width, height = self.frame.width // reduce, self.frame.height // reduce
        return np.asarray(self.frame.to_ndarray(format="bgr24", width=width, height=height))

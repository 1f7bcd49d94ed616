"""Frames to network input, as OpenCV's DNN prepares a Darknet model's input.

`cv2.dnn.blobFromImage(img, 1/255, (S, S), swapRB=True, crop=False)`: a plain bilinear
resize of the uint8 image to S x S (aspect ratio not kept), BGR -> RGB, then x / 255
(done on the tensor). Letterboxing (aspect kept, the rest gray 128, as Darknet pads with
0.5) is the option. `Placement` maps network pixels back to the original image's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from csc.errors import DetectorError

U8 = NDArray[np.uint8]
LETTERBOX_FILL = 128


@dataclass(frozen=True, slots=True)
class Placement:
    """network_px = image_px * scale + offset, per axis; and the image's size."""

    scale_x: float
    scale_y: float
    offset_x: float
    offset_y: float
    width: int
    height: int


def read_image(path: Path) -> U8:
    """Read an image file as BGR uint8; a clear error if it is missing or not an image."""
    if not path.is_file():
        raise DetectorError(f"{path}: image not found")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DetectorError(f"{path}: cannot read the image (not an image file, or corrupt)")
    return np.asarray(image, dtype=np.uint8)


def as_bgr(frame: object, index: int) -> U8:
    """A frame as (H, W, 3) BGR uint8; gray and BGRA frames are converted."""
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8:
        kind = getattr(frame, "dtype", type(frame).__name__)
        raise DetectorError(f"frame {index}: expected a uint8 BGR image array, got {kind}")
    if frame.ndim == 2 or (frame.ndim == 3 and frame.shape[2] == 1):
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    if frame.ndim == 3 and frame.shape[2] == 4:
        return np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGRA2BGR), dtype=np.uint8)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] < 1 or frame.shape[1] < 1:
        raise DetectorError(f"frame {index}: expected an (H, W, 3) BGR image, got {frame.shape}")
    return frame


def resize_plain(bgr: U8, size_px: int) -> tuple[U8, Placement]:
    """Bilinear resize to size x size and BGR -> RGB (OpenCV DNN's Darknet input)."""
    height, width = bgr.shape[:2]
    resized = cv2.resize(bgr, (size_px, size_px), interpolation=cv2.INTER_LINEAR)
    rgb = np.asarray(cv2.cvtColor(resized, cv2.COLOR_BGR2RGB), dtype=np.uint8)
    return rgb, Placement(size_px / width, size_px / height, 0.0, 0.0, width, height)


def letterbox(bgr: U8, size_px: int) -> tuple[U8, Placement]:
    """Resize keeping the aspect ratio, centred on a gray size x size canvas; RGB."""
    height, width = bgr.shape[:2]
    scale = min(size_px / width, size_px / height)
    new_w = max(1, min(size_px, round(width * scale)))
    new_h = max(1, min(size_px, round(height * scale)))
    resized = cv2.resize(bgr, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    canvas = np.full((size_px, size_px, 3), LETTERBOX_FILL, dtype=np.uint8)
    dx, dy = (size_px - new_w) // 2, (size_px - new_h) // 2
    canvas[dy : dy + new_h, dx : dx + new_w] = cv2.cvtColor(resized, cv2.COLOR_BGR2RGB)
    return canvas, Placement(new_w / width, new_h / height, float(dx), float(dy), width, height)


def to_image_xyxy(
    cxcywh: NDArray[np.float32], placement: Placement, size_px: int, *, clip: bool = True
) -> NDArray[np.float32]:
    """Boxes as fractions of the network input -> x1, y1, x2, y2 in image pixels."""
    net = cxcywh * size_px
    half = net[:, 2:4] / 2
    x1y1, x2y2 = net[:, :2] - half, net[:, :2] + half
    boxes = np.concatenate([x1y1, x2y2], axis=1).astype(np.float32, copy=False)
    boxes[:, 0::2] = (boxes[:, 0::2] - placement.offset_x) / placement.scale_x
    boxes[:, 1::2] = (boxes[:, 1::2] - placement.offset_y) / placement.scale_y
    if clip:
        clip_to_image(boxes, placement)
    return boxes.astype(np.float32)


def clip_to_image(boxes_xyxy: NDArray[np.float32], placement: Placement) -> None:
    """Clip x1, y1, x2, y2 boxes to the image, in place."""
    np.clip(boxes_xyxy[:, 0::2], 0, placement.width, out=boxes_xyxy[:, 0::2])
    np.clip(boxes_xyxy[:, 1::2], 0, placement.height, out=boxes_xyxy[:, 1::2])

"""Real person photos, cut into sprites that the camera pastes at each pedestrian's place.

The crop rectangles were found once by inspection (and checked with YOLOv3-tiny, which
finds a person in each): three people of `bus.jpg` (Ultralytics' street photo; its
fourth, half-hidden person at the left edge is left out) and the woman of `person.jpg`
(Darknet's sample photo). Each sprite comes mirrored too, so there are eight.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from csc.assets import AssetError, asset_path

U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]

# (photo, (x1, y1, x2, y2)) in the photo's pixels
PERSON_CROPS: tuple[tuple[str, tuple[int, int, int, int]], ...] = (
    ("bus.jpg", (52, 392, 240, 905)),  # beige coat, sunglasses, facing the camera
    ("bus.jpg", (222, 400, 348, 860)),  # black coat, red shirt
    ("bus.jpg", (668, 390, 810, 880)),  # walking, dark clothes (cut by the photo's edge)
    ("person.jpg", (186, 94, 278, 376)),  # blue jacket, from behind
)
FEATHER = 0.06  # fraction of the sprite's width over which its edges fade in


@dataclass(frozen=True)
class Sprite:
    bgr: U8
    alpha: F32  # (h, w) in [0, 1]: the crop's edges feathered into the scene
    levels: tuple[tuple[U8, F32], ...] = ()  # halvings of (bgr, alpha), for quick scaling

    def level_for(self, height_px: int) -> tuple[U8, F32]:
        """The smallest pre-scaled copy at least `height_px` tall (or the full crop)."""
        for bgr, alpha in reversed(self.levels):
            if bgr.shape[0] >= height_px:
                return bgr, alpha
        return self.bgr, self.alpha

    @property
    def aspect(self) -> float:
        """Width over height."""
        return float(self.bgr.shape[1] / self.bgr.shape[0])


def _feather(h: int, w: int) -> F32:
    ramp = max(2.0, FEATHER * w)
    x = np.minimum(np.arange(w) + 0.5, w - np.arange(w) - 0.5) / ramp
    y = np.minimum(np.arange(h) + 0.5, h - np.arange(h) - 0.5) / ramp
    return np.asarray(np.clip(np.minimum(y[:, None], x[None, :]), 0.0, 1.0), dtype=np.float32)


@functools.lru_cache(maxsize=1)
def load_sprites() -> tuple[Sprite, ...]:
    """Every crop and its mirror image (needs the `photos` assets in the cache)."""
    out = []
    for name, (x1, y1, x2, y2) in PERSON_CROPS:
        photo = cv2.imread(str(asset_path(name)), cv2.IMREAD_COLOR)
        if photo is None:
            raise AssetError(
                f"{asset_path(name)}: unreadable image; run `csc models fetch --model photos`"
            )
        crop: U8 = np.ascontiguousarray(photo[y1:y2, x1:x2], dtype=np.uint8)
        alpha = _feather(*crop.shape[:2])
        mirrored: U8 = np.ascontiguousarray(crop[:, ::-1])
        for bgr in (crop, mirrored):
            levels: list[tuple[U8, F32]] = []
            b: U8 = bgr
            a: F32 = alpha
            while b.shape[0] > 40:
                size = (max(1, b.shape[1] // 2), b.shape[0] // 2)
                b = np.asarray(cv2.resize(b, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
                a = np.asarray(cv2.resize(a, size, interpolation=cv2.INTER_AREA), dtype=np.float32)
                levels.append((b, a))
            out.append(Sprite(bgr, alpha, tuple(levels)))
    return tuple(out)


def sprite_aspects() -> tuple[float, ...]:
    """Width / height of each sprite, without loading the photos."""
    aspects = []
    for _, (x1, y1, x2, y2) in PERSON_CROPS:
        aspects += [(x2 - x1) / (y2 - y1)] * 2
    return tuple(aspects)


def paste(
    image: U8, sprite: Sprite, box: tuple[int, int, int, int], clip: tuple[int, int, int, int]
) -> None:
    """Draw `sprite` scaled to `box` (x1, y1, x2, y2; may leave the image), only inside `clip`."""
    x1, y1, x2, y2 = box
    w, h = x2 - x1, y2 - y1
    if w < 1 or h < 1:
        return
    src, src_alpha = sprite.level_for(h)
    interp = cv2.INTER_AREA if h < src.shape[0] else cv2.INTER_LINEAR
    bgr = cv2.resize(src, (w, h), interpolation=interp)
    alpha = cv2.resize(src_alpha, (w, h), interpolation=interp)[..., None]
    cx1, cy1, cx2, cy2 = clip
    sub = (slice(cy1 - y1, cy2 - y1), slice(cx1 - x1, cx2 - x1))
    region = image[cy1:cy2, cx1:cx2].astype(np.float32)
    a = alpha[sub]
    image[cy1:cy2, cx1:cx2] = (region * (1 - a) + bgr[sub].astype(np.float32) * a).astype(np.uint8)

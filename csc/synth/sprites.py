"""Real pedestrians, cut out of real footage, that the camera pastes at each person's place.

The people come from `vtest.avi`, OpenCV's sample video of a campus plaza filmed by a
static camera (795 frames at 768 × 576; fetched from the `opencv-python-headless` sdist on
PyPI, so every platform has it). A static camera makes clean silhouettes: the background
is the per-pixel median of the video, and a person is a connected blob of pixels that
differ from it. A blob becomes a sprite when it looks like one whole, unoccluded person:

* 55–160 px tall, width / height in `ASPECT_RANGE`, filling at least 35 % of its box;
* clear of the frame's edges and of every other blob (no groups, no half people);
* frames `FRAME_STEP` apart, so one walker gives a few different strides, not copies.

Each sprite is the blob's tight box of real pixels with the silhouette as its alpha
(feathered by one pixel), so the scene shows through around the body: the detector sees a
person on the campus, not a photo pasted over it. Each comes mirrored too. Cutting takes
a few seconds, so the result is cached beside the fetched video (`SPRITES_VERSION` names
the rule; change it with the rule).
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from csc.assets import AssetError, asset_path

U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]

FOOTAGE = "vtest.avi"
SPRITES_VERSION = 2
BACKGROUND_EVERY = 8  # frames sampled for the median background
FRAME_STEP = 20  # frames between the cuts
DIFF_THRESHOLD = 28  # max channel difference from the background for a person pixel
HEIGHT_RANGE_PX = (55, 160)
ASPECT_RANGE = (0.22, 0.5)  # width / height of a whole walking person
MIN_FILL = 0.35  # share of the box the silhouette covers
EDGE_MARGIN_PX = 3
CLEAR_PX = 6  # no other blob within this distance of the box
MAX_SPRITES = 60  # before mirroring


@dataclass(frozen=True)
class Sprite:
    """One person: real pixels and the silhouette (alpha) they are cut out with."""

    bgr: U8
    alpha: F32  # (h, w) in [0, 1]: 1 on the person, 0 on the background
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


def _person_mask(frame: U8, background: U8) -> U8:
    """1 where the frame differs from the background, opened and closed to whole blobs."""
    diff = cv2.absdiff(frame, background).max(axis=2)
    mask = (diff > DIFF_THRESHOLD).astype(np.uint8)
    mask = cv2.morphologyEx(
        mask, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
    )
    close = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 7))
    return np.asarray(cv2.morphologyEx(mask, cv2.MORPH_CLOSE, close), dtype=np.uint8)


Box = tuple[int, int, int, int]


def _lone_blobs(frame: U8, background: U8) -> tuple[npt.NDArray[np.int32], list[tuple[int, Box]]]:
    """The frame's blob labels, and (label, box) of each whole, lone person (module docstring)."""
    height, width = background.shape[:2]
    lo_h, hi_h = HEIGHT_RANGE_PX
    lo_a, hi_a = ASPECT_RANGE
    n, labels, stats, _ = cv2.connectedComponentsWithStats(_person_mask(frame, background))
    found = []
    for i in range(1, n):
        x, y, w, h, area = (int(v) for v in stats[i])
        if not (lo_h <= h <= hi_h and lo_a <= w / h <= hi_a and area >= MIN_FILL * w * h):
            continue
        m = EDGE_MARGIN_PX
        if x < m or y < m or x + w > width - m or y + h > height - m:
            continue
        c = CLEAR_PX
        around = labels[max(0, y - c) : y + h + c, max(0, x - c) : x + w + c]
        if ((around != i) & (around > 0)).sum() > 10:
            continue
        found.append((i, (x, y, x + w, y + h)))
    return np.asarray(labels, dtype=np.int32), found


def lone_people(frame: U8, background: U8) -> list[Box]:
    """Boxes (x1, y1, x2, y2) of the whole, lone people of one frame (module docstring)."""
    return [box for _, box in _lone_blobs(frame, background)[1]]


def cut_people(frames: list[U8], background: U8) -> list[tuple[U8, F32]]:
    """(bgr, alpha) of every whole, lone person, in frames `FRAME_STEP` apart."""
    out: list[tuple[U8, F32]] = []
    for k in range(0, len(frames), FRAME_STEP):
        frame = frames[k]
        labels, people = _lone_blobs(frame, background)
        for label, (x1, y1, x2, y2) in people:
            silhouette = (labels[y1:y2, x1:x2] == label).astype(np.float32)
            alpha = np.asarray(cv2.GaussianBlur(silhouette, (3, 3), 0), dtype=np.float32)
            out.append((np.ascontiguousarray(frame[y1:y2, x1:x2]), alpha))
            if len(out) == MAX_SPRITES:
                return out
    return out


def footage_background(frames: list[U8]) -> U8:
    """The static camera's background: the per-pixel median of every 8th frame."""
    return np.asarray(np.median(np.stack(frames[::BACKGROUND_EVERY]), axis=0), dtype=np.uint8)


def read_footage(path: Path) -> list[U8]:
    """Every frame of the footage, decoded in order (BGR)."""
    cap = cv2.VideoCapture(str(path))
    frames: list[U8] = []
    try:
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            frames.append(np.asarray(frame, dtype=np.uint8))
    finally:
        cap.release()
    if not frames:
        raise AssetError(
            f"{path}: no frames could be decoded; run `csc models fetch --model photos`"
        )
    return frames


def _cache_path(footage: Path) -> Path:
    return footage.with_name(f".{footage.stem}.sprites-v{SPRITES_VERSION}.npz")


def _cut_from_footage(footage: Path) -> list[tuple[U8, F32]]:
    cache = _cache_path(footage)
    if cache.is_file() and cache.stat().st_mtime >= footage.stat().st_mtime:
        with np.load(cache) as data:
            n = len(data.files) // 2
            return [(data[f"bgr{k}"], data[f"alpha{k}"]) for k in range(n)]
    frames = read_footage(footage)
    people = cut_people(frames, footage_background(frames))
    if not people:
        raise AssetError(f"{footage}: no whole person could be cut out of the footage")
    arrays: dict[str, npt.NDArray[Any]] = {}
    for k, (bgr, alpha) in enumerate(people):
        arrays[f"bgr{k}"], arrays[f"alpha{k}"] = bgr, alpha
    tmp = cache.with_name(f"{cache.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)  # type: ignore[arg-type]  # numpy stubs: allow_pickle kw
    tmp.replace(cache)
    return people


def _pyramid(bgr: U8, alpha: F32) -> Sprite:
    levels: list[tuple[U8, F32]] = []
    b, a = bgr, alpha
    while b.shape[0] > 40:
        size = (max(1, b.shape[1] // 2), b.shape[0] // 2)
        b = np.asarray(cv2.resize(b, size, interpolation=cv2.INTER_AREA), dtype=np.uint8)
        a = np.asarray(cv2.resize(a, size, interpolation=cv2.INTER_AREA), dtype=np.float32)
        levels.append((b, a))
    return Sprite(bgr, alpha, tuple(levels))


@functools.lru_cache(maxsize=1)
def load_sprites() -> tuple[Sprite, ...]:
    """Every person cut from the footage, and their mirror images (needs `photos` fetched)."""
    out = []
    for bgr, alpha in _cut_from_footage(asset_path(FOOTAGE)):
        out.append(_pyramid(bgr, alpha))
        mirrored = np.ascontiguousarray(bgr[:, ::-1]), np.ascontiguousarray(alpha[:, ::-1])
        out.append(_pyramid(*mirrored))
    return tuple(out)


def sprite_aspects() -> tuple[float, ...]:
    """Width / height of each sprite (cuts them on first use)."""
    return tuple(s.aspect for s in load_sprites())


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

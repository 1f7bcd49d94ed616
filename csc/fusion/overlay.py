"""The paper's overlay picture: a camera frame, its person boxes and the lidar points of
each validated cluster drawn over them, one colour per match (presentation; uses cv2).

Boxes without a match are drawn grey; boxes that failed the in-bounds check are drawn
dashed-red (a thin red outline); the points of a match in `points` mode are only those
inside its box.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from csc.fusion.classify import MatchMode
from csc.fusion.scan import ScanFusion

U8 = npt.NDArray[np.uint8]

PALETTE = (
    (230, 159, 0),
    (86, 180, 233),
    (0, 158, 115),
    (240, 228, 66),
    (0, 114, 178),
    (213, 94, 0),
    (204, 121, 167),
)
"""Okabe-Ito colours (as RGB), colour-blind safe; cycled over the matches."""


def bgr(rgb: tuple[int, int, int]) -> tuple[int, int, int]:
    """An RGB colour as OpenCV's BGR."""
    return (rgb[2], rgb[1], rgb[0])


def draw_dots(out: U8, uv: npt.NDArray[np.float64], colour: tuple[int, int, int], r: int) -> None:
    """Filled discs of radius R px at the pixels UV, in place: one mask, dilated, instead of
    a call per point."""
    h, w = out.shape[:2]
    ij = uv.round().astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
    ij = ij[ok]
    if not len(ij):
        return
    # only the points' bounding box (plus the radius) is masked and dilated
    x0, y0 = np.maximum(ij.min(axis=0) - r, 0)
    x1, y1 = np.minimum(ij.max(axis=0) + r + 1, (w, h))
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    mask[ij[:, 1] - y0, ij[:, 0] - x0] = 255
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    out[y0:y1, x0:x1][cv2.dilate(mask, disc) > 0] = colour


def draw_overlay(
    image_bgr: U8, fusion: ScanFusion, boxes_xyxy: npt.ArrayLike, *, radius_px: int = 3
) -> U8:
    """A copy of the frame with boxes and the matched clusters' projected points."""
    out = np.ascontiguousarray(image_bgr).copy()
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    matched = set(fusion.matches.box_id.tolist())
    rejected = set(fusion.rejected.box_id.tolist())
    for b, (x1, y1, x2, y2) in enumerate(boxes.round().astype(int)):
        if b not in matched:
            colour = (0, 0, 255) if b in rejected else (160, 160, 160)
            cv2.rectangle(out, (x1, y1), (x2, y2), colour, 1)
    uv, labels = fusion.cloud[:, 3:5], fusion.cloud_label
    m = fusion.matches
    font = max(0.5, out.shape[1] / 1900)  # readable on a 960 px frame and on 1920 px
    placed: list[tuple[int, int, int, int]] = []
    for i in range(len(m)):
        colour = bgr(PALETTE[i % len(PALETTE)])
        x1, y1, x2, y2 = boxes[m.box_id[i]]
        sel = labels == m.cluster_id[i]
        if m.mode[i] == MatchMode.POINTS:
            u, v = uv[:, 0], uv[:, 1]
            sel &= (u >= x1) & (u <= x2) & (v >= y1) & (v <= y2)
        draw_dots(out, uv[sel], colour, radius_px)
        p1 = (round(x1), round(y1))
        cv2.rectangle(out, p1, (round(x2), round(y2)), colour, 2)
        label = f"{m.range_m[i]:.1f} m"
        x, y = place_label(label, p1, font, placed)
        cv2.putText(out, label, (x, y), 0, font, colour, 1, cv2.LINE_AA)
    return out


def place_label(
    label: str, corner: tuple[int, int], font: float, placed: list[tuple[int, int, int, int]]
) -> tuple[int, int]:
    """Where to print LABEL above a box's top-left CORNER (px): moved up past the labels
    already PLACED (their rectangles, to which its own is added) instead of over them."""
    (tw, th), _ = cv2.getTextSize(label, 0, font, 1)
    x, y = corner[0], max(corner[1] - 4, th + 2)
    while any(_overlaps((x, y - th, x + tw, y), r) for r in placed) and y > th + 2:
        y -= th + 3  # stack labels of neighbouring boxes instead of overprinting them
    placed.append((x, y - th, x + tw, y))
    return x, y


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]

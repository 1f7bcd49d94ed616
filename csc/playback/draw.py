"""Drawing one frame's overlay (presentation; uses cv2): person boxes, the 3D matches'
projected lidar points with their range and z-score, the pedestrian tracks (a velocity
arrow from the person's ground point, labelled `#12 1.3 m/s`) and a banner with the road
type.

Accepted matches take the fusion overlay's colour-blind-safe palette (less its vermillion),
one colour each; matches the sanity check rejected are red; boxes without a match are thin grey. The
drawing helpers (discs from a mask, label stacking) are the fusion overlay's. Tracks are
white on a black outline (light grey where the track was not detected at its latest scan,
only predicted), so they read on any background and apart from the matches' colours.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from csc.fusion.overlay import PALETTE, bgr, draw_dots, place_label
from csc.playback.scene import FrameScene, TrackView
from csc.roads import UNLABELLED, RoadType

U8 = npt.NDArray[np.uint8]
REJECTED_BGR = (0, 0, 255)
ACCEPTED_RGB = tuple(c for c in PALETTE if c != (213, 94, 0))  # vermillion: too like red
UNMATCHED_BGR = (170, 170, 170)
TEXT_BGR = (245, 245, 245)
TRACK_BGR = (255, 255, 255)
COASTING_BGR = (190, 190, 190)
FONT = cv2.FONT_HERSHEY_SIMPLEX

ROAD_NAMES = {
    RoadType.SHARED.value: "shared space",
    RoadType.SEMI_SHARED.value: "semi-shared road",
    RoadType.REGULAR.value: "regular road",
    RoadType.EXCLUDE.value: "excluded zone",
    UNLABELLED: "no zone",
}


def match_colour(index: int, sane: bool) -> tuple[int, int, int]:
    """The BGR colour of the INDEX-th match of a frame."""
    return bgr(ACCEPTED_RGB[index % len(ACCEPTED_RGB)]) if sane else REJECTED_BGR


def match_label(range_m: float, zscore: float, sane: bool) -> str:
    """`6.9 m z -0.3`, and `rejected` where the sanity check rejected the match."""
    z = "" if not np.isfinite(zscore) else f" z {round(zscore, 1) + 0.0:+.1f}"  # no -0.0
    return f"{range_m:.1f} m{z}{'' if sane else ' rejected'}"


def draw_scene(image: U8, scene: FrameScene, scale: float, *, radius_px: int = 2) -> U8:
    """IMAGE (BGR, in place) with SCENE drawn over it; SCALE maps original pixels to it."""
    font = max(0.4, image.shape[1] / 2200)
    for b, (x1, y1, x2, y2) in enumerate((scene.boxes_xyxy * scale).round().astype(int)):
        if scene.box_match[b] < 0:
            cv2.rectangle(image, (x1, y1), (x2, y2), UNMATCHED_BGR, 1)
    placed: list[tuple[int, int, int, int]] = []
    for i, m in enumerate(scene.matches):
        colour = match_colour(i, m.sane)
        if len(m.uv):
            draw_dots(image, m.uv * scale, colour, radius_px)
        x1, y1, x2, y2 = (m.box_xyxy * scale).round().astype(int)
        cv2.rectangle(image, (x1, y1), (x2, y2), colour, 2)
        label = match_label(m.range_m, m.zscore, m.sane)
        (tw, _), _ = cv2.getTextSize(label, FONT, font, 1)
        corner = (max(0, min(int(x1), image.shape[1] - tw - 2)), int(y1))  # inside the frame
        x, y = place_label(label, corner, font, placed)
        cv2.putText(image, label, (x, y), FONT, font, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, label, (x, y), FONT, font, colour, 1, cv2.LINE_AA)
    draw_tracks(image, scene.tracks, scale, font=font, placed=placed)
    draw_banner(image, scene)
    return image


def track_label(track_id: int, speed_mps: float) -> str:
    """`#12 1.3 m/s`."""
    return f"#{track_id} {speed_mps:.1f} m/s"


def draw_tracks(
    image: U8,
    tracks: tuple[TrackView, ...],
    scale: float,
    *,
    font: float,
    placed: list[tuple[int, int, int, int]],
) -> None:
    """Each track's velocity arrow, label and ground point, in place (SCALE: original pixels
    to IMAGE's); labels sit just below the ground point, stacked clear of the labels already
    PLACED. The ground points go on last, so in a crowd no arrow or label hides one."""
    h, w = image.shape[:2]
    for tr in tracks:
        colour = TRACK_BGR if tr.measured else COASTING_BGR
        u, v = (int(c) for c in (tr.uv * scale).round())
        if tr.has_arrow:
            # far ends are clipped: cv2 takes 32-bit pixels and clips to the image itself
            end = np.clip((tr.ahead_uv * scale).round(), -4 * w, 4 * w).astype(int)
            tip = (int(end[0]), int(end[1]))
            cv2.arrowedLine(image, (u, v), tip, (0, 0, 0), 4, cv2.LINE_AA, tipLength=0.25)
            cv2.arrowedLine(image, (u, v), tip, colour, 2, cv2.LINE_AA, tipLength=0.25)
        label = track_label(tr.track_id, tr.speed_mps)
        (tw, th), _ = cv2.getTextSize(label, FONT, font, 1)
        x = max(0, min(u - tw // 2, w - tw - 2))
        y = min(v + th + 10, h - 2)
        while any(_overlaps((x, y - th, x + tw, y), r) for r in placed) and y < h - 2:
            y = min(y + th + 3, h - 2)  # below the ones in the way
        placed.append((x, y - th, x + tw, y))
        cv2.putText(image, label, (x, y), FONT, font, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(image, label, (x, y), FONT, font, colour, 1, cv2.LINE_AA)
    for tr in tracks:
        u, v = (int(c) for c in (tr.uv * scale).round())
        cv2.circle(image, (u, v), 4, (0, 0, 0), -1, cv2.LINE_AA)
        cv2.circle(image, (u, v), 3, TRACK_BGR if tr.measured else COASTING_BGR, -1, cv2.LINE_AA)


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def banner_text(scene: FrameScene) -> str:
    """`shared space  limit 10 km/h  t 12.4 s`."""
    parts = []
    if scene.speeds is not None:
        road = scene.speeds.road_type
        parts.append(ROAD_NAMES.get(road, road))
        if np.isfinite(scene.speeds.legal_kph):
            parts.append(f"limit {scene.speeds.legal_kph:.0f} km/h")
    parts.append(f"t {scene.t_s:.1f} s")
    return "   ".join(parts)


def draw_banner(image: U8, scene: FrameScene) -> None:
    """The road type, its limit and the time, top left on a darkened band."""
    text = banner_text(scene)
    font = max(0.5, image.shape[1] / 1700)
    (tw, th), base = cv2.getTextSize(text, FONT, font, 1)
    h, w = th + base + 10, min(tw + 16, image.shape[1])
    roi = image[:h, :w]
    roi[:] = (roi.astype(np.uint16) * 2 // 5).astype(np.uint8)
    cv2.putText(image, text, (8, th + 5), FONT, font, TEXT_BGR, 1, cv2.LINE_AA)

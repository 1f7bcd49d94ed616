"""The strip chart under the camera image (presentation; uses cv2): the driver's speed and
the controller's legal, context, proximity and final speeds over time, a band coloured by
the binding layer, a cursor at the frame's time, and the 2D and 3D person counts.

The chart shows pages of `page_s` seconds; each page's curves are drawn once, and a frame
only copies its page and draws the cursor and the counts over it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.controller.final import BINDING_NAMES
from csc.fusion.overlay import PALETTE, bgr
from csc.playback.scene import Speeds

U8 = npt.NDArray[np.uint8]
F64 = npt.NDArray[np.float64]
FONT = cv2.FONT_HERSHEY_SIMPLEX

SERIES = (  # column, legend, BGR colour, line width
    ("driver_kph", "driver", (235, 235, 235), 1),
    ("legal_kph", "legal", bgr(PALETTE[4]), 1),
    ("context_kph", "context", bgr(PALETTE[0]), 1),
    ("proximity_kph", "proximity", bgr(PALETTE[5]), 1),
    ("final_kph", "final", bgr(PALETTE[2]), 2),
)
LAYER_BGR = {"legal": bgr(PALETTE[4]), "context": bgr(PALETTE[0]), "proximity": bgr(PALETTE[5])}
BACKGROUND_BGR = (28, 28, 28)
GRID_BGR = (70, 70, 70)
TEXT_BGR = (220, 220, 220)
CURSOR_BGR = (255, 255, 255)


@dataclass(frozen=True)
class StripLayout:
    """Pixel geometry of the chart: plot area [left, right) x [top, bottom)."""

    width: int
    height: int
    left: int = 44
    right_pad: int = 10
    top: int = 24
    bottom_pad: int = 30  # binding band and time labels

    @property
    def right(self) -> int:
        """The plot area's right edge (px)."""
        return self.width - self.right_pad

    @property
    def bottom(self) -> int:
        """The plot area's bottom edge (px)."""
        return self.height - self.bottom_pad


class StripChart:
    """Draws the chart of a timeline between START_S and END_S (absolute seconds)."""

    def __init__(
        self,
        timeline: pd.DataFrame,
        *,
        start_s: float,
        end_s: float,
        origin_s: float,
        width: int,
        height: int,
        page_s: float = 60.0,
    ) -> None:
        self.layout = StripLayout(width, height)
        self.origin_s = origin_s  # times are labelled from here (the drive's start)
        self.start_s, self.end_s = start_s, max(end_s, start_s + 1e-3)
        self.page_s = page_s
        pad = 1.0
        inside = timeline[(timeline["t"] >= start_s - pad) & (timeline["t"] <= end_s + pad)]
        self.t = inside["t"].to_numpy(np.float64)
        self.values = {c: inside[c].to_numpy(np.float64) for c, *_ in SERIES}
        self.binding: npt.NDArray[np.str_] = inside["binding"].to_numpy().astype(str)
        top = max((np.nanmax(v) for v in self.values.values() if np.isfinite(v).any()), default=0)
        self.max_kph = max(20.0, 5.0 * math.ceil(float(top) * 1.05 / 5.0))
        self._pages: dict[int, U8] = {}

    # -- geometry ---------------------------------------------------------------------------
    def page_bounds(self, t: float) -> tuple[int, float, float]:
        """The page index of time T and its first and last time (absolute seconds)."""
        span = self.end_s - self.start_s
        if span <= self.page_s:
            return 0, self.start_s, self.end_s
        k = int((t - self.start_s) // self.page_s)
        lo = self.start_s + k * self.page_s
        return k, lo, min(lo + self.page_s, self.end_s)

    def x_of(self, t: F64 | float, lo: float, hi: float) -> F64:
        """Pixel columns of times T on the page [LO, HI]."""
        g = self.layout
        frac = (np.asarray(t, dtype=np.float64) - lo) / max(hi - lo, 1e-9)
        return np.asarray(g.left + frac * (g.right - 1 - g.left))

    def y_of(self, kph: F64) -> F64:
        """The pixel row of each speed (km/h) in the plot area."""
        g = self.layout
        frac = np.asarray(kph, dtype=np.float64) / self.max_kph
        return np.asarray(g.bottom - 1 - frac * (g.bottom - 1 - g.top))

    # -- a page's background ------------------------------------------------------------------
    def page(self, t: float) -> U8:
        """The chart's page for time T, without cursor (drawn once, then cached)."""
        k, lo, hi = self.page_bounds(t)
        if k not in self._pages:
            self._pages = {k: self._draw_page(lo, hi)}  # one page at a time in memory
        return self._pages[k]

    def _draw_page(self, lo: float, hi: float) -> U8:
        g = self.layout
        img = np.empty((g.height, g.width, 3), dtype=np.uint8)
        img[:] = BACKGROUND_BGR
        self._grid(img, lo, hi)
        sel = (self.t >= lo - 0.5) & (self.t <= hi + 0.5)
        x = self.x_of(self.t[sel], lo, hi)
        self._binding_band(img, x, self.binding[sel])
        for column, _, colour, thickness in SERIES:
            y = self.y_of(self.values[column][sel])
            for run in _finite_runs(x, y):
                cv2.polylines(img, [run], False, colour, thickness, cv2.LINE_AA)
        cv2.rectangle(img, (g.left, g.top), (g.right - 1, g.bottom - 1), GRID_BGR, 1)
        self._legend(img)
        return img

    def _grid(self, img: U8, lo: float, hi: float) -> None:
        g = self.layout
        step = 5 if self.max_kph <= 30 else 10
        for kph in range(0, int(self.max_kph) + 1, step):
            y = round(float(self.y_of(np.array([kph]))[0]))
            cv2.line(img, (g.left, y), (g.right - 1, y), GRID_BGR, 1)
            cv2.putText(img, f"{kph}", (4, y + 4), FONT, 0.38, TEXT_BGR, 1, cv2.LINE_AA)
        cv2.putText(img, "km/h", (4, g.top - 8), FONT, 0.38, TEXT_BGR, 1, cv2.LINE_AA)
        span = hi - lo
        tick = next((s for s in (1, 2, 5, 10, 20, 30, 60) if span / s <= 10), 120)
        first = math.ceil((lo - self.origin_s) / tick) * tick
        for rel in np.arange(first, hi - self.origin_s + 1e-9, tick):
            x = round(float(self.x_of(self.origin_s + rel, lo, hi)))
            cv2.line(img, (x, g.bottom), (x, g.bottom + 3), GRID_BGR, 1)
            label = f"{rel:g} s"
            (tw, _), _ = cv2.getTextSize(label, FONT, 0.38, 1)
            xt = min(max(x - tw // 2, g.left), g.width - tw - 2)
            cv2.putText(img, label, (xt, g.height - 6), FONT, 0.38, TEXT_BGR, 1, cv2.LINE_AA)

    def _binding_band(self, img: U8, x: F64, binding: npt.NDArray[np.str_]) -> None:
        """A 5 px band under the plot, coloured by the layer that sets the final speed."""
        g = self.layout
        if x.size == 0:
            return
        edges = np.concatenate(([x[0]], (x[1:] + x[:-1]) / 2, [x[-1]]))
        y0, y1 = g.bottom + 5, g.bottom + 10
        for name, colour in LAYER_BGR.items():
            for i in np.flatnonzero(binding == name):
                a = int(max(edges[i], g.left))
                b = int(min(edges[i + 1], g.right - 1))
                if b >= a:
                    img[y0:y1, a : b + 1] = colour

    def _legend(self, img: U8) -> None:
        x = self.layout.left
        for _, name, colour, _ in SERIES:
            cv2.line(img, (x, 12), (x + 14, 12), colour, 2)
            cv2.putText(img, name, (x + 18, 16), FONT, 0.4, TEXT_BGR, 1, cv2.LINE_AA)
            (tw, _), _ = cv2.getTextSize(name, FONT, 0.4, 1)
            x += tw + 32

    # -- one frame ------------------------------------------------------------------------------
    def frame(self, t: float, speeds: Speeds | None) -> U8:
        """The chart at time T: its page, the cursor and the counts."""
        img = self.page(t).copy()
        _, lo, hi = self.page_bounds(t)
        g = self.layout
        x = round(float(self.x_of(t, lo, hi)))
        img[g.top : g.bottom + 10, max(x, 0) : x + 2] = CURSOR_BGR
        text = counts_text(speeds)
        (tw, _), _ = cv2.getTextSize(text, FONT, 0.45, 1)
        cv2.putText(img, text, (g.width - tw - 10, 16), FONT, 0.45, CURSOR_BGR, 1, cv2.LINE_AA)
        return img


def counts_text(speeds: Speeds | None) -> str:
    """`2D 6  3D 4  final 11.2 km/h (proximity)`: the persons in the frame, its accepted 3D
    matches, and the final speed with the layer that sets it."""
    if speeds is None:
        return "no replay step"
    n_2d = "-" if not np.isfinite(speeds.n_2d) else f"{speeds.n_2d:.0f}"
    final = "-" if not np.isfinite(speeds.final_kph) else f"{speeds.final_kph:.1f} km/h"
    binding = f" ({speeds.binding})" if speeds.binding in BINDING_NAMES[1:] else ""
    return f"2D {n_2d}  3D {speeds.n_3d}  final {final}{binding}"


def _finite_runs(x: F64, y: F64) -> list[npt.NDArray[np.int32]]:
    """The polyline pieces (int32 (N, 1, 2)) where Y is defined."""
    ok = np.isfinite(y)
    if not ok.any():
        return []
    edges = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    pts = np.column_stack([x, np.where(ok, y, 0)]).round().astype(np.int32)
    return [pts[a:b].reshape(-1, 1, 2) for a, b in zip(starts, ends, strict=True)]

"""What the detector returns for one frame (numpy only, so importing it is cheap)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


def _no_class_ids() -> NDArray[np.int64]:
    return np.zeros(0, dtype=np.int64)


@dataclass(frozen=True)
class Detections:
    """One frame's boxes, best score first.

    `boxes_xyxy` are x1, y1, x2, y2 in pixels of the original image (clipped to it);
    `class_ids` index the detector's `class_names` (all 0, `person`, by default); it may
    be left empty by code that builds Detections of persons only.
    """

    boxes_xyxy: NDArray[np.float32]  # (n, 4)
    scores: NDArray[np.float32]  # (n,)
    class_ids: NDArray[np.int64] = field(default_factory=_no_class_ids)

    def __len__(self) -> int:
        return int(self.scores.shape[0])

    @classmethod
    def empty(cls) -> Detections:
        """No boxes: what a frame without detections gets."""
        return cls(np.zeros((0, 4), np.float32), np.zeros(0, np.float32))

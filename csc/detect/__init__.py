"""The 2D person detector: Darknet YOLOv3 / YOLOv3-tiny run in torch.

The only package of csc that imports torch. `Detections` is importable without torch;
`Detector` and `load_detector` import it on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from csc.detect.detections import Detections

if TYPE_CHECKING:
    from csc.detect.detector import Detector, load_detector

__all__ = ["Detections", "Detector", "load_detector", "set_threads"]


def set_threads(threads: int) -> None:
    """Run torch's CPU kernels in this process with THREADS intra-op threads."""
    torch: Any = importlib.import_module("torch")
    if torch.get_num_threads() != threads:
        torch.set_num_threads(threads)


def __getattr__(name: str) -> Any:
    if name in ("Detector", "load_detector"):
        return getattr(importlib.import_module("csc.detect.detector"), name)
    raise AttributeError(f"module 'csc.detect' has no attribute {name!r}")

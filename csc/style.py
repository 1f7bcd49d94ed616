"""One figure style for every plot csc draws (fonts, sizes, colours, print resolution)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import matplotlib as mpl
from matplotlib.figure import Figure

from csc.atomic import atomic_path
from csc.roads import RoadType

DPI = 200  # print resolution of the PNGs
SINGLE_COLUMN_IN = (4.8, 3.4)
WIDE_IN = (9.0, 4.8)
ROAD_COLOURS = {
    RoadType.SHARED.value: "#d95f02",
    RoadType.SEMI_SHARED.value: "#e6ab02",
    RoadType.REGULAR.value: "#1b9e77",
    RoadType.EXCLUDE.value: "#999999",
}
LAYER_COLOURS = {
    "driver": "#000000",
    "legal": "#7570b3",
    "context": "#1b9e77",
    "proximity": "#d95f02",
    "final": "#e7298a",
}
RC: dict[str, Any] = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "savefig.bbox": "tight",
    "savefig.dpi": DPI,
}


def figure(size_in: tuple[float, float] = SINGLE_COLUMN_IN, **kwargs: Any) -> Figure:
    """A new figure in csc's style, not attached to any GUI (safe in workers and CI)."""
    mpl.rcParams.update(cast(Any, RC))
    return Figure(figsize=size_in, layout="constrained", **kwargs)


def save(fig: Figure, path: Path, *, pdf: bool = False) -> Path:
    """Write FIG to PATH atomically (PNG, plus a PDF beside it when asked)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    if pdf:
        with atomic_path(path.with_suffix(".pdf")) as tmp:
            fig.savefig(tmp, format="pdf")
    return path

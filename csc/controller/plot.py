"""The replay's figures: the paper's timeline per drive and the histograms of final − driver."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from csc.roads import PROFILE_ROADS
from csc.style import LAYER_COLOURS, ROAD_COLOURS, WIDE_IN, figure

HIST_RANGE_KPH = (-25.0, 15.0)
PATH_COLOUR = "#6a3d9a"  # the path-aware proximity layer where the paper's is final's
LINESTYLES = ("-", "--", "-.", ":", (0, (5, 1, 1, 1)), (0, (1, 2)))


def _shade_roads(ax: Axes, t: npt.NDArray[np.float64], road: npt.NDArray[np.str_]) -> list[str]:
    """Shade each run of a road type; returns the road types drawn."""
    if t.size == 0:
        return []
    change = np.flatnonzero(road[1:] != road[:-1]) + 1
    starts = np.concatenate(([0], change))
    ends = np.concatenate((change, [t.size]))
    drawn = []
    for a, b in zip(starts, ends, strict=True):
        kind = str(road[a])
        if kind in ROAD_COLOURS:
            ax.axvspan(t[a], t[b - 1], color=ROAD_COLOURS[kind], alpha=0.12, lw=0)
            drawn.append(kind)
    return list(dict.fromkeys(drawn))


def _proximity_layers(tl: pd.DataFrame, scale: float) -> tuple[str, tuple[str, str] | None]:
    """The label of the timeline's proximity layer, and the column and label of the other
    layer (None in a timeline that has only one)."""
    if "path_proximity_kph" not in tl or "paper_proximity_kph" not in tl:
        return "proximity", None
    paper = f"proximity (paper, k = {scale:g})"
    if np.array_equal(tl["proximity_kph"], tl["paper_proximity_kph"], equal_nan=True):
        return paper, ("path_proximity_kph", "proximity (path layer)")
    return "proximity (path layer)", ("paper_proximity_kph", paper)


def timeline_figure(
    tl: pd.DataFrame, drive: str, window_s: tuple[float, float] | None = None
) -> Figure:
    """Speeds of the driver and each layer against time (top); 2D and 3D counts (bottom)."""
    scale = float(tl["scale"].iloc[0])
    tl = tl[tl["scale"] == scale]
    t0 = float(tl["t"].iloc[0])
    if window_s is not None:
        tl = tl[(tl["t"] - t0 >= window_s[0]) & (tl["t"] - t0 <= window_s[1])]
    t = tl["t"].to_numpy() - t0
    fig = figure((WIDE_IN[0], WIDE_IN[1] * 1.1))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2.2, 1))
    roads = _shade_roads(top, t, tl["road_type"].to_numpy().astype(str))
    top.plot(t, tl["legal_kph"], color=LAYER_COLOURS["legal"], lw=1.0, ls="--", label="legal")
    top.plot(
        t, tl["context_kph"], color=LAYER_COLOURS["context"], lw=3.0, alpha=0.55, label="context"
    )
    main, other = _proximity_layers(tl, scale)
    top.plot(t, tl["proximity_kph"], color=LAYER_COLOURS["proximity"], lw=1.0, label=main)
    if other is not None:  # the other proximity layer, for comparison (not in final)
        top.plot(t, tl[other[0]], color=PATH_COLOUR, lw=1.0, ls=":", label=other[1])
    top.plot(
        t,
        tl["final_kph"],
        color=LAYER_COLOURS["final"],
        lw=1.3,
        ls=(0, (4, 1.5)),
        label="final (controller)",
    )
    top.plot(t, tl["driver_kph"], color=LAYER_COLOURS["driver"], lw=1.2, label="driver")
    top.set_ylabel("speed (km/h)")
    top.set_ylim(0, max(30.0, float(np.nanmax(tl["legal_kph"].to_numpy())) + 3))
    handles, labels = top.get_legend_handles_labels()
    handles += [Patch(color=ROAD_COLOURS[r], alpha=0.3) for r in roads]
    labels += [f"{r} road" for r in roads]
    top.legend(handles, labels, loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    top.set_title(f"Drive {drive}: driver vs controller (k = {scale:g})")
    bottom.step(t, tl["n_2d"], where="post", color="#1f78b4", lw=1.0, label="2D persons (camera)")
    bottom.step(
        t, tl["n_3d"], where="post", color="#d95f02", lw=1.0, label="3D pedestrians (fused)"
    )
    bottom.set_ylabel("count")
    bottom.set_xlabel("time since start (s)")
    bottom.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    return fig


def histogram_figure(timelines: pd.DataFrame, scales: Sequence[float]) -> Figure:
    """Per road type, the distribution of final − driver, one curve per scale."""
    tl = timelines[np.isfinite(timelines["final_kph"]) & np.isfinite(timelines["driver_kph"])]
    roads = [r for r in PROFILE_ROADS if (tl["road_type"] == r).any()]
    roads = roads or ["all"]
    fig = figure((3.2 * len(roads) + 1.6, 3.2))
    axes = np.atleast_1d(fig.subplots(1, len(roads), sharey=True))
    bins = np.arange(HIST_RANGE_KPH[0], HIST_RANGE_KPH[1] + 0.5, 1.0)
    colours = [LAYER_COLOURS["final"], "#1b9e77", "#7570b3", "#d95f02", "#666666", "#e6ab02"]
    for ax, road in zip(axes, roads, strict=True):
        part = tl if road == "all" else tl[tl["road_type"] == road]
        for i, scale in enumerate(scales):
            diff = (part["final_kph"] - part["driver_kph"])[part["scale"] == scale]
            diff = np.clip(diff.to_numpy(), *HIST_RANGE_KPH)
            ax.hist(
                diff,
                bins=bins,
                density=True,
                histtype="step",
                lw=1.4,
                ls=LINESTYLES[i % len(LINESTYLES)],
                color=colours[i % len(colours)],
                label=f"k = {scale:g} (n={diff.size})",
            )
        ax.axvline(0, color="black", lw=0.8)
        ax.set_title(f"{road} road")
        ax.set_xlabel("final − driver (km/h)")
        ax.annotate(
            "← more conservative", (0.02, 0.95), xycoords="axes fraction", fontsize=7, va="top"
        )
    axes[0].set_ylabel("density (1/(km/h))")
    axes[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    return fig

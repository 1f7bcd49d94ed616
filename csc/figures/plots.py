"""Figures the paper lacks: which layer binds, and the 3D detector against range."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from csc.controller.final import LAYERS
from csc.roads import PROFILE_ROADS
from csc.style import LAYER_COLOURS, SINGLE_COLUMN_IN, figure

ROAD_ORDER = (*PROFILE_ROADS, "all")


def binding_figure(metrics: pd.DataFrame) -> Figure:
    """Share of time each layer set the final speed, per road type (panels) and scale (bars)."""
    share_cols = [f"share_{layer}" for layer in LAYERS]
    weighted = metrics.assign(**{c: metrics[c] * metrics["n_steps"] for c in share_cols})
    pooled = weighted.groupby(["road_type", "scale"], sort=True)[[*share_cols, "n_steps"]].sum()
    pooled[share_cols] = pooled[share_cols].div(pooled["n_steps"], axis=0)
    roads = [r for r in ROAD_ORDER if r in pooled.index.get_level_values(0)]
    fig = figure((2.6 * len(roads) + 1.6, SINGLE_COLUMN_IN[1]))
    axes = np.atleast_1d(fig.subplots(1, max(1, len(roads)), sharey=True))
    for ax, road in zip(axes, roads, strict=False):
        part = pooled.loc[road]
        x = np.arange(len(part))
        bottom = np.zeros(len(part))
        for layer, col in zip(LAYERS, share_cols, strict=True):
            h = part[col].to_numpy()
            ax.bar(x, h, bottom=bottom, color=LAYER_COLOURS[layer], width=0.7, label=layer)
            bottom += h
        ax.set_xticks(x, [f"{k:g}" for k in part.index])
        ax.set_xlabel("lateral scaling k")
        ax.set_title(f"{road} road" if road != "all" else "all roads")
        ax.set_ylim(0, 1.0)
        ax.grid(axis="x", visible=False)
    axes[0].set_ylabel("share of time binding")
    axes[-1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False, title="layer")
    return fig


def evaluation_figure(per_bin: pd.DataFrame) -> Figure:
    """Recall (left) and precision (right) of the 3D pedestrians against range, one line per
    run of `bench.pedestrians` (true boxes, detector boxes), before the sanity check."""
    raw = per_bin[per_bin["check"] == "raw"] if "check" in per_bin else per_bin
    runs = list(dict.fromkeys(raw["run"])) if "run" in raw else [""]
    fig = figure((SINGLE_COLUMN_IN[0] * 2, SINGLE_COLUMN_IN[1]))
    axes = fig.subplots(1, 2, sharey=True)
    colours = ("#1b9e77", "#7570b3", "#d95f02", "#666666")
    for i, run in enumerate(runs):
        part = raw[raw["run"] == run] if run else raw
        mid = (part["range_low_m"] + part["range_high_m"]) / 2
        for ax, col in zip(axes, ("recall", "precision"), strict=True):
            ax.plot(mid, part[col], "o-", color=colours[i % len(colours)], label=run or col)
    for ax, col in zip(axes, ("recall", "precision"), strict=True):
        ax.axvline(15.0, color="black", lw=0.6, ls=":")
        ax.set_xlabel("range from the vehicle (m)")
        ax.set_title(f"3D pedestrians: {col}")
        ax.set_ylim(0, 1.05)
    axes[0].set_ylabel("share")
    axes[1].legend(loc="center left", bbox_to_anchor=(1.02, 0.5), frameon=False)
    return fig

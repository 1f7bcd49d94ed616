"""Figures the paper lacks: which layer binds, and the 3D detector against range."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from csc.controller.final import LAYERS
from csc.style import LAYER_COLOURS, SINGLE_COLUMN_IN, figure

ROAD_ORDER = ("shared", "semi-shared", "regular", "all")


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


def evaluation_figure(per_bin: pd.DataFrame, title: str) -> Figure:
    """Precision and recall of the 3D pedestrians per range bin, with counts."""
    fig = figure(SINGLE_COLUMN_IN)
    ax = fig.add_subplot()
    mid = (per_bin["range_low_m"] + per_bin["range_high_m"]) / 2
    ax.plot(mid, per_bin["recall"], "o-", color="#1b9e77", label="recall")
    ax.plot(mid, per_bin["precision"], "s-", color="#d95f02", label="precision")
    for x, n in zip(mid, per_bin["n_true"], strict=True):
        ax.annotate(f"n={n}", (x, 0.02), ha="center", fontsize=6, color="#555555")
    ax.set_xlabel("range from the vehicle (m)")
    ax.set_ylabel("share")
    ax.set_ylim(0, 1.05)
    ax.set_title(title)
    ax.legend(frameon=False, loc="lower left")
    return fig

"""The paper's speed-profile figure: normalised stacked bars, one bar per density bin.

Stacks are the 5 KPH speed bins (colour from slow to fast, legend on the right); each bar
is labelled with its sample count; bars with too few samples are hatched.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import colormaps
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from csc.profile.table import Profile
from csc.segments import Segments
from csc.style import ROAD_COLOURS, SINGLE_COLUMN_IN, WIDE_IN, figure


def profile_figure(profile: Profile, title: str | None = None) -> Figure:
    """The stacked bar chart of one profile."""
    fig = figure((SINGLE_COLUMN_IN[0] + 1.2, SINGLE_COLUMN_IN[1]))
    ax = fig.add_subplot()
    tallies = profile.tallies
    bins = list(profile.table["density_bin"])
    speed_bins = list(dict.fromkeys(tallies["speed_bin"]))
    # Keep the legend short: only speed bins that hold samples somewhere.
    used = tallies.groupby("speed_bin", sort=False)["count"].sum()
    speed_bins = [b for b in speed_bins if used[b] > 0] or speed_bins[:1]
    frac = (
        tallies.pivot(index="density_bin", columns="speed_bin", values="fraction")
        .reindex(index=bins, columns=speed_bins)
        .fillna(0.0)
    )
    cmap = colormaps["viridis"]
    x = np.arange(len(bins))
    low = profile.table["low_samples"].to_numpy(bool)
    bottom = np.zeros(len(bins))
    for i, sb in enumerate(speed_bins):
        height = frac[sb].to_numpy()
        bars = ax.bar(
            x,
            height,
            bottom=bottom,
            width=0.7,
            color=cmap(i / max(1, len(speed_bins) - 1)),
            edgecolor="white",
            linewidth=0.5,
            label=f"{sb} km/h",
        )
        for bar, is_low in zip(bars, low, strict=True):
            if is_low:
                bar.set_hatch("///")
        bottom += height
    for xi, n in zip(x, profile.table["n_samples"], strict=True):
        ax.text(float(xi), 1.01, f"n={n}", ha="center", va="bottom", fontsize=7)
        if n == 0:
            ax.text(
                float(xi),
                0.5,
                "no samples",
                ha="center",
                va="center",
                fontsize=7,
                rotation=90,
                color="#777777",
            )
    ax.set_xticks(x, bins)
    ax.set_xlabel("pedestrian density (persons in the front camera)")
    ax.set_ylabel("fraction of frames")
    ax.set_ylim(0, 1.08)
    ax.grid(axis="x", visible=False)
    ax.set_title(title or f"Speed profile: {profile.road_type}")
    handles: list[Patch] = [
        Patch(facecolor=cmap(i / max(1, len(speed_bins) - 1)), label=f"{sb} km/h")
        for i, sb in enumerate(speed_bins)
    ][::-1]
    if low.any():
        handles.append(
            Patch(facecolor="white", edgecolor="#555555", hatch="///", label="few samples")
        )
    ax.legend(
        handles=handles,
        title="speed",
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        frameon=False,
    )
    return fig


def zones_figure(segments: Segments, tracks: dict[str, pd.DataFrame]) -> Figure:
    """The segments file's zones (filled by road type) under the drives' GPS tracks."""
    fig = figure(WIDE_IN)
    ax = fig.add_subplot()
    seen: set[str] = set()
    for zone in segments.zones:
        polygons = getattr(zone.geometry, "geoms", [zone.geometry])
        for poly in polygons:
            colour = ROAD_COLOURS[zone.road_type.value]
            label = zone.road_type.value if zone.road_type.value not in seen else None
            seen.add(zone.road_type.value)
            xs, ys = poly.exterior.xy
            ax.fill(xs, ys, color=colour, alpha=0.35, lw=0, label=label)
            ax.plot(xs, ys, color=colour, lw=0.8)
            for hole in poly.interiors:
                hx, hy = hole.xy
                ax.fill(hx, hy, color="white", lw=0)
                ax.plot(hx, hy, color=colour, lw=0.8, ls="--")
        c = zone.geometry.representative_point()
        ax.annotate(zone.name, (c.x, c.y), fontsize=6, ha="center", color="#333333")
    for drive, track in tracks.items():
        ok = track[["lon", "lat"]].dropna()
        ax.plot(ok["lon"], ok["lat"], lw=0.8, alpha=0.8, label=f"drive {drive}")
    ax.set_xlabel("longitude (°)")
    ax.set_ylabel("latitude (°)")
    ax.set_aspect(1.0 / np.cos(np.deg2rad(_mid_latitude(segments, tracks))))
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_title(f"Road-type zones: {Path(segments.source).name}")
    ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), frameon=False)
    return fig


def _mid_latitude(segments: Segments, tracks: dict[str, pd.DataFrame]) -> float:
    bounds = segments.bounds_lonlat()
    if bounds is not None:
        return (bounds[1] + bounds[3]) / 2
    lats = [t["lat"].dropna() for t in tracks.values()]
    values = pd.concat(lats) if lats else pd.Series(dtype=float)
    return float(values.mean()) if len(values) else 0.0

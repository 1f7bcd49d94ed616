"""The paper's findings, measured on a run: the profile against the paper, and the sweep.

Two tables for shared and semi-shared space together (the paper's grouping):

* `profile_against_paper`: the built profile's mean speed per density bin beside the
  paper's shared column, with the difference and the number of samples;
* `sweep_summary`: per lateral scaling factor k, the share of time each layer binds and
  mean(final − driver), pooled over the drives of `metrics.csv` weighted by their steps.

A third, `layers_summary`, sets the two proximity layers side by side (the paper's at every
k, the path-aware one): proximity binds, mean(final − driver), the share of time slower than
the driver by more than 2 kph and the progress ratio, from `csc replay`'s layers.csv.

`findings_markdown` renders them for `figures/findings.md` (and the README).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from csc.controller.compare import pooled
from csc.controller.final import LAYERS
from csc.profile.paper import DENSITY_BINS, PAPER_COLUMNS_KPH
from csc.roads import SHARED_ROADS


def profile_against_paper(profile: pd.DataFrame) -> pd.DataFrame:
    """PROFILE (density_bin, n_samples, mean_kph) beside the paper's shared column (kph)."""
    paper = dict(zip(DENSITY_BINS, PAPER_COLUMNS_KPH["shared"], strict=True))
    out = profile[["density_bin", "n_samples", "mean_kph"]].copy()
    out["paper_kph"] = [paper.get(str(b), np.nan) for b in out["density_bin"]]
    out["diff_kph"] = out["mean_kph"] - out["paper_kph"]
    return out.reset_index(drop=True)


def sweep_summary(metrics: pd.DataFrame, roads: Sequence[str] = SHARED_ROADS) -> pd.DataFrame:
    """Per scale: n_steps, share_<layer> for each layer, mean_diff_kph (final − driver).

    METRICS has `csc replay`'s metrics.csv columns; rows of ROADS are pooled, each weighted
    by its `n_steps`.
    """
    rows = metrics[metrics["road_type"].astype(str).isin(roads)]
    out = []
    for scale in sorted(rows["scale"].unique()):
        group = rows[rows["scale"] == scale]
        w = group["n_steps"].to_numpy(np.float64)
        total = float(w.sum())
        if total == 0:
            continue
        row: dict[str, float] = {"scale": float(scale), "n_steps": total}
        for layer in LAYERS:
            row[f"share_{layer}"] = float((group[f"share_{layer}"] * w).sum() / total)
        row["mean_diff_kph"] = float((group["mean_diff_kph"] * w).sum() / total)
        out.append(row)
    columns = ["scale", "n_steps", *(f"share_{layer}" for layer in LAYERS), "mean_diff_kph"]
    return pd.DataFrame(out, columns=columns)


def layers_summary(layers: pd.DataFrame, roads: Sequence[str] = SHARED_ROADS) -> pd.DataFrame:
    """LAYERS (`csc replay`'s layers.csv) pooled over ROADS and the drives: one row per
    layer and scale (the path layer's scale NaN), weighted by time."""
    rows = layers[layers["road_type"].astype(str).isin(roads)].assign(road_type="+".join(roads))
    table = pooled(rows)
    return table.drop(columns=["road_type"]).sort_values(
        ["layer", "scale"], kind="stable", na_position="last"
    )


def findings_markdown(
    profile: pd.DataFrame | None, sweep: pd.DataFrame, layers: pd.DataFrame | None = None
) -> str:
    """The tables as Markdown (the profile's only where one was built, the layers' where
    given)."""
    parts = ["# Findings: shared and semi-shared space\n"]
    if profile is not None:
        shown = profile.copy()
        shown["n_samples"] = shown["n_samples"].astype(int)
        shown = shown.round(2).rename(
            columns={
                "density_bin": "density",
                "n_samples": "samples",
                "mean_kph": "csc (km/h)",
                "paper_kph": "paper (km/h)",
                "diff_kph": "difference",
            }
        )
        parts += [
            "## Speed profile (detector counts) against the paper\n",
            _plain_markdown(shown),
        ]
    shown = sweep.copy()
    shown["n_steps"] = shown["n_steps"].astype(int)
    for layer in LAYERS:
        shown[f"share_{layer}"] = (100 * shown[f"share_{layer}"]).round(1)
    shown = shown.rename(columns={f"share_{layer}": f"{layer} binds %" for layer in LAYERS})
    parts += [
        "## Which layer binds, and final − driver, per lateral scaling factor k\n",
        _plain_markdown(
            shown.round(2).rename(columns={"mean_diff_kph": "mean(final − driver) km/h"})
        ),
    ]
    if layers is not None and len(layers):
        parts += ["## The two proximity layers\n", _plain_markdown(_layers_shown(layers))]
    return "\n".join(parts)


def _layers_shown(layers: pd.DataFrame) -> pd.DataFrame:
    names = [
        f"paper, k = {k:g}" if layer == "paper" else "path-aware"
        for layer, k in zip(layers["layer"], layers["scale"], strict=True)
    ]
    return pd.DataFrame(
        {
            "layer": names,
            "proximity binds %": (100 * layers["share_proximity"]).round(1).to_numpy(),
            "mean(final − driver) km/h": layers["mean_diff_kph"].round(2).to_numpy(),
            "slower than the driver by > 2 km/h %": (100 * layers["share_slower_2kph"])
            .round(1)
            .to_numpy(),
            "progress ∫final / ∫driver": layers["progress_ratio"].round(3).to_numpy(),
        }
    )


def _plain_markdown(table: pd.DataFrame) -> str:
    cols = [str(c) for c in table.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" for _ in cols) + "|"]
    for row in table.itertuples(index=False):
        pairs = zip(cols, row, strict=True)
        cells = (f"{v:+g}" if c == "difference" else _cell(v) for c, v in pairs)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _cell(value: object) -> str:
    return f"{value:g}" if isinstance(value, float | int | np.floating | np.integer) else str(value)

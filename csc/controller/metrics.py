"""How the controller compares with the human driver, per drive, road type and scale.

On every step where both the final and the driver's speed are defined:
`mean_diff_kph` and `median_diff_kph` of final − driver (negative: the controller is
slower, more conservative), `share_conservative` (share of time final < driver),
`mean_abs_diff_kph`, and the share of time each layer was the binding one. Road type
`all` pools every labelled stretch (not `exclude`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from csc.controller.final import LAYERS

METRIC_COLUMNS = (
    "drive",
    "road_type",
    "scale",
    "n_steps",
    "duration_s",
    "mean_diff_kph",
    "median_diff_kph",
    "share_conservative",
    "mean_abs_diff_kph",
    *(f"share_{layer}" for layer in LAYERS),
)
SKIP_ROADS = ("", "exclude")


def replay_metrics(timeline: pd.DataFrame, drive: str, step_s: float) -> pd.DataFrame:
    ok = np.isfinite(timeline["final_kph"].to_numpy()) & np.isfinite(
        timeline["driver_kph"].to_numpy()
    )
    road = timeline["road_type"].astype(str).to_numpy()
    ok &= ~np.isin(road, SKIP_ROADS)
    diff = (timeline["final_kph"] - timeline["driver_kph"]).to_numpy()[ok]
    binding = timeline["binding"].astype(str).to_numpy()[ok]
    frame = pd.DataFrame(
        {
            "road_type": road[ok],
            "scale": timeline["scale"].to_numpy()[ok],
            "diff": diff,
            "abs_diff": np.abs(diff),
            "conservative": diff < 0,
            **{f"share_{layer}": binding == layer for layer in LAYERS},
        }
    )
    pooled = pd.concat([frame, frame.assign(road_type="all")], ignore_index=True)
    agg = pooled.groupby(["road_type", "scale"], sort=True).agg(
        n_steps=("diff", "size"),
        mean_diff_kph=("diff", "mean"),
        median_diff_kph=("diff", "median"),
        share_conservative=("conservative", "mean"),
        mean_abs_diff_kph=("abs_diff", "mean"),
        **{f"share_{layer}": (f"share_{layer}", "mean") for layer in LAYERS},
    )
    out = agg.reset_index()
    out.insert(0, "drive", drive)
    out["duration_s"] = out["n_steps"] * step_s
    return out[list(METRIC_COLUMNS)]

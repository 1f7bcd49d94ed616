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
    tl = timeline[np.isfinite(timeline["final_kph"]) & np.isfinite(timeline["driver_kph"])]
    tl = tl[~tl["road_type"].isin(SKIP_ROADS)]
    pooled = tl.assign(road_type="all")
    rows = []
    for (road, scale), g in pd.concat([tl, pooled]).groupby(["road_type", "scale"], sort=True):
        diff = (g["final_kph"] - g["driver_kph"]).to_numpy()
        binding = g["binding"].to_numpy()
        rows.append(
            {
                "drive": drive,
                "road_type": road,
                "scale": scale,
                "n_steps": len(g),
                "duration_s": len(g) * step_s,
                "mean_diff_kph": float(diff.mean()),
                "median_diff_kph": float(np.median(diff)),
                "share_conservative": float((diff < 0).mean()),
                "mean_abs_diff_kph": float(np.abs(diff).mean()),
                **{f"share_{layer}": float((binding == layer).mean()) for layer in LAYERS},
            }
        )
    return pd.DataFrame(rows, columns=list(METRIC_COLUMNS))

"""The two proximity layers side by side: how conservative each makes the controller.

Per drive and road type (and `all`), for the paper's layer at every scale k and for the
path-aware layer, over the steps where the layer's final speed and the driver's are
defined:

* `share_proximity`: the share of time the proximity layer binds (sets the final speed);
* `mean_diff_kph`: mean(final − driver);
* `share_slower_2kph`: the share of time the controller is slower than the driver by more
  than 2 kph (`SLOWER_KPH`);
* `progress_ratio`: ∫final dt / ∫driver dt, the distance the controller would cover over
  the distance the driver covered (1: as far; below: it holds the car back).

The path layer does not depend on k; its rows have `scale` NaN.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from csc.controller.final import binding_codes
from csc.controller.metrics import SKIP_ROADS

SLOWER_KPH = 2.0
LAYER_COLUMNS = (
    "drive",
    "road_type",
    "layer",
    "scale",
    "n_steps",
    "duration_s",
    "share_proximity",
    "mean_diff_kph",
    "share_slower_2kph",
    "progress_ratio",
)
PROXIMITY_CODE = 3  # csc.controller.final.BINDING_NAMES.index("proximity")


def _rows(
    part: pd.DataFrame, layer: str, scale: float, drive: str, step_s: float
) -> list[dict[str, object]]:
    prox = part[f"{layer}_proximity_kph"].to_numpy(np.float64)
    final = part[f"{layer}_final_kph"].to_numpy(np.float64)
    driver = part["driver_kph"].to_numpy(np.float64)
    legal = part["legal_kph"].to_numpy(np.float64)
    context = part["context_kph"].to_numpy(np.float64)
    road = part["road_type"].astype(str).to_numpy()
    binds = binding_codes(legal, context, prox) == PROXIMITY_CODE
    ok = np.isfinite(final) & np.isfinite(driver) & ~np.isin(road, SKIP_ROADS)
    rows = []
    for name in sorted({*np.unique(road[ok]), "all"}):
        sel = ok & ((road == name) if name != "all" else True)
        n = int(sel.sum())
        if n == 0:
            continue
        diff = final[sel] - driver[sel]
        driven = float(driver[sel].sum())
        rows.append(
            {
                "drive": drive,
                "road_type": name,
                "layer": layer,
                "scale": scale,
                "n_steps": n,
                "duration_s": n * step_s,
                "share_proximity": float(binds[sel].mean()),
                "mean_diff_kph": float(diff.mean()),
                "share_slower_2kph": float((diff < -SLOWER_KPH).mean()),
                "progress_ratio": float(final[sel].sum() / driven) if driven > 0 else np.nan,
            }
        )
    return rows


def layer_comparison(timeline: pd.DataFrame, drive: str, step_s: float) -> pd.DataFrame:
    """One drive's TIMELINE (every scale) as one row per road type, layer and scale."""
    rows: list[dict[str, object]] = []
    scales = pd.unique(timeline["scale"])
    for k in scales:
        rows += _rows(timeline[timeline["scale"] == k], "paper", float(k), drive, step_s)
    if len(scales):
        first = timeline[timeline["scale"] == scales[0]]
        rows += _rows(first, "path", np.nan, drive, step_s)
    return pd.DataFrame(rows, columns=list(LAYER_COLUMNS))


def pooled(layers: pd.DataFrame) -> pd.DataFrame:
    """LAYERS (rows of several drives) pooled per road type, layer and scale, weighted by
    time (the progress ratio pools as a ratio of sums)."""
    if layers.empty:
        return layers.copy()
    w = layers["n_steps"].astype(float)
    frame = layers.assign(
        _w=w,
        _prox=layers["share_proximity"] * w,
        _diff=layers["mean_diff_kph"] * w,
        _slow=layers["share_slower_2kph"] * w,
    )
    keys = ["road_type", "layer", "scale"]
    g = frame.groupby(keys, dropna=False, sort=True)
    out = g[["_w", "_prox", "_diff", "_slow", "duration_s"]].sum()
    # progress: sum(final)/sum(driver) per drive is not additive; weight by time instead
    prog = (frame["progress_ratio"] * frame["_w"]).groupby(
        [frame[k] for k in keys], dropna=False, sort=True
    ).sum() / out["_w"]
    return pd.DataFrame(
        {
            "n_steps": out["_w"].astype(int),
            "duration_s": out["duration_s"],
            "share_proximity": out["_prox"] / out["_w"],
            "mean_diff_kph": out["_diff"] / out["_w"],
            "share_slower_2kph": out["_slow"] / out["_w"],
            "progress_ratio": prog,
        }
    ).reset_index()

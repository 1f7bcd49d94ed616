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
    """One row per road type (and `all`) and scale; a loop over those groups, not steps."""
    final = timeline["final_kph"].to_numpy(np.float64)
    driver = timeline["driver_kph"].to_numpy(np.float64)
    road_codes, road_names = pd.factorize(timeline["road_type"], sort=True)
    scale_codes, scale_values = pd.factorize(timeline["scale"], sort=True)
    bind_codes, bind_names = pd.factorize(timeline["binding"])
    skip = np.isin(np.asarray(road_names, dtype=str), SKIP_ROADS)
    ok = np.isfinite(final) & np.isfinite(driver) & (road_codes >= 0)
    ok &= ~skip[np.clip(road_codes, 0, None)]
    diff = (final - driver)[ok]
    rc, sc, bc = road_codes[ok], scale_codes[ok], bind_codes[ok]
    layer_code = {
        layer: list(bind_names).index(layer) if layer in bind_names else -1 for layer in LAYERS
    }
    roads = [(i, str(n)) for i, n in enumerate(road_names) if not skip[i]]
    rows = []
    for r_idx, road in sorted([*roads, (-1, "all")], key=lambda r: r[1]):
        in_road = rc == r_idx if r_idx >= 0 else np.ones(rc.shape, dtype=bool)
        for s_idx, scale in enumerate(scale_values):
            sel = in_road & (sc == s_idx)
            n = int(sel.sum())
            if n == 0:
                continue
            d = diff[sel]
            binding = np.bincount(bc[sel], minlength=len(bind_names))
            rows.append(
                {
                    "drive": drive,
                    "road_type": road,
                    "scale": float(scale),
                    "n_steps": n,
                    "duration_s": n * step_s,
                    "mean_diff_kph": float(d.mean()),
                    "median_diff_kph": float(np.median(d)),
                    "share_conservative": float((d < 0).mean()),
                    "mean_abs_diff_kph": float(np.abs(d).mean()),
                    **{
                        f"share_{layer}": float(binding[c] / n) if c >= 0 else 0.0
                        for layer, c in layer_code.items()
                    },
                }
            )
    return pd.DataFrame(rows, columns=list(METRIC_COLUMNS))

"""Precision and recall of the 3D pedestrians against ground truth (synthetic drives).

Per lidar scan, fused matches and true pedestrians are paired one to one by position
(the assignment of least total distance, scipy's `linear_sum_assignment`, pairs farther
apart than `max_error_m` are not pairs). A true pedestrian *should* be found when the
camera shows it (it has a true box in the frame fused with the scan) and the lidar hits it
(`min_points` returns or more). Then, per range bin (horizontal range from base_link):

* recall: found / should-be-found pedestrians;
* precision: matches paired with any true pedestrian / all matches (binned by the
  match's range);
* median position error (m) of the paired matches.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.optimize import linear_sum_assignment

RANGE_BINS_M = (0.0, 5.0, 10.0, 15.0, 20.0, 30.0, 50.0)
EVAL_COLUMNS = (
    "range_bin",
    "range_low_m",
    "range_high_m",
    "n_true",
    "n_found",
    "recall",
    "n_matches",
    "n_correct",
    "precision",
    "median_error_m",
)


def pair_scan(
    match_xy: npt.NDArray[np.float64], true_xy: npt.NDArray[np.float64], max_error_m: float
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """(match index, truth index, distance) of the pairs of one scan."""
    if len(match_xy) == 0 or len(true_xy) == 0:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty, np.empty(0)
    dist = np.hypot(
        match_xy[:, None, 0] - true_xy[None, :, 0], match_xy[:, None, 1] - true_xy[None, :, 1]
    )
    rows, cols = linear_sum_assignment(np.where(dist <= max_error_m, dist, 1e6))
    ok = dist[rows, cols] <= max_error_m
    return rows[ok].astype(np.intp), cols[ok].astype(np.intp), dist[rows[ok], cols[ok]]


def evaluate(
    matches: pd.DataFrame,
    truth: pd.DataFrame,
    *,
    max_error_m: float = 1.0,
    range_bins_m: Sequence[float] = RANGE_BINS_M,
) -> pd.DataFrame:
    """Per range bin, recall, precision and position error.

    MATCHES: `t` (scan time), `x`, `y`, `range` (base_link). TRUTH: per scan and person,
    `t`, `person_id`, `x`, `y`, `range_m`, `should_find` (bool).
    """
    m_t = matches["t"].to_numpy(np.float64)
    t_t = truth["t"].to_numpy(np.float64)
    found = np.zeros(len(truth), dtype=bool)
    correct = np.zeros(len(matches), dtype=bool)
    error = np.full(len(matches), np.nan)
    m_xy = matches[["x", "y"]].to_numpy(np.float64)
    t_xy = truth[["x", "y"]].to_numpy(np.float64)
    for t in np.unique(np.concatenate([m_t, t_t])):  # one iteration per scan
        mi = np.flatnonzero(np.isclose(m_t, t, atol=1e-6, rtol=0))
        ti = np.flatnonzero(np.isclose(t_t, t, atol=1e-6, rtol=0))
        a, b, d = pair_scan(m_xy[mi], t_xy[ti], max_error_m)
        found[ti[b]] = True
        correct[mi[a]] = True
        error[mi[a]] = d
    edges = np.asarray(range_bins_m, dtype=np.float64)
    should = truth["should_find"].to_numpy(bool)
    t_bin = np.digitize(truth["range_m"].to_numpy(np.float64), edges) - 1
    m_bin = np.digitize(matches["range"].to_numpy(np.float64), edges) - 1
    rows = []
    for k in range(len(edges) - 1):
        tk = (t_bin == k) & should
        mk = m_bin == k
        n_true, n_found = int(tk.sum()), int((found & tk).sum())
        n_m, n_c = int(mk.sum()), int((correct & mk).sum())
        errs = error[mk & correct]
        rows.append(
            {
                "range_bin": f"{edges[k]:g}-{edges[k + 1]:g} m",
                "range_low_m": edges[k],
                "range_high_m": edges[k + 1],
                "n_true": n_true,
                "n_found": n_found,
                "recall": n_found / n_true if n_true else np.nan,
                "n_matches": n_m,
                "n_correct": n_c,
                "precision": n_c / n_m if n_m else np.nan,
                "median_error_m": float(np.median(errs)) if errs.size else np.nan,
            }
        )
    return pd.DataFrame(rows, columns=list(EVAL_COLUMNS))


def summary(per_bin: pd.DataFrame, within_m: float = 15.0) -> dict[str, float]:
    """Recall, precision and median error pooled over the bins within WITHIN_M and beyond."""
    out: dict[str, float] = {}
    for name, part in (
        (f"within {within_m:g} m", per_bin[per_bin["range_high_m"] <= within_m]),
        (f"beyond {within_m:g} m", per_bin[per_bin["range_low_m"] >= within_m]),
    ):
        n_true, n_m = part["n_true"].sum(), part["n_matches"].sum()
        out[f"recall {name}"] = part["n_found"].sum() / n_true if n_true else np.nan
        out[f"precision {name}"] = part["n_correct"].sum() / n_m if n_m else np.nan
    return out

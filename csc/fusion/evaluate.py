"""Precision and recall of the 3D pedestrians against ground truth (synthetic drives).

Per lidar scan, fused matches and true pedestrians are paired one to one by position
(the assignment of least total distance, scipy's `linear_sum_assignment`; pairs farther
apart than `max_error_m` are not pairs). A true pedestrian *should* be found when the
camera shows it (it has a true box in the frame fused with the scan) and the lidar hits it
(`min_box_points` returns or more). Pairing is done in two rounds: first with the
pedestrians that should be found, then the matches left over with the others (a match on
someone the lidar barely sees, or the camera hides, is no false positive, and it cannot
take a visible pedestrian's pair). Then, per range bin (horizontal range from base_link):

* recall: found / should-be-found pedestrians (binned by the true range);
* precision: matches paired with any true pedestrian / all matches (binned by the
  match's range);
* median position error (m) of the paired matches (binned by the match's range).

Matches and pedestrians beyond the last bin edge are not counted. Scans are told apart by
their time `t`: rows less than `SAME_SCAN_S` apart are the same scan.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.optimize import linear_sum_assignment

from csc.errors import CscError

F64 = npt.NDArray[np.float64]
Bool = npt.NDArray[np.bool_]
Index = npt.NDArray[np.intp]

RANGE_BINS_M = (0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0, 40.0)
SAME_SCAN_S = 1e-3
MATCH_COLUMNS = ("t", "x", "y", "range")
TRUTH_COLUMNS = ("t", "x", "y", "range_m", "should_find")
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


class EvaluationError(CscError):
    """Tables that cannot be scored (a missing column, bad range bins)."""


@dataclass(frozen=True, slots=True, eq=False)
class Pairing:
    """Per truth row whether it was `found`; per match whether it is `correct`, its error."""

    found: Bool
    correct: Bool
    error_m: F64


def pair_scan(match_xy: F64, true_xy: F64, max_error_m: float) -> tuple[Index, Index, F64]:
    """(match index, truth index, distance) of the pairs of one scan."""
    if len(match_xy) == 0 or len(true_xy) == 0:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty, np.empty(0)
    dist = np.hypot(
        match_xy[:, None, 0] - true_xy[None, :, 0], match_xy[:, None, 1] - true_xy[None, :, 1]
    )
    # a non-pair costs more than any set of pairs: the most pairs first, then the nearest
    cost = np.where(dist <= max_error_m, dist, 1e6 + max_error_m * (len(dist) + 1))
    rows, cols = linear_sum_assignment(cost)
    ok = dist[rows, cols] <= max_error_m
    return rows[ok].astype(np.intp), cols[ok].astype(np.intp), dist[rows[ok], cols[ok]]


def _check(frame: pd.DataFrame, columns: Sequence[str], what: str) -> None:
    missing = [c for c in columns if c not in frame.columns]
    if missing:
        raise EvaluationError(f"evaluate: the {what} table lacks column(s) {', '.join(missing)}")


def scan_keys(*times: F64) -> list[npt.NDArray[np.int64]]:
    """One integer per scan for each array of times (rows < SAME_SCAN_S apart share one)."""
    every = np.concatenate(times) if times else np.empty(0)
    order = np.sort(every)
    starts = order[np.concatenate([[True], np.diff(order) >= SAME_SCAN_S])] if order.size else order
    out = []
    for t in times:
        key = np.searchsorted(starts, t + SAME_SCAN_S / 2, side="right") - 1
        out.append(key.astype(np.int64))
    return out


def _groups(key: npt.NDArray[np.int64]) -> dict[int, Index]:
    if key.size == 0:
        return {}
    order = np.argsort(key, kind="stable")
    uniq, first = np.unique(key[order], return_index=True)
    return {int(k): g for k, g in zip(uniq, np.split(order, first[1:]), strict=True)}


def pair(matches: pd.DataFrame, truth: pd.DataFrame, *, max_error_m: float = 1.0) -> Pairing:
    """Pair each scan's matches with its true pedestrians (module docstring: two rounds)."""
    _check(matches, MATCH_COLUMNS, "matches")
    _check(truth, TRUTH_COLUMNS, "truth")
    m_key, t_key = scan_keys(matches["t"].to_numpy(np.float64), truth["t"].to_numpy(np.float64))
    m_xy = matches[["x", "y"]].to_numpy(np.float64)
    t_xy = truth[["x", "y"]].to_numpy(np.float64)
    should = truth["should_find"].to_numpy(bool)
    found = np.zeros(len(truth), dtype=bool)
    correct = np.zeros(len(matches), dtype=bool)
    error = np.full(len(matches), np.nan)
    by_truth = _groups(t_key)
    for key, mi in _groups(m_key).items():  # one iteration per scan with matches
        ti = by_truth.get(key, np.empty(0, dtype=np.intp))
        left = mi
        for part in (ti[should[ti]], ti[~should[ti]]):
            a, b, d = pair_scan(m_xy[left], t_xy[part], max_error_m)
            found[part[b]] = True
            correct[left[a]] = True
            error[left[a]] = d
            left = np.setdiff1d(left, left[a])
    return Pairing(found=found & should, correct=correct, error_m=error)


def _edges(range_bins_m: Sequence[float]) -> F64:
    edges = np.asarray(range_bins_m, dtype=np.float64)
    if edges.ndim != 1 or len(edges) < 2 or not (np.diff(edges) > 0).all():
        raise EvaluationError(
            f"evaluate: range bins {list(range_bins_m)} must be 2 or more increasing edges"
        )
    return edges


def per_bin(
    matches: pd.DataFrame,
    truth: pd.DataFrame,
    pairing: Pairing,
    range_bins_m: Sequence[float] = RANGE_BINS_M,
) -> pd.DataFrame:
    """The EVAL_COLUMNS table of a pairing, one row per range bin."""
    edges = _edges(range_bins_m)
    should = truth["should_find"].to_numpy(bool)
    t_bin = np.digitize(truth["range_m"].to_numpy(np.float64), edges) - 1
    m_bin = np.digitize(matches["range"].to_numpy(np.float64), edges) - 1
    rows = []
    for k in range(len(edges) - 1):
        tk = (t_bin == k) & should
        mk = m_bin == k
        n_true, n_found = int(tk.sum()), int((pairing.found & tk).sum())
        n_m, n_c = int(mk.sum()), int((pairing.correct & mk).sum())
        errs = pairing.error_m[mk & pairing.correct]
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


def evaluate(
    matches: pd.DataFrame,
    truth: pd.DataFrame,
    *,
    max_error_m: float = 1.0,
    range_bins_m: Sequence[float] = RANGE_BINS_M,
) -> pd.DataFrame:
    """Per range bin, recall, precision and position error.

    MATCHES: `t` (scan time), `x`, `y`, `range` (base_link). TRUTH: per scan and person,
    `t`, `x`, `y`, `range_m`, `should_find` (bool).
    """
    _edges(range_bins_m)
    pairing = pair(matches, truth, max_error_m=max_error_m)
    return per_bin(matches, truth, pairing, range_bins_m)


def median_error_m(matches: pd.DataFrame, pairing: Pairing, low_m: float, high_m: float) -> float:
    """The median error of the paired matches with a range in [low_m, high_m)."""
    r = matches["range"].to_numpy(np.float64)
    sel = pairing.correct & (r >= low_m) & (r < high_m)
    return float(np.median(pairing.error_m[sel])) if sel.any() else float("nan")


def summary(per_bin: pd.DataFrame, within_m: float = 15.0) -> dict[str, float]:
    """Recall and precision pooled over the bins within WITHIN_M and beyond.

    Pooled counts, not means of the bins' ratios; a part without a single pedestrian (or
    match) gives NaN. WITHIN_M should be a bin edge (a straddling bin counts in neither).
    """
    out: dict[str, float] = {}
    for name, part in (
        (f"within {within_m:g} m", per_bin[per_bin["range_high_m"] <= within_m]),
        (f"beyond {within_m:g} m", per_bin[per_bin["range_low_m"] >= within_m]),
    ):
        n_true, n_m = int(part["n_true"].sum()), int(part["n_matches"].sum())
        out[f"recall {name}"] = float(part["n_found"].sum() / n_true) if n_true else np.nan
        out[f"precision {name}"] = float(part["n_correct"].sum() / n_m) if n_m else np.nan
    return out

"""Joining time series: values sampled at some times, read at others (pure numpy).

Extraction joins GPS fixes to odometry rows with it; the profile and the replay read the
odometry at frame and step times.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def join_by_time(t_s: F64, fix_t_s: F64, values: F64, *, max_gap_s: float) -> F64:
    """`values` (one per fix, (m,) or (m, k)) linearly interpolated at times `t_s`.

    Fixes with a non-finite time or value are ignored. A time gets a value only between
    two fixes at most `max_gap_s` apart (or exactly at a fix); before the first fix, after
    the last and inside longer gaps it is NaN.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    ft = np.asarray(fix_t_s, dtype=np.float64)
    fv = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(fv) if fv.ndim == 1 else np.isfinite(fv).all(axis=1)
    ok = finite & np.isfinite(ft)
    if not ok.all():
        ft, fv = ft[ok], fv[ok]
    if ft.size > 1 and not (ft[1:] >= ft[:-1]).all():  # tables are written sorted: rare
        order = np.argsort(ft, kind="stable")
        ft, fv = ft[order], fv[order]
    shape = (len(t_s), *fv.shape[1:])
    if len(ft) == 0:
        return np.full(shape, np.nan)
    right = np.searchsorted(ft, t_s, side="right")
    lo = np.clip(right - 1, 0, len(ft) - 1)
    hi = np.clip(right, 0, len(ft) - 1)
    gap = ft[hi] - ft[lo]
    between = (right > 0) & (right < len(ft)) & (gap <= max_gap_s)
    at_fix = (right > 0) & (t_s == ft[lo])
    weight = np.where(gap > 0, (t_s - ft[lo]) / np.where(gap > 0, gap, 1.0), 0.0)
    if fv.ndim > 1:
        weight = weight[:, None]
    out = fv[lo] + weight * (fv[hi] - fv[lo])
    valid = between | at_fix
    if fv.ndim > 1:
        valid = valid[:, None]
    return np.asarray(np.where(valid, out, np.nan).reshape(shape), dtype=np.float64)

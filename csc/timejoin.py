"""Joining time series: values sampled at some times, read at others (pure numpy).

Extraction joins GPS fixes to odometry rows with it; the profile and the replay read the
odometry at frame and step times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Bracket:
    """Where each time falls among sorted fix times: the fixes either side, the weight of the
    later one, and whether the time gets a value (a gap of at most max_gap_s, or at a fix)."""

    lo: npt.NDArray[np.intp]
    hi: npt.NDArray[np.intp]
    weight: F64
    valid: npt.NDArray[np.bool_]

    @classmethod
    def of(cls, t_s: F64, fix_t_s: F64, max_gap_s: float) -> Bracket:
        """The bracket of times T_S among FIX_T_S (finite, sorted ascending, at least one)."""
        ft = fix_t_s
        right = np.searchsorted(ft, t_s, side="right")
        lo = np.clip(right - 1, 0, len(ft) - 1)
        hi = np.clip(right, 0, len(ft) - 1)
        t_lo = ft[lo]
        gap = ft[hi] - t_lo
        between = (right > 0) & (right < len(ft)) & (gap <= max_gap_s)
        at_fix = (right > 0) & (t_s == t_lo)
        weight = np.where(gap > 0, (t_s - t_lo) / np.where(gap > 0, gap, 1.0), 0.0)
        return cls(lo, hi, weight, between | at_fix)

    def interpolate(self, values: F64) -> F64:
        """VALUES (one per fix, finite) linearly interpolated; NaN where a time gets none."""
        v_lo = values[self.lo]
        out = v_lo + self.weight * (values[self.hi] - v_lo)
        return np.asarray(np.where(self.valid, out, np.nan), dtype=np.float64)


def join_series(
    t_s: F64, fix_t_s: F64, series: Sequence[Sequence[F64]], *, max_gap_s: float
) -> list[list[F64]]:
    """Each series of value columns (one value per fix each) interpolated at times `t_s`.

    A series is a group of columns sampled together (lat and lon of a GPS fix): a fix with a
    non-finite time, or a non-finite value in any column of the series, is ignored for that
    series. A time gets a value only between two of the series' fixes at most `max_gap_s`
    apart (or exactly at one); before the first fix, after the last and inside longer gaps
    it is NaN. Series that keep every fix share one search of the fix times.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    ft_all = np.asarray(fix_t_s, dtype=np.float64)
    t_ok = np.isfinite(ft_all)
    shared: Bracket | None = None
    out = []
    for columns in series:
        cols = [np.asarray(c, dtype=np.float64) for c in columns]
        ok = t_ok.copy()
        for c in cols:
            ok &= np.isfinite(c)
        ft = ft_all
        if not ok.all():
            ft, cols = ft[ok], [c[ok] for c in cols]
        if ft.size > 1 and not (ft[1:] >= ft[:-1]).all():  # tables are written sorted: rare
            order = np.argsort(ft, kind="stable")
            ft, cols = ft[order], [c[order] for c in cols]
        if len(ft) == 0:
            out.append([np.full(t_s.shape, np.nan) for _ in cols])
            continue
        if ft is ft_all:  # every fix kept, in order: the same bracket for each such series
            shared = shared or Bracket.of(t_s, ft, max_gap_s)
            bracket = shared
        else:
            bracket = Bracket.of(t_s, ft, max_gap_s)
        out.append([bracket.interpolate(c) for c in cols])
    return out


def join_by_time(t_s: F64, fix_t_s: F64, values: F64, *, max_gap_s: float) -> F64:
    """`values` (one per fix, (m,) or (m, k)) linearly interpolated at times `t_s`.

    Fixes with a non-finite time or value are ignored. A time gets a value only between
    two fixes at most `max_gap_s` apart (or exactly at a fix); before the first fix, after
    the last and inside longer gaps it is NaN. (`join_series` joins several at once.)
    """
    fv = np.asarray(values, dtype=np.float64)
    if fv.ndim == 1:
        return join_series(t_s, fix_t_s, [[fv]], max_gap_s=max_gap_s)[0][0]
    shape = (len(np.asarray(t_s)), *fv.shape[1:])
    flat = fv.reshape(fv.shape[0], int(np.prod(fv.shape[1:])))
    (cols,) = join_series(t_s, fix_t_s, [list(flat.T)], max_gap_s=max_gap_s)
    if not cols:
        return np.full(shape, np.nan)
    return np.asarray(np.column_stack(cols).reshape(shape), dtype=np.float64)

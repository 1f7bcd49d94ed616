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
        right = np.searchsorted(fix_t_s, t_s, side="right")
        hi = np.minimum(right, len(fix_t_s) - 1)
        lo = np.maximum(right - 1, 0)
        t_lo = fix_t_s[lo]
        gap = fix_t_s[hi] - t_lo
        after_first = right > 0
        between = after_first & (right < len(fix_t_s)) & (gap <= max_gap_s)
        at_fix = after_first & (t_s == t_lo)
        apart = gap > 0
        weight = np.where(apart, (t_s - t_lo) / np.where(apart, gap, 1.0), 0.0)
        return cls(lo, hi, weight, between | at_fix)

    def interpolate(self, values: F64) -> F64:
        """VALUES (one per fix, finite) linearly interpolated; NaN where a time gets none."""
        v_lo = values[self.lo]
        out = np.asarray(v_lo + self.weight * (values[self.hi] - v_lo), dtype=np.float64)
        out[~self.valid] = np.nan
        return out


def join_series(
    t_s: F64, fix_t_s: F64, series: Sequence[Sequence[F64]], *, max_gap_s: float
) -> list[list[F64]]:
    """Each series of value columns (one value per fix each) interpolated at times `t_s`.

    A series is a group of columns sampled together (lat and lon of a GPS fix): a fix with a
    non-finite time, or a non-finite value in any column of the series, is ignored for that
    series. A time gets a value only between two of the series' fixes at most `max_gap_s`
    apart (or exactly at one); before the first fix, after the last and inside longer gaps
    it is NaN. Fixes may come in any order (fixes at the same time keep their order in the
    table: at that time and just after it, the last of them counts). Series that keep every fix
    share one search of the fix times.
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    ft_all = np.asarray(fix_t_s, dtype=np.float64)
    t_ok = np.isfinite(ft_all)
    every_t = bool(t_ok.all())
    in_order: bool | None = None  # whether ft_all is sorted: checked once, if needed
    shared: Bracket | None = None
    out = []
    for columns in series:
        cols = [np.asarray(c, dtype=np.float64) for c in columns]
        ok = _usable_fixes(cols, t_ok, every_t)
        if ok is None and len(ft_all):
            in_order = _ascending(ft_all) if in_order is None else in_order
            if in_order:  # every fix kept, in order: one bracket for every such series
                shared = Bracket.of(t_s, ft_all, max_gap_s) if shared is None else shared
                out.append([shared.interpolate(c) for c in cols])
                continue
        ft = ft_all
        if ok is not None:
            ft, cols = ft_all[ok], [c[ok] for c in cols]
        out.append(_join(t_s, ft, cols, max_gap_s))
    return out


def _usable_fixes(
    cols: list[F64], t_ok: npt.NDArray[np.bool_], every_t: bool
) -> npt.NDArray[np.bool_] | None:
    """The fixes with a finite time (T_OK; EVERY_T: all) and finite COLS; None: all."""
    if not cols:
        return None if every_t else t_ok
    ok = np.isfinite(cols[0])
    for c in cols[1:]:
        ok &= np.isfinite(c)
    if not every_t:
        ok &= t_ok
    return None if ok.all() else ok


def _ascending(t: F64) -> bool:
    return bool(t.size < 2 or (t[1:] >= t[:-1]).all())


def _join(t_s: F64, ft: F64, cols: list[F64], max_gap_s: float) -> list[F64]:
    """COLS (finite, one value per fix) at T_S among the finite fix times FT (any order)."""
    if not _ascending(ft):  # tables are written sorted: rare
        order = np.argsort(ft, kind="stable")
        ft, cols = ft[order], [c[order] for c in cols]
    if len(ft) == 0:
        return [np.full(t_s.shape, np.nan) for _ in cols]
    bracket = Bracket.of(t_s, ft, max_gap_s)
    return [bracket.interpolate(c) for c in cols]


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

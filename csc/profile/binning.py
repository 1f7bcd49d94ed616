"""Density bins (person counts) and speed bins (KPH) of the speed profile."""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

_LOOKUP_MAX = 4096  # counts up to this are binned through a table of every count


@dataclass(frozen=True, slots=True)
class DensityBins:
    """Lower edges of the density bins: (0, 3, 6, 9) gives 0-2, 3-5, 6-8, 9+."""

    edges: tuple[int, ...]

    @classmethod
    def of(cls, edges: Sequence[int]) -> DensityBins:
        """Bins of lower EDGES (person counts); ValueError unless they start at 0 and increase."""
        e = tuple(int(x) for x in edges)
        if not e or e[0] != 0 or any(b <= a for a, b in itertools.pairwise(e)):
            raise ValueError(f"density bin edges must start at 0 and increase: {list(edges)}")
        return cls(e)

    @property
    def labels(self) -> tuple[str, ...]:
        """Each bin's label: `0-2`, `3`, …, and the open top bin `9+`."""
        inner = [
            f"{lo}-{hi - 1}" if hi - 1 > lo else f"{lo}"
            for lo, hi in zip(self.edges, self.edges[1:], strict=False)
        ]
        return (*inner, f"{self.edges[-1]}+")

    def codes(self, counts: npt.ArrayLike) -> npt.NDArray[np.intp]:
        """Index into `labels` of each count (counts below 0 are an error)."""
        c = np.asarray(counts)
        if c.size and (c.min() < 0):
            raise ValueError("person counts must be >= 0")
        edges = np.asarray(self.edges)
        if c.dtype.kind in "iu" and c.size > _LOOKUP_MAX and c.max() <= _LOOKUP_MAX:
            # many small integer counts: one bin per possible count, then a gather
            lookup = np.searchsorted(edges, np.arange(int(c.max()) + 1), side="right") - 1
            return np.asarray(lookup[c], dtype=np.intp)
        return np.searchsorted(edges, c, side="right") - 1

    def code_of(self, count: int) -> int:
        """Index into `labels` of one person count (>= 0): `codes` for a scalar."""
        return bisect.bisect_right(self.edges, count) - 1

    def label_of(self, counts: npt.ArrayLike) -> npt.NDArray[np.str_]:
        """The bin label of each person count (ValueError for a negative count)."""
        return np.asarray(self.labels)[self.codes(counts)]


@dataclass(frozen=True, slots=True)
class SpeedBins:
    """Speed bins of `width_kph`: [0, 5), [5, 10), ...; the top bin holds everything above."""

    width_kph: float
    n_bins: int

    @classmethod
    def covering(cls, width_kph: float, max_kph: float) -> SpeedBins:
        """Bins of WIDTH_KPH (km/h), enough that MAX_KPH falls in the last one (at least one)."""
        n = max(1, int(np.floor(max(max_kph, 0.0) / width_kph)) + 1)
        return cls(width_kph, n)

    @property
    def labels(self) -> tuple[str, ...]:
        """Each bin's label in km/h: `0-5`, `5-10`, …"""
        w = self.width_kph
        return tuple(f"{_fmt(i * w)}-{_fmt((i + 1) * w)}" for i in range(self.n_bins))

    def lower_kph(self) -> npt.NDArray[np.float64]:
        """Each bin's lower edge (km/h)."""
        return np.arange(self.n_bins, dtype=np.float64) * float(self.width_kph)

    def codes(self, speed_kph: npt.ArrayLike) -> npt.NDArray[np.intp]:
        """Index of each speed's bin (km/h): below 0 in the first, above the top in the last.

        Speeds must not be NaN (their index is meaningless).
        """
        s = np.maximum(np.asarray(speed_kph, dtype=np.float64), 0.0)
        return np.minimum((s // self.width_kph).astype(np.intp), self.n_bins - 1)


def _fmt(x: float) -> str:
    return f"{x:g}"

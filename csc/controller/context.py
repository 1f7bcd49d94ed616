"""The context layer: the profile's speed for the current person count and road type.

A `ContextTable` maps each road type to one speed per density bin. Built profiles are
named after the road types they hold (`shared`, or a group such as `shared+semi-shared`):
a road type takes the profile built for it alone, else a group that contains it, else
(only when asked: `[controller] profile_fallback`) the paper's table. Steps on unlabelled
or `exclude` stretches, and bins a profile has no samples for, have no context speed
(NaN: the final speed is then the minimum of the other layers).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.errors import CscError
from csc.profile.binning import DensityBins
from csc.profile.paper import DENSITY_BINS, PAPER_KPH

F64 = npt.NDArray[np.float64]


class ContextError(CscError):
    """The profiles lack a road type the drive visits."""


@dataclass(frozen=True)
class ContextTable:
    """The context layer's table: a speed (km/h) per density bin for each road type.

    `source` says which built profile each road type's speeds came from (`paper` for the
    paper's table).
    """

    bins: DensityBins
    kph: Mapping[str, tuple[float, ...]]  # road type → speed per density bin
    source: Mapping[str, str]  # road type → the profile it came from ("paper" for the default)

    def lookup_kph(self, road_type: npt.ArrayLike, n_persons: npt.ArrayLike) -> F64:
        """Each step's context speed (NaN on road types without a table, or no count)."""
        road = np.asarray(road_type).astype(str)
        counts = np.asarray(n_persons, dtype=np.float64)
        out = np.full(road.shape, np.nan)
        known = np.isfinite(counts)
        codes = self.bins.codes(np.where(known, counts, 0).astype(np.int64))
        for name, values in self.kph.items():
            rows = (road == name) & known
            out[rows] = np.asarray(values, dtype=np.float64)[codes[rows]]
        return out


def paper_context(bins: DensityBins) -> ContextTable:
    """The paper's table for each road type; ContextError unless BINS are its 0-2, 3-5, 6-8, 9+."""
    if bins.labels != DENSITY_BINS:
        raise ContextError(
            f"the paper's table has the bins {', '.join(DENSITY_BINS)}; [profile] density_bins "
            f"{list(bins.edges)} needs profiles built with them (csc profile)"
        )
    return ContextTable(bins, dict(PAPER_KPH), dict.fromkeys(PAPER_KPH, "paper"))


def context_from_profiles(
    tables: Mapping[str, pd.DataFrame],
    bins: DensityBins,
    needed: Iterable[str],
    *,
    fallback: bool,
) -> ContextTable:
    """The context table for the road types NEEDED from built profile TABLES.

    TABLES maps a profile's name (its road type or group, e.g. `shared+semi-shared`) to its
    table (columns density_bin, mean_kph).
    """
    kph: dict[str, tuple[float, ...]] = {}
    source: dict[str, str] = {}
    paper = paper_context(bins) if fallback else None
    for road in sorted(set(needed)):
        name = _profile_for(road, tables)
        if name is not None:
            kph[road] = _speeds(tables[name], bins, name)
            source[road] = name
        elif paper is not None and road in paper.kph:
            kph[road], source[road] = paper.kph[road], "paper"
        else:
            have = ", ".join(sorted(tables)) or "none"
            raise ContextError(
                f"no speed profile for road type {road} (built profiles: {have}); run "
                f"`csc profile --road {road}`, or set [controller] profile_fallback = true "
                "to use the paper's table"
            )
    return ContextTable(bins, kph, source)


def _profile_for(road: str, tables: Mapping[str, pd.DataFrame]) -> str | None:
    if road in tables:
        return road
    groups = sorted((n for n in tables if road in n.split("+")), key=lambda n: n.count("+"))
    return groups[0] if groups else None


def _speeds(table: pd.DataFrame, bins: DensityBins, name: str) -> tuple[float, ...]:
    by_bin = dict(zip(table["density_bin"].astype(str), table["mean_kph"], strict=True))
    missing = [b for b in bins.labels if b not in by_bin]
    if missing:
        raise ContextError(
            f"profile {name} has no density bin {missing[0]}: it was built with other "
            "[profile] density_bins; rebuild it with csc profile"
        )
    return tuple(float(by_bin[b]) for b in bins.labels)

"""The speed profile: per density bin, how fast the human drove (the context layer's table).

Each sample is one detector frame: its person count and the vehicle speed at that time.
Per density bin the table holds `n_samples`, `mean_kph` (the lookup value), `std_kph`
(sample standard deviation), a 95% confidence interval of the mean (Student's t) and
`low_samples` (fewer than `min_samples`: flagged, drawn hatched, never silently trusted).
The tallies count samples per density bin × 5 KPH speed bin, with the fraction of the
density bin's samples (what the stacked bars draw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy import stats

from csc.config import ProfileConfig
from csc.profile.binning import DensityBins, SpeedBins

TABLE_COLUMNS = (
    "road_type",
    "density_bin",
    "n_samples",
    "mean_kph",
    "std_kph",
    "ci95_low_kph",
    "ci95_high_kph",
    "low_samples",
)
TALLY_COLUMNS = (
    "road_type",
    "density_bin",
    "speed_bin",
    "speed_low_kph",
    "speed_high_kph",
    "count",
    "fraction",
)


@dataclass(frozen=True)
class Profile:
    """One road type's (or group's) profile: the lookup table and the tallies behind it."""

    road_type: str
    table: pd.DataFrame
    tallies: pd.DataFrame

    def lookup_kph(self) -> dict[str, float]:
        """Density bin label → mean speed (km/h; NaN for a bin without samples)."""
        return dict(zip(self.table["density_bin"], self.table["mean_kph"], strict=True))


def build_profile(
    n_persons: npt.ArrayLike,
    speed_kph: npt.ArrayLike,
    config: ProfileConfig,
    road_type: str,
) -> Profile:
    """The profile of one set of samples (vectorised: bincount, no loop over samples)."""
    counts = np.asarray(n_persons)
    speed = np.asarray(speed_kph, dtype=np.float64)
    if counts.shape != speed.shape:
        raise ValueError("n_persons and speed_kph must have the same length")
    dbins = DensityBins.of(config.density_bins)
    nd = len(dbins.labels)
    d = dbins.codes(counts)
    n = np.bincount(d, minlength=nd).astype(np.int64)
    total = np.bincount(d, weights=speed, minlength=nd)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / n
        sq = np.bincount(d, weights=(speed - mean[d]) ** 2 if d.size else speed, minlength=nd)
        std = np.sqrt(sq / (n - 1))
        half = stats.t.ppf(0.975, np.maximum(n - 1, 1)) * std / np.sqrt(n)
    std = np.where(n > 1, std, np.nan)
    half = np.where(n > 1, half, np.nan)
    table = pd.DataFrame(
        {
            "road_type": road_type,
            "density_bin": list(dbins.labels),
            "n_samples": n,
            "mean_kph": np.where(n > 0, mean, np.nan),
            "std_kph": std,
            "ci95_low_kph": mean - half,
            "ci95_high_kph": mean + half,
            "low_samples": n < config.min_samples,
        },
        columns=list(TABLE_COLUMNS),
    )
    sbins = SpeedBins.covering(config.speed_bin_kph, float(speed.max()) if speed.size else 0.0)
    ns = sbins.n_bins
    s = sbins.codes(speed)
    grid = np.bincount(d * ns + s, minlength=nd * ns).reshape(nd, ns)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = grid / grid.sum(axis=1, keepdims=True)
    low = sbins.lower_kph()
    tallies = pd.DataFrame(
        {
            "road_type": road_type,
            "density_bin": np.repeat(dbins.labels, ns),
            "speed_bin": np.tile(sbins.labels, nd),
            "speed_low_kph": np.tile(low, nd),
            "speed_high_kph": np.tile(low + sbins.width_kph, nd),
            "count": grid.ravel(),
            "fraction": np.nan_to_num(frac.ravel()),
        },
        columns=list(TALLY_COLUMNS),
    )
    return Profile(road_type, table, tallies)

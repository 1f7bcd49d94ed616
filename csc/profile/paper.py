"""The paper's speed profile (Jiang, Worrall, Shan), the context layer's default.

`profiles/paper.csv` holds the same numbers for users; a test keeps the two equal. The
paper groups shared and semi-shared spaces together ("shared"), so semi-shared road uses
the shared column.
"""

from __future__ import annotations

import pandas as pd

DENSITY_BINS = ("0-2", "3-5", "6-8", "9+")
PAPER_KPH: dict[str, tuple[float, ...]] = {
    "shared": (14.7, 13.0, 11.1, 8.5),
    "semi-shared": (14.7, 13.0, 11.1, 8.5),
    "regular": (20.0, 19.7, 18.2, 18.8),
}


def paper_table() -> pd.DataFrame:
    """The paper's table in the profile's long form: road_type, density_bin, mean_kph."""
    rows = [
        {"road_type": road, "density_bin": label, "mean_kph": kph}
        for road, values in PAPER_KPH.items()
        for label, kph in zip(DENSITY_BINS, values, strict=True)
    ]
    return pd.DataFrame(rows, columns=["road_type", "density_bin", "mean_kph"])

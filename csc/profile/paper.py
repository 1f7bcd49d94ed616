"""The paper's speed table (Jiang, Worrall, Shan): its density bins and mean speeds.

The one owner of the paper's numbers. The config's default density bins, the context
layer's default table and the synthetic driver take them from here; `profiles/paper.csv`
is a copy for users that a test keeps equal to `paper_table()`. The table has two
columns, shared (shared and semi-shared space together: `csc.roads.PAPER_GROUPS`) and
regular; `PAPER_KPH` gives each profile road type its group's column. Nothing heavy is
imported here: the config (and so `csc --help`) imports this module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from csc.roads import PROFILE_ROADS, paper_group

if TYPE_CHECKING:
    import pandas as pd

DENSITY_EDGES: tuple[int, ...] = (0, 3, 6, 9)  # lower edges of the paper's density bins
DENSITY_BINS = ("0-2", "3-5", "6-8", "9+")  # their labels (DensityBins.of(DENSITY_EDGES))
# The paper's table by its groups (km/h per density bin).
PAPER_COLUMNS_KPH: dict[str, tuple[float, ...]] = {
    "shared": (14.7, 13.0, 11.1, 8.5),
    "regular": (20.0, 19.7, 18.2, 18.8),
}
# ... by profile road type: semi-shared road takes the shared column.
PAPER_KPH: dict[str, tuple[float, ...]] = {
    str(road): PAPER_COLUMNS_KPH[paper_group(road)] for road in PROFILE_ROADS
}


def paper_table() -> pd.DataFrame:
    """The paper's table in the profile's long form: road_type, density_bin, mean_kph."""
    import pandas as pd  # noqa: PLC0415 - the config imports this module; pandas is heavy

    rows = [
        {"road_type": road, "density_bin": label, "mean_kph": kph}
        for road, values in PAPER_KPH.items()
        for label, kph in zip(DENSITY_BINS, values, strict=True)
    ]
    return pd.DataFrame(rows, columns=["road_type", "density_bin", "mean_kph"])

"""The local metric frame of the synthetic campus and its GPS coordinates.

x east, y north in metres about an origin near the University of Sydney; lat/lon by an
equirectangular projection, which is exact to centimetres over the route's few hundred
metres.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]

ORIGIN_LAT_DEG = -33.888
ORIGIN_LON_DEG = 151.19
ORIGIN_ALT_M = 42.0
EARTH_RADIUS_M = 6_378_137.0


def to_lat_lon(x_m: npt.ArrayLike, y_m: npt.ArrayLike) -> tuple[F64, F64]:
    """Local (x east, y north) metres → (lat, lon) degrees."""
    x = np.asarray(x_m, dtype=np.float64)
    y = np.asarray(y_m, dtype=np.float64)
    lat = ORIGIN_LAT_DEG + np.degrees(y / EARTH_RADIUS_M)
    lon = ORIGIN_LON_DEG + np.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(ORIGIN_LAT_DEG))))
    return lat, lon

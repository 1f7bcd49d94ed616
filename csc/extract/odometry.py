"""The odometry table's columns from the pass's raw arrays: heading, speed in km/h, the GPS
position joined by time, rows sorted by time.

Pure numpy: no files, no bag library, no threads. Times are float64 seconds on the bag's
clock.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from csc.config import ExtractConfig
from csc.timejoin import join_by_time
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]

RAW_COLUMNS = ("t", "t_receive", "speed_mps", "yaw_rate", "x", "y", "qx", "qy", "qz", "qw")
"""The columns the pass gathers per odometry message (all float64)."""

GPS_COLUMNS = ("t", "lat", "lon")
"""The columns the pass gathers per GPS fix (all float64)."""


def yaw_from_quaternion(xyzw: F64) -> F64:
    """Heading (rad, about z) of (n, 4) quaternions x, y, z, w; NaN rows stay NaN."""
    x, y, z, w = xyzw[:, 0], xyzw[:, 1], xyzw[:, 2], xyzw[:, 3]
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def gps_at(t: F64, gps: Mapping[str, F64], *, max_gap_s: float) -> F64:
    """(n, 2) latitude and longitude at each time T, joined by time from the GPS fixes
    (GPS_COLUMNS); NaN where no fix is within MAX_GAP_S."""
    fixes = np.stack([gps["lat"], gps["lon"]], axis=1)
    return join_by_time(t, gps["t"], fixes, max_gap_s=max_gap_s)


def odometry_columns(
    raw: Mapping[str, F64], gps: Mapping[str, F64], config: ExtractConfig
) -> tuple[dict[str, F64], int]:
    """The odometry table's columns (csc.tables ODOMETRY) from the RAW_COLUMNS of each
    message in bag (receive) order and the GPS fixes, and how many header stamps went back.

    Header stamps that go backwards are sorted into place (a stable sort), since every later
    stage reads the table as a time series sorted by `t`.
    """
    t, speed, yaw_rate = raw["t"], raw["speed_mps"], raw["yaw_rate"]
    quat = np.stack([raw["qx"], raw["qy"], raw["qz"], raw["qw"]], axis=1)
    latlon = gps_at(t, gps, max_gap_s=config.gps_max_gap_s)
    columns = {
        "t": t,
        "t_receive": raw["t_receive"],
        "speed_mps": speed,
        "speed_kph": speed * MPS_TO_KPH,
        "yaw_rate": yaw_rate,
        "x": raw["x"],
        "y": raw["y"],
        "yaw": yaw_from_quaternion(quat),
        "lat": latlon[:, 0],
        "lon": latlon[:, 1],
    }
    if t.size > 1 and not (t[1:] >= t[:-1]).all():
        order = np.argsort(t, kind="stable")
        return {name: values[order] for name, values in columns.items()}, int(
            (t[1:] < t[:-1]).sum()
        )
    return columns, 0

"""Profile samples: one per detector frame, with the vehicle's speed and road type then.

A frame's speed is the odometry speed linearly interpolated at the frame's time; frames
outside the odometry's time span, or in a gap of it longer than `max_gap_s`, give no
sample. Its position is the GPS fix interpolated the same way (NaN without a fix nearby),
and its road type comes from the segments file (`csc.segments.label_rows`). Samples with a
negative speed (reversing) are dropped: the profile describes driving forward.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.segments import UNLABELLED, Segments, label_rows

SAMPLE_COLUMNS = ("drive", "t", "n_persons", "speed_kph", "lat", "lon", "road_type")
MAX_GAP_S = 1.0


def interpolate_at(
    t_query: npt.NDArray[np.float64],
    t: npt.NDArray[np.float64],
    values: npt.NDArray[np.float64],
    max_gap_s: float = MAX_GAP_S,
) -> npt.NDArray[np.float64]:
    """VALUES (sampled at sorted T, NaNs ignored) at T_QUERY; NaN where no data is near."""
    ok = np.isfinite(values) & np.isfinite(t)
    if not ok.all():
        t, values = t[ok], values[ok]
    out = np.full(t_query.shape, np.nan)
    if t.size == 0:
        return out
    if t.size > 1 and not (t[1:] >= t[:-1]).all():  # tables are written sorted: rarely taken
        order = np.argsort(t, kind="stable")
        t, values = t[order], values[order]
    right = np.clip(np.searchsorted(t, t_query, side="left"), 0, t.size - 1)
    left = np.clip(right - 1, 0, t.size - 1)
    exact = t[right] == t_query
    inside = (t_query >= t[0]) & (t_query <= t[-1])
    near = exact | ((t[right] - t[left]) <= max_gap_s)
    keep = inside & near
    out[keep] = np.interp(t_query[keep], t, values)
    return out


def drive_samples(
    drive: str,
    frames: pd.DataFrame,
    odometry: pd.DataFrame,
    segments: Segments | None,
    camera: str,
) -> pd.DataFrame:
    """The samples of one drive's front camera (CAMERA) frames."""
    f = frames[frames["camera"] == camera] if "camera" in frames else frames
    t_f = f["t"].to_numpy(np.float64)
    t_o = odometry["t"].to_numpy(np.float64)
    speed = interpolate_at(t_f, t_o, odometry["speed_kph"].to_numpy(np.float64))
    lat = _column_at(t_f, odometry, "lat")
    lon = _column_at(t_f, odometry, "lon")
    if segments is None:
        road = np.full(t_f.shape, UNLABELLED)
    else:
        road = label_rows(segments, lon, lat, t_f, drive).road_type
    out = pd.DataFrame(
        {
            "drive": drive,
            "t": t_f,
            "n_persons": f["n_persons"].to_numpy(np.int64),
            "speed_kph": speed,
            "lat": lat,
            "lon": lon,
            "road_type": road,
        },
        columns=list(SAMPLE_COLUMNS),
    )
    keep = np.isfinite(speed) & (speed >= 0)
    return out.loc[keep].reset_index(drop=True)


def _column_at(
    t_query: npt.NDArray[np.float64], table: pd.DataFrame, name: str
) -> npt.NDArray[np.float64]:
    if name not in table:
        return np.full(t_query.shape, np.nan)
    return interpolate_at(t_query, table["t"].to_numpy(np.float64), table[name].to_numpy(float))

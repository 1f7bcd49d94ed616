"""Profile samples: one per detector frame, with the vehicle's speed and road type then.

A frame's speed is the odometry speed linearly interpolated at the frame's time; frames
outside the odometry's time span, or in a gap of it longer than `max_gap_s`, give no
sample. Its position is the GPS fix interpolated the same way (NaN without a fix nearby),
and its road type comes from the segments file (`csc.segments.label_rows`). Samples with a
negative speed (reversing) are dropped: the profile describes driving forward.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from csc.segments import UNLABELLED, Segments, label_rows
from csc.timejoin import join_by_time

SAMPLE_COLUMNS = ("drive", "t", "n_persons", "speed_kph", "lat", "lon", "road_type")
MAX_GAP_S = 1.0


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
    speed = join_by_time(t_f, t_o, odometry["speed_kph"].to_numpy(np.float64), max_gap_s=MAX_GAP_S)
    if {"lat", "lon"} <= set(odometry.columns):  # one join for both: fixes have both or none
        fixes = np.column_stack([odometry["lat"].to_numpy(np.float64), odometry["lon"]])
        lat, lon = join_by_time(t_f, t_o, fixes, max_gap_s=MAX_GAP_S).T
    else:
        lat = lon = np.full(t_f.shape, np.nan)
    if segments is None:
        road = np.full(t_f.shape, UNLABELLED)
    else:
        road = label_rows(segments, lon, lat, t_f, drive).road_type
    out = pd.DataFrame(
        {
            "drive": pd.Categorical.from_codes(np.zeros(t_f.size, np.int8), pd.Index([drive])),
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

"""Profile samples: one per detector frame, with the vehicle's speed and road type then.

A frame's speed is the odometry speed linearly interpolated at the frame's time; frames
outside the odometry's time span, or in a gap of it longer than `max_gap_s`, give no
sample. Its position is the GPS fix interpolated the same way (NaN without a fix nearby),
and its road type comes from the segments file (`csc.segments.label_rows`). Samples with a
negative speed (reversing) are dropped: the profile describes driving forward.

Per drive the samples are arrays (`DriveSamples`, the road type as a code into
`ROAD_LABELS`); `samples_frame` makes one table of many drives at the end.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa

from csc.roads import ROAD_LABELS, UNLABELLED
from csc.segments import Segments, label_items, road_codes
from csc.timejoin import join_series

SAMPLE_COLUMNS = ("drive", "t", "n_persons", "speed_kph", "lat", "lon", "road_type")
MAX_GAP_S = 1.0
F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class DriveSamples:
    """One drive's samples, column by column; `road` indexes `ROAD_LABELS`."""

    t: F64
    n_persons: npt.NDArray[np.int64]
    speed_kph: F64
    lat: F64
    lon: F64
    road: npt.NDArray[np.int8]

    def __len__(self) -> int:
        return len(self.t)


def sample_arrays(
    drive: str,
    frames: pd.DataFrame,
    odometry: pd.DataFrame,
    segments: Segments | None,
    camera: str,
) -> DriveSamples:
    """The samples of one drive's front camera (CAMERA) frames, as arrays."""
    t_f = frames["t"].to_numpy(np.float64)
    n_persons = frames["n_persons"].to_numpy(np.int64)
    if "camera" in frames:
        front = (frames["camera"] == camera).to_numpy(bool)
        t_f, n_persons = t_f[front], n_persons[front]
    t_o = odometry["t"].to_numpy(np.float64)
    series = [[odometry["speed_kph"].to_numpy(np.float64)]]
    gps = {"lat", "lon"} <= set(odometry.columns)
    if gps:  # one series for both: fixes have both or none
        series.append([odometry["lat"].to_numpy(np.float64), odometry["lon"].to_numpy(np.float64)])
    joined = join_series(t_f, t_o, series, max_gap_s=MAX_GAP_S)
    speed = joined[0][0]
    lat, lon = joined[1] if gps else (np.full(t_f.shape, np.nan), np.full(t_f.shape, np.nan))
    keep = np.flatnonzero(np.isfinite(speed) & (speed >= 0))
    t_k, lat, lon = t_f[keep], lat[keep], lon[keep]
    if segments is None:
        road = np.full(keep.shape, ROAD_LABELS.index(UNLABELLED), dtype=np.int8)
    else:
        road = road_codes(segments, label_items(segments, lon, lat, t_k, drive))
    return DriveSamples(t_k, n_persons[keep], speed[keep], lat, lon, road)


def samples_frame(drives: Sequence[str], parts: Sequence[DriveSamples]) -> pd.DataFrame:
    """One table (SAMPLE_COLUMNS) of the samples of DRIVES (one part each, in order).

    `drive` is a categorical of the drive names (no string per row); `road_type` a string
    column made from the codes in one pass.
    """
    sizes = [len(p) for p in parts]
    codes_of_drive = np.repeat(np.arange(len(parts), dtype=np.int32), sizes)
    drive = pd.Categorical.from_codes(codes_of_drive, pd.Index(list(drives)))  # codes narrowed

    def cat(name: str, dtype: type[np.generic]) -> npt.NDArray[np.generic]:
        return np.concatenate([getattr(p, name) for p in parts] or [np.empty(0, dtype)])

    codes = cat("road", np.int8)
    road = pa.array(ROAD_LABELS, pa.large_string()).take(pa.array(codes))
    return pd.DataFrame(
        {
            "drive": drive,
            "t": cat("t", np.float64),
            "n_persons": cat("n_persons", np.int64),
            "speed_kph": cat("speed_kph", np.float64),
            "lat": cat("lat", np.float64),
            "lon": cat("lon", np.float64),
            "road_type": pd.array(road, dtype="str"),
        },
        columns=list(SAMPLE_COLUMNS),
        copy=False,
    )


def drive_samples(
    drive: str,
    frames: pd.DataFrame,
    odometry: pd.DataFrame,
    segments: Segments | None,
    camera: str,
) -> pd.DataFrame:
    """The samples of one drive's front camera (CAMERA) frames (SAMPLE_COLUMNS)."""
    return samples_frame([drive], [sample_arrays(drive, frames, odometry, segments, camera)])

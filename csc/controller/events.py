"""The driver's braking events for a person, and whether a proximity layer answers them.

Two sources of events:

* a synthetic drive's truth frames (`<stem>.truth.frames.parquet`) say when the driver
  braked and for whom (`truth_braking_events`);
* a real drive has only the driver's speed: a run of steps decelerating at least
  `[tune] brake_decel_mps2` for at least `brake_min_s` (`speed_braking_events`); whom it
  was for is asked of the people in the path (`in_path_events`).

An event *for a person in the path* is one whose person (on a real drive: any person) is
in the car's path during the event's first second, as csc.controller.safety asks it (no
margins), with the car at the speed it would drive without slowing for anyone: the lower
of its legal and context speeds (the driver's own speed already holds its braking).

A layer *answers* an event when its proximity speed is defined and below the context
speed (the legal limit where there is no context) within `response_s` of its start.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.config import Config
from csc.controller.safety import in_path_steps
from csc.controller.timeline import Placed, Track
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]
Bool = npt.NDArray[np.bool_]
MERGE_S = 1.0  # braking runs closer than this are one event
RESPONSE_S = 1.0  # a layer must respond within this of an event's start
IN_PATH_S = 1.0  # the person must be in the path within this of the event's start
EVENT_COLUMNS = ("t_start", "t_end", "person_id", "road_type", "min_person_limit_kph", "n_frames")


def _runs(flag: Bool, t: F64, merge_s: float) -> list[list[int]]:
    """The [start, end) index runs of FLAG over sorted times T, runs closer than MERGE_S merged."""
    edges = np.diff(np.concatenate(([0], flag.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[list[int]] = []
    for a, b in zip(starts, ends, strict=True):  # one iteration per run
        if runs and t[a] - t[runs[-1][1] - 1] < merge_s:
            runs[-1][1] = int(b)
        else:
            runs.append([int(a), int(b)])
    return runs


def truth_braking_events(
    frames: pd.DataFrame, merge_s: float = MERGE_S, *, person_binds: bool = True
) -> pd.DataFrame:
    """The driver's braking-for-a-person events of one synthetic drive's truth FRAMES.

    A braking frame: `gap_person_id >= 0` and `person_limit_kph < target_kph` (the person
    caps the command below the table); with PERSON_BINDS, also `person_limit_kph <=
    feature_limit_kph` where that column exists (the person, not a turn or bump ahead, is
    the lower cap). An event is a maximal run of braking frames, runs separated by less than
    MERGE_S merged. Columns: `t_start`, `t_end` (first and last braking frame), `person_id`
    and `road_type` at the start, `min_person_limit_kph`, `n_frames` (braking frames).
    """
    f = frames.sort_values("t", kind="stable").reset_index(drop=True)
    brake = (f["person_limit_kph"] < f["target_kph"]) & (f["gap_person_id"] >= 0)
    if person_binds and "feature_limit_kph" in f:
        brake &= f["person_limit_kph"] <= f["feature_limit_kph"]
    t = f["t"].to_numpy(np.float64)
    flag = brake.to_numpy(bool)
    limit = f["person_limit_kph"].to_numpy(np.float64)
    rows = [
        {
            "t_start": t[a],
            "t_end": t[b - 1],
            "person_id": int(f["gap_person_id"].iloc[a]),
            "road_type": str(f["road_type"].iloc[a]),
            "min_person_limit_kph": float(limit[a:b][flag[a:b]].min()),
            "n_frames": int(flag[a:b].sum()),
        }
        for a, b in _runs(flag, t, merge_s)
    ]
    return pd.DataFrame(rows, columns=list(EVENT_COLUMNS))


def speed_braking_events(
    t: F64,
    speed_kph: F64,
    road_type: npt.NDArray[np.str_],
    *,
    decel_mps2: float,
    min_s: float,
    merge_s: float = MERGE_S,
) -> pd.DataFrame:
    """The driver's braking events from its speed alone (a real drive): runs of steps
    decelerating at least DECEL_MPS2 (over the step's central difference) for at least MIN_S.
    `person_id` is -1 (any person); `min_person_limit_kph` is the lowest speed in the run."""
    if t.size < 3:
        return pd.DataFrame(columns=list(EVENT_COLUMNS))
    accel = np.gradient(np.nan_to_num(speed_kph, nan=0.0) / MPS_TO_KPH, t)
    flag = np.isfinite(speed_kph) & (accel <= -decel_mps2)
    rows = []
    for a, b in _runs(flag, t, 0.0):
        if t[b - 1] - t[a] + (t[1] - t[0]) < min_s:
            continue
        rows.append(
            {
                "t_start": t[a],
                "t_end": t[b - 1],
                "person_id": -1,
                "road_type": str(road_type[a]),
                "min_person_limit_kph": float(np.nanmin(speed_kph[a:b])),
                "n_frames": int(b - a),
            }
        )
    events = pd.DataFrame(rows, columns=list(EVENT_COLUMNS))
    if len(events) > 1:  # runs closer than MERGE_S are one event
        gap = events["t_start"].to_numpy()[1:] - events["t_end"].to_numpy()[:-1]
        group = np.concatenate(([0], np.cumsum(gap >= merge_s)))
        events = events.groupby(group).agg(
            t_start=("t_start", "first"),
            t_end=("t_end", "last"),
            person_id=("person_id", "first"),
            road_type=("road_type", "first"),
            min_person_limit_kph=("min_person_limit_kph", "min"),
            n_frames=("n_frames", "sum"),
        )
    return events.reset_index(drop=True)


def any_in_window(t: F64, flag: Bool, starts: F64, within_s: float) -> Bool:
    """Per start, whether FLAG holds at some T in [start, start + WITHIN_S] (T sorted)."""
    cum = np.concatenate(([0], np.cumsum(np.asarray(flag, dtype=np.int64))))
    lo = np.searchsorted(t, starts, side="left")
    hi = np.searchsorted(t, starts + within_s, side="right")
    return np.asarray(cum[hi] - cum[lo] > 0, dtype=bool)


def slows_below(proximity_kph: F64, context_kph: F64, legal_kph: F64) -> Bool:
    """Per step: the proximity speed defined and below the context speed (below the legal
    limit where the context is undefined)."""
    ref = np.where(np.isfinite(context_kph), context_kph, legal_kph)
    return np.asarray(np.isfinite(proximity_kph) & (proximity_kph < ref), dtype=bool)


def answered(events: pd.DataFrame, t: F64, slows: Bool, within_s: float = RESPONSE_S) -> Bool:
    """Per event, whether the layer slows the car (SLOWS per step: `slows_below`) within
    WITHIN_S of its start (T: the steps, sorted)."""
    return any_in_window(t, slows, events["t_start"].to_numpy(np.float64), within_s)


def in_path_events(
    events: pd.DataFrame,
    track: Track,
    people: pd.DataFrame,
    unslowed_kph: F64,
    config: Config,
    *,
    placed: Placed | None = None,
) -> Bool:
    """Per event, whether its person (person_id -1: anyone) of PEOPLE (truth_tracks, or the
    drive's own tracks) is in the car's path within IN_PATH_S of its start, the car at
    UNSLOWED_KPH (the lower of its legal and context speeds; PLACED: PEOPLE on the paths)."""
    if events.empty:
        return np.zeros(0, dtype=bool)
    steps = in_path_steps(unslowed_kph, track, people, config, placed)
    out = []
    for start, pid in zip(events["t_start"], events["person_id"], strict=True):  # per event
        sel = (steps.t_s >= start) & (steps.t_s <= start + IN_PATH_S)
        if pid >= 0:
            sel &= steps.person_id == pid
        out.append(bool(sel.any()))
    return np.asarray(out, dtype=bool)

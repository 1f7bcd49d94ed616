"""The driver's braking events (truth frames, or the speed alone) and the window test."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from csc.controller.events import any_in_window, speed_braking_events, truth_braking_events


def _braking(rows: list[tuple[float, float, float, int]]) -> pd.DataFrame:
    f = pd.DataFrame(rows, columns=["t", "person_limit_kph", "target_kph", "gap_person_id"])
    return f.assign(road_type="shared")


def test_braking_events_merge_runs_less_than_a_second_apart() -> None:
    inf = math.inf
    frames = _braking(
        [
            (0.0, inf, 14.7, -1),
            (0.1, 10.0, 14.7, 4),  # event 1 starts
            (0.2, 8.0, 14.7, 4),
            (0.3, inf, 14.7, -1),
            (0.9, 9.0, 14.7, 4),  # 0.7 s after the last braking frame: merged
            (1.0, 12.0, 11.1, 4),  # the person no longer caps the command
            (3.0, 5.0, 14.7, 7),  # event 2
            (3.1, 5.0, 14.7, -1),  # nobody in the corridor: no cap
        ]
    )
    ev = truth_braking_events(frames.sample(frac=1.0, random_state=1))  # any row order
    assert len(ev) == 2
    assert ev["t_start"].tolist() == [0.1, 3.0]
    assert ev["t_end"].tolist() == [0.9, 3.0]
    assert ev["person_id"].tolist() == [4, 7]
    assert ev["n_frames"].tolist() == [3, 1]
    assert ev["min_person_limit_kph"].tolist() == [8.0, 5.0]
    assert truth_braking_events(frames.iloc[:1]).empty


def test_braking_events_leave_out_runs_a_turn_or_bump_caps_lower() -> None:
    rows = [(0.0, 10.0, 14.7, 4), (0.1, 9.0, 14.7, 4), (0.2, math.inf, 14.7, -1)]
    frames = _braking([*rows, (5.0, 6.0, 14.7, 5)])
    frames["feature_limit_kph"] = [8.0, 12.0, 12.0, math.inf]  # the bump caps lower at first
    ev = truth_braking_events(frames)
    assert ev["t_start"].tolist() == [0.1, 5.0]
    assert len(truth_braking_events(frames, person_binds=False)) == 2
    assert truth_braking_events(frames, person_binds=False)["t_start"].iloc[0] == 0.0


def test_any_in_window() -> None:
    t = np.arange(0.0, 3.0, 0.1)
    flag = np.zeros(t.size, dtype=bool)
    flag[15] = True  # t = 1.5
    got = any_in_window(t, flag, np.array([0.0, 0.5, 1.6]), 1.0)
    assert got.tolist() == [False, True, False]


def test_speed_braking_events_are_the_runs_of_hard_enough_deceleration() -> None:
    """18 kph, then 1 m/s2 of braking for 2 s, then a soft 0.2 m/s2 slow-down, then a
    brake too short to count (0.3 s)."""
    t = np.arange(0.0, 20.0, 0.1)
    v = np.full(t.size, 5.0)
    v[(t >= 2.0) & (t < 4.0)] = 5.0 - (t[(t >= 2.0) & (t < 4.0)] - 2.0)
    v[t >= 4.0] = 3.0
    soft = (t >= 6.0) & (t < 11.0)
    v[soft] = 3.0 - 0.2 * (t[soft] - 6.0)
    v[t >= 11.0] = 2.0
    short = (t >= 14.0) & (t < 14.3)
    v[short] = 2.0 - (t[short] - 14.0)
    v[t >= 14.3] = 1.7
    road = np.full(t.size, "shared")
    ev = speed_braking_events(t, v * 3.6, road, decel_mps2=0.5, min_s=0.5)
    assert len(ev) == 1
    assert math.isclose(ev["t_start"].iloc[0], 2.0, abs_tol=0.11)
    assert math.isclose(ev["t_end"].iloc[0], 4.0, abs_tol=0.11)
    assert ev["person_id"].iloc[0] == -1 and ev["road_type"].iloc[0] == "shared"
    assert math.isclose(ev["min_person_limit_kph"].iloc[0], 3.0 * 3.6, abs_tol=0.5)
    none = speed_braking_events(t, np.full(t.size, 18.0), road, decel_mps2=0.5, min_s=0.5)
    assert none.empty and list(none.columns) == list(ev.columns)
    assert isinstance(ev, pd.DataFrame)

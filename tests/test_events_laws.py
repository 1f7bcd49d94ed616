"""The braking events' and answers' rules that events.py's docstrings state, with known
answers (what `make mutate` found unpinned): the speed events' duration and merging, the
truth events' braking frames, slowing below the reference and the response window."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from csc.controller.events import (
    EVENT_COLUMNS,
    answered,
    any_in_window,
    slows_below,
    speed_braking_events,
    truth_braking_events,
)
from csc.units import MPS_TO_KPH

T0 = 100.0  # the drive's clock does not start at 0


def _drive(decel_runs: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """10 m/s, slowing at 3 m/s² over each (start, end) of DECEL_RUNS (s after T0), 0.1 s
    steps; road shared before 2 s, semi-shared to 3 s, regular after."""
    t = np.arange(0.0, 6.0, 0.1)
    a = np.zeros_like(t)
    for lo, hi in decel_runs:
        a[(t >= lo - 1e-9) & (t < hi - 1e-9)] = -3.0
    v = 10.0 + np.concatenate(([0.0], np.cumsum(a[:-1] * 0.1)))
    road = np.where(t < 2.0 - 1e-9, "shared", np.where(t < 3.0 - 1e-9, "semi-shared", "regular"))
    return T0 + t, v * MPS_TO_KPH, road


def test_speed_events_known_answer_with_merging_and_a_short_run() -> None:
    # decelerating 0.2 s from 0.5 s (one frame at full rate: too short), 1.0-1.5 s and
    # 2.0-2.5 s (frames 1.1-1.4 and 2.1-2.4, 0.7 s apart: one event), 4.5-5.0 s
    t, kph, road = _drive([(0.5, 0.7), (1.0, 1.5), (2.0, 2.5), (4.5, 5.0)])
    ev = speed_braking_events(t, kph, road, decel_mps2=2.0, min_s=0.35)
    assert list(ev.columns) == list(EVENT_COLUMNS)
    assert ev["t_start"].to_numpy() - T0 == pytest.approx([1.1, 4.6])
    assert ev["t_end"].to_numpy() - T0 == pytest.approx([2.4, 4.9])
    assert ev["person_id"].tolist() == [-1, -1]
    assert ev["road_type"].tolist() == ["shared", "regular"]  # at the merged event's start
    v_min = np.array([10.0 - 0.6 - 1.2 - 0.3 - 1.2, 10.0 - 0.6 - 1.5 - 1.5 - 1.2])
    assert ev["min_person_limit_kph"].to_numpy() == pytest.approx(v_min * MPS_TO_KPH)
    assert ev["n_frames"].tolist() == [8, 4]  # decelerating frames only


def test_speed_events_merge_each_run_with_the_one_before() -> None:
    # 1.1-1.4, 2.1-2.4 and 2.9-3.2: 0.7 s and 0.5 s apart (but 1.5 s after the first)
    t, kph, road = _drive([(1.0, 1.5), (2.0, 2.5), (2.8, 3.3)])
    ev = speed_braking_events(t, kph, road, decel_mps2=2.0, min_s=0.35)
    assert ev["n_frames"].tolist() == [12]


def test_speed_events_two_runs_merge_into_one() -> None:
    t, kph, road = _drive([(1.0, 1.5), (2.0, 2.5)])
    ev = speed_braking_events(t, kph, road, decel_mps2=2.0, min_s=0.35)
    assert len(ev) == 1 and ev["n_frames"].tolist() == [8]
    assert list(ev.columns) == list(EVENT_COLUMNS)


@pytest.mark.parametrize(("min_s", "n"), [(0.35, 1), (0.45, 0)])
def test_a_run_of_four_frames_lasts_four_steps(min_s: float, n: int) -> None:
    t, kph, road = _drive([(1.0, 1.5)])
    assert len(speed_braking_events(t, kph, road, decel_mps2=2.0, min_s=min_s)) == n


def test_three_samples_are_enough_for_a_speed_event() -> None:
    t = T0 + np.array([0.0, 0.1, 0.2])
    ev = speed_braking_events(
        t, np.array([10.0, 9.5, 9.0]) * MPS_TO_KPH, np.full(3, "shared"), decel_mps2=2.0, min_s=0.25
    )
    assert len(ev) == 1
    none = speed_braking_events(
        t[:2], np.zeros(2), np.full(2, "shared"), decel_mps2=2.0, min_s=0.25
    )
    assert none.empty and list(none.columns) == list(EVENT_COLUMNS)


def _frames(
    person: list[float], target: list[float], gap_id: list[int], **more: list[float]
) -> pd.DataFrame:
    n = len(person)
    return pd.DataFrame(
        {
            "t": T0 + 0.25 * np.arange(n),
            "person_limit_kph": person,
            "target_kph": target,
            "gap_person_id": gap_id,
            "road_type": ["shared"] * n,
            **more,
        }
    )


def test_truth_braking_frames_known_answer() -> None:
    # below the target for person 0: braking; at the target: not; no person (-1): not
    f = _frames([10.0, 12.0, 20.0, 10.0], [20.0, 20.0, 20.0, 20.0], [0, 0, 0, -1])
    ev = truth_braking_events(f)
    assert list(ev.columns) == list(EVENT_COLUMNS)
    assert ev["person_id"].tolist() == [0] and ev["n_frames"].tolist() == [2]
    assert ev["t_end"].tolist() == [T0 + 0.25] and ev["road_type"].tolist() == ["shared"]
    assert ev["min_person_limit_kph"].tolist() == [10.0]
    # the person binds at or below a turn's or bump's limit, not above it
    capped = _frames([10.0, 10.0], [20.0, 20.0], [3, 3], feature_limit_kph=[10.0, 9.0])
    assert truth_braking_events(capped)["n_frames"].tolist() == [1]
    above = _frames([10.0, 25.0], [20.0, 20.0], [3, 3], feature_limit_kph=[30.0, 30.0])
    assert truth_braking_events(above)["n_frames"].tolist() == [1]  # 25 is not below 20


def test_truth_runs_merge_when_less_than_merge_s_apart() -> None:
    # frames every 0.25 s: braking at 0-0.5 s and from 1.25 s (0.75 s after): one event;
    # from 1.5 s (exactly 1 s after): two
    person = [10.0] * 3 + [30.0] * 2 + [10.0] * 2
    one = truth_braking_events(_frames(person, [20.0] * 7, [1] * 7))
    assert len(one) == 1 and one["n_frames"].tolist() == [5]
    person = [10.0] * 3 + [30.0] * 3 + [10.0] * 2
    two = truth_braking_events(_frames(person, [20.0] * 8, [1] * 8))
    assert two["t_start"].tolist() == [T0, T0 + 1.5]
    never = truth_braking_events(_frames([30.0, 30.0], [20.0, 20.0], [1, 1]))
    assert never.empty and list(never.columns) == list(EVENT_COLUMNS)


def test_slowing_is_below_the_context_speed_else_the_legal_limit() -> None:
    prox = np.array([np.nan, 10.0, 20.0, 15.0, 5.0])
    context = np.array([20.0, 20.0, 20.0, np.nan, np.nan])
    legal = np.array([30.0, 30.0, 30.0, 15.0, 30.0])
    got = slows_below(prox, context, legal)
    assert got.dtype == np.bool_ and got.tolist() == [False, True, False, False, True]


def test_the_response_window_includes_both_ends() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    flag = np.array([False, True, False, False])
    starts = np.array([1.0, 0.0, 1.5, -0.5])
    assert any_in_window(t, flag, starts, 1.0).tolist() == [True, True, False, False]
    first = np.array([True, False, False, False])  # set at the first step only
    assert any_in_window(t, first, np.array([0.0, 0.5]), 1.0).tolist() == [True, False]
    events = pd.DataFrame({"t_start": [1.0, 2.5]})
    assert answered(events, t, flag).tolist() == [True, False]
    assert answered(events, t, flag, within_s=0.0).tolist() == [True, False]


def test_an_event_is_for_a_person_in_the_path_within_a_second_of_its_start() -> None:
    from csc.config import Config
    from csc.controller.events import in_path_events
    from tests.test_path_layer import _track_for, _truth, straight_paths

    n = 30  # 3 s of 0.1 s steps, the car at 5 m/s along +x
    paths, arc = straight_paths(n, 5.0)
    track = _track_for(paths, arc, n)
    t = track.t
    people = pd.concat(
        [
            _truth(t, np.full(n, 25.0), np.zeros(n), person=5),  # standing in the path
            _truth(t, np.full(n, 25.0), np.full(n, 10.0), person=0),  # 10 m aside
            _truth(t[20:], np.full(10, 25.0), np.zeros(10), person=9),  # from 2.0 s on
            _truth(t[:11], np.full(11, 25.0), np.zeros(11), person=10),  # until 1.0 s
        ],
        ignore_index=True,
    )
    events = pd.DataFrame(
        {"t_start": [0.5, 0.5, 0.5, 0.5, 1.0, 1.0, 1.1], "person_id": [5, 0, -1, 9, 9, 10, 10]}
    )
    got = in_path_events(events, track, people, np.full(n, 5.0 * MPS_TO_KPH), Config())
    assert got.dtype == np.bool_
    assert got.tolist() == [True, False, True, False, True, True, False]
    none = in_path_events(events[:0], track, people, np.zeros(n), Config())
    assert none.dtype == np.bool_ and none.size == 0

"""The path-aware layer's rules that conflict.py's docstrings state, with known answers
(what `make mutate` found unpinned): the speed band, the intervals, the car's body, the
hold, the lateral slow-down's bounds, the yield speed and the per-step minimum."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pandas as pd
import pytest

from csc.config import PathConfig
from csc.controller.conflict import (
    Judged,
    People,
    interval_where_linear_in,
    judge,
    path_proximity_kph,
    speed_band,
    yield_speed_mps,
)
from csc.controller.route import OnPath, Paths
from csc.units import MPS_TO_KPH
from tests.test_path_layer import CFG, CTRL, LAW, STEP_S, car, people, straight_paths

F64 = npt.NDArray[np.float64]
HALF = CTRL.half_width_m + CFG.person_radius_m  # 1.4 m: the corridor's half-width


def _a(v: npt.ArrayLike, n: int) -> F64:
    return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()


def judge_on(
    s: npt.ArrayLike,
    l: npt.ArrayLike,  # noqa: E741
    vx: npt.ArrayLike = 0.0,
    vy: npt.ArrayLike = 0.0,
    *,
    step: npt.ArrayLike = 0,
    v_car: float = 5.0,
    known: bool = True,
    vel_std: float = 0.0,
    within: bool = True,
    track_id: npt.ArrayLike | None = None,
    cfg: PathConfig = CFG,
) -> Judged:
    """People placed directly on a straight path along +x (s along, l to the left); each
    pair its own track unless TRACK_ID says otherwise."""
    st = np.atleast_1d(np.asarray(step, dtype=np.intp))
    n = max(st.size, np.size(s), np.size(l))
    st = np.broadcast_to(st, (n,)).copy()
    n_steps = int(st.max()) + 1 if st.size else 1
    paths, _ = straight_paths(n_steps, v_car)
    arc = np.arange(n_steps) * STEP_S * v_car
    on = OnPath(_a(s, n), _a(l, n), np.ones(n), np.zeros(n), np.full(n, within))
    ids = np.arange(n) if track_id is None else track_id
    who = people(st, 0.0, 0.0, vx, vy, track_id=ids, vel_std=vel_std, known=known)
    return judge(who, paths, car(n_steps, v_car, arc), LAW, cfg, max_range_m=30.0, on=on)


def test_the_lowest_speed_of_each_step_whatever_the_pairs_order() -> None:
    n = 6
    got = path_proximity_kph(
        Judged(
            step=np.array([2, 0, 2, 1, 0, 1]),
            track_id=np.arange(n),
            s_m=np.zeros(n),
            l_m=np.zeros(n),
            v_s_mps=np.zeros(n),
            v_l_mps=np.zeros(n),
            conflict_now=np.zeros(n, bool),
            conflict=np.zeros(n, bool),
            stop_s_m=np.zeros(n),
            speed_kph=np.array([10.0, np.nan, 5.0, 7.0, 3.0, 9.0]),
        ),
        4,
    )
    assert got[:3].tolist() == [3.0, 7.0, 5.0] and math.isnan(got[3])


@pytest.mark.parametrize(
    ("v", "speed", "band", "want"),
    [
        (1.0, 2.0, 0.5, (0.75, 1.25)),  # the walking speed 2 ± 0.5: the component scales
        (-1.0, 2.0, 0.5, (-1.25, -0.75)),
        (1.0, 2.0, 3.0, (0.0, 2.5)),  # the band's low edge stops at standing still
        (0.0, 0.0, 0.5, (0.0, 0.0)),  # standing: no band
    ],
)
def test_speed_band_known_answers(
    v: float, speed: float, band: float, want: tuple[float, float]
) -> None:
    lo, hi = speed_band(np.array([v]), np.array([speed]), np.array([band]))
    assert (lo[0], hi[0]) == pytest.approx(want)


@pytest.mark.parametrize(
    ("a", "b", "lo", "hi", "want"),
    [
        (0.0, 1.0, 1.0, 2.0, (1.0, 2.0)),
        (4.0, -2.0, 0.0, 2.0, (1.0, 2.0)),
        (0.0, 0.5, 1.0, 2.0, (2.0, 4.0)),  # slow, but moving
        (0.0, 1.0, -10.0, 10.0, (0.0, 5.0)),  # clipped to [t0, t1]
        (1.0, 0.0, 1.0, 2.0, (0.0, 5.0)),  # standing at a bound: inside, throughout
        (2.0, 0.0, 1.0, 2.0, (0.0, 5.0)),
    ],
)
def test_interval_where_linear_in_known_answers(
    a: float, b: float, lo: float, hi: float, want: tuple[float, float]
) -> None:
    start, end = interval_where_linear_in(np.array([a]), np.array([b]), lo, hi, t0=0.0, t1=5.0)
    assert (start[0], end[0]) == pytest.approx(want)


def test_interval_of_a_standing_point_outside_is_empty() -> None:
    start, end = interval_where_linear_in(
        np.array([2.5]), np.array([0.0]), 1.0, 2.0, t0=0.0, t1=5.0
    )
    assert start[0] > end[0]


def test_yield_speed_known_answers() -> None:
    c = car(1, 5.0, np.zeros(1))
    room = 10.0 - CTRL.front_offset_m - CFG.person_radius_m  # 6 m to the person's place
    got = yield_speed_mps(
        np.array([10.0, 10.0, 10.0, 3.0]), np.array([2.0, 0.0, np.inf, 2.0]), c, CFG
    )
    # cleared in 2 s; cleared already (at once, 1 ms); never (stop); no room left (stop)
    assert got.tolist() == pytest.approx([room / 2.0, room / 1e-3, 0.0, 0.0])


def _rotated(theta: float, n_steps: int, v_car: float) -> tuple[Paths, F64]:
    paths, arc = straight_paths(n_steps, v_car)
    c, s = math.cos(theta), math.sin(theta)
    return dataclasses.replace(paths, x=c * paths.x - s * paths.y, y=s * paths.x + c * paths.y), arc


def test_judging_is_the_same_whatever_the_paths_heading() -> None:
    # crossing, walking along, diagonal and standing people, with velocity noise
    x = np.array([20.0, 12.0, 15.0, 10.0, 25.0, 15.0])
    y = np.array([-5.0, 0.3, 4.0, -1.6, 2.5, 8.0])
    vx = np.array([0.0, 1.0, -0.8, 0.1, 0.0, 0.0])
    vy = np.array([1.4, 0.0, -1.0, 0.1, -1.2, 0.0])
    base = None
    for theta in (0.0, 0.7, 2.5):
        paths, arc = _rotated(theta, 1, 5.0)
        c, s = math.cos(theta), math.sin(theta)
        who = people(
            np.zeros(6),
            c * x - s * y,
            s * x + c * y,
            c * vx - s * vy,
            s * vx + c * vy,
            vel_std=0.3,
            track_id=np.arange(6),
        )
        got = judge(who, paths, car(1, 5.0, arc), LAW, CFG, max_range_m=30.0)
        if base is None:
            base = got
            assert 0 < base.conflict.sum() < 6
            continue
        for f in ("s_m", "l_m", "v_s_mps", "v_l_mps", "stop_s_m", "speed_kph"):
            np.testing.assert_allclose(getattr(got, f), getattr(base, f), atol=1e-6, err_msg=f)
        assert got.conflict.tolist() == base.conflict.tolist()


def test_a_person_without_a_velocity_walks_straight_at_the_path() -> None:
    # an unknown track's velocity (here a poor first guess along the path) is not used:
    # 4 m to the right it walks left at 1.4 m/s, in the corridor from 2.6/1.4 to 5.4/1.4 s
    got = judge_on(15.0, -4.0, 3.0, 0.0, v_car=4.0, known=False)
    assert got.v_s_mps.tolist() == [0.0] and got.v_l_mps.tolist() == [1.4]
    assert got.conflict.tolist() == [True] and got.stop_s_m.tolist() == [15.0]
    room = 15.0 - CTRL.front_offset_m - CFG.person_radius_m
    after = room / (5.4 / 1.4 + CFG.time_margin_s)
    want = max(float(LAW.speed_mps(np.array([15.0]))[0]), after) * MPS_TO_KPH
    assert got.speed_kph[0] == pytest.approx(want)


def test_the_speed_band_widens_when_a_person_reaches_the_corridor() -> None:
    # 4.5 m to the right walking left at 0.6 m/s with a velocity std of 0.2 m/s: at 0.6 m/s
    # they reach the corridor (3.1 m) after the 5 s horizon, at 0.6 + 1.96·0.2 within it
    slow = judge_on(20.0, -4.5, 0.0, 0.6, v_car=4.0)
    noisy = judge_on(20.0, -4.5, 0.0, 0.6, v_car=4.0, vel_std=0.2)
    assert slow.conflict.tolist() == [False] and noisy.conflict.tolist() == [True]
    # walking away at 0.6 ± 0.39 m/s from 1 m inside the corridor's edge: the band's low
    # edge (0.21 m/s) leaves it later; the speed that passes after them follows it
    away = judge_on(10.0, -1.0, 0.0, -0.6, v_car=4.0, vel_std=0.2)
    lo = 0.6 - CFG.speed_band_sigma * 0.2
    clear = (HALF - 1.0) / lo + CFG.time_margin_s
    room = 10.0 - CTRL.front_offset_m - CFG.person_radius_m
    want = max(float(LAW.speed_mps(np.array([10.0]))[0]), room / clear) * MPS_TO_KPH
    assert away.conflict.tolist() == [True]
    assert away.speed_kph[0] == pytest.approx(want)


def test_walking_exactly_at_the_static_speed_is_walking() -> None:
    moving = judge_on(20.0, -3.0, 0.0, CFG.static_speed_mps)
    standing = judge_on(20.0, -3.0, 0.0, 0.99 * CFG.static_speed_mps)
    assert moving.v_l_mps.tolist() == [CFG.static_speed_mps]
    assert standing.v_l_mps.tolist() == [0.0]


@pytest.mark.parametrize(("offset", "conflict"), [(-4.7, True), (-4.9, False)])
def test_the_car_covers_a_place_until_its_rear_has_passed(offset: float, conflict: bool) -> None:
    # car at 5 m/s, person 6 m ahead walking in at 1.4 m/s: the rear (0.8 m behind
    # base_link, + 0.5 m radius) passes their place at 7.3/5 = 1.46 s, + 1 s margin;
    # from 4.7 m they reach the corridor at 3.3/1.4 = 2.36 s, from 4.9 m at 2.5 s
    got = judge_on(6.0, offset, 0.0, 1.4)
    assert got.conflict.tolist() == [conflict]


def test_the_stop_point_is_where_the_person_will_be_when_the_conflict_starts() -> None:
    # in the corridor already, walking along the path at 1 m/s: the car's front reaches
    # them from (10 - 4)/4 - 1 = 0.5 s; crossing from 5 m at 1.4 m/s while walking along:
    # in the corridor from 3.6/1.4 s, the car covers their place from 3 s
    inside = judge_on(10.0, 0.0, 1.0, 0.0)
    crossing = judge_on(20.0, -5.0, 1.0, 1.4)
    assert inside.conflict.tolist() == [True] and crossing.conflict.tolist() == [True]
    assert inside.stop_s_m[0] == pytest.approx(10.5)
    assert crossing.stop_s_m[0] == pytest.approx(20.0 + 1.0 * 3.0)


def test_a_person_beyond_the_paths_end_is_not_in_conflict() -> None:
    assert judge_on(45.0, 0.0, v_car=10.0, within=False).conflict.tolist() == [False]
    assert judge_on(45.0, 0.0, v_car=10.0).conflict.tolist() == [True]


def test_a_conflict_holds_for_hold_s_at_the_place_where_it_began() -> None:
    # step 0: standing in the path 10 m ahead; from step 1 standing 6 m to the right: the
    # conflict holds 1.0 s (10 steps of 0.1 s), its stop point fixed along the route while
    # the car moves 0.5 m a step
    steps = np.arange(13)
    l = np.where(steps == 0, 0.0, -6.0)  # noqa: E741
    got = judge_on(10.0, l, step=steps, track_id=0)
    assert got.conflict_now.tolist() == [True] + [False] * 12
    assert got.conflict.tolist() == [True] * 11 + [False] * 2
    assert got.stop_s_m[:11] == pytest.approx(10.0 - 0.5 * steps[:11])
    assert got.stop_s_m[11:] == pytest.approx([10.0, 10.0])  # its own place again
    none = judge_on(np.empty(0), np.empty(0), step=np.empty(0, np.intp))
    assert none.step.size == 0 and none.speed_kph.size == 0


def test_the_lateral_slow_down_between_its_bounds() -> None:
    cfg = dataclasses.replace(CFG, lateral_margin_m=2.0)
    beside = np.array([1.0, 2.0, 2.01, 1.0, 1.0, 1.0])
    s = np.array([10.0, 10.0, 10.0, 30.0, 30.01, CTRL.front_offset_m])
    got = judge_on(s, -(CTRL.half_width_m + beside), cfg=cfg)
    lo, hi = cfg.slow_min_kph, cfg.slow_max_kph
    mid = lo + 0.5 * (hi - lo)
    # half the margin: half way; at the margin: the top; beyond it, past the range or level
    # with the front bumper: none
    assert got.conflict.tolist() == [False] * 6
    np.testing.assert_allclose(got.speed_kph, [mid, hi, np.nan, mid, np.nan, np.nan])


def test_people_are_carried_to_the_steps_time_and_known_from_their_age() -> None:
    tracks = pd.DataFrame(
        {
            "t": [1.0, 1.0, 2.0],
            "track_id": [4, 5, 6],
            "x": [10.0, 0.0, 0.0],
            "y": [1.0, 0.0, 0.0],
            "vx_mps": [1.0, 0.0, 0.0],
            "vy_mps": [-2.0, 0.0, 0.0],
            "vel_std_mps": [0.25, 0.0, 0.0],
            "confirmed": [True, False, True],
            "age_s": [0.5, 3.0, 0.4],
        }
    )
    t_steps = np.array([1.0, 1.5, 2.0])
    got = People.of_rows(tracks, t_steps, np.array([1, 1, 2]), np.array([0, 1, 2]), min_age_s=0.5)
    assert got.x.tolist() == [10.5, 0.0, 0.0] and got.y.tolist() == [0.0, 0.0, 0.0]
    assert got.known.tolist() == [True, False, False]  # age 0.5 is old enough; unconfirmed
    assert got.track_id.dtype == np.int64 and got.track_id.tolist() == [4, 5, 6]
    assert got.vel_std_mps.tolist() == [0.25, 0.0, 0.0]


def test_the_band_widens_toward_the_path_from_either_side() -> None:
    # the mirror of the case above: 4.5 m to the left walking right
    slow = judge_on(20.0, 4.5, 0.0, -0.6, v_car=4.0)
    noisy = judge_on(20.0, 4.5, 0.0, -0.6, v_car=4.0, vel_std=0.2)
    assert slow.conflict.tolist() == [False] and noisy.conflict.tolist() == [True]


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_a_person_without_a_velocity_who_arrives_after_the_car_is_no_conflict(side: float) -> None:
    # car at 10 m/s, a fresh track 8 m ahead, 5 m to the side: walking at the path at
    # 1.4 m/s it reaches the corridor at 3.6/1.4 = 2.6 s, after the car's rear has passed
    # (8 + 1.3)/10 + 1 s margin = 1.9 s
    got = judge_on(8.0, side * 5.0, v_car=10.0, known=False)
    assert got.conflict.tolist() == [False]
    near = judge_on(8.0, side * 2.5, v_car=10.0, known=False)  # there at 0.8 s: a conflict
    assert near.conflict.tolist() == [True]


def test_a_person_who_stays_in_the_corridor_past_the_horizon_is_braked_for() -> None:
    # horizon 1 s, no margin; standing in the path 10 m ahead of a car at 10 m/s: in the
    # corridor to the horizon's end, so no speed passes after them: the braking law
    cfg = dataclasses.replace(CFG, horizon_s=1.0, time_margin_s=0.0)
    got = judge_on(10.0, 0.0, v_car=10.0, cfg=cfg)
    assert got.conflict.tolist() == [True]
    assert got.speed_kph[0] == pytest.approx(LAW.speed_mps(np.array([10.0]))[0] * MPS_TO_KPH)


def test_the_lateral_slow_down_starts_just_beside_the_cars_side() -> None:
    # 25 m ahead of a car at the minimum speed: out of reach within the horizon, no conflict
    beside = np.array([0.0, 0.01])
    got = judge_on(25.0, -(CTRL.half_width_m + beside), v_car=1.0)
    assert got.conflict.tolist() == [False, False]
    assert got.track_id.tolist() == [0, 1]
    assert math.isnan(got.speed_kph[0])  # at the side line itself: inside the car's width
    assert got.speed_kph[1] == pytest.approx(
        CFG.slow_min_kph + 0.01 / CFG.lateral_margin_m * (CFG.slow_max_kph - CFG.slow_min_kph)
    )

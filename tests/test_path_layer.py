"""The path-aware proximity layer with known answers: geometry decides the conflicts.

A brute-force reference steps τ every millisecond over the horizon and asks the question
itself: is the person inside the corridor while the car's body, at the judged speed, is at
their place along the path (within the time margin)? The layer's interval algebra must
give the same answer.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
import pandas as pd
import pytest

from csc.config import Config, ControllerConfig, PathConfig
from csc.controller.conflict import Car, Judged, People, judge, path_proximity_kph
from csc.controller.path import along_path
from csc.controller.proximity import SpeedLaw
from csc.controller.route import DriveRoute, Paths, future_paths, project
from csc.controller.safety import safety_of
from csc.controller.timeline import Track
from csc.track import empty_tracks
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]
CFG = PathConfig()
CTRL = ControllerConfig()
LAW = SpeedLaw.of(CTRL)
STEP_S = 0.1


def straight_paths(n_steps: int, speed_mps: float) -> tuple[Paths, F64]:
    """A car driving +x from the origin at SPEED_MPS: each step's straight path, its arc."""
    t = np.arange(n_steps) * STEP_S
    x0 = speed_mps * t
    zeros = np.zeros(n_steps)
    route = DriveRoute.of(
        np.arange(0, 200.0, 0.1),
        np.arange(0, 200.0, 0.1) * speed_mps,
        np.zeros(2000),
        max_gap_s=1.0,
    )
    paths = future_paths(
        route,
        t,
        pose_x=x0,
        pose_y=zeros,
        pose_yaw=zeros,
        curvature=zeros,
        lookahead_m=CFG.lookahead_m,
        step_m=CFG.sample_m,
    )
    return paths, x0


def car(n_steps: int, speed_mps: float, arc_m: F64) -> Car:
    return Car(
        step_s=STEP_S,
        speed_mps=np.full(n_steps, speed_mps),
        arc_m=arc_m,
        half_width_m=CTRL.half_width_m,
        front_offset_m=CTRL.front_offset_m,
        rear_offset_m=CFG.rear_offset_m,
    )


def people(
    step: npt.ArrayLike,
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    vx: npt.ArrayLike,
    vy: npt.ArrayLike,
    *,
    track_id: npt.ArrayLike = 0,
    vel_std: float = 0.0,
    known: bool = True,
) -> People:
    st = np.atleast_1d(np.asarray(step, dtype=np.intp))
    n = st.size

    def f(v: npt.ArrayLike) -> F64:
        return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()

    return People(
        step=st,
        track_id=np.broadcast_to(np.asarray(track_id, dtype=np.int64), (n,)).copy(),
        x=f(x),
        y=f(y),
        vx_mps=f(vx),
        vy_mps=f(vy),
        vel_std_mps=f(vel_std),
        known=np.full(n, known),
    )


def brute_force_conflict(s_m: float, l_m: float, v_s: float, v_l: float, v_car: float) -> bool:
    """The question asked directly, every millisecond of the horizon."""
    tau = np.arange(0.0, CFG.horizon_s + 1e-9, 1e-3)
    half = CTRL.half_width_m + CFG.person_radius_m
    in_corridor = np.abs(l_m + v_l * tau) <= half
    # the car's body [base - rear - r, base + front + r] at the person's place along the path
    wide = np.arange(-CFG.time_margin_s, CFG.horizon_s + CFG.time_margin_s + 1e-9, 1e-3)
    gap = s_m + v_s * wide - v_car * wide
    covered = (gap >= -CFG.rear_offset_m - CFG.person_radius_m) & (
        gap <= CTRL.front_offset_m + CFG.person_radius_m
    )
    if not covered.any():
        return False
    first, last = wide[covered][0] - CFG.time_margin_s, wide[covered][-1] + CFG.time_margin_s
    return bool((in_corridor & (tau >= first - 1e-3) & (tau <= last + 1e-3)).any())


@pytest.mark.parametrize(("v_car", "ahead_m"), [(2.0, 10.0), (5.0, 20.0)])
def test_a_crossing_person_is_in_conflict_exactly_when_the_geometry_says(
    v_car: float, ahead_m: float
) -> None:
    """A person AHEAD_M ahead walks across the straight path at 1.4 m/s from offsets -12..+12
    m (and away from it): conflict exactly where the brute-force reference finds one."""
    paths, arc = straight_paths(1, v_car)
    offsets = np.arange(-12.0, 12.01, 0.25)
    cases = [(o, -np.sign(o) * 1.4 if o else 1.4) for o in offsets]
    cases += [(o, np.sign(o) * 1.4) for o in offsets if abs(o) > 1.5]  # walking away
    ls = np.array([c[0] for c in cases])
    vls = np.array([c[1] for c in cases])
    got = judge(
        people(np.zeros(ls.size), ahead_m, ls, 0.0, vls),
        paths,
        car(1, v_car, arc),
        LAW,
        CFG,
        max_range_m=CTRL.max_range_m,
    )
    want = [brute_force_conflict(ahead_m, o, 0.0, vl, v_car) for o, vl in cases]
    assert got.conflict_now.tolist() == want
    assert 5 < sum(want) < len(want) - 5  # both answers occur
    # in conflict, the braking law to where the person crosses (AHEAD_M along the path)
    np.testing.assert_allclose(
        got.speed_kph[got.conflict], LAW.speed_mps(ahead_m) * MPS_TO_KPH, rtol=1e-9
    )


def test_the_conflicts_start_time_follows_the_crossing() -> None:
    """Car at 5 m/s, person 20 m ahead, 5 m to the right, walking left at 1.4 m/s: inside
    the 1.4 m half-corridor from τ = 3.6/1.4 to 6.4/1.4 s; the car's body covers x = 20 m
    from τ = 3.2 to 4.26 s (± 1 s margin): a conflict, stopping at 20 m."""
    paths, arc = straight_paths(1, 5.0)
    got = judge(
        people(0, 20.0, -5.0, 0.0, 1.4), paths, car(1, 5.0, arc), LAW, CFG, max_range_m=30.0
    )
    assert got.conflict_now.tolist() == [True]
    np.testing.assert_allclose(got.stop_s_m, [20.0])
    # the same person 9 m to the right enters the corridor only after the horizon
    late = judge(
        people(0, 20.0, -9.0, 0.0, 1.4), paths, car(1, 5.0, arc), LAW, CFG, max_range_m=30.0
    )
    assert late.conflict_now.tolist() == [False]


def test_a_person_walking_parallel_3_m_beside_the_corridor_never_slows_the_car() -> None:
    """Walking 3 m beside the corridor, towards the car and away, over 10 s of approach."""
    n = 100
    paths, arc = straight_paths(n, 4.0)
    steps = np.arange(n)
    beside = CTRL.half_width_m + 3.0
    for sign in (1.0, -1.0):
        for v in (1.4, -1.4):
            x = 30.0 + v * steps * STEP_S
            got = judge(
                people(steps, x, sign * beside, v, 0.0, vel_std=0.05),
                paths,
                car(n, 4.0, arc),
                LAW,
                CFG,
                max_range_m=CTRL.max_range_m,
            )
            assert not got.conflict.any()
            assert np.isnan(path_proximity_kph(got, n)).all()


def test_a_person_who_stops_at_the_kerb_stops_being_a_conflict_within_the_hold() -> None:
    """Walking toward the path until step 20, then standing at the kerb 2.5 m to the right
    (outside the 1.4 m half-corridor): the conflict ends hold_s after the last one."""
    n = 60
    paths, arc = straight_paths(n, 3.0)
    steps = np.arange(n)
    stop_step = 20
    walking = steps < stop_step
    y = np.where(walking, -5.0 + 1.4 * steps * STEP_S, -5.0 + 1.4 * stop_step * STEP_S)
    y = np.minimum(y, -2.5)
    vy = np.where(walking & (y < -2.5), 1.4, 0.0)
    got = judge(
        people(steps, 18.0, y, 0.0, vy, vel_std=0.0),
        paths,
        car(n, 3.0, arc),
        LAW,
        CFG,
        max_range_m=CTRL.max_range_m,
    )
    last_now = int(np.flatnonzero(got.conflict_now)[-1])
    assert last_now < stop_step  # once standing, no new conflict
    held = np.flatnonzero(got.conflict)
    assert held[-1] == last_now + round(CFG.hold_s / STEP_S)  # held exactly hold_s
    assert not got.conflict[held[-1] + 1 :].any()
    # while held, the stop point stays where the conflict began, along the route
    np.testing.assert_allclose(got.stop_s_m[held] + arc[held], got.stop_s_m[held[0]] + arc[held[0]])


def curve_then_straight(turn_m: float, radius_m: float) -> tuple[F64, F64]:
    """A route that turns left on RADIUS_M for TURN_M, then goes straight (1 m/s poses)."""
    s = np.arange(0.0, 80.0, 0.1)
    angle = np.minimum(s, turn_m) / radius_m
    on_turn = s <= turn_m
    x_turn, y_turn = radius_m * np.sin(angle), radius_m * (1 - np.cos(angle))
    a_end = turn_m / radius_m
    x_end, y_end = radius_m * np.sin(a_end), radius_m * (1 - np.cos(a_end))
    rest = s - turn_m
    x = np.where(on_turn, x_turn, x_end + rest * np.cos(a_end))
    y = np.where(on_turn, y_turn, y_end + rest * np.sin(a_end))
    return x, y


def test_a_curved_route_keeps_a_person_inside_the_bend_out_of_the_path() -> None:
    """The car turns left (radius 10 m) for 5 m, then drives straight. A person standing on
    the circle the current curvature would follow, 12 m along it, is inside the bend: on the
    route they are 2.4 m beside it, out of the corridor and its margin; on the arc they
    are straight in the car's way, and the paper's layer binds on them."""
    radius, turn = 10.0, 5.0
    x, y = curve_then_straight(turn, radius)
    route = DriveRoute.of(np.arange(x.size) * 0.1, x, y, max_gap_s=1.0)
    person_x, person_y = radius * np.sin(1.2), radius * (1 - np.cos(1.2))
    kappa = np.array([1.0 / radius])
    on_route = future_paths(
        route,
        np.array([0.0]),
        pose_x=np.zeros(1),
        pose_y=np.zeros(1),
        pose_yaw=np.zeros(1),
        curvature=kappa,
        lookahead_m=CFG.lookahead_m,
        step_m=CFG.sample_m,
    )
    assert on_route.from_route.tolist() == [True]
    arc_only = future_paths(
        DriveRoute.of(np.empty(0), np.empty(0), np.empty(0), max_gap_s=1.0),
        np.array([0.0]),
        pose_x=np.zeros(1),
        pose_y=np.zeros(1),
        pose_yaw=np.zeros(1),
        curvature=kappa,
        lookahead_m=CFG.lookahead_m,
        step_m=CFG.sample_m,
    )
    assert arc_only.from_route.tolist() == [False]
    standing = people(0, person_x, person_y, 0.0, 0.0, vel_std=0.05)
    c = car(1, 3.0, np.zeros(1))
    kept_out = judge(standing, on_route, c, LAW, CFG, max_range_m=30.0)
    assert abs(kept_out.l_m[0]) == pytest.approx(2.36, abs=0.05)
    assert not kept_out.conflict.any() and np.isnan(kept_out.speed_kph).all()
    in_arc = judge(standing, arc_only, c, LAW, CFG, max_range_m=30.0)
    assert in_arc.conflict.tolist() == [True]
    assert in_arc.stop_s_m[0] == pytest.approx(12.0, abs=0.1)  # along the circle
    s, d = along_path(np.array([person_x]), np.array([person_y]), kappa, CTRL.half_width_m)
    assert s[0] == pytest.approx(12.0, abs=1e-6) and d[0] == pytest.approx(0.0, abs=1e-6)


def test_the_route_ends_in_the_arc_fallback() -> None:
    """Within lookahead_m of the drive's end the future poses run out: the arc takes over."""
    t = np.arange(0.0, 30.0, 0.1)
    route = DriveRoute.of(t, 2.0 * t, np.zeros(t.size), max_gap_s=1.0)  # 60 m in all
    steps = np.array([0.0, 9.5, 15.0, 29.0])
    paths = future_paths(
        route,
        steps,
        pose_x=2.0 * steps,
        pose_y=np.zeros(4),
        pose_yaw=np.zeros(4),
        curvature=np.zeros(4),
        lookahead_m=40.0,
        step_m=0.5,
    )
    assert paths.from_route.tolist() == [True, True, False, False]
    # either way the straight path gives the same place to a point 10 m ahead, 1 m left
    on = project(paths, np.arange(4), 2.0 * steps + 10.0, np.ones(4))
    np.testing.assert_allclose(on.s_m, 10.0, atol=1e-9)
    np.testing.assert_allclose(on.l_m, 1.0, atol=1e-9)


def test_a_person_without_a_velocity_walks_at_the_path() -> None:
    """A fresh track 4 m to the right of the path, 15 m ahead, standing still as far as its
    (unknown) velocity says: taken to walk toward the path at 1.4 m/s, so it conflicts; the
    same person with a known zero velocity does not."""
    paths, arc = straight_paths(1, 4.0)
    c = car(1, 4.0, arc)
    fresh = judge(
        people(0, 15.0, -4.0, 0.0, 0.0, known=False), paths, c, LAW, CFG, max_range_m=30.0
    )
    assert fresh.conflict.tolist() == [True] and fresh.v_l_mps[0] == pytest.approx(1.4)
    still = judge(people(0, 15.0, -4.0, 0.0, 0.0, known=True), paths, c, LAW, CFG, max_range_m=30.0)
    assert still.conflict.tolist() == [False] and np.isnan(still.speed_kph).all()


def test_a_person_just_beside_the_corridor_gets_the_lateral_slow_down() -> None:
    """Standing 0.5 m beside the car's side, 10 m ahead, out of the corridor's person radius
    of conflict only if the radius were larger: the linear slow-down between 8 and 15 kph."""
    paths, arc = straight_paths(1, 3.0)
    beside = CTRL.half_width_m + 0.5
    cfg = dataclasses.replace(CFG, person_radius_m=0.3)
    got: Judged = judge(
        people(0, 10.0, beside, 0.0, 0.0), paths, car(1, 3.0, arc), LAW, cfg, max_range_m=30.0
    )
    assert got.conflict.tolist() == [False]
    want = cfg.slow_min_kph + 0.5 / cfg.lateral_margin_m * (cfg.slow_max_kph - cfg.slow_min_kph)
    np.testing.assert_allclose(got.speed_kph, [want])


def _track_for(paths: Paths, arc: F64, n: int) -> Track:
    """A Track carrying only what safety_of reads: the steps' times, paths and arc."""
    empty = np.empty(0)
    return Track(
        t=np.arange(n) * STEP_S,
        driver_kph=np.zeros(n),
        curvature=np.zeros(n),
        road_type=np.full(n, "shared"),
        legal_kph=np.full(n, 25.0),
        n_2d=np.zeros(n),
        n_3d=np.zeros(n, dtype=np.int64),
        ped_step=np.empty(0, dtype=np.intp),
        ped_s_m=empty,
        ped_d_m=empty,
        tracks=empty_tracks(),
        paths=paths,
        arc_m=arc,
    )


def _truth(t: F64, x: F64, y: F64, person: int = 7) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "t": t,
            "track_id": person,
            "x": x,
            "y": y,
            "vx_mps": np.gradient(x, t),
            "vy_mps": np.gradient(y, t),
            "speed_mps": 0.0,
            "pos_std_m": 0.0,
            "vel_std_mps": 0.0,
            "age_s": np.inf,
            "hits": 1,
            "misses": 0,
            "confirmed": True,
            "measured": True,
        }
    )


def test_drac_and_ttc_of_a_person_standing_in_the_path() -> None:
    """At 5 m/s with a person standing 13.5 m ahead of base_link (10 m from the bumper):
    DRAC = 5² / (2·10) = 1.25 m/s², TTC = 10 / 5 = 2 s."""
    paths, arc = straight_paths(1, 5.0)
    truth = _truth(np.array([0.0, 0.1]), np.array([13.5, 13.5]), np.zeros(2))
    got = safety_of(np.array([5.0 * MPS_TO_KPH]), _track_for(paths, arc, 1), truth, Config())
    np.testing.assert_allclose(got.drac_mps2, [1.25])
    np.testing.assert_allclose(got.ttc_s, [2.0])
    assert got.summary()["steps_drac_serious"] == 0


def test_a_person_walking_ahead_at_the_cars_speed_is_not_in_its_path() -> None:
    paths, arc = straight_paths(1, 4.0)
    t = np.array([0.0, 0.1])
    ahead = _truth(t, 10.0 + 4.0 * t, np.zeros(2))
    got = safety_of(np.array([4.0 * MPS_TO_KPH]), _track_for(paths, arc, 1), ahead, Config())
    assert got.drac_mps2.tolist() == [0.0] and got.ttc_s.tolist() == [np.inf]
    # half the car's speed: it closes at 2 m/s on a 6.5 m gap: DRAC 2² / 13 = 0.31 m/s²
    slow = _truth(t, 10.0 + 2.0 * t, np.zeros(2))
    got = safety_of(np.array([4.0 * MPS_TO_KPH]), _track_for(paths, arc, 1), slow, Config())
    np.testing.assert_allclose(got.drac_mps2, [4.0 / 13.0])


def test_a_person_standing_beside_the_path_with_a_noisy_velocity_stands_still() -> None:
    """0.07 m/s of filter noise toward the path, σ 0.3 m/s: below static_speed_mps, so the
    speed band along that noise's heading does not carry them into the corridor."""
    paths, arc = straight_paths(1, 3.0)
    got = judge(
        people(0, 10.0, -2.4, 0.0, 0.07, vel_std=0.3),
        paths,
        car(1, 3.0, arc),
        LAW,
        CFG,
        max_range_m=30.0,
    )
    assert got.conflict.tolist() == [False]
    moving = judge(
        people(0, 10.0, -2.4, 0.0, 0.7, vel_std=0.3),
        paths,
        car(1, 3.0, arc),
        LAW,
        CFG,
        max_range_m=30.0,
    )
    assert moving.conflict.tolist() == [True]  # the same place, walking in: a conflict


def test_someone_who_would_step_into_the_cars_side_is_not_braked_for() -> None:
    """Level with the car's doors (2 m ahead of base_link, behind the 3.5 m front offset),
    walking in from 2 m: braking cannot avoid them, so no conflict; 8 m ahead it is one."""
    paths, arc = straight_paths(1, 3.0)
    c = car(1, 3.0, arc)
    side = judge(people(0, 2.0, -2.0, 0.0, 1.4), paths, c, LAW, CFG, max_range_m=30.0)
    ahead = judge(people(0, 8.0, -2.0, 0.0, 1.4), paths, c, LAW, CFG, max_range_m=30.0)
    assert side.conflict.tolist() == [False] and ahead.conflict.tolist() == [True]


def test_a_conflict_allows_the_speed_that_arrives_after_the_person_has_crossed() -> None:
    """Car at 5 m/s; a person 10 m ahead, 0.8 m to the left, leaving to the left at 1.4 m/s:
    in the 1.4 m half-corridor until τ = 0.6/1.4 s, while the car's body reaches them from
    τ = 1.2 s (0.2 s with the margin): a conflict. Arriving at their place (10 m less the
    3.5 m front offset and 0.5 m radius) 1 s after they left allows 6 m / 1.43 s, above
    the braking law's speed to 10 m (3.25 m/s)."""
    paths, arc = straight_paths(1, 5.0)
    got = judge(people(0, 10.0, 0.8, 0.0, 1.4), paths, car(1, 5.0, arc), LAW, CFG, max_range_m=30.0)
    assert got.conflict.tolist() == [True]
    clear_s = (1.4 - 0.8) / 1.4 + CFG.time_margin_s
    yield_kph = (10.0 - CTRL.front_offset_m - CFG.person_radius_m) / clear_s * MPS_TO_KPH
    assert yield_kph > LAW.speed_mps(10.0) * MPS_TO_KPH
    np.testing.assert_allclose(got.speed_kph, [yield_kph], rtol=1e-9)

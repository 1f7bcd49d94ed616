"""The planned path's rules that route.py's docstrings state, with known answers (what
`make mutate` found unpinned): the arc fallback's geometry, the samples, when the drive's
own route is the path (its reach, its gaps, its ends), the car's pose as the first sample,
and where `project` puts points on a path (along it, beside it, behind the car, beyond
the path's end)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from csc.controller.path import STRAIGHT_CURVATURE
from csc.controller.route import DriveRoute, Paths, future_paths, project

F64 = npt.NDArray[np.float64]
NO_ROUTE = DriveRoute.of(np.empty(0), np.empty(0), np.empty(0), max_gap_s=1.0)


def _f(v: npt.ArrayLike, n: int) -> F64:
    return np.broadcast_to(np.asarray(v, dtype=np.float64), (n,)).copy()


def paths_of(
    route: DriveRoute,
    t: npt.ArrayLike,
    x: npt.ArrayLike = 0.0,
    y: npt.ArrayLike = 0.0,
    *,
    yaw: npt.ArrayLike = 0.0,
    curvature: npt.ArrayLike = 0.0,
    lookahead_m: float = 40.0,
    step_m: float = 0.5,
) -> Paths:
    ts = np.atleast_1d(np.asarray(t, dtype=np.float64))
    n = ts.size
    return future_paths(
        route,
        ts,
        pose_x=_f(x, n),
        pose_y=_f(y, n),
        pose_yaw=_f(yaw, n),
        curvature=_f(curvature, n),
        lookahead_m=lookahead_m,
        step_m=step_m,
    )


def arc(x: float, y: float, yaw: float, curvature: float, **kw: float) -> Paths:
    """One step's path without a route: the arc of CURVATURE from the pose (X, Y, YAW)."""
    return paths_of(NO_ROUTE, 0.0, x, y, yaw=yaw, curvature=curvature, **kw)


# --- the arc fallback -------------------------------------------------------------------


@pytest.mark.parametrize("turn", [1.0, -1.0])
def test_the_arc_fallback_is_a_circle_of_radius_one_over_the_curvature(turn: float) -> None:
    """From (1, 2) heading +y on a left (right) turn of radius R = 10/pi m: after 5 m a
    quarter circle (heading -x (+x), at (1 -+ R, 2 + R)), after 10 m half of it."""
    r = 10.0 / math.pi
    p = arc(1.0, 2.0, math.pi / 2, turn / r)
    assert not p.from_route[0]
    x, y = p.x[0], p.y[0]
    assert (x[0], y[0]) == pytest.approx((1.0, 2.0))
    assert (x[10], y[10]) == pytest.approx((1.0 - turn * r, 2.0 + r))  # s = 5 m
    assert (x[20], y[20]) == pytest.approx((1.0 - turn * 2 * r, 2.0))  # s = 10 m
    centre = (1.0 - turn * r, 2.0)
    assert np.hypot(x - centre[0], y - centre[1]) == pytest.approx(np.full(x.size, r))


def test_an_undefined_curvature_is_straight_ahead_an_undefined_yaw_along_x() -> None:
    ahead = np.arange(81) * 0.5
    up = arc(1.0, 2.0, math.pi / 2, float("nan"))
    assert up.x[0] == pytest.approx(np.full(81, 1.0)) and up.y[0] == pytest.approx(2.0 + ahead)
    east = arc(1.0, 2.0, float("nan"), 0.05)  # a pose without a yaw heads along x
    r = 20.0
    assert (east.x[0][0], east.y[0][0]) == pytest.approx((1.0, 2.0))
    assert np.hypot(east.x[0] - 1.0, east.y[0] - (2.0 + r)) == pytest.approx(np.full(81, r))


def test_a_curvature_below_the_straight_threshold_is_a_straight_line() -> None:
    """`STRAIGHT_CURVATURE`: below it a path is straight; at it, an arc (40 m of radius
    10 km ends R (1 - cos(40 / R)) = 8 cm to the left)."""
    below = arc(0.0, 0.0, 0.0, 0.99 * STRAIGHT_CURVATURE)
    assert below.y[0].tolist() == [0.0] * 81 and below.x[0][-1] == pytest.approx(40.0)
    at = arc(0.0, 0.0, 0.0, STRAIGHT_CURVATURE)
    r = 1.0 / STRAIGHT_CURVATURE
    assert at.y[0][-1] == pytest.approx(r * (1.0 - math.cos(40.0 / r)), rel=1e-9)
    assert at.y[0][-1] == pytest.approx(0.08, abs=1e-4)


@pytest.mark.parametrize(
    ("lookahead_m", "step_m", "last_m"), [(40.0, 0.5, 40.0), (10.0, 3.0, 12.0), (1.0, 1.0, 1.0)]
)
def test_the_samples_are_step_m_apart_from_the_car_to_at_least_lookahead_m(
    lookahead_m: float, step_m: float, last_m: float
) -> None:
    p = arc(3.0, 4.0, 0.0, 0.0, lookahead_m=lookahead_m, step_m=step_m)
    assert p.step_m == step_m
    assert p.x[0] == pytest.approx(3.0 + np.arange(0.0, last_m + 1e-9, step_m))
    assert p.x[0][0] == 3.0 and p.x[0][-1] == pytest.approx(3.0 + last_m)
    assert p.y[0].tolist() == [4.0] * p.x.shape[1]


def test_from_route_is_a_mask_of_the_steps() -> None:
    p = paths_of(NO_ROUTE, [0.0, 1.0, 2.0])
    assert p.x[~p.from_route].shape == (3, 81)
    assert p.x[p.from_route].shape == (0, 81)


def test_no_path_has_no_samples_and_is_never_the_route() -> None:
    p = Paths.none(3)
    assert p.x.shape == (3, 0) and p.y.shape == (3, 0)
    assert p.x[~p.from_route].shape == (3, 0)
    assert p.from_route.tolist() == [False, False, False]


# --- the drive's own route --------------------------------------------------------------


def test_a_route_leaves_out_rows_without_a_time_or_a_position() -> None:
    nan = float("nan")
    route = DriveRoute.of(
        np.array([0.0, 1.0, nan, 2.0, 3.0, 4.0]),
        np.array([0.0, 1.0, 7.0, 2.0, nan, 5.0]),
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, nan]),
        max_gap_s=2.0,
    )
    assert route.t.tolist() == [0.0, 1.0, 2.0]
    assert route.x.tolist() == [0.0, 1.0, 2.0] and route.arc_m.tolist() == [0.0, 1.0, 2.0]
    assert route.has_poses


def test_a_route_puts_rows_in_time_order_keeping_the_order_of_rows_at_one_time() -> None:
    """Rows given latest first, two at each time: in time order, the first given of each
    pair first, the car moves 1 m a row (999 m in all, not a zigzag)."""
    n = 500
    t = np.repeat(np.arange(n, dtype=np.float64), 2)[::-1].copy()
    x = (2 * np.repeat(np.arange(n), 2) + np.tile([1, 0], n))[::-1].astype(np.float64)
    route = DriveRoute.of(t, x, np.zeros(2 * n), max_gap_s=1.0)
    assert route.x.tolist() == list(range(2 * n))
    assert route.arc_m[-1] == 2 * n - 1


def test_a_gap_is_longer_than_max_gap_s() -> None:
    """Poses exactly MAX_GAP_S apart are one stretch; a longer wait starts another."""
    route = DriveRoute.of(
        np.array([0.0, 1.0, 2.0, 3.5]), np.array([0.0, 3.0, 6.0, 9.0]), np.zeros(4), max_gap_s=1.0
    )
    assert route.segment.tolist() == [0, 0, 0, 1]
    assert route.arc_m[:3].tolist() == [0.0, 3.0, 6.0]


def test_two_poses_100_m_apart_give_the_straight_line_between_them() -> None:
    """A second apart, exactly the largest step that is not a gap: halfway, 50 m of the
    route are ahead, more than the 40 m look-ahead."""
    route = DriveRoute.of(np.array([0.0, 1.0]), np.array([0.0, 100.0]), np.zeros(2), max_gap_s=1.0)
    p = paths_of(route, 0.5, 50.0, 0.0, yaw=1.0, curvature=0.2)  # yaw, curvature unused
    assert p.from_route.tolist() == [True]
    assert p.x[0] == pytest.approx(50.0 + np.arange(81) * 0.5)
    assert p.y[0] == pytest.approx(np.zeros(81))


def test_the_route_is_the_path_while_it_reaches_lookahead_m_ahead() -> None:
    """Poses every second at 2 m/s for 60 m: at t = 10 s the route reaches exactly 40 m
    ahead (the path), at 10.5 s only 39 m (the arc)."""
    t = np.arange(31.0)
    route = DriveRoute.of(t, 2.0 * t, np.zeros(t.size), max_gap_s=1.0)
    p = paths_of(route, [10.0, 10.5], [20.0, 21.0], curvature=0.1)
    assert p.from_route.tolist() == [True, False]
    assert p.y[0] == pytest.approx(np.zeros(81))  # the route: straight along x
    assert p.y[1][-1] > 1.0  # the arc of curvature 0.1 turns left


def test_a_path_never_bridges_a_gap_in_the_odometry() -> None:
    """Poses at 2 m/s for t in [0, 30] s, none in (30, 40) s, then again to 100 s. Before
    the drive, in the gap, at its end: the arc. At the first pose after the gap: the
    route (120 m ahead)."""
    t = np.concatenate((np.arange(31.0), np.arange(40.0, 101.0)))
    x = np.concatenate((2.0 * np.arange(31.0), 80.0 + 2.0 * np.arange(61.0)))
    route = DriveRoute.of(t, x, np.zeros(t.size), max_gap_s=1.0)
    assert route.segment.tolist() == [0] * 31 + [1] * 61
    steps = np.array([-1.0, 10.0, 35.0, 40.0, 70.0, 100.0])
    pose_x = np.interp(steps, t, x)
    p = paths_of(route, steps, pose_x, curvature=0.1)
    assert p.from_route.tolist() == [False, True, False, True, True, False]
    assert p.x[3] == pytest.approx(80.0 + np.arange(81) * 0.5)
    assert p.y[3] == pytest.approx(np.zeros(81))


def test_a_lone_pose_before_a_gap_is_no_route() -> None:
    """The first pose alone, then a 5 s gap, then poses every second: at the first pose
    nothing of its stretch lies ahead, so the path is the arc."""
    t = np.concatenate(([0.0], np.arange(5.0, 61.0)))
    route = DriveRoute.of(t, 2.0 * t, np.zeros(t.size), max_gap_s=1.0)
    p = paths_of(route, [0.0, 5.0], [0.0, 10.0])
    assert p.from_route.tolist() == [False, True]


def test_the_first_sample_is_the_cars_pose_and_the_path_the_route_from_it() -> None:
    """A route along +y at 2 m/s; at t = 10 s the car's pose is (0.5, 20.3), not the
    odometry row's (0, 20): the path is the route moved by that offset."""
    t = np.arange(61.0)
    route = DriveRoute.of(t, np.zeros(t.size), 2.0 * t, max_gap_s=1.0)
    p = paths_of(route, 10.0, 0.5, 20.3, yaw=0.0)
    assert p.from_route.tolist() == [True]
    assert (p.x[0][0], p.y[0][0]) == (0.5, pytest.approx(20.3))
    assert p.x[0] == pytest.approx(np.full(81, 0.5))
    assert p.y[0] == pytest.approx(20.3 + np.arange(81) * 0.5)


# --- points on paths --------------------------------------------------------------------

UP = arc(0.0, 0.0, math.pi / 2, 0.0)  # 40 m along +y from the origin, left is -x


def _on(px: float, py: float, paths: Paths = UP, step: int = 0) -> tuple[float, ...]:
    on = project(paths, np.array([step], dtype=np.intp), np.array([px]), np.array([py]))
    return float(on.s_m[0]), float(on.l_m[0]), float(on.tx[0]), float(on.ty[0]), bool(on.within[0])


@pytest.mark.parametrize(
    ("px", "py", "s", "l"),
    [
        (-2.0, 9.8, 9.8, 2.0),  # 2 m to the left, between samples
        (2.0, 10.2, 10.2, -2.0),  # 2 m to the right
        (1.0, 0.3, 0.3, -1.0),  # on the first segment, nearer the second sample
        (-1.0, 39.8, 39.8, 1.0),  # on the last segment
        (0.0, 25.0, 25.0, 0.0),  # on a sample
    ],
)
def test_a_point_beside_a_straight_path(px: float, py: float, s: float, l: float) -> None:  # noqa: E741
    got = _on(px, py)
    assert got[:4] == pytest.approx((s, l, 0.0, 1.0), abs=1e-9)
    assert got[4]  # within the path


def test_a_point_behind_the_car_has_its_foot_at_the_car() -> None:
    s, l, tx, ty, within = _on(1.0, -3.0)  # noqa: E741
    assert (s, l, tx, ty) == pytest.approx((0.0, -1.0, 0.0, 1.0), abs=1e-9)
    assert not within


def test_a_point_beyond_the_path_has_its_foot_at_the_paths_end() -> None:
    s, l, tx, ty, within = _on(-0.5, 45.0)  # noqa: E741
    assert (s, l, tx, ty) == pytest.approx((40.0, 0.5, 0.0, 1.0), abs=1e-9)
    assert not within


def test_points_on_a_circle_are_placed_on_their_own_steps_path() -> None:
    """Step 0 turns left on a circle of radius 10 m from the origin heading +x (centre
    (0, 10)); step 1 is straight along +y. A point 2 m inside the circle, 10.25 m along it
    (midway between two samples), is 2 m to the path's left and 10.25 m along it (both
    less the chords' 3 mm); on step 1's path the same point is py along it, px to the
    right."""
    paths = paths_of(NO_ROUTE, [0.0, 0.0], yaw=[0.0, math.pi / 2], curvature=[0.1, 0.0])
    theta = 1.025  # 10.25 m along the circle
    px, py = 8.0 * math.sin(theta), 10.0 - 8.0 * math.cos(theta)
    on = project(paths, np.array([0, 1], dtype=np.intp), np.array([px, px]), np.array([py, py]))
    assert on.s_m[0] == pytest.approx(10.25, abs=3e-3)
    assert on.l_m[0] == pytest.approx(2.0, abs=4e-3)
    assert (on.tx[0], on.ty[0]) == pytest.approx((math.cos(theta), math.sin(theta)), abs=1e-6)
    assert on.s_m[1] == pytest.approx(py) and on.l_m[1] == pytest.approx(-px)
    assert on.within.tolist() == [True, True]


def test_no_points_project_to_nothing() -> None:
    none = np.empty(0)
    on = project(UP, np.empty(0, dtype=np.intp), none, none)
    for v in (on.s_m, on.l_m, on.tx, on.ty, on.within):
        assert v.shape == (0,)
    assert none[on.within].shape == (0,)  # a mask, as for any points

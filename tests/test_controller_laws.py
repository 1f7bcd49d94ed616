"""Boundaries of the proximity and path layers that their docstrings state, with known
answers (what `make mutate` found unpinned)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from csc.controller.final import binding_layer, limit_decrease, minimum_of_layers
from csc.controller.path import along_path, curvature_from_yaw_rate
from csc.controller.proximity import SpeedLaw, proximity_kph, relevant
from csc.units import MPS_TO_KPH

LAW = SpeedLaw("braking", 2.0, 0.5, 1.0, 3.0)


def test_only_pedestrians_ahead_and_within_range_are_relevant() -> None:
    # s > 0 (at the vehicle or behind it: no) and s <= max range (inclusive)
    s = [-1.0, 0.0, 0.5, 20.0, 30.0, 30.0001]
    assert relevant(s, 30.0).tolist() == [False, False, True, True, True, False]


def test_proximity_takes_each_steps_lowest_speed_whatever_the_row_order() -> None:
    step = np.array([2, 0, 2, 1, 0])
    s = np.array([10.0, 20.0, 5.0, 8.0, 12.0])
    d = np.zeros(5)
    out = proximity_kph(step, s, d, n_steps=4, scale=3.0, law=LAW, max_range_m=30.0)
    v = LAW.speed_mps(np.array([12.0, 8.0, 5.0])) * MPS_TO_KPH
    assert out[:3] == pytest.approx(v)
    assert math.isnan(out[3])  # no pedestrian at step 3
    rows = np.array([1, 4, 3, 2, 0])  # grouped by step: the same answer
    again = proximity_kph(
        step[rows], s[rows], d[rows], n_steps=4, scale=3.0, law=LAW, max_range_m=30.0
    )
    assert np.array_equal(out, again, equal_nan=True)
    late = proximity_kph(  # the first row's step is the lowest, a later one is out of order
        np.array([0, 2, 1]), s[:3], d[:3], n_steps=4, scale=3.0, law=LAW, max_range_m=30.0
    )
    assert late[:3] == pytest.approx(LAW.speed_mps(s[[0, 2, 1]]) * MPS_TO_KPH)


def test_curvature_is_defined_from_the_minimum_speed_on() -> None:
    k = curvature_from_yaw_rate([0.2, 0.2, 0.2, -0.3], [0.99, 1.0, 2.0, -2.0], min_speed_mps=1.0)
    assert math.isnan(k[0])
    assert k[1:].tolist() == pytest.approx([0.2, 0.1, 0.15])


def test_a_curvature_of_exactly_the_threshold_is_a_curve() -> None:
    # κ = 1e-4 (R = 10 km): "below this a path is a straight line"; 100 m ahead the arc
    # is 0.5 m to the side
    s, d = along_path([100.0], [0.5], 1e-4, half_width_m=0.1)
    assert d[0] == 0.0 and s[0] == pytest.approx(100.0, abs=0.01)
    s, d = along_path([100.0], [0.5], 0.99e-4, half_width_m=0.1)
    assert d[0] == pytest.approx(0.4)  # straight


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_arc_length_around_the_turn_quarter_and_half_circle(side: float) -> None:
    # radius 10 m, turning left (side 1) or right (-1): the point a quarter turn round is
    # at (10, ±10), half a turn at (0, ±20): s = πR/2 and πR (the half-open (-πR, πR])
    x = np.array([10.0, 0.0, 12.0])
    y = side * np.array([10.0, 20.0, 10.0])
    s, d = along_path(x, y, side * 0.1, half_width_m=1.0)
    assert s.tolist() == pytest.approx([5 * math.pi, 10 * math.pi, 5 * math.pi])
    assert d.tolist() == pytest.approx([0.0, 0.0, 1.0])  # 2 m outside the arc, less 1 m


NAN_ = float("nan")


def test_binding_layer_ties_go_to_the_first_and_none_defined_is_empty() -> None:
    legal, context, prox = [NAN_, 10.0, 10.0, NAN_], [NAN_, 10.0, 12.0, 8.0], [NAN_, 5.0, 10.0, 8.0]
    assert binding_layer(legal, context, prox).tolist() == ["", "proximity", "legal", "context"]
    assert minimum_of_layers(legal, context, prox)[1:].tolist() == [5.0, 10.0, 8.0]
    assert math.isnan(minimum_of_layers(legal, context, prox)[0])


@pytest.mark.parametrize(
    ("speed", "decel", "jerk", "want"),
    [
        # 1 m/s² over 1 s steps: 3.6 kph a step; the first step and rises are never limited
        ([36.0, 18.0, 18.0, 40.0], 1.0, 0.0, [36.0, 32.4, 28.8, 40.0]),
        ([36.0, 0.0], 0.5, 0.0, [36.0, 34.2]),  # a limit below 1 m/s² still limits
        # 1 m/s³: the deceleration ramps up 1 m/s² a step, and on to a full stop
        ([36.0, 0.0, 0.0, 0.0, 0.0], 0.0, 1.0, [36.0, 32.4, 25.2, 14.4, 0.0]),
        ([36.0, 0.0, 0.0], 0.0, 0.5, [36.0, 34.2, 30.6]),
        # both: the ramp, capped at 2 m/s²
        ([36.0, 0.0, 0.0, 0.0, 0.0, 0.0], 2.0, 1.0, [36.0, 32.4, 25.2, 18.0, 10.8, 3.6]),
        # a rise ends the ramp: the next fall starts again from 0 m/s²
        ([36.0, 0.0, 40.0, 0.0], 0.0, 1.0, [36.0, 32.4, 40.0, 36.4]),
        # an undefined step ends it too; the step after it is not limited
        ([36.0, 0.0, NAN_, 0.0, 0.0], 0.0, 1.0, [36.0, 32.4, NAN_, 0.0, 0.0]),
    ],
)
def test_limit_decrease_known_answers(
    speed: list[float], decel: float, jerk: float, want: list[float]
) -> None:
    out = limit_decrease(np.array(speed), 1.0, decel, jerk)
    assert out == pytest.approx(np.array(want), nan_ok=True)


@pytest.mark.parametrize(
    ("speed", "step", "decel", "jerk", "want"),
    [
        # falls gentler than the limits are left as they are (1.8 kph in 1 s: 0.5 m/s²)
        ([36.0, 34.2, 33.0], 1.0, 1.0, 1.0, [36.0, 34.2, 33.0]),
        # the limits are per second, not per step: 0.5 s steps fall half as far
        ([36.0, 0.0, 0.0], 0.5, 1.0, 0.0, [36.0, 34.2, 32.4]),
        # 1 m/s³ over 0.5 s steps: the deceleration grows 0.5 m/s² a step
        ([36.0, 0.0, 0.0], 0.5, 0.0, 1.0, [36.0, 35.1, 33.3]),
    ],
)
def test_limit_decrease_gentle_falls_and_other_step_lengths(
    speed: list[float], step: float, decel: float, jerk: float, want: list[float]
) -> None:
    out = limit_decrease(np.array(speed), step, decel, jerk)
    assert out == pytest.approx(np.array(want))

"""The human driver: target speed from the paper's table, with lag, noise and caution.

Target: the paper's speed profile for the road type and the number of people visible in
the front camera within `count_range_m` (25 m). The paper's table is indexed by a
detector's count, and a detector at the camera's resolution finds people out to about
that range (the synth's 960 × 604 frames at YOLOv3-tiny's 608 px input: recall 0.75 at
20–25 m, 0.57 at 25–30 m, 0.15 at 30–40 m); people farther away do not change how fast a
driver passes through a crowd. Semi-shared roads use the shared column (the paper's
figures group shared and semi-shared together); `semi_shared_mix` moves them toward the
regular column (0: shared, 1: regular). The driver's command is that target plus a slow
random drift (an Ornstein–Uhlenbeck process, ±`noise_kph`), capped by what the road
ahead allows: a sharp turn (lateral acceleration), a speed bump, or a person directly
ahead (braking distance). The speed follows the command through a first-order lag within
acceleration limits: an unhurried one toward the table's speed as the crowd changes (a
driver adjusts to the density over seconds, up and down alike), a quick one when braking
for a person, a turn or a bump.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from csc.profile.binning import DensityBins
from csc.profile.paper import DENSITY_EDGES, PAPER_COLUMNS_KPH
from csc.roads import RoadType
from csc.synth.route import Route
from csc.units import MPS_TO_KPH

PAPER_BINS = DensityBins.of(DENSITY_EDGES)  # the bins of the table the driver follows
SETTLED_KPH = 0.5  # the driver is settled within this of its uncapped command


@dataclass(frozen=True)
class DriverParams:
    """How the simulated human drives."""

    lag_s: float = 1.5  # time constant toward the table's speed, up or down
    brake_lag_s: float = 0.6  # ... toward a lower speed that a person, turn or bump demands
    noise_kph: float = 1.0  # standard deviation of the drift around the table's speed
    noise_tau_s: float = 5.0  # its correlation time
    semi_shared_mix: float = 0.0
    feature_decel_mps2: float = 1.0  # comfortable braking into a turn or bump
    person_decel_mps2: float = 2.0  # braking for a person ahead
    person_gap_m: float = 6.5  # base_link to a person ahead when stopped (≈ 3 m from the bumper)
    corridor_half_width_m: float = 1.7  # a person this close to the path is "directly ahead"
    lookahead_m: float = 80.0
    count_range_m: float = 25.0  # people in view this close are the crowd the driver counts
    max_accel_mps2: float = 1.2
    max_decel_mps2: float = 4.0

    def counted(self, ranges_m: Iterable[float]) -> int:
        """How many of the people in view (horizontal ranges from base_link) the driver counts."""
        return sum(1 for r in ranges_m if r <= self.count_range_m)


def table_kph(road: RoadType, n_visible: int, *, semi_shared_mix: float = 0.0) -> float:
    """The paper's mean speed for `road` at `n_visible` people (exclude: the stretch's own)."""
    k = PAPER_BINS.code_of(n_visible)
    shared, regular = PAPER_COLUMNS_KPH["shared"][k], PAPER_COLUMNS_KPH["regular"][k]
    if road is RoadType.REGULAR:
        return regular
    if road is RoadType.SEMI_SHARED:
        return shared + semi_shared_mix * (regular - shared)
    return shared


def feature_limit_mps(route: Route, s_m: float, v_mps: float, params: DriverParams) -> float:
    """The fastest speed that still slows comfortably to every turn and bump ahead."""
    limit = math.inf
    for feature in route.features:
        v_f = feature.speed_kph / MPS_TO_KPH
        gap = route.lap_distance(s_m, feature.s0_m)
        length = feature.s1_m - feature.s0_m
        if -length - 1.0 <= gap <= 0.0:
            limit = min(limit, v_f)
        elif 0.0 < gap < params.lookahead_m:
            gap_eff = max(0.0, gap - v_mps * params.brake_lag_s)
            limit = min(limit, math.sqrt(v_f * v_f + 2 * params.feature_decel_mps2 * gap_eff))
    return limit


def person_limit_mps(gap_m: float, params: DriverParams) -> float:
    """Speed from the braking distance to a person `gap_m` ahead of base_link (inf: none)."""
    if not math.isfinite(gap_m):
        return math.inf
    room = max(0.0, gap_m - params.person_gap_m)
    return math.sqrt(2 * params.person_decel_mps2 * room)


@dataclass(frozen=True)
class DriverState:
    """The driver after one step: speed (m/s), people counted, table and aimed-at speeds (km/h).

    `settled`: nothing ahead caps the command, and the speed is within `SETTLED_KPH` of it
    (the table's speed plus the drift): the driver drives the table, not a transition.
    """

    speed_mps: float
    n_counted: int  # the people the target is for
    target_kph: float  # the table's speed for the road and the count
    command_kph: float  # what the driver aims at: target + drift, capped by the road ahead
    settled: bool = False


class Driver:
    """Steps the driver's speed at a fixed rate."""

    def __init__(self, params: DriverParams, rng: np.random.Generator, speed_mps: float) -> None:
        self.params = params
        self.rng = rng
        self.speed_mps = speed_mps
        self.drift_kph = 0.0

    def step(
        self, dt_s: float, *, road: RoadType, n_visible: int, limit_mps: float = math.inf
    ) -> DriverState:
        """Advance the driver DT_S seconds on ROAD, N_VISIBLE people counted; returns the new state.

        The command is the table's speed plus a slow random drift, capped at LIMIT_MPS (m/s: the
        road ahead or a person); the speed follows it with a lag, within the accel/decel limits.
        """
        p = self.params
        decay = math.exp(-dt_s / p.noise_tau_s)
        self.drift_kph = self.drift_kph * decay + p.noise_kph * math.sqrt(
            1 - decay * decay
        ) * float(self.rng.standard_normal())
        target = table_kph(road, n_visible, semi_shared_mix=p.semi_shared_mix)
        cruise = max(0.0, target + self.drift_kph) / MPS_TO_KPH
        command = min(cruise, limit_mps)
        braking = limit_mps < cruise and command < self.speed_mps
        tau = p.brake_lag_s if braking else p.lag_s
        accel = (command - self.speed_mps) / tau
        accel = min(max(accel, -p.max_decel_mps2), p.max_accel_mps2)
        self.speed_mps = max(0.0, self.speed_mps + accel * dt_s)
        settled = limit_mps >= cruise and abs(self.speed_mps - cruise) * MPS_TO_KPH <= SETTLED_KPH
        return DriverState(self.speed_mps, n_visible, target, command * MPS_TO_KPH, settled)

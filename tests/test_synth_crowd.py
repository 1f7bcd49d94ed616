"""The synthetic crowd's dense end: gatherings, a driver that settles, a loop that sweeps every bin.

These run the motion alone (`csc.synth.motion`: the crowd, the camera's visibility and the
driver, no pixels), so a minutes-long drive takes seconds.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd
import pytest

from csc.profile.paper import PAPER_COLUMNS_KPH
from csc.roads import SHARED_ROADS as SHARED
from csc.roads import RoadType
from csc.synth.driver import PAPER_BINS, SETTLED_KPH, Driver, DriverParams, table_kph
from csc.synth.motion import truth_frames
from csc.synth.pedestrians import GATHERINGS, Crowd, Gathering, Kind
from csc.synth.world import campus_route


def test_a_gathering_is_dense_in_its_core_and_thins_out_at_its_ends() -> None:
    place = Gathering("plaza", "Science Road", 30.0, 80.0, 52.0, ((3.0, 10.0),), fringe_m=15.0)
    u = np.linspace(0.0, 80.0, 80_001)
    density = place.density_per_m(u)
    peak = 52.0 / (80.0 - 15.0)
    assert density[0] == 0.0 and density[-1] == 0.0
    assert place.density_per_m(7.5) == pytest.approx(peak / 2)  # half way up the fringe
    assert place.density_per_m([15.0, 40.0, 65.0]) == pytest.approx([peak] * 3)
    assert np.trapezoid(density, u) == pytest.approx(52.0, rel=1e-4)  # `people` on average


def _forecourt() -> tuple[Gathering, float, float]:
    """The forecourt and the arc lengths (m) it spans on the first lap."""
    science = next(s for s in campus_route().stretches if s.name == "Science Road")
    place = next(g for g in GATHERINGS if g.name == "Fisher Library forecourt")
    a = science.s0_m + place.at_m
    return place, a, a + place.length_m


def _gathered(crowd: Crowd, a_m: float, b_m: float) -> np.ndarray:
    """Who of CROWD belongs to the gathering spanning [A_M, B_M): they keep within it."""
    c = crowd.a
    return (c["lo"] >= a_m - 1e-9) & (c["hi"] <= b_m + 1e-9) & (c["kind"] != Kind.CROSSER)


def test_people_gather_at_the_places_and_stay_there() -> None:
    place, a, b = _forecourt()
    middle, core_m = (a + b) / 2, place.length_m / 2 - place.fringe_m

    def in_core(crowd: Crowd) -> int:
        return int((_gathered(crowd, a, b) & (np.abs(crowd.a["s"] - middle) < core_m)).sum())

    counts, before, after = [], [], []
    for seed in range(12):
        crowd = Crowd(campus_route(), seed=seed, start_s_m=middle)
        counts.append(_gathered(crowd, a, b).sum())
        before.append(in_core(crowd))
        for _ in range(300):  # 30 s with the car standing in the middle of it
            crowd.step(0.1, s_car_m=middle, speed_mps=0.0)
        after.append(in_core(crowd))
    assert np.mean(counts) == pytest.approx(place.people, rel=0.15)  # Poisson around `people`
    assert np.mean(after) == pytest.approx(np.mean(before), rel=0.1)  # they mill where they are
    s = crowd.a["s"][_gathered(crowd, a, b)]
    assert ((s >= a) & (s <= b)).all()


def test_people_at_a_gathering_keep_off_the_path() -> None:
    place, a, b = _forecourt()
    crowd = Crowd(campus_route(), seed=1, start_s_m=(a + b) / 2)
    mine = _gathered(crowd, a, b)
    assert mine.sum() > 20
    d = crowd.a["d"][mine]
    assert (np.abs(d) >= min(abs(x) for band in place.bands for x in band)).all()


def test_a_crosser_who_has_passed_the_corridor_no_longer_holds_the_car() -> None:
    crowd = Crowd(campus_route(), seed=3, start_s_m=500.0, density_scale=0.0)
    crowd.a = {k: v[:0] for k, v in crowd.a.items()}
    row: dict[str, Any] = {"id": 9, "s": 520.0, "kind": Kind.CROSSING, "height": 1.7}

    def gap(d_m: float, vd_mps: float) -> float:
        for key, column in crowd.a.items():
            crowd.a[key] = np.array([{**row, "d": d_m, "vd": vd_mps}.get(key, 0.0)], column.dtype)
        return crowd.nearest_ahead(500.0, 1.7)[1]

    assert gap(3.5, -1.3) == pytest.approx(20.0)  # stepping toward the path: in the way
    assert gap(1.0, -1.3) == pytest.approx(20.0)  # in the corridor
    assert gap(-3.5, -1.3) == math.inf  # past it, walking away on the other side
    assert gap(-1.0, -1.3) == pytest.approx(20.0)  # still in the corridor


def test_a_drive_starts_on_its_way_not_stopped_at_a_person() -> None:
    """Started in the middle of the shared space, the car drives the table's speed."""
    for seed in (3, 103):
        frames = truth_frames(minutes=0.05, seed=seed, start_m=520.0)
        first = frames.iloc[0]
        assert first.speed_kph == pytest.approx(first.target_kph, abs=0.1)
        # nobody steps in front of it in its first 3 s (they have seen it coming)
        assert (frames["person_limit_kph"] > frames["target_kph"]).all()


def test_the_driver_settles_at_the_table_for_a_steady_count() -> None:
    driver = Driver(DriverParams(noise_kph=0.0), np.random.default_rng(0), 14.7 / 3.6)
    settled_after = None
    for step in range(500):  # 10 s at 50 Hz, 12 people counted from t = 0
        state = driver.step(0.02, road=RoadType.SHARED, n_visible=12)
        if state.settled and settled_after is None:
            settled_after = (step + 1) * 0.02
        if settled_after is not None:
            assert state.settled  # and it holds it
    # 14.7 → 8.5 kph with the 1.5 s lag: within 0.5 kph after 1.5 · ln(6.2 / 0.5) = 3.8 s
    assert settled_after == pytest.approx(1.5 * math.log(6.2 / SETTLED_KPH), abs=0.1)
    assert state.speed_mps * 3.6 == pytest.approx(8.5, abs=0.05)
    capped = driver.step(0.02, road=RoadType.SHARED, n_visible=12, limit_mps=1.0)
    assert not capped.settled  # braking for a person is not the table


@pytest.fixture(scope="module")
def loop() -> pd.DataFrame:
    """A 6-minute drive's truth frames (a lap and a half), at the detector's 5 Hz."""
    frames = truth_frames(minutes=6.0, seed=211, start_m=0.0)
    return frames.iloc[::2]


def test_the_loop_puts_the_driver_in_every_density_bin_long_enough(loop: pd.DataFrame) -> None:
    on = loop[loop["road_type"].isin(SHARED)]
    bins = on["n_counted"].map(PAPER_BINS.code_of)
    samples = bins.value_counts().sort_index()
    assert list(samples.index) == [0, 1, 2, 3] and samples.min() >= 30, samples
    settled_s = on.groupby(bins)["settled"].sum() / 5.0
    assert settled_s.min() >= 5.0, settled_s  # each bin holds the table, not only transitions
    runs = _runs_s(loop["n_counted"].to_numpy() >= 9, hz=5.0)
    assert runs.max() >= 15.0, runs  # a crowd the car takes seconds to pass, not a blip


def test_the_true_count_profile_gives_back_the_table_the_driver_follows(
    loop: pd.DataFrame,
) -> None:
    on = loop[loop["road_type"].isin(SHARED)]
    mean = on.groupby(on["n_counted"].map(PAPER_BINS.code_of))["speed_kph"].mean()
    paper = PAPER_COLUMNS_KPH["shared"]
    for k, kph in mean.items():
        assert kph == pytest.approx(paper[int(k)], abs=1.0), mean
    settled = on[on["settled"]]
    err = settled["speed_kph"] - settled["n_counted"].map(lambda n: table_kph(RoadType.SHARED, n))
    assert err.abs().mean() < 1.5  # settled: the table plus the driver's ±1 kph drift


def _runs_s(flags: np.ndarray, hz: float) -> np.ndarray:
    edges = np.diff(np.r_[0, flags.astype(int), 0])
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return (ends - starts) / hz

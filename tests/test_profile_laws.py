"""The speed profile's table and tallies on a known sample set, and the time join's
interpolation on known series (what `make mutate` found unpinned)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats

from csc.config import ProfileConfig
from csc.profile.table import TABLE_COLUMNS, TALLY_COLUMNS, build_profile
from csc.timejoin import join_by_time, join_series


def test_profile_known_answer_with_empty_and_single_sample_bins() -> None:
    # 0-2: 10 and 14 kph; 3-5: one sample at 20 kph; 6-8 and 9+: none
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # empty and one-sample bins warn about nothing
        prof = build_profile([0, 1, 4], [10.0, 14.0, 20.0], ProfileConfig(min_samples=2), "shared")
    assert prof.road_type == "shared"
    t = prof.table
    assert list(t.columns) == list(TABLE_COLUMNS)
    assert t["road_type"].tolist() == ["shared"] * 4
    assert t["n_samples"].tolist() == [2, 1, 0, 0]
    assert t["low_samples"].tolist() == [False, True, True, True]
    assert t["mean_kph"].iloc[:2].tolist() == [12.0, 20.0]
    half = stats.t.ppf(0.975, 1) * math.sqrt(8.0) / math.sqrt(2.0)  # std √8, 1 degree of freedom
    assert t["std_kph"].iloc[0] == pytest.approx(math.sqrt(8.0))
    assert t["ci95_low_kph"].iloc[0] == pytest.approx(12.0 - half)
    assert t["ci95_high_kph"].iloc[0] == pytest.approx(12.0 + half)
    for col in ("std_kph", "ci95_low_kph", "ci95_high_kph"):  # one sample: no spread
        assert t[col].dtype == np.float64 and t[col].iloc[1:].isna().all()
    assert t["mean_kph"].iloc[2:].isna().all()
    assert prof.lookup_kph()["3-5"] == 20.0

    tl = prof.tallies
    assert list(tl.columns) == list(TALLY_COLUMNS)
    assert tl["road_type"].eq("shared").all()
    first = tl[tl["density_bin"] == "0-2"]  # speeds up to 20 kph: 5 bins of 5 kph
    assert first["speed_low_kph"].tolist() == [0.0, 5.0, 10.0, 15.0, 20.0]
    assert first["speed_high_kph"].tolist() == [5.0, 10.0, 15.0, 20.0, 25.0]
    assert first["count"].tolist() == [0, 0, 2, 0, 0]
    assert first["fraction"].tolist() == [0.0, 0.0, 1.0, 0.0, 0.0]
    assert tl[tl["density_bin"] == "9+"]["fraction"].eq(0.0).all()  # no samples: 0, not NaN


def test_a_profile_of_no_samples_has_one_speed_bin_and_no_means() -> None:
    prof = build_profile(np.array([], np.int64), [], ProfileConfig(speed_bin_kph=1.0), "regular")
    assert prof.table["n_samples"].tolist() == [0, 0, 0, 0]
    assert prof.table["mean_kph"].isna().all()
    assert prof.tallies["speed_bin"].tolist() == ["0-1"] * 4


NAN = float("nan")


def test_join_known_answers_at_fixes_and_inside_gaps() -> None:
    fix_t = np.array([0.0, 2.0, 3.0, 10.0])
    values = np.array([0.0, 4.0, 6.0, 20.0])
    t = np.array([0.0, 1.0, 2.0, 2.5, 3.0, 5.0, 10.0, 10.5])
    got = join_by_time(t, fix_t, values, max_gap_s=2.5)
    # at the first and last fix: their values, even next to a long gap; inside it: none
    want = [0.0, 2.0, 4.0, 5.0, 6.0, NAN, 20.0, NAN]
    assert got == pytest.approx(want, nan_ok=True)


@pytest.mark.parametrize(
    ("fix_t", "values", "t", "want"),
    [
        ([2.0, 0.0], [4.0, 0.0], [1.0], [2.0]),
        ([0.0, 3.0, 1.0], [0.0, 6.0, 2.0], [0.5, 2.0], [1.0, 4.0]),
    ],
)
def test_join_fixes_in_any_order(
    fix_t: list[float], values: list[float], t: list[float], want: list[float]
) -> None:
    got = join_by_time(np.array(t), np.array(fix_t), np.array(values), max_gap_s=5.0)
    assert got.tolist() == pytest.approx(want)


def test_join_row_order_matters_only_among_fixes_at_the_same_time() -> None:
    rng = np.random.default_rng(3)
    fix_t = rng.integers(0, 8, 40).astype(np.float64)  # many fixes share a time
    values = np.arange(40, dtype=np.float64)
    order = np.argsort(fix_t, kind="stable")  # sorted, same-time fixes in table order
    t = np.arange(0.0, 8.0, 0.25)
    got = join_by_time(t, fix_t, values, max_gap_s=2.0)
    again = join_by_time(t, fix_t[order], values[order], max_gap_s=2.0)
    assert np.array_equal(got, again, equal_nan=True)


def test_join_ignores_a_fix_with_a_bad_value_in_any_column_of_its_series() -> None:
    fix_t = np.arange(5.0)
    lat = np.array([0.0, NAN, 2.0, 3.0, 4.0])
    lon = np.array([0.0, 10.0, 20.0, NAN, 40.0])
    (got_lat, got_lon), (alone,) = join_series(
        np.array([1.0, 3.0]), fix_t, [[lat, lon], [lon]], max_gap_s=5.0
    )
    assert got_lat.tolist() == [1.0, 3.0]  # fixes 1 and 3 ignored for both columns
    assert got_lon.tolist() == [10.0, 30.0]
    assert alone.tolist() == [10.0, 30.0]  # lon alone keeps fix 1 (and skips its own 3)


def test_join_ignores_fixes_with_a_bad_time_or_value() -> None:
    fix_t = np.array([0.0, 1.0, 2.0, NAN])
    values = np.array([0.0, NAN, 2.0, 9.0])
    assert join_by_time(np.array([1.0]), fix_t, values, max_gap_s=5.0).tolist() == [1.0]
    one = join_by_time(
        np.array([0.0, 0.5]), np.array([0.0, 1.0]), np.array([5.0, NAN]), max_gap_s=5.0
    )
    assert one[0] == 5.0 and math.isnan(one[1])  # a single usable fix: only at it
    none = join_by_time(
        np.array([0.0, 0.5]), np.array([0.0, 1.0]), np.array([NAN, NAN]), max_gap_s=5.0
    )
    assert none.dtype == np.float64 and none.shape == (2,) and np.isnan(none).all()


def test_join_of_values_with_no_columns_keeps_the_shape() -> None:
    got = join_by_time(np.array([0.0, 1.0, 2.0]), np.arange(3.0), np.zeros((3, 0)), max_gap_s=1.0)
    assert got.shape == (3, 0) and got.dtype == np.float64


def test_join_ignores_a_fix_at_an_infinite_time_even_without_a_gap_limit() -> None:
    fix_t = np.array([0.0, 1.0, np.inf])
    got = join_by_time(np.array([0.5, 5.0]), fix_t, np.array([0.0, 1.0, 9.0]), max_gap_s=np.inf)
    assert got[0] == 0.5 and math.isnan(got[1])  # after the last finite fix: none

"""csc.fusion.evaluate on tables with known answers."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from csc.fusion.evaluate import (
    EVAL_COLUMNS,
    EvaluationError,
    evaluate,
    median_error_m,
    pair,
    pair_scan,
    scan_keys,
    summary,
)

T0 = 1_526_531_517.0  # bag times are large: scans must be told apart without rtol


def matches(*rows: tuple[float, float, float]) -> pd.DataFrame:
    """(t offset, x, y) rows; `range` from x, y."""
    t, x, y = (np.array([r[i] for r in rows], dtype=np.float64) for i in range(3))
    return pd.DataFrame({"t": T0 + t, "x": x, "y": y, "range": np.hypot(x, y)})


def truth(*rows: tuple[float, float, float, bool]) -> pd.DataFrame:
    """(t offset, x, y, should_find) rows."""
    t, x, y = (np.array([r[i] for r in rows], dtype=np.float64) for i in range(3))
    return pd.DataFrame(
        {
            "t": T0 + t,
            "person_id": np.arange(len(rows)),
            "x": x,
            "y": y,
            "range_m": np.hypot(x, y),
            "should_find": [bool(r[3]) for r in rows],
        }
    )


def row(table: pd.DataFrame, low_m: float) -> pd.Series:
    return table.loc[table["range_low_m"] == low_m].iloc[0]


def test_one_found_one_missed_in_one_bin() -> None:
    table = evaluate(matches((0.0, 6.1, 0.0)), truth((0.0, 6.0, 0.0, True), (0.0, 8.0, 3.0, True)))
    assert tuple(table.columns) == EVAL_COLUMNS
    b = row(table, 5.0)
    assert (b.n_true, b.n_found, b.n_matches, b.n_correct) == (2, 1, 1, 1)
    assert b.recall == pytest.approx(0.5) and b.precision == pytest.approx(1.0)
    assert b.median_error_m == pytest.approx(0.1)
    assert np.isnan(row(table, 0.0).recall) and np.isnan(row(table, 0.0).precision)


def test_a_match_farther_than_max_error_is_a_false_positive_and_a_miss() -> None:
    table = evaluate(matches((0.0, 7.5, 0.0)), truth((0.0, 6.0, 0.0, True)), max_error_m=1.0)
    b = row(table, 5.0)
    assert (b.n_found, b.n_correct, b.n_matches) == (0, 0, 1)
    assert b.precision == 0.0 and b.recall == 0.0 and np.isnan(b.median_error_m)


def test_two_matches_on_one_person_count_once() -> None:
    table = evaluate(matches((0.0, 12.0, 0.1), (0.0, 12.0, -0.3)), truth((0.0, 12.0, 0.0, True)))
    b = row(table, 10.0)
    assert (b.n_true, b.n_found, b.n_matches, b.n_correct) == (1, 1, 2, 1)
    assert b.median_error_m == pytest.approx(0.1)  # the nearer one is the pair


def test_scans_are_paired_separately() -> None:
    # the match of the first scan is at the person's place in the second scan only
    m = matches((0.0, 6.0, 0.0))
    t = truth((0.0, 9.0, 0.0, True), (0.1, 6.0, 0.0, True))
    table = evaluate(m, t)
    assert row(table, 5.0).n_found == 0 and row(table, 5.0).n_correct == 0


def test_someone_not_to_be_found_is_no_false_positive_and_no_miss() -> None:
    table = evaluate(
        matches((0.0, 6.0, 0.0)), truth((0.0, 6.05, 0.0, False), (0.0, 14.0, 0.0, False))
    )
    assert row(table, 5.0).n_correct == 1 and row(table, 5.0).n_true == 0
    assert row(table, 10.0).n_true == 0 and np.isnan(row(table, 10.0).recall)


def test_a_visible_person_is_paired_before_a_hidden_one() -> None:
    # the match is nearer the hidden person, but the visible one is within max_error_m
    m = matches((0.0, 6.0, 0.0))
    t = truth((0.0, 6.0, 0.05, False), (0.0, 6.0, 0.6, True))
    p = pair(m, t)
    assert p.found.tolist() == [False, True]
    assert p.correct.tolist() == [True] and p.error_m[0] == pytest.approx(0.6)


def test_recall_is_binned_by_true_range_and_precision_by_match_range() -> None:
    # a person at 14.8 m found by a match at 15.3 m: recall in 10-15, precision in 15-20
    table = evaluate(matches((0.0, 15.3, 0.0)), truth((0.0, 14.8, 0.0, True)))
    assert row(table, 10.0).n_found == 1 and row(table, 10.0).n_matches == 0
    assert row(table, 15.0).n_correct == 1 and row(table, 15.0).n_true == 0


def test_beyond_the_last_edge_nothing_counts() -> None:
    table = evaluate(
        matches((0.0, 60.0, 0.0)), truth((0.0, 60.0, 0.0, True)), range_bins_m=(0.0, 15.0, 40.0)
    )
    assert table["n_true"].sum() == 0 and table["n_matches"].sum() == 0


def test_summary_pools_counts_within_and_beyond() -> None:
    m = matches((0.0, 6.0, 0.0), (0.0, 12.0, 0.0), (0.0, 30.0, 5.0), (0.2, 20.0, 0.0))
    t = truth(
        (0.0, 6.0, 0.2, True),
        (0.0, 12.0, 0.0, True),
        (0.0, 9.0, -3.0, True),
        (0.0, 30.0, 0.0, True),
        (0.2, 20.0, 0.4, True),
    )
    table = evaluate(m, t, range_bins_m=(0.0, 5.0, 10.0, 15.0, 20.0, 40.0))
    s = summary(table, 15.0)
    assert s["recall within 15 m"] == pytest.approx(2 / 3)
    assert s["precision within 15 m"] == pytest.approx(1.0)
    assert s["recall beyond 15 m"] == pytest.approx(1 / 2)  # (30, 5) is 5 m off (30, 0)
    assert s["precision beyond 15 m"] == pytest.approx(1 / 2)
    p = pair(m, t)
    assert median_error_m(m, p, 0.0, 15.0) == pytest.approx(0.1)
    assert median_error_m(m, p, 15.0, 40.0) == pytest.approx(0.4)


def test_no_matches_gives_zero_recall_and_no_precision() -> None:
    table = evaluate(matches(), truth((0.0, 6.0, 0.0, True)))
    assert row(table, 5.0).recall == 0.0 and np.isnan(row(table, 5.0).precision)


def test_pair_scan_prefers_more_pairs_to_shorter_ones() -> None:
    # match 0 is nearest truth 1, but pairing it with truth 0 lets match 1 take truth 1
    a, b, d = pair_scan(
        np.array([[0.0, 0.0], [1.6, 0.0]]), np.array([[-0.9, 0.0], [0.7, 0.0]]), 1.0
    )
    assert sorted(zip(a.tolist(), b.tolist(), strict=True)) == [(0, 0), (1, 1)]
    np.testing.assert_allclose(np.sort(d), [0.9, 0.9])


def test_scan_keys_group_times_within_a_millisecond() -> None:
    a, b = scan_keys(np.array([T0, T0 + 0.1, T0 + 0.2]), np.array([T0 + 0.0002, T0 + 0.1999]))
    assert a.tolist() == [0, 1, 2] and b.tolist() == [0, 2]


def test_missing_columns_are_one_clear_error() -> None:
    with pytest.raises(EvaluationError, match="should_find"):
        evaluate(matches((0.0, 6.0, 0.0)), truth((0.0, 6.0, 0.0, True)).drop(columns="should_find"))
    with pytest.raises(EvaluationError, match="increasing"):
        evaluate(matches(), truth(), range_bins_m=(0.0, 10.0, 5.0))

"""The replay's metrics with known answers: what counts, how it is pooled, each column."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from csc.controller.metrics import METRIC_COLUMNS, replay_metrics

NAN = np.nan
# (road_type, scale, final_kph, driver_kph, binding)
STEPS = [
    ("semi-shared", 5.0, 20.0, 10.0, "context"),  # +10: first seen, yet sorted into place
    ("shared", 3.0, 10.0, 12.0, "context"),  # -2
    ("shared", 3.0, 15.0, 12.0, "legal"),  # +3
    ("shared", 3.0, 12.0, 12.0, "proximity"),  # 0: as fast as the driver, not slower
    ("regular", 3.0, 20.0, 16.0, "legal"),  # +4
    ("exclude", 3.0, 5.0, 20.0, "proximity"),  # left out: not an informative stretch
    ("", 3.0, 5.0, 20.0, "proximity"),  # left out: not labelled
    (None, 3.0, 5.0, 20.0, "proximity"),  # left out: no road type
    ("shared", 3.0, NAN, 12.0, ""),  # left out: no final speed
    ("regular", 3.0, 18.0, NAN, "legal"),  # left out: no driver speed
    ("shared", 5.0, 9.0, 12.0, "proximity"),  # -3, another scale
]


def timeline(steps: list[tuple[object, ...]]) -> pd.DataFrame:
    return pd.DataFrame(steps, columns=["road_type", "scale", "final_kph", "driver_kph", "binding"])


def test_metrics_per_road_type_and_scale_with_all_pooled() -> None:
    m = replay_metrics(timeline(STEPS), "drive7", 0.5)
    assert list(m.columns) == list(METRIC_COLUMNS)
    assert list(zip(m["road_type"], m["scale"], strict=True)) == [
        ("all", 3.0),
        ("all", 5.0),
        ("regular", 3.0),
        ("semi-shared", 5.0),  # a road type with steps at one scale only
        ("shared", 3.0),
        ("shared", 5.0),
    ]
    assert (m["drive"] == "drive7").all()
    rows = m.set_index(["road_type", "scale"])
    a = rows.loc[("all", 3.0)]
    assert a["n_steps"] == 4 and a["duration_s"] == 2.0
    assert a["mean_diff_kph"] == pytest.approx(1.25)
    assert a["median_diff_kph"] == pytest.approx(1.5)
    assert a["share_conservative"] == pytest.approx(0.25)
    assert a["mean_abs_diff_kph"] == pytest.approx(2.25)
    assert (a["share_legal"], a["share_context"], a["share_proximity"]) == (0.5, 0.25, 0.25)
    s = rows.loc[("shared", 3.0)]
    assert s["n_steps"] == 3 and s["duration_s"] == 1.5
    assert s["mean_diff_kph"] == pytest.approx(1 / 3)
    assert s["median_diff_kph"] == 0.0
    assert s["share_conservative"] == pytest.approx(1 / 3)
    assert s["mean_abs_diff_kph"] == pytest.approx(5 / 3)
    r = rows.loc[("regular", 3.0)]
    assert (r["n_steps"], r["mean_diff_kph"], r["share_conservative"]) == (1, 4.0, 0.0)
    assert (r["share_legal"], r["share_context"], r["share_proximity"]) == (1.0, 0.0, 0.0)
    f = rows.loc[("shared", 5.0)]
    assert (f["n_steps"], f["mean_diff_kph"], f["share_conservative"]) == (1, -3.0, 1.0)
    assert f["share_proximity"] == 1.0
    b = rows.loc[("all", 5.0)]
    assert (b["n_steps"], b["mean_diff_kph"], b["mean_abs_diff_kph"]) == (2, 3.5, 6.5)
    assert (b["share_context"], b["share_proximity"]) == (0.5, 0.5)
    assert rows.loc[("semi-shared", 5.0)]["mean_diff_kph"] == 10.0


def test_a_layer_that_never_binds_has_a_zero_share() -> None:
    steps = [("regular", 3.0, 20.0, 16.0, "legal")] * 2 + [("shared", 3.0, 10.0, 16.0, "legal")]
    m = replay_metrics(timeline(steps), "d", 0.1)
    assert m["road_type"].tolist() == ["all", "regular", "shared"]
    assert m["mean_diff_kph"].tolist() == pytest.approx([2 / 3, 4.0, -6.0])
    assert m["share_legal"].tolist() == [1.0, 1.0, 1.0]
    assert m["share_context"].tolist() == [0.0, 0.0, 0.0]
    assert m["share_proximity"].tolist() == [0.0, 0.0, 0.0]
    assert m["duration_s"].tolist() == pytest.approx([0.3, 0.2, 0.1])


def test_a_timeline_with_nothing_to_compare_has_no_rows() -> None:
    m = replay_metrics(timeline([("exclude", 3.0, 20.0, 16.0, "legal")]), "d", 0.1)
    assert m.empty and list(m.columns) == list(METRIC_COLUMNS)

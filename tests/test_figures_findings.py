"""The findings tables: the profile against the paper, and the sweep pooled over drives."""

from __future__ import annotations

import pandas as pd
import pytest

from csc.figures.findings import findings_markdown, profile_against_paper, sweep_summary


def test_profile_beside_the_papers_shared_column() -> None:
    profile = pd.DataFrame(
        {"density_bin": ["0-2", "3-5", "6-8", "9+"], "n_samples": [10, 20, 30, 40]}
    ).assign(mean_kph=[14.0, 13.5, 11.1, 9.0])
    got = profile_against_paper(profile)
    assert got["paper_kph"].tolist() == [14.7, 13.0, 11.1, 8.5]
    assert got["diff_kph"].tolist() == pytest.approx([-0.7, 0.5, 0.0, 0.5])


def test_sweep_pools_shared_and_semi_shared_weighted_by_steps() -> None:
    rows = [
        # drive, road, scale, steps, share legal/context/proximity, mean diff
        ("a", "shared", 1.0, 300, 0.0, 0.7, 0.3, -3.0),
        ("b", "semi-shared", 1.0, 100, 0.2, 0.8, 0.0, 1.0),
        ("a", "regular", 1.0, 1000, 1.0, 0.0, 0.0, 5.0),  # not pooled
        ("a", "all", 1.0, 1400, 0.0, 0.0, 0.0, 9.0),  # not pooled
        ("a", "shared", 8.0, 300, 0.0, 1.0, 0.0, 0.5),
    ]
    columns = [
        "drive", "road_type", "scale", "n_steps",
        "share_legal", "share_context", "share_proximity", "mean_diff_kph",
    ]  # fmt: skip
    sweep = sweep_summary(pd.DataFrame(rows, columns=columns))
    assert sweep["scale"].tolist() == [1.0, 8.0]
    k1 = sweep.iloc[0]
    assert k1["n_steps"] == 400
    assert k1["share_proximity"] == pytest.approx(0.225)  # (300·0.3 + 100·0) / 400
    assert k1["share_legal"] == pytest.approx(0.05)
    assert k1["mean_diff_kph"] == pytest.approx(-2.0)  # (300·-3 + 100·1) / 400
    text = findings_markdown(profile_against_paper(_profile()), sweep)
    assert "| 1 | 400 | 5 | 72.5 | 22.5 | -2 |" in text
    assert "| 0-2 | 10 | 14 | 14.7 | -0.7 |" in text


def _profile() -> pd.DataFrame:
    return pd.DataFrame({"density_bin": ["0-2"], "n_samples": [10], "mean_kph": [14.0]})


def test_the_layers_pool_shared_and_semi_shared_weighted_by_time() -> None:
    from csc.figures.findings import layers_summary

    columns = ["drive", "road_type", "layer", "scale", "n_steps", "duration_s", "share_proximity",
               "mean_diff_kph", "share_slower_2kph", "progress_ratio"]  # fmt: skip
    layers = pd.DataFrame(
        [
            ("a", "shared", "paper", 1.0, 300, 30.0, 0.4, -2.0, 0.3, 0.8),
            ("b", "semi-shared", "paper", 1.0, 100, 10.0, 0.0, 0.0, 0.1, 1.0),
            ("a", "regular", "paper", 1.0, 900, 90.0, 1.0, -9.0, 1.0, 0.1),  # not pooled
            ("a", "shared", "path", float("nan"), 300, 30.0, 0.1, -0.5, 0.1, 0.96),
            ("b", "semi-shared", "path", float("nan"), 100, 10.0, 0.0, 0.0, 0.0, 1.0),
        ],
        columns=columns,
    )
    got = layers_summary(layers).set_index("layer")
    assert got.loc["paper", "share_proximity"] == pytest.approx(0.3)
    assert got.loc["paper", "share_slower_2kph"] == pytest.approx(0.25)
    assert got.loc["paper", "progress_ratio"] == pytest.approx(0.85)
    assert got.loc["path", "mean_diff_kph"] == pytest.approx(-0.375)
    text = findings_markdown(None, sweep_summary(pd.DataFrame(columns=[
        "drive", "road_type", "scale", "n_steps", "share_legal", "share_context",
        "share_proximity", "mean_diff_kph"])), layers_summary(layers))  # fmt: skip
    assert "## The two proximity layers" in text
    assert "| paper, k = 1 | 30 |" in text and "| path-aware | 7.5 |" in text

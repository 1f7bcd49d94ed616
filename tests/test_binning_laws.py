"""The density and speed bins' rules that their docstrings state, with known answers
(what `make mutate` found unpinned): strictly increasing edges, float counts, the bins
at either end of the speed range and how many bins cover a top speed."""

from __future__ import annotations

import numpy as np
import pytest

from csc.profile.binning import DensityBins, SpeedBins

BINS = DensityBins.of((0, 3, 6, 9))


def test_density_edges_must_strictly_increase() -> None:
    with pytest.raises(ValueError, match="start at 0 and increase"):
        DensityBins.of((0, 3, 3, 9))


@pytest.mark.parametrize("n", [4, 5000])  # few and many (the lookup route for integers)
def test_float_counts_bin_as_their_integers(n: int) -> None:
    counts = np.resize(np.array([0, 2, 3, 5, 6, 8, 9, 40]), n)
    want = np.resize(np.array([0, 0, 1, 1, 2, 2, 3, 3]), n)
    assert BINS.codes(counts.astype(np.float64)).tolist() == want.tolist()
    assert BINS.codes(counts).tolist() == want.tolist()


def test_speed_bins_below_zero_go_first_and_above_the_top_last() -> None:
    bins = SpeedBins(1.0, 3)  # [0, 1), [1, 2), [2, ...)
    assert bins.codes([-3.0, 0.0, 0.5, 1.0, 1.99, 2.0, 100.0]).tolist() == [0, 0, 0, 1, 1, 2, 2]
    assert SpeedBins.covering(5.0, 20.0).codes([19.9, 20.0, 500.0]).tolist() == [3, 4, 4]


@pytest.mark.parametrize(
    ("width", "top", "n"),
    [(5.0, 3.0, 1), (5.0, -1.0, 1), (1.0, 0.0, 1), (1.0, 0.5, 1), (5.0, 5.0, 2), (5.0, 24.9, 5)],
)
def test_enough_speed_bins_that_the_top_speed_falls_in_the_last(
    width: float, top: float, n: int
) -> None:
    assert SpeedBins.covering(width, top).n_bins == n


def test_speed_bins_lower_edges_are_multiples_of_the_width() -> None:
    assert SpeedBins(5.0, 3).lower_kph().tolist() == [0.0, 5.0, 10.0]
    assert SpeedBins(2.5, 2).labels == ("0-2.5", "2.5-5")

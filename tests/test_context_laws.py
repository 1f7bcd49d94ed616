"""The context and legal layers' rules that their docstrings state, with known answers
(what `make mutate` found unpinned): which built profile a road type takes, the paper's
fallback, what an unusable profile says, and steps without a count or a zone limit."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from csc.controller.context import ContextError, context_from_profiles, paper_context
from csc.controller.legal import legal_kph
from csc.profile.binning import DensityBins
from csc.profile.paper import PAPER_KPH

BINS = DensityBins.of((0, 3, 6, 9))


def _profile(*kph: float, labels: tuple[str, ...] = BINS.labels) -> pd.DataFrame:
    return pd.DataFrame({"density_bin": list(labels), "mean_kph": list(kph)})


def test_a_road_type_takes_the_smallest_group_that_holds_it() -> None:
    tables = {  # the widest group first, and first in name order too
        "regular+semi-shared+shared": _profile(1.0, 1.0, 1.0, 1.0),
        "semi-shared+shared": _profile(2.0, 2.0, 2.0, 2.0),
    }
    ctx = context_from_profiles(tables, BINS, ["shared"], fallback=False)
    assert ctx.source == {"shared": "semi-shared+shared"}
    assert ctx.kph["shared"] == (2.0, 2.0, 2.0, 2.0)
    ctx = context_from_profiles(
        {**tables, "shared": _profile(3, 3, 3, 3)}, BINS, ["shared"], fallback=False
    )
    assert ctx.source == {"shared": "shared"}  # its own profile before any group


def test_the_papers_table_names_its_source_for_every_road_type() -> None:
    ctx = paper_context(BINS)
    assert ctx.source == dict.fromkeys(PAPER_KPH, "paper")
    got = context_from_profiles({}, BINS, ["regular"], fallback=True)
    assert got.source == {"regular": "paper"}
    assert got.kph["regular"] == PAPER_KPH["regular"]


def test_a_profile_without_one_of_the_bins_is_an_error_naming_it() -> None:
    short = _profile(10.0, 9.0, 8.0, labels=("0-2", "3-5", "6-8"))
    with pytest.raises(ContextError, match=r"profile shared has no density bin 9\+"):
        context_from_profiles({"shared": short}, BINS, ["shared"], fallback=False)


@pytest.mark.parametrize(
    ("tables", "have"),
    [
        ({}, "none"),
        ({"shared": _profile(1, 1, 1, 1), "regular": _profile(2, 2, 2, 2)}, "regular, shared"),
    ],
)
def test_a_missing_road_type_lists_the_built_profiles(
    tables: dict[str, pd.DataFrame], have: str
) -> None:
    with pytest.raises(ContextError, match=rf"semi-shared \(built profiles: {have}\)"):
        context_from_profiles(tables, BINS, ["semi-shared"], fallback=False)


def test_a_step_without_a_count_has_no_context_speed() -> None:
    ctx = paper_context(BINS)
    out = ctx.lookup_kph(["shared", "shared", "regular", ""], [None, 4, 9, 1])
    assert math.isnan(out[0]) and math.isnan(out[3])  # no count; no road type
    assert out[1:3].tolist() == [13.0, 18.8]


def test_legal_takes_the_zone_limit_else_the_default() -> None:
    out = legal_kph([30, None, float("nan"), 10], 20)
    assert out.dtype == np.float64
    assert out.tolist() == [30.0, 20.0, 20.0, 10.0]

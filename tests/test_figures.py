"""The figure stage's own pieces: the lookup table's formats and the evaluation figure."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from csc.errors import CscError
from csc.figures.build import _read_evaluation, longest_run
from csc.figures.plots import evaluation_figure
from csc.figures.tables import lookup_table, to_latex, to_markdown
from csc.style import save


def _profile(means: list[float], n: list[int]) -> pd.DataFrame:
    return pd.DataFrame(
        {"density_bin": ["0-2", "3-5", "6-8", "9+"], "mean_kph": means, "n_samples": n}
    )


def test_lookup_table_in_three_formats() -> None:
    lut = lookup_table(
        {
            "shared+semi-shared": _profile([14.7, 13.0, 11.1, 8.5], [500, 400, 300, 200]),
            "regular": _profile([20.0, 19.7, float("nan"), 18.8], [900, 50, 0, 3]),
        }
    )
    assert list(lut.columns) == [
        "density_bin", "shared+semi-shared_kph", "shared+semi-shared_n", "regular_kph", "regular_n"
    ]  # fmt: skip
    md = to_markdown(lut)
    assert md.splitlines()[0] == (
        "| density | shared+semi-shared (km/h) | shared+semi-shared n "
        "| regular (km/h) | regular n |"
    )
    assert "| 6-8 | 11.1 | 300 | – | 0 |" in md
    tex = to_latex(lut, "caption")
    assert r"\begin{tabular}{lrrrr}" in tex and r"\end{tabular}" in tex
    assert r"6-8 & 11.1 & 300 & -- & 0 \\" in tex
    assert "9+" in tex and "_" not in tex.replace(r"\_", "")


def test_longest_run() -> None:
    import numpy as np

    road = np.array(["", "shared", "shared", "", "shared", "shared", "shared", "regular"])
    assert longest_run(road, "shared") == (4, 7)
    assert longest_run(road, "semi-shared") == (0, 0)


def test_evaluation_figure_from_the_bench_table(tmp_path: Path) -> None:
    rows = [
        {
            "range_low_m": lo,
            "range_high_m": lo + 5,
            "recall": r,
            "precision": p,
            "run": run,
            "check": "raw",
        }
        for run, r, p in (("true boxes", 0.95, 0.97), ("detector", 0.45, 0.9))
        for lo in (0.0, 5.0, 10.0, 15.0)
    ]
    path = tmp_path / "per_bin.csv"
    pd.DataFrame(rows).to_csv(path, index=False)
    png = save(evaluation_figure(_read_evaluation(path)), tmp_path / "eval.png")
    assert png.stat().st_size > 10_000
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(CscError, match="not an evaluation table"):
        _read_evaluation(tmp_path / "bad.csv")

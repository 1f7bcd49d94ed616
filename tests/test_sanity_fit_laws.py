"""The sanity fit's laws with known answers: the two forms, the two-sided outlier rule, the
usable matches, the passes, the boundaries of `sane` (what `make mutate` found unpinned)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from csc.config import SanityConfig
from csc.sanity import SanityError, SanityFit, apply_sanity, fit_sanity

# h = 800 / r + 5 plus a noise orthogonal to (1, 1/r): least squares gives back (800, 5)
# exactly, and the residuals are the noise
X = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # 1 / r, times 10
NOISE = np.array([1.0, -2.0, 0.0, 2.0, -1.0])
R = 10.0 / X
H = 800.0 / R + 5.0 + NOISE


def law(n: int, form: str = "loglog") -> tuple[np.ndarray, np.ndarray]:
    """N matches on h = 1700 / r with residuals of one size in the form's own space."""
    r = np.linspace(3.0, 25.0, n)
    sign = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    if form == "loglog":
        return 1700.0 / r * np.exp(0.02 * sign), r
    return 1700.0 / r + sign, r


def test_the_inverse_form_is_least_squares_in_pixels() -> None:
    fit = fit_sanity(H, R, form="inverse")
    assert fit.coef == pytest.approx((800.0, 5.0))
    assert fit.predict_px([10.0, 20.0]) == pytest.approx([85.0, 45.0])
    assert fit.residual(H, R) == pytest.approx(NOISE, abs=1e-9)  # pixels, not log pixels
    # the residuals' standard deviation with n - 2 degrees of freedom (two parameters)
    assert fit.residual_std == pytest.approx(np.sqrt(np.sum(NOISE**2) / (len(H) - 2)))
    assert fit.zscore(H, R) == pytest.approx(NOISE / fit.residual_std, abs=1e-9)
    assert (fit.n_matches, fit.n_rejected) == (5, 0)
    assert (fit.range_min_m, fit.range_max_m) == (2.0, 10.0)


def test_the_loglog_form_is_least_squares_in_log_pixels() -> None:
    r = np.array([2.0, 4.0, 8.0, 16.0])
    h = 1600.0 / r * np.exp([0.1, -0.1, -0.1, 0.1])  # orthogonal to (1, log r)
    fit = fit_sanity(h, r)
    assert fit.form == "loglog"  # the default form
    assert fit.coef == pytest.approx((np.log(1600.0), -1.0))
    assert fit.predict_px([10.0]) == pytest.approx([160.0])
    assert fit.residual(h, r) == pytest.approx([0.1, -0.1, -0.1, 0.1])


@pytest.mark.parametrize("form", ["loglog", "inverse"])
def test_boxes_too_short_are_rejected_as_well_as_boxes_too_tall(form: str) -> None:
    h, r = law(60, form)
    h[10] *= 3.0  # a box far too tall for its range
    h[40] /= 3.0  # a box far too short for its range
    fit = fit_sanity(h, r, form=form)
    z = fit.zscore(h, r)
    assert z[10] > fit.z_limit and z[40] < -fit.z_limit
    assert fit.n_rejected == 2 and fit.n_matches == 60
    sane = apply_sanity(pd.DataFrame({"box_height_px": h, "camera_range_m": r}), fit)["sane"]
    assert not sane[10] and not sane[40] and sane.sum() == 58
    clean = fit_sanity(np.delete(h, [10, 40]), np.delete(r, [10, 40]), form=form)
    # a further pass fits the matches the previous one kept
    assert fit_sanity(h, r, form=form, iterations=3).coef == pytest.approx(clean.coef)


def test_the_defaults_are_the_configs_two_sigma_and_two_passes() -> None:
    cfg = SanityConfig()
    h, r = law(60)
    h[10] *= 3.0
    assert fit_sanity(h, r) == fit_sanity(
        h, r, form=cfg.fit, z_limit=cfg.z_limit, iterations=cfg.iterations
    )
    assert (cfg.z_limit, cfg.iterations) == (2.0, 2)
    assert fit_sanity(h, r).z_limit == 2.0


def test_one_pass_is_the_papers_single_fit_over_all_matches() -> None:
    h, r = law(60)
    h[-1] *= 4.0  # the farthest match is an outlier
    one = fit_sanity(h, r, iterations=1)
    two = fit_sanity(h, r, iterations=2)
    assert one.range_max_m == 25.0  # the single fit covered every match ...
    assert two.range_max_m == pytest.approx(r[-2])  # ... the second only the kept ones
    assert one.n_rejected >= 1 and one.coef != two.coef


def test_only_finite_positive_heights_and_ranges_are_usable() -> None:
    h, r = law(20)
    bad_h = [np.nan, np.inf, 0.0, -50.0, 100.0, 100.0, 100.0, None]
    bad_r = [5.0, 5.0, 5.0, 5.0, np.nan, 0.0, -3.0, 5.0]
    both = fit_sanity(np.concatenate([h, bad_h]), np.concatenate([r, bad_r]), form="inverse")
    alone = fit_sanity(h, r, form="inverse")
    assert both.n_matches == 20 and both == alone
    # a box a fraction of a pixel tall, or a person closer than a metre, is usable
    tiny = fit_sanity([*h, 0.5, 900.0], [*r, 30.0, 0.9], form="inverse")
    assert tiny.n_matches == 22


def test_excluded_rows_take_no_part_and_the_rest_still_must_be_usable() -> None:
    h, r = law(20)
    hh, rr = np.concatenate([h, [40.0, 100.0]]), np.concatenate([r, [2.0, 0.0]])
    exclude = [0] * 20 + [1, 0]  # truthy: the cut box; the zero-range row is unusable anyway
    fit = fit_sanity(hh, rr, exclude=exclude)
    assert fit.n_matches == 20 and fit == fit_sanity(h, r)


def test_three_usable_matches_are_enough() -> None:
    h, r = np.array([300.0, 160.0, 95.0]), np.array([3.0, 6.0, 10.0])
    fit = fit_sanity(h, r, form="inverse")
    assert fit.n_matches == 3 and fit.n_rejected == 0
    assert 0.0 < fit.residual_std < 10.0  # one degree of freedom: a real spread
    assert np.all(np.abs(fit.zscore(h, r)) <= 1.0)
    with pytest.raises(SanityError, match="2 usable matches"):
        fit_sanity([300.0, 160.0, 0.0], [3.0, 6.0, 10.0])


def test_a_pass_that_keeps_fewer_than_three_matches_stops_at_the_last_fit() -> None:
    # the first fit's z-scores of these 4 matches: 0.77, -1.03, -0.26, 0.52
    h, r = H[:4], R[:4]
    # z_limit 0.6 keeps 2: too few for a second fit, the first one stands
    fit = fit_sanity(h, r, form="inverse", z_limit=0.6, iterations=3)
    first = fit_sanity(h, r, form="inverse", z_limit=0.6, iterations=1)
    assert isinstance(fit, SanityFit)
    assert fit.coef == first.coef and fit.n_rejected == 2
    # z_limit 0.8 keeps 3: enough for a second fit, on those 3
    second = fit_sanity(h, r, form="inverse", z_limit=0.8, iterations=2)
    assert second.coef != first.coef
    assert second.coef == fit_sanity(h[[0, 2, 3]], r[[0, 2, 3]], form="inverse").coef


def test_sane_is_within_the_limit_inclusive_and_one_sided_for_cut_boxes() -> None:
    fit = SanityFit("inverse", (100.0, 0.0), 1.0, 2.0, 10, 0, 1.0, 20.0)  # 10 px at 10 m
    frame = pd.DataFrame(
        {
            "box_height_px": [12.0, 8.0, 12.5, 7.5, 12.0, 12.5, 3.0],
            "camera_range_m": [10.0] * 7,
            "box_cut": [False, False, False, False, True, True, True],
        }
    )
    out = apply_sanity(frame, fit)
    assert out["zscore"].tolist() == [2.0, -2.0, 2.5, -2.5, 2.0, 2.5, -7.0]
    assert out["sane"].tolist() == [True, True, False, False, True, False, True]
    assert out["sane"].dtype == bool

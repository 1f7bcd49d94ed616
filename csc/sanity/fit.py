"""The sanity check: box height against range over all matches of the drives.

A person H metres tall at distance r from the camera spans about f·H/r pixels (pinhole;
for the equidistant fisheye the angle 2·atan(H/2r) ≈ H/r gives the same law), so box
height is proportional to 1/range. Two forms of the line of best fit:

* `loglog` (default): log h = c + p·log r, least squares. The spread of people's heights
  (and of the detector's box padding) is multiplicative, so in log space the residuals of
  near and far matches are alike; p comes out close to -1 when the law holds.
* `inverse`: h = a / r + b, least squares in pixels. Residuals grow as 1/r, so near
  matches dominate the spread and far outliers are rejected less readily.

`r` is the distance from the camera (`camera_range_m`), the one the law is about. Each fit
rejects the matches whose residual is beyond `z_limit` standard deviations of the kept
matches' residuals; with `iterations` > 1 the next fit uses only the kept matches (1 is
the paper's single pass). The final z-score of every match is against the last fit.

A box cut by the image's top or bottom edge (`box_cut`: a person close to a wide-angle
camera often has their feet or head out of the frame) shows only part of the person, so
its height says nothing about the fit: cut boxes are left out of the fit, and judged
one-sided — rejected only when even the cut box is too tall for its range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from csc.errors import CscError

F64 = npt.NDArray[np.float64]

FORMS = ("loglog", "inverse")


class SanityError(CscError):
    """Too few matches to fit, or a saved fit that cannot be read."""


@dataclass(frozen=True, slots=True)
class SanityFit:
    """A fit of box height (px) against camera range (m); JSON via to_dict/from_dict."""

    form: str
    coef: tuple[float, float]
    residual_std: float
    z_limit: float
    n_matches: int
    n_rejected: int
    range_min_m: float
    range_max_m: float

    def predict_px(self, range_m: npt.ArrayLike) -> F64:
        """The expected box height at each range."""
        r = np.asarray(range_m, dtype=np.float64)
        a, b = self.coef
        if self.form == "loglog":
            return np.asarray(np.exp(a + b * np.log(r)))
        return np.asarray(a / r + b)

    def residual(self, box_height_px: npt.ArrayLike, range_m: npt.ArrayLike) -> F64:
        """Residuals in the fit's own space (log pixels or pixels)."""
        h = np.asarray(box_height_px, dtype=np.float64)
        if self.form == "loglog":
            return np.asarray(np.log(h) - np.log(self.predict_px(range_m)))
        return np.asarray(h - self.predict_px(range_m))

    def zscore(self, box_height_px: npt.ArrayLike, range_m: npt.ArrayLike) -> F64:
        """Each match's residual in units of the fit's residual standard deviation."""
        return np.asarray(self.residual(box_height_px, range_m) / self.residual_std)

    def to_dict(self) -> dict[str, Any]:
        """The fit as a JSON-ready dict (what `sanity.json` holds)."""
        return {
            "form": self.form,
            "coef": list(self.coef),
            "residual_std": self.residual_std,
            "z_limit": self.z_limit,
            "n_matches": self.n_matches,
            "n_rejected": self.n_rejected,
            "range_min_m": self.range_min_m,
            "range_max_m": self.range_max_m,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SanityFit:
        """The fit `to_dict` wrote; SanityError for a missing or bad field or an unknown form."""
        try:
            a, b = (float(v) for v in data["coef"])
            fit = cls(
                form=str(data["form"]),
                coef=(a, b),
                residual_std=float(data["residual_std"]),
                z_limit=float(data["z_limit"]),
                n_matches=int(data["n_matches"]),
                n_rejected=int(data["n_rejected"]),
                range_min_m=float(data["range_min_m"]),
                range_max_m=float(data["range_max_m"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise SanityError(f"sanity fit: missing or bad field ({err!r})") from None
        if fit.form not in FORMS:
            raise SanityError(f"sanity fit: form {fit.form!r} is not one of {', '.join(FORMS)}")
        return fit


def _least_squares(form: str, h: F64, r: F64) -> tuple[float, float]:
    if form == "loglog":
        x, y = np.log(r), np.log(h)
        slope, intercept = np.polyfit(x, y, 1)
        return float(intercept), float(slope)
    a, b = np.polyfit(1.0 / r, h, 1)
    return float(a), float(b)


def fit_sanity(
    box_height_px: npt.ArrayLike,
    range_m: npt.ArrayLike,
    *,
    form: str = "loglog",
    z_limit: float = 2.0,
    iterations: int = 2,
    exclude: npt.ArrayLike | None = None,
) -> SanityFit:
    """Fit box height against range; see the module docstring for the forms and passes.

    Rows where `exclude` is true (cut boxes) take no part in the fit.
    """
    if form not in FORMS:
        raise SanityError(f"sanity fit: form {form!r} is not one of {', '.join(FORMS)}")
    h = np.asarray(box_height_px, dtype=np.float64)
    r = np.asarray(range_m, dtype=np.float64)
    usable = np.isfinite(h) & np.isfinite(r) & (h > 0) & (r > 0)
    if exclude is not None:
        usable &= ~np.asarray(exclude, dtype=bool)
    if usable.sum() < 3:
        raise SanityError(
            f"sanity fit: {int(usable.sum())} usable matches (box height > 0 and range > 0); "
            "at least 3 are needed"
        )
    keep = usable.copy()
    fit: SanityFit | None = None
    for _ in range(max(iterations, 1)):
        if keep.sum() < 3:
            break
        coef = _least_squares(form, h[keep], r[keep])
        trial = SanityFit(form, coef, 1.0, z_limit, int(usable.sum()), 0, 0.0, 0.0)
        res = trial.residual(h, r)
        std = float(np.std(res[keep], ddof=2)) if keep.sum() > 2 else 0.0
        std = std if std > 0 else 1e-12
        fit = SanityFit(
            form=form,
            coef=coef,
            residual_std=std,
            z_limit=z_limit,
            n_matches=int(usable.sum()),
            n_rejected=0,
            range_min_m=float(r[keep].min()),
            range_max_m=float(r[keep].max()),
        )
        keep = usable & (np.abs(res / std) <= z_limit)
    assert fit is not None  # the first pass always runs: usable.sum() >= 3
    rejected = int(usable.sum() - keep.sum())
    return SanityFit(
        form=fit.form,
        coef=fit.coef,
        residual_std=fit.residual_std,
        z_limit=fit.z_limit,
        n_matches=fit.n_matches,
        n_rejected=rejected,
        range_min_m=fit.range_min_m,
        range_max_m=fit.range_max_m,
    )


def apply_sanity(
    frame: pd.DataFrame,
    fit: SanityFit,
    *,
    height_column: str = "box_height_px",
    range_column: str = "camera_range_m",
    cut_column: str = "box_cut",
) -> pd.DataFrame:
    """A copy of `frame` with `zscore` (residual / std) and `sane` columns.

    `sane` is |z| <= limit, or z <= limit for a cut box (the column `cut_column`, if any).
    """
    z = fit.zscore(frame[height_column].to_numpy(), frame[range_column].to_numpy())
    out = frame.copy()
    out["zscore"] = z
    sane = np.abs(z) <= fit.z_limit
    if cut_column in frame:
        cut = frame[cut_column].to_numpy(dtype=bool)
        sane = np.where(cut, z <= fit.z_limit, sane)
    out["sane"] = sane
    return out

"""The paper's "box height vs range" figure: matches, the fit, and the rejected points."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from csc.sanity.fit import SanityFit, apply_sanity
from csc.style import SINGLE_COLUMN_IN, figure


def sanity_figure(matches: pd.DataFrame, fit: SanityFit) -> Figure:
    """Box height against camera range, accepted and rejected matches, the fit and ±z band.

    Accepted and rejected are `apply_sanity`'s verdicts (a cut box is judged one-sided).
    """
    fig = figure((SINGLE_COLUMN_IN[0] + 0.6, SINGLE_COLUMN_IN[1] + 0.3))
    ax = fig.add_subplot()
    r = matches["camera_range_m"].to_numpy(np.float64)
    h = matches["box_height_px"].to_numpy(np.float64)
    sane = apply_sanity(matches, fit)["sane"].to_numpy(dtype=bool)
    ax.scatter(
        r[sane], h[sane], s=6, color="#1b9e77", alpha=0.6, lw=0, label=f"accepted ({sane.sum()})"
    )
    ax.scatter(
        r[~sane],
        h[~sane],
        s=10,
        color="#d95f02",
        marker="x",
        lw=0.8,
        label=f"rejected ({(~sane).sum()})",
    )
    lo = max(0.5, float(np.nanmin(r)) * 0.9) if r.size else 1.0
    hi = float(np.nanmax(r)) * 1.05 if r.size else 30.0
    grid = np.linspace(lo, hi, 200)
    ax.plot(grid, fit.predict_px(grid), color="black", lw=1.2, label=_fit_label(fit))
    if fit.form == "loglog":
        band = np.exp(fit.z_limit * fit.residual_std)
        upper, lower = fit.predict_px(grid) * band, fit.predict_px(grid) / band
    else:
        upper = fit.predict_px(grid) + fit.z_limit * fit.residual_std
        lower = fit.predict_px(grid) - fit.z_limit * fit.residual_std
    ax.fill_between(
        grid, lower, upper, color="black", alpha=0.08, lw=0, label=f"±{fit.z_limit:g} σ"
    )
    ax.set_xlabel("range from the camera (m)")
    ax.set_ylabel("person box height (px)")
    ax.set_title("Sanity check: box height vs range")
    ax.set_ylim(0, max(float(np.nanmax(h)) * 1.1 if h.size else 100.0, 10.0))
    ax.legend(frameon=False)
    return fig


def _fit_label(fit: SanityFit) -> str:
    a, b = fit.coef
    if fit.form == "loglog":
        return rf"fit $h = {np.exp(a):.0f}\,r^{{{b:.2f}}}$"
    return rf"fit $h = {a:.0f}/r {b:+.1f}$"

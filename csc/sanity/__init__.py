"""The sanity check: person-box height against range over all 3D matches of the drives.

`fit` is the math (the line of best fit, z-scores, the verdicts); `check` the stage that
`csc profile`, `csc replay` and `csc figures` all call (the fit over every drive's
matches, `sanity.json`, applying it to a drive's pedestrians); `plot` its figure.
"""

from csc.sanity.check import (
    SANITY_JSON,
    SANITY_PNG,
    SanityCheck,
    all_matches,
    fit_matches,
    keep_sane,
    read_sanity,
    sanity_check,
    write_sanity,
)
from csc.sanity.fit import FORMS, SanityError, SanityFit, apply_sanity, fit_sanity

__all__ = [
    "FORMS",
    "SANITY_JSON",
    "SANITY_PNG",
    "SanityCheck",
    "SanityError",
    "SanityFit",
    "all_matches",
    "apply_sanity",
    "fit_matches",
    "fit_sanity",
    "keep_sane",
    "read_sanity",
    "sanity_check",
    "write_sanity",
]

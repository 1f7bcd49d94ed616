"""The sanity check as a stage: fit over every drive's matches, save, read back, apply.

`csc profile` and `csc figures` fit over all extracted drives and write
`PROFILES/sanity.json` (the fit) and `PROFILES/sanity.png`; `csc replay` reads that fit,
or, before any profile is built, fits over the drives it replays (and says so). All three
go through `sanity_check`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from csc.atomic import write_text
from csc.config import Config
from csc.errors import CscError
from csc.sanity.fit import SanityError, SanityFit, apply_sanity, fit_sanity
from csc.tables import PEDESTRIANS, extracted_drives, has_table, read_table

SANITY_JSON = "sanity.json"
SANITY_PNG = "sanity.png"
MATCH_COLUMNS = ("t", "box_height_px", "camera_range_m")
CHECK_COLUMNS = ("box_height_px", "camera_range_m")


@dataclass(frozen=True)
class SanityCheck:
    """The fit the drives are checked with, the matches it was made from, and its origin.

    `fit` is None with fewer than 3 usable matches (nothing is rejected then); `note` says
    when it was fitted in this run without being saved (else None).
    """

    fit: SanityFit | None
    matches: pd.DataFrame
    note: str | None = None


def all_matches(data_dir: Path) -> pd.DataFrame:
    """Every extracted drive's fused 3D matches (pedestrians.parquet), with a drive column."""
    parts = []
    for folder in extracted_drives(data_dir):
        if has_table(folder, PEDESTRIANS):
            table = read_table(folder / PEDESTRIANS, MATCH_COLUMNS, None)
            parts.append(table.assign(drive=folder.name))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def fit_matches(matches: pd.DataFrame, config: Config) -> SanityFit | None:
    """The fit over MATCHES with the `[sanity]` settings (None with fewer than 3, or
    without box heights and camera ranges)."""
    if len(matches) < 3 or not set(CHECK_COLUMNS) <= set(matches.columns):
        return None
    f = config.sanity
    return fit_sanity(
        matches["box_height_px"].to_numpy(),
        matches["camera_range_m"].to_numpy(),
        form=f.fit,
        z_limit=f.z_limit,
        iterations=f.iterations,
        exclude=matches["box_cut"].to_numpy(dtype=bool) if "box_cut" in matches else None,
    )


def write_sanity(fit: SanityFit, matches: pd.DataFrame, out_dir: Path) -> tuple[Path, Path]:
    """`sanity.json` (the fit, which the replay applies) and `sanity.png` (the figure)."""
    from csc.sanity.plot import sanity_figure  # noqa: PLC0415  (matplotlib only when drawing)
    from csc.style import save  # noqa: PLC0415

    path = write_text(out_dir / SANITY_JSON, json.dumps(fit.to_dict(), indent=2) + "\n")
    png = save(sanity_figure(matches, fit), out_dir / SANITY_PNG)
    return path, png


def read_sanity(profiles_dir: Path) -> SanityFit | None:
    """The fit saved in PROFILES_DIR/sanity.json (None if there is none)."""
    path = profiles_dir / SANITY_JSON
    if not path.is_file():
        return None
    try:
        return SanityFit.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (json.JSONDecodeError, SanityError, KeyError, TypeError, ValueError) as err:
        msg = f"{path}: unreadable sanity fit ({err}); re-run csc profile"
        raise CscError(msg) from None


def sanity_check(
    matches: pd.DataFrame, config: Config, profiles_dir: Path, *, refit: bool
) -> SanityCheck:
    """The sanity check of the drives whose MATCHES (`all_matches`) are given.

    REFIT (csc profile, csc figures): fit over all the matches and write `sanity.json` and
    `sanity.png` into PROFILES_DIR. Otherwise (csc replay): the fit saved there, or without
    one a fit over the matches that is not saved.
    """
    if not refit:
        saved = read_sanity(profiles_dir)
        if saved is not None:
            return SanityCheck(saved, matches)
    fit = fit_matches(matches, config)
    if fit is None:
        return SanityCheck(None, matches)
    if refit:
        write_sanity(fit, matches, profiles_dir)
        return SanityCheck(fit, matches)
    note = f"no {profiles_dir / SANITY_JSON}: sanity check fitted over this run"
    return SanityCheck(fit, matches, note)


def keep_sane(pedestrians: pd.DataFrame, fit: SanityFit | None) -> pd.DataFrame:
    """The rows of a drive's pedestrians table the fit accepts, with `zscore` and `sane`.

    Without a fit, or a table without the check's columns, the rows are kept as they are.
    """
    p = pedestrians
    if fit is None or not len(p) or not set(CHECK_COLUMNS) <= set(p.columns):
        return p
    checked = apply_sanity(p, fit)
    return checked[checked["sane"]].reset_index(drop=True)

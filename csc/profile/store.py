"""Profiles on disk: read extracted drives' tables, write `profiles/<road>.*` atomically."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq

from csc.atomic import write_csv, write_parquet, write_text
from csc.config import Config
from csc.errors import CscError
from csc.fusion.sanity import SanityFit, fit_sanity
from csc.fusion.sanity_plot import sanity_figure
from csc.profile.plot import profile_figure
from csc.profile.samples import drive_samples
from csc.profile.table import Profile, build_profile
from csc.segments import PROFILE_ROADS, UNLABELLED, Segments
from csc.style import save

FRAMES = "frames.parquet"
ODOMETRY = "odometry.parquet"
INCOMPLETE = ".csc-incomplete"  # csc.extract.tables.INCOMPLETE: tables being replaced


class ProfileError(CscError):
    """A profile cannot be built from the data given."""


@dataclass(frozen=True, slots=True)
class ProfileFiles:
    table_parquet: Path
    table_csv: Path
    tallies_csv: Path
    figure_png: Path


def extracted_drives(data_dir: Path) -> list[Path]:
    """The drive folders under DATA_DIR that hold frames and odometry tables."""
    if not data_dir.is_dir():
        raise ProfileError(
            f"{data_dir}: no such data folder; run `csc extract BAGS --out {data_dir}`"
        )
    drives = sorted(
        p.parent for p in data_dir.glob(f"*/{FRAMES}") if (p.parent / ODOMETRY).is_file()
    )
    for folder in drives:
        if (folder / INCOMPLETE).exists():
            raise ProfileError(
                f"{folder}: its extraction was interrupted while writing the tables; re-run "
                "`csc extract` (it redoes only the unfinished drives)"
            )
    if not drives:
        raise ProfileError(
            f"{data_dir}: no extracted drives (no <drive>/{FRAMES} and {ODOMETRY}); "
            f"run `csc extract BAGS --out {data_dir}` first"
        )
    return drives


def read_table(
    path: Path, columns: Sequence[str], optional: Sequence[str] | None = (), *, what: str = ""
) -> pd.DataFrame:
    """An extracted table with its required COLUMNS and those of OPTIONAL it has (None: all).

    A missing, unreadable or incomplete table is one line naming it and saying to re-run
    csc extract.
    """
    kind = f"{what} table" if what else "table"
    try:
        have = pq.read_schema(path).names
        extra = have if optional is None else optional
        wanted = [c for c in dict.fromkeys((*columns, *extra)) if c in have]
        arrow = pq.read_table(path, columns=wanted)
        # numpy columns straight from arrow: a third of the time of to_pandas on 50 Hz tables
        table = pd.DataFrame({c: arrow.column(c).to_numpy() for c in wanted}, copy=False)
    except FileNotFoundError:
        raise ProfileError(f"{path}: no {kind}; re-run `csc extract` on this drive") from None
    except (OSError, ValueError) as err:
        msg = f"{path}: unreadable {kind} ({err}); re-run `csc extract --force`"
        raise ProfileError(msg) from None
    missing = [c for c in columns if c not in table]
    if missing:
        raise ProfileError(f"{path}: {kind} lacks {', '.join(missing)}; re-run csc extract")
    return table


def front_camera(config: Config) -> str:
    """The camera whose person count is the density: the first configured namespace."""
    return config.topics.cameras[0].rstrip("/").rsplit("/", 1)[-1]


def load_samples(data_dir: Path, segments: Segments | None, config: Config) -> pd.DataFrame:
    """Every extracted drive's samples, labelled with road types."""
    camera = front_camera(config)
    parts = []
    for folder in extracted_drives(data_dir):
        frames = read_table(folder / FRAMES, ("t", "n_persons"), ("camera",), what="frames")
        odometry = read_table(
            folder / ODOMETRY, ("t", "speed_kph"), ("lat", "lon"), what="odometry"
        )
        parts.append(drive_samples(folder.name, frames, odometry, segments, camera))
    return pd.concat(parts, ignore_index=True)


def group_name(roads: Sequence[str]) -> str:
    return "+".join(dict.fromkeys(roads))


def profile_for(
    samples: pd.DataFrame, roads: Sequence[str], config: Config, data_dir: Path
) -> Profile:
    """The profile of the samples labelled with any of ROADS."""
    for road in roads:
        if road not in PROFILE_ROADS:
            raise ProfileError(f"--road {road}: use one of {', '.join(PROFILE_ROADS)}")
    chosen = samples[samples["road_type"].isin(list(roads))]
    name = group_name(roads)
    if chosen.empty:
        labelled = samples[samples["road_type"] != UNLABELLED]["road_type"].value_counts()
        have = ", ".join(f"{k} {v}" for k, v in labelled.items()) or "none"
        raise ProfileError(
            f"{data_dir}: no samples of road type {name} in {samples['drive'].nunique()} "
            f"drive(s) (samples per road type: {have}); check the segments file's zones"
        )
    return build_profile(
        chosen["n_persons"].to_numpy(), chosen["speed_kph"].to_numpy(), config.profile, name
    )


def write_profile(profile: Profile, out_dir: Path, *, pdf: bool = False) -> ProfileFiles:
    """Write the table (parquet + csv), the tallies (csv) and the stacked-bar figure."""
    stem = out_dir / profile.road_type
    files = ProfileFiles(
        stem.with_suffix(".parquet"),
        stem.with_suffix(".csv"),
        stem.with_name(f"{profile.road_type}.tallies.csv"),
        stem.with_suffix(".png"),
    )
    write_parquet(files.table_parquet, profile.table)
    write_csv(files.table_csv, profile.table)
    write_csv(files.tallies_csv, profile.tallies)
    save(profile_figure(profile), files.figure_png, pdf=pdf)
    return files


PEDESTRIANS = "pedestrians.parquet"
SANITY_JSON = "sanity.json"


def all_matches(data_dir: Path) -> pd.DataFrame:
    """Every extracted drive's fused 3D matches (pedestrians.parquet), with a drive column."""
    parts = []
    for folder in extracted_drives(data_dir):
        path = folder / PEDESTRIANS
        if path.is_file():
            needed = ("t", "box_height_px", "camera_range_m")
            table = read_table(path, needed, None, what="pedestrians")
            parts.append(table.assign(drive=folder.name))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def fit_sanity_check(matches: pd.DataFrame, config: Config) -> SanityFit | None:
    """The sanity-check fit over all matches (None with fewer than 3)."""
    if len(matches) < 3:
        return None
    f = config.fusion
    return fit_sanity(
        matches["box_height_px"].to_numpy(),
        matches["camera_range_m"].to_numpy(),
        form=f.sanity_fit,
        z_limit=f.sanity_z_limit,
        iterations=f.sanity_iterations,
        exclude=matches["box_cut"].to_numpy(dtype=bool) if "box_cut" in matches else None,
    )


def write_sanity(fit: SanityFit, matches: pd.DataFrame, out_dir: Path) -> tuple[Path, Path]:
    """`sanity.json` (the fit, which the replay applies) and `sanity.png` (the figure)."""
    path = write_text(out_dir / SANITY_JSON, json.dumps(fit.to_dict(), indent=2) + "\n")
    png = save(sanity_figure(matches, fit), out_dir / "sanity.png")
    return path, png


def read_sanity(profiles_dir: Path) -> SanityFit | None:
    path = profiles_dir / SANITY_JSON
    if not path.is_file():
        return None
    try:
        return SanityFit.from_dict(json.loads(path.read_text(encoding="utf-8")))
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise ProfileError(f"{path}: unreadable sanity fit ({err}); re-run csc profile") from None

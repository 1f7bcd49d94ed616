"""Profiles on disk: the samples of the extracted drives in, `profiles/<road>.*` out."""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from csc.atomic import write_csv, write_parquet
from csc.config import Config
from csc.errors import CscError
from csc.profile.plot import profile_figure
from csc.profile.samples import DriveSamples, sample_arrays, samples_frame
from csc.profile.table import Profile, build_profile
from csc.roads import PROFILE_ROADS, UNLABELLED
from csc.segments import Segments
from csc.style import save
from csc.tables import FRAMES, ODOMETRY, extracted_drives, read_table
from csc.workspace import read

READ_THREADS = 2  # drives read at once: decoding overlaps the other drive's numpy work


class ProfileError(CscError):
    """A profile cannot be built from the data given."""


@dataclass(frozen=True, slots=True)
class ProfileFiles:
    """The files `write_profile` wrote: table (parquet, csv), tallies (csv), figure (png)."""

    table_parquet: Path
    table_csv: Path
    tallies_csv: Path
    figure_png: Path


def load_samples(data_dir: Path, segments: Segments | None, camera: str) -> pd.DataFrame:
    """Every extracted drive's samples, labelled with road types; CAMERA's count is the
    density.

    No frame of CAMERA in any drive is a ProfileError listing the drives and the cameras
    their frames tables hold.
    """

    def one(folder: Path) -> tuple[DriveSamples, list[str] | None]:
        frames = read_table(folder / FRAMES, ("t", "n_persons"), ("camera",), copy=False)
        odometry = read_table(folder / ODOMETRY, ("t", "speed_kph"), ("lat", "lon"), copy=False)
        cams = sorted(str(c) for c in pd.unique(frames["camera"])) if "camera" in frames else None
        return sample_arrays(folder.name, frames, odometry, segments, camera), cams

    folders = extracted_drives(data_dir)
    with ThreadPoolExecutor(max_workers=min(READ_THREADS, len(folders))) as pool:
        done = list(pool.map(one, folders))  # parquet decoding and numpy release the GIL
    parts = [samples for samples, _ in done]
    seen = {f.name: cams for f, (_, cams) in zip(folders, done, strict=True) if cams is not None}
    if seen and not any(camera in cams for cams in seen.values()):
        listed = "; ".join(f"{d}: {', '.join(c) or 'none'}" for d, c in seen.items())
        raise ProfileError(
            f"{data_dir}: no frames of camera {camera} in the {len(seen)} drive(s) found "
            f"(cameras in their frames tables: {listed}); pass --camera NAME"
        )
    return samples_frame([f.name for f in folders], parts)


def camera_gaps(data_dir: Path, camera: str) -> list[str]:
    """One line per extracted drive whose video of CAMERA lacked frames (the manifest's
    `recovered.videos`): the profile uses the frames that are there."""
    lines = []
    for folder in extracted_drives(data_dir):
        manifest = read(folder)
        lack = None if manifest is None else manifest.video_gap(camera)
        if lack is None:
            continue
        line = f"{folder.name}: camera {camera} lacks {lack.frames_missing} of its frames"
        if lack.missing_from_s is not None:
            line += f", missing from t = {lack.missing_from_s:.3f} s"
        lines.append(line + "; the profile uses the frames that are there")
    return lines


def group_name(roads: Sequence[str]) -> str:
    """The profile name of ROADS: the road types joined by `+` in order, repeats dropped."""
    return "+".join(dict.fromkeys(roads))


def profile_for(
    samples: pd.DataFrame, roads: Sequence[str], config: Config, data_dir: Path
) -> Profile:
    """The profile of the samples labelled with any of ROADS."""
    for road in roads:
        if road not in PROFILE_ROADS:
            raise ProfileError(f"--road {road}: use one of {', '.join(PROFILE_ROADS)}")
    chosen = samples["road_type"].isin(list(roads)).to_numpy(bool)
    name = group_name(roads)
    if not chosen.any():
        labelled = samples[samples["road_type"] != UNLABELLED]["road_type"].value_counts()
        have = ", ".join(f"{k} {v}" for k, v in labelled.items()) or "none"
        raise ProfileError(
            f"{data_dir}: no samples of road type {name} in {samples['drive'].nunique()} "
            f"drive(s) (samples per road type: {have}); check the segments file's zones"
        )
    n_persons, speed = samples["n_persons"].to_numpy(), samples["speed_kph"].to_numpy()
    return build_profile(n_persons[chosen], speed[chosen], config.profile, name)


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

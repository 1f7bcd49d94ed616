"""`csc replay`: every extracted drive through the controller, for every scale, in one run.

Reads each drive's tables once (`odometry`, `frames`, `pedestrians` if fused), the built
profiles (or the paper's table before any is built) and the segments file; writes
`replay/<drive>/timeline.parquet` (one row per step per scale), the drive's timeline
figure, `replay/histogram.png` (final − driver per road type and scale) and
`replay/metrics.csv`.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from csc.atomic import write_csv, write_parquet, write_text
from csc.config import Config
from csc.controller.context import ContextTable, context_from_profiles, paper_context
from csc.controller.metrics import SKIP_ROADS, replay_metrics
from csc.controller.plot import histogram_figure, timeline_figure
from csc.controller.timeline import DriveInputs, prepare, timeline
from csc.errors import CscError
from csc.fusion.sanity import apply_sanity
from csc.profile.binning import DensityBins
from csc.profile.store import (
    FRAMES,
    ODOMETRY,
    SANITY_JSON,
    extracted_drives,
    fit_sanity_check,
    front_camera,
    read_sanity,
    read_table,
)
from csc.segments import Segments
from csc.style import save

PEDESTRIANS = "pedestrians.parquet"
PED_COLUMNS = ("t", "x", "y")


class ReplayError(CscError):
    """A drive or an option cannot be replayed."""


@dataclass(frozen=True, slots=True)
class ReplayResult:
    drives: tuple[str, ...]
    metrics_csv: Path
    histogram_png: Path
    timelines: tuple[Path, ...]
    context_sources: dict[str, str]
    notes: tuple[str, ...]


def check_scales(scales: Sequence[float]) -> tuple[float, ...]:
    if not scales:
        raise ReplayError("give at least one --scale (the lateral scaling factor k, e.g. 3)")
    for k in scales:
        if not (np.isfinite(k) and k > 0):
            raise ReplayError(f"--scale {k}: the lateral scaling factor must be > 0")
    return tuple(dict.fromkeys(float(k) for k in scales))


def built_profiles(profiles_dir: Path) -> dict[str, pd.DataFrame]:
    """The profile tables under PROFILES_DIR by name (`shared`, `shared+semi-shared`, ...)."""
    tables = {}
    for path in sorted(profiles_dir.glob("*.parquet")) if profiles_dir.is_dir() else []:
        table = pd.read_parquet(path)
        if {"density_bin", "mean_kph"} <= set(table.columns):
            tables[path.stem] = table
    return tables


def load_drive(folder: Path) -> tuple[DriveInputs, list[str]]:
    notes = []
    odometry = read_table(
        folder / ODOMETRY, ("t", "speed_kph", "yaw_rate"), ("lat", "lon"), what="odometry"
    )
    if len(odometry) < 2:
        raise ReplayError(f"{folder / ODOMETRY}: the drive has no odometry to replay")
    frames = read_table(folder / FRAMES, ("t", "n_persons"), ("camera",), what="frames")
    ped_path = folder / PEDESTRIANS
    if ped_path.is_file():
        peds = read_table(ped_path, PED_COLUMNS, None, what="pedestrians")
    else:
        peds = pd.DataFrame({c: pd.Series(dtype=float) for c in PED_COLUMNS})
        notes.append(f"{folder.name}: no {PEDESTRIANS}: proximity layer undefined")
    return DriveInputs(folder.name, odometry, frames, peds.reset_index(drop=True)), notes


def sanity_checked(
    drives: list[tuple[DriveInputs, list[str]]],
    profiles_dir: Path,
    config: Config,
    notes: list[str],
) -> list[tuple[DriveInputs, list[str]]]:
    """The drives with only the 3D matches the sanity check accepts.

    The fit is `PROFILES/sanity.json` (written by csc profile); without it, the fit is made
    here over all the drives' matches (and not saved).
    """
    peds = [d.pedestrians for d, _ in drives if "camera_range_m" in d.pedestrians]
    matches = pd.concat(peds, ignore_index=True) if peds else pd.DataFrame()
    fit = read_sanity(profiles_dir)
    if fit is None:
        fit = fit_sanity_check(matches, config)
        if fit is not None:
            notes.append(f"no {profiles_dir / SANITY_JSON}: sanity check fitted over this run")
    if fit is None:
        return drives
    out = []
    for drive, n in drives:
        p = drive.pedestrians
        if "camera_range_m" in p and "box_height_px" in p and len(p):
            p = apply_sanity(p, fit)
            p = p[p["sane"]].reset_index(drop=True)
        out.append((dataclasses.replace(drive, pedestrians=p), n))
    return out


def context_for(
    profiles_dir: Path, roads: set[str], config: Config, notes: list[str]
) -> ContextTable:
    bins = DensityBins.of(config.profile.density_bins)
    tables = built_profiles(profiles_dir)
    if not tables:
        notes.append(f"no profiles built in {profiles_dir}: the paper's table is the context layer")
        paper = paper_context(bins)
        keep = {r: v for r, v in paper.kph.items() if r in roads}
        return ContextTable(bins, keep, dict.fromkeys(keep, "paper"))
    return context_from_profiles(tables, bins, roads, fallback=config.controller.profile_fallback)


def replay_all(
    data_dir: Path,
    profiles_dir: Path,
    segments: Segments | None,
    *,
    scales: Sequence[float],
    out_dir: Path,
    config: Config,
    progress: Callable[[str], None] = lambda _m: None,
) -> ReplayResult:
    ks = check_scales(scales)
    camera = front_camera(config)
    notes: list[str] = []
    drives = [load_drive(f) for f in extracted_drives(data_dir)]
    for _, n in drives:
        notes += n
    drives = sanity_checked(drives, profiles_dir, config, notes)
    # Steps without context first: the road types visited decide which profiles are needed.
    bins = DensityBins.of(config.profile.density_bins)
    no_context = ContextTable(bins, {}, {})
    prepared = [prepare(drive, segments, no_context, config, camera) for drive, _ in drives]
    visited = set().union(*(set(np.unique(s.road_type)) for s in prepared)) - set(SKIP_ROADS)
    context = context_for(profiles_dir, visited, config, notes)
    timelines, metrics, paths = [], [], []
    for (drive, _), bare in zip(drives, prepared, strict=True):
        progress(drive.name)
        steps = dataclasses.replace(bare, context_kph=context.lookup_kph(bare.road_type, bare.n_2d))
        tl = timeline(steps, ks, config)
        folder = out_dir / drive.name
        paths.append(write_parquet(folder / "timeline.parquet", tl))
        save(timeline_figure(tl, drive.name), folder / "timeline.png")
        timelines.append(tl)
        metrics.append(replay_metrics(tl, drive.name, config.controller.step_s))
    all_tl = pd.concat(timelines, ignore_index=True)
    metrics_csv = write_csv(out_dir / "metrics.csv", pd.concat(metrics, ignore_index=True))
    hist = save(histogram_figure(all_tl, ks), out_dir / "histogram.png")
    sources = dict(context.source)
    write_text(out_dir / "context.json", json.dumps(sources, indent=2) + "\n")
    return ReplayResult(
        tuple(d.name for d, _ in drives), metrics_csv, hist, tuple(paths), sources, tuple(notes)
    )

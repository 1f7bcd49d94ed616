"""`csc replay`: every extracted drive through the controller, for every scale, in one run.

Three steps, kept apart:

* `load_inputs` reads each drive's tables once (`odometry`, `frames`, `pedestrians` if
  fused, the latter sanity-checked), and the built profiles (none: the paper's table);
* `replay` computes, with no files: each drive's timeline (one row per step per scale),
  the metrics (final − driver per drive, road type and scale) and the context layer's
  sources;
* `write_replay` writes `replay/<drive>/timeline.parquet` and its figure,
  `replay/metrics.csv`, `replay/histogram.png` and `replay/context.json`.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from csc.atomic import write_csv, write_parquet, write_text
from csc.config import Config
from csc.controller.compare import layer_comparison
from csc.controller.context import ContextTable, context_from_profiles, paper_context
from csc.controller.metrics import SKIP_ROADS, replay_metrics
from csc.controller.safety import safety_of
from csc.controller.timeline import DriveInputs, Track, timeline, track_of, uses_paper_layer
from csc.errors import CscError
from csc.profile.binning import DensityBins
from csc.sanity import SanityCheck, keep_sane, sanity_check
from csc.segments import Segments
from csc.tables import (
    FRAMES,
    ODOMETRY,
    PEDESTRIANS,
    SCANS,
    extracted_drives,
    has_table,
    read_output_table,
    read_table,
)

PED_COLUMNS = ("t", "x", "y")
TIMELINE = "timeline.parquet"
TRACKS = "tracks.parquet"


class ReplayError(CscError):
    """A drive or an option cannot be replayed."""


@dataclass(frozen=True)
class ReplayInputs:
    """Everything the replay computes from, loaded: no file is read after this.

    `drives` hold only the 3D matches the sanity check accepts; `profiles` are the built
    profile tables by name (`shared`, `shared+semi-shared`, ...), empty before any is built;
    `camera` is the front camera, whose count is the density; `sanity` the check the drives'
    matches went through (its fit and all the matches, for the figure).
    """

    drives: tuple[DriveInputs, ...]
    segments: Segments | None
    profiles: Mapping[str, pd.DataFrame]
    camera: str
    sanity: SanityCheck
    notes: tuple[str, ...]


@dataclass(frozen=True)
class ReplayResult:
    """The replay of every drive at every scale, in memory.

    `timelines` maps each drive to its timeline (columns of csc.controller.timeline);
    `metrics` has one row per drive, road type and scale (csc.controller.metrics);
    `context_sources` maps each road type to the profile its context speed came from.
    """

    scales: tuple[float, ...]
    timelines: Mapping[str, pd.DataFrame]
    metrics: pd.DataFrame
    context_sources: Mapping[str, str]
    notes: tuple[str, ...]
    # per drive, the tracked pedestrians (csc.track); the layers side by side
    # (csc.controller.compare: one row per drive, road type, layer and scale)
    tracks: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    layers: pd.DataFrame = field(default_factory=pd.DataFrame)
    # per drive and layer (the paper's at the first scale): DRAC and TTC against the tracks
    # (a real drive has no ground truth; csc.controller.safety)
    safety: pd.DataFrame = field(default_factory=pd.DataFrame)

    @property
    def drives(self) -> tuple[str, ...]:
        """The drives replayed, in order."""
        return tuple(self.timelines)

    def all_timelines(self) -> pd.DataFrame:
        """Every drive's timeline in one table, with a `drive` column."""
        return pd.concat(
            [tl.assign(drive=name) for name, tl in self.timelines.items()], ignore_index=True
        )


@dataclass(frozen=True, slots=True)
class ReplayFiles:
    """What `write_replay` wrote."""

    metrics_csv: Path
    histogram_png: Path
    context_json: Path
    timelines: tuple[Path, ...]
    layers_csv: Path | None = None
    safety_csv: Path | None = None


def check_scales(scales: Sequence[float]) -> tuple[float, ...]:
    """The distinct scales of a sweep, in order; none, or one not > 0, is a ReplayError."""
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
        table = read_output_table(path, "profile table")
        if {"density_bin", "mean_kph"} <= set(table.columns):
            tables[path.stem] = table
    return tables


def load_drive(folder: Path) -> tuple[DriveInputs, list[str]]:
    """One extracted drive's tables, and a note if it has no pedestrians table."""
    notes = []
    odometry = read_table(
        folder / ODOMETRY, ("t", "speed_kph", "yaw_rate"), ("lat", "lon", "x", "y", "yaw")
    )
    if len(odometry) < 2:
        raise ReplayError(f"{folder / ODOMETRY}: the drive has no odometry to replay")
    frames = read_table(folder / FRAMES, ("t", "n_persons"), ("camera",))
    scan_times = None
    if has_table(folder, PEDESTRIANS):
        peds = read_table(folder / PEDESTRIANS, PED_COLUMNS, None)
        if has_table(folder, SCANS):
            scan_times = read_table(folder / SCANS, ("t",))["t"].to_numpy(np.float64)
    else:
        peds = pd.DataFrame({c: pd.Series(dtype=float) for c in PED_COLUMNS})
        notes.append(f"{folder.name}: no {PEDESTRIANS}: proximity layer undefined")
    drive = DriveInputs(folder.name, odometry, frames, peds.reset_index(drop=True), scan_times)
    return drive, notes


def load_inputs(
    data_dir: Path,
    profiles_dir: Path,
    segments: Segments | None,
    config: Config,
    *,
    camera: str | None = None,
    refit: bool = False,
) -> ReplayInputs:
    """Read every extracted drive under DATA_DIR, sanity-check its 3D matches with the fit
    in PROFILES_DIR (or one made over these drives), and read the built profiles.

    CAMERA is the front camera (None: the config's; csc.settings resolves it from the
    drives' manifests). REFIT (csc figures) fits over these drives' matches and saves the
    fit into PROFILES_DIR first, as csc profile does (csc.sanity.sanity_check)."""
    notes: list[str] = []
    loaded = []
    for folder in extracted_drives(data_dir):
        drive, drive_notes = load_drive(folder)
        loaded.append(drive)
        notes += drive_notes
    parts = [d.pedestrians.assign(drive=d.name) for d in loaded if len(d.pedestrians)]
    matches = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    check = sanity_check(matches, config, profiles_dir, refit=refit)
    if check.note is not None:
        notes.append(check.note)
    drives = tuple(replace(d, pedestrians=keep_sane(d.pedestrians, check.fit)) for d in loaded)
    profiles = built_profiles(profiles_dir)
    if not profiles:
        notes.append(f"no profiles built in {profiles_dir}: the paper's table is the context layer")
    front = camera if camera is not None else config.topics.front_camera
    return ReplayInputs(drives, segments, profiles, front, check, tuple(notes))


def context_table(
    profiles: Mapping[str, pd.DataFrame], roads: set[str], config: Config
) -> ContextTable:
    """The context layer for the road types ROADS: the built PROFILES, else the paper's."""
    bins = DensityBins.of(config.profile.density_bins)
    if not profiles:
        paper = paper_context(bins)
        keep = {r: v for r, v in paper.kph.items() if r in roads}
        return ContextTable(bins, keep, dict.fromkeys(keep, "paper"))
    return context_from_profiles(profiles, bins, roads, fallback=config.controller.profile_fallback)


def replay(
    inputs: ReplayInputs,
    config: Config,
    scales: Sequence[float],
    *,
    progress: Callable[[str], None] = lambda _m: None,
) -> ReplayResult:
    """Every drive of INPUTS through the controller at every scale (no files)."""
    ks = check_scales(scales)
    camera = inputs.camera
    # The road types visited decide which profiles are needed, so the tracks come first.
    tracks = [track_of(drive, inputs.segments, config, camera) for drive in inputs.drives]
    visited = set().union(*(set(np.unique(tr.road_type)) for tr in tracks)) - set(SKIP_ROADS)
    context = context_table(inputs.profiles, visited, config)
    timelines, metrics, layers, safety = {}, [], [], []
    step_s = config.controller.step_s
    for drive, track in zip(inputs.drives, tracks, strict=True):
        progress(drive.name)
        tl = timeline(track, context.lookup_kph(track.road_type, track.n_2d), ks, config)
        timelines[drive.name] = tl
        metrics.append(replay_metrics(tl, drive.name, step_s))
        layers.append(layer_comparison(tl, drive.name, step_s))
        safety.append(safety_against_tracks(tl, track, drive.name, config))
    own_k = {r: c.scale for r, c in config.roads.named().items() if c.scale is not None}
    notes = inputs.notes
    if own_k and uses_paper_layer(config.controller):
        listed = ", ".join(f"{r} k = {k:g}" for r, k in own_k.items())
        notes += (f"[roads] sets the paper layer's k on {listed}; the sweep's k on the rest",)
    return ReplayResult(
        scales=ks,
        timelines=timelines,
        metrics=pd.concat(metrics, ignore_index=True),
        context_sources=dict(context.source),
        notes=notes,
        tracks={d.name: tr.tracks for d, tr in zip(inputs.drives, tracks, strict=True)},
        layers=pd.concat(layers, ignore_index=True),
        safety=pd.concat(safety, ignore_index=True),
    )


SAFETY_COLUMNS = (
    "drive",
    "layer",
    "scale",
    "reference",
    "max_drac_mps2",
    "steps_drac_serious",
    "min_ttc_s",
    "steps_in_path",
)


def safety_against_tracks(
    timeline: pd.DataFrame, track: Track, drive: str, config: Config
) -> pd.DataFrame:
    """Each computed layer's safety on DRIVE (the paper's at the timeline's first scale),
    with the drive's own tracks in place of the truth it does not have."""
    rows = []
    first = timeline[timeline["scale"] == timeline["scale"].iloc[0]] if len(timeline) else timeline
    for layer in ("paper", "path"):
        final = first[f"{layer}_final_kph"].to_numpy(np.float64)
        if not np.isfinite(final).any():
            continue  # not computed ([controller] both_layers = false)
        summary = safety_of(final, track, track.tracks, config).summary()
        scale = float(first["scale"].iloc[0]) if layer == "paper" else np.nan
        rows.append(
            {"drive": drive, "layer": layer, "scale": scale, "reference": "tracks", **summary}
        )
    return pd.DataFrame(rows, columns=list(SAFETY_COLUMNS))


def write_replay(result: ReplayResult, out_dir: Path) -> ReplayFiles:
    """The replay's files under OUT_DIR: timelines and their figures, metrics, histogram."""
    from csc.controller.plot import histogram_figure, timeline_figure  # noqa: PLC0415
    from csc.style import save  # noqa: PLC0415  (matplotlib only when drawing)

    paths = []
    for name, tl in result.timelines.items():
        paths.append(write_parquet(out_dir / name / TIMELINE, tl))
        if name in result.tracks:
            write_parquet(out_dir / name / TRACKS, result.tracks[name])
        save(timeline_figure(tl, name), out_dir / name / "timeline.png")
    metrics_csv = write_csv(out_dir / "metrics.csv", result.metrics)
    layers_csv = write_csv(out_dir / "layers.csv", result.layers)
    safety_csv = write_csv(out_dir / "safety.csv", result.safety)
    all_tl = pd.concat(list(result.timelines.values()), ignore_index=True)
    hist = save(histogram_figure(all_tl, result.scales), out_dir / "histogram.png")
    sources = json.dumps(dict(result.context_sources), indent=2) + "\n"
    context_json = write_text(out_dir / "context.json", sources)
    return ReplayFiles(metrics_csv, hist, context_json, tuple(paths), layers_csv, safety_csv)

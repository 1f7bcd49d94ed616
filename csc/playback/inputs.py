"""One extracted drive as playback sees it: its tables, its bag and the replay's timeline.

`load_drive_view` is the one place where playback reads the extraction's tables and runs
the replay for one drive (in memory, at one scale k); everything else in csc.playback
takes the `DriveView` it returns.

The 3D matches keep both outcomes of the sanity check (`zscore`, `sane`): playback shows
the rejected ones too, while the timeline is computed, as `csc replay` does, from the
accepted ones only. The sanity fit is the replay's: the profiles folder's `sanity.json`,
else one made over the matches of every drive in the data folder.

The pedestrian tracks (csc.track, odometry frame) are the same replay's: the table
`csc replay` writes as `replay/<drive>/tracks.parquet`, computed here from the same
accepted matches rather than read back, so a stale or missing replay folder cannot
disagree with the timeline drawn beside it. A drive whose odometry has no pose (x, y,
yaw) has no tracks.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from csc import workspace
from csc.config import Config, LoadedConfig
from csc.controller.replay import ReplayInputs, built_profiles, load_drive, replay
from csc.controller.timeline import DriveInputs
from csc.errors import CscError
from csc.sanity import SanityCheck, SanityFit, all_matches, apply_sanity, sanity_check
from csc.segments import Segments
from csc.settings import follow_drive
from csc.tables import (
    DETECTIONS,
    FRAMES,
    INCOMPLETE,
    ODOMETRY,
    SCANS,
    read_table,
)
from csc.track import empty_tracks
from csc.workspace import Manifest, Workspace, manifest_path

DETECTION_COLUMNS = ("t", "camera", "frame_index", "x1", "y1", "x2", "y2", "score")
FRAME_COLUMNS = ("t", "frame_index", "width", "height", "n_persons")


class PlaybackError(CscError):
    """A drive cannot be rendered or exported: missing tables or bag, or a bad span."""


@dataclass(frozen=True)
class DriveView:
    """What playback shows of one extracted drive (tables sorted by `t`, seconds).

    `frames` and `detections` are the front camera's; `pedestrians` every 3D match with
    `zscore` and `sane`; `timeline` the replay's steps at `scale`; `start_s` the bag's
    first receive time, from which spans (`--from`, `--to`) are counted. `tracks` are
    the replay's pedestrian tracks (csc.track's columns, odometry frame; none without a
    pose) and `odometry` the drive's odometry (`t`, and `x`, `y`, `yaw` where it has a
    pose), to place them in the vehicle frame.
    """

    name: str
    folder: Path
    bag: Path
    camera: str
    start_s: float
    end_s: float
    scale: float
    config: Config
    frames: pd.DataFrame
    detections: pd.DataFrame
    pedestrians: pd.DataFrame
    scans: pd.DataFrame
    timeline: pd.DataFrame
    sanity: SanityFit | None
    notes: tuple[str, ...]
    tracks: pd.DataFrame = field(default_factory=empty_tracks)
    odometry: pd.DataFrame = field(default_factory=pd.DataFrame)


def read_manifest(folder: Path) -> Manifest:
    """The drive folder's manifest; a folder that is not a finished extraction is an error."""
    if not (folder / FRAMES).is_file() or not (folder / ODOMETRY).is_file():
        raise PlaybackError(
            f"{folder}: not an extracted drive (no {FRAMES} and {ODOMETRY}); give a "
            "DATA/<drive> folder written by `csc extract`"
        )
    if (folder / INCOMPLETE).exists():
        raise PlaybackError(
            f"{folder}: its extraction was interrupted while writing the tables; re-run "
            "`csc extract` on it"
        )
    found = workspace.read(folder)
    if found is None:
        raise PlaybackError(
            f"{manifest_path(folder)}: missing, so the drive's bag is unknown; "
            "re-run `csc extract` on the bag"
        )
    return found


def recorded_bag(folder: Path, manifest: Manifest) -> Path:
    """The bag the drive was extracted from; it must still be at the recorded path."""
    bag = Path(manifest.path)
    if not bag.exists():
        raise PlaybackError(
            f"{folder}: its bag is not at {bag} (the path recorded in "
            f"{manifest_path(folder).name}); put the bag (and its camera videos) back there, "
            "or re-extract it from where it is now"
        )
    return bag


def replay_sanity(profiles_dir: Path, data_dir: Path, config: Config) -> SanityCheck:
    """The replay's sanity check: PROFILES_DIR/sanity.json, else a fit over the matches of
    every drive in DATA_DIR (as `csc replay` makes it)."""
    return sanity_check(all_matches(data_dir), config, profiles_dir, refit=False)


def judged(pedestrians: pd.DataFrame, fit: SanityFit | None) -> pd.DataFrame:
    """The 3D matches with `zscore` (NaN without a fit) and `sane` (all without one)."""
    if fit is not None and len(pedestrians) and "camera_range_m" in pedestrians:
        return apply_sanity(pedestrians, fit).reset_index(drop=True)
    return pedestrians.assign(zscore=np.nan, sane=True).reset_index(drop=True)


def drive_timeline(
    drive: DriveInputs,
    segments: Segments | None,
    profiles_dir: Path,
    config: Config,
    *,
    scale: float,
    sanity: SanityCheck,
    notes: list[str],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The replay's timeline of one drive at SCALE and its pedestrian tracks (as
    `csc replay` writes them; its pedestrians: the accepted ones)."""
    profiles = built_profiles(profiles_dir)
    if not profiles:
        notes.append(f"no profiles built in {profiles_dir}: the paper's table is the context layer")
    inputs = ReplayInputs((drive,), segments, profiles, config.topics.front_camera, sanity, ())
    result = replay(inputs, config, [scale])
    tracks = result.tracks.get(drive.name)
    return result.timelines[drive.name], empty_tracks() if tracks is None else tracks


def load_drive_view(
    drive_dir: Path,
    config: LoadedConfig | Config,
    k: float | None = None,
    *,
    profiles_dir: Path | None = None,
    segments_path: Path | None = None,
) -> DriveView:
    """Read one extracted drive and replay it at scale K (default `[controller] scale`).

    The settings extraction read follow the drive (csc.settings.follow_drive: a CONFIG
    that sets one to another value is an error; a plain Config sets none). PROFILES_DIR
    defaults to `profiles` beside the data folder, SEGMENTS_PATH to the data folder's
    `segments.geojson`; without one the road type is unknown (noted).
    """
    folder = drive_dir
    ws = Workspace.of_drive(folder, profiles=profiles_dir)
    manifest = read_manifest(folder)
    bag = recorded_bag(folder, manifest)
    loaded = (
        config
        if isinstance(config, LoadedConfig)
        else LoadedConfig(config, "caller", None, frozenset())
    )
    cfg = follow_drive(folder, manifest, loaded)
    scale = cfg.controller.scale if k is None else float(k)
    if not (np.isfinite(scale) and scale > 0):
        raise PlaybackError(f"-k {scale:g}: the lateral scaling factor must be > 0")
    data_dir, profiles = ws.data, ws.profiles
    found = ws.segments(segments_path, required=False)
    notes: list[str] = [] if found.note is None else [found.note]
    segments = found.load()
    camera = cfg.topics.front_camera
    frames = read_table(folder / FRAMES, FRAME_COLUMNS, ("camera", "t_receive"))
    if "camera" in frames:
        frames = frames[frames["camera"] == camera]
    frames = frames.sort_values("t", kind="stable").reset_index(drop=True)
    detections = read_table(folder / DETECTIONS, DETECTION_COLUMNS, ())
    detections = detections[detections["camera"] == camera].reset_index(drop=True)
    drive, replay_notes = load_drive(folder)
    notes += replay_notes
    sanity = replay_sanity(profiles, data_dir, cfg)
    fit = sanity.fit
    pedestrians = judged(drive.pedestrians, fit)
    scans = read_table(folder / SCANS, ("t",), ())
    accepted = pedestrians[pedestrians["sane"].to_numpy(dtype=bool)].reset_index(drop=True)
    drive = dataclasses.replace(drive, pedestrians=accepted)
    tl, tracks = drive_timeline(
        drive, segments, profiles, cfg, scale=scale, sanity=sanity, notes=notes
    )
    start_s, end_s = manifest.start_s, manifest.end_s
    return DriveView(
        name=folder.name,
        folder=folder,
        bag=bag,
        camera=camera,
        start_s=start_s,
        end_s=end_s,
        scale=scale,
        config=cfg,
        frames=frames,
        detections=detections,
        pedestrians=pedestrians,
        scans=scans.sort_values("t").reset_index(drop=True),
        timeline=tl,
        sanity=fit,
        notes=tuple(notes),
        tracks=tracks.sort_values(["t", "track_id"], kind="stable").reset_index(drop=True),
        odometry=drive.odometry.sort_values("t", kind="stable").reset_index(drop=True),
    )

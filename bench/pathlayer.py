"""The path-aware proximity layer on synthetic drives: tracking, conservatism, safety.

Items 7 and 8 of `python -m bench validity` (issue 30), on the same drives and replay:

7. **tracking vs truth** within 15 m (`WITHIN_M`): each track row is matched to the
   nearest true person of its scan within 1 m (`MATCH_M`). Reported: the median speed
   error of tracks older than 1 s; the share of true people seen for >= 2 s (scans within
   15 m) that one track covers for >= 80 % of that time; identity switches (a true person's
   matched track id changing) per 100 track-seconds.
8. **the layers side by side** on shared + semi-shared steps: for the paper's layer at
   every k and the path layer, the share of time slower than the driver by > 2 kph and the
   progress ratio (csc.controller.compare), and the safety of each layer's final speed
   against the true people (csc.controller.safety: max DRAC, steps above 3.35 m/s², least
   TTC) and the braking events each answers within 1 s: all of the driver's, and those
   whose person is in the car's path during the event's first second (the truth's
   positions and velocities, no margins, the car at the lower of its legal and context
   speeds, not slowing for anyone; the synthetic
   driver also brakes for a crosser who is leaving its corridor). Run twice: with the detector's
   3D pedestrians, and with extraction's fusion of the true boxes (perfect perception).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.spatial import cKDTree

from csc.config import Config
from csc.controller.compare import layer_comparison, pooled
from csc.controller.events import in_path_events
from csc.controller.safety import DRAC_SERIOUS_MPS2, safety_of, truth_tracks
from csc.controller.timeline import DriveInputs, Track, timeline, track_of
from csc.profile.store import group_name
from csc.roads import SHARED_ROADS

F64 = npt.NDArray[np.float64]
WITHIN_M = 15.0
MATCH_M = 1.0
OLDER_S = 1.0
SEEN_S = 2.0
COVER_SHARE = 0.8


def match_tracks(tracks: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """Each track row with the true person nearest it in its scan (within MATCH_M), their
    true velocity, and the distance from the car (truth rows are in the odometry frame with
    `range_m`); unmatched rows have person_id -1."""
    out = tracks.assign(person_id=-1, true_speed_mps=np.nan, range_m=np.nan)
    if tracks.empty or truth.empty:
        return out
    t_tr = truth["t"].to_numpy(np.float64)
    pts = np.column_stack([truth["x"], truth["y"], t_tr * 1e3])  # scans far apart in "t"
    tree = cKDTree(pts)
    q = np.column_stack([tracks["x"], tracks["y"], tracks["t"].to_numpy(np.float64) * 1e3])
    dist, idx = tree.query(q, distance_upper_bound=MATCH_M)
    ok = np.isfinite(dist)
    j = np.where(ok, idx, 0)
    out["person_id"] = np.where(ok, truth["track_id"].to_numpy(np.int64)[j], -1)
    out["true_speed_mps"] = np.where(ok, truth["speed_mps"].to_numpy(np.float64)[j], np.nan)
    out["range_m"] = np.where(ok, truth["range_m"].to_numpy(np.float64)[j], np.nan)
    return out


def tracking_scores(tracks: pd.DataFrame, truth: pd.DataFrame, scan_s: float) -> dict[str, Any]:
    """Speed error, coverage and identity switches of TRACKS against TRUTH (one drive's
    truth_in_odometry, with `should_find`: in the fused camera's view and hit by the lidar).

    Coverage: of the people in view within WITHIN_M for >= SEEN_S, the share whom one track
    follows for >= COVER_SHARE of those scans."""
    near = truth[truth["range_m"] <= WITHIN_M]
    m = match_tracks(tracks, near)
    matched = m[m["person_id"] >= 0]
    old = matched[matched["age_s"] > OLDER_S]
    err = (old["speed_mps"] - old["true_speed_mps"]).abs().to_numpy(np.float64)
    in_view = near[near["should_find"]] if "should_find" in near else near
    seen = in_view.groupby("track_id")["t"].count()
    long_seen = seen[seen * scan_s >= SEEN_S].index
    hits = matched.merge(
        in_view[["t", "track_id"]].rename(columns={"track_id": "person_id"}),
        on=["t", "person_id"],
    )
    covered = 0
    for pid in long_seen:  # one iteration per true person, not per point
        best = hits.loc[hits["person_id"] == pid, "track_id"].value_counts()
        share = float(best.iloc[0]) / float(seen.loc[pid]) if len(best) else 0.0
        covered += share >= COVER_SHARE
    ordered = matched.sort_values(["person_id", "t"], kind="stable")
    pid_a, tid_a = ordered["person_id"].to_numpy(), ordered["track_id"].to_numpy()
    switches = int(((pid_a[1:] == pid_a[:-1]) & (tid_a[1:] != tid_a[:-1])).sum())
    return {
        "speed_errors": err,
        "people_seen_2s": len(long_seen),
        "people_covered": covered,
        "switches": switches,
        "track_s": float(len(tracks)) * scan_s,
    }


def truth_in_odometry(scans: pd.DataFrame, odometry: pd.DataFrame) -> pd.DataFrame:
    """The truth scans as tracks (odometry frame, true velocities) with their range (and
    `should_find`, where SCANS has it: bench.pedestrians.truth_rows)."""
    tr = truth_tracks(scans, odometry)
    keep = [c for c in ("t", "person_id", "range_m", "should_find") if c in scans]
    extra = scans[keep].rename(columns={"person_id": "track_id"})
    return tr.merge(extra, on=["t", "track_id"], how="left")


@dataclasses.dataclass(frozen=True)
class LayerRun:
    """One drive replayed with one kind of perception: its track, timeline and truth."""

    stem: str
    track: Track
    timeline: pd.DataFrame
    truth: pd.DataFrame  # truth_tracks of the drive (odometry frame)


def replay_drive(
    drive: DriveInputs,
    context_kph: Callable[[Track], F64],
    segments: Any,
    config: Config,
    scales: Sequence[float],
) -> tuple[Track, pd.DataFrame]:
    """DRIVE's track and timeline at SCALES (the context layer as the replay had it)."""
    track = track_of(drive, segments, config, config.topics.front_camera)
    return track, timeline(track, context_kph(track), scales, config)


def layer_rows(
    runs: Sequence[LayerRun],
    config: Config,
    responds: Callable[..., Any],
    events: dict[str, pd.DataFrame],
) -> pd.DataFrame:
    """Per layer (paper at each k, path) on shared + semi-shared steps: conservatism,
    safety against the truth, and the braking events answered."""
    step_s = config.controller.step_s
    comp = pd.concat(
        [layer_comparison(r.timeline, r.stem, step_s) for r in runs], ignore_index=True
    )
    shared = comp[comp["road_type"].isin(SHARED_ROADS)].assign(road_type=group_name(SHARED_ROADS))
    table = pooled(shared)
    rows = []
    for _, row in table.iterrows():
        layer, k = row["layer"], row["scale"]
        drac, serious, ttc, answered, n_events, not_in_path = 0.0, 0, np.inf, 0, 0, 0
        answered_in_path, events_in_path = 0, 0
        for r in runs:
            at = k if layer == "paper" else r.timeline["scale"].iloc[0]
            tl = r.timeline[r.timeline["scale"] == at]
            tl = tl.sort_values("t", kind="stable")
            final = tl[f"{layer}_final_kph"].to_numpy(np.float64)
            roads = tl["road_type"].astype(str).to_numpy()
            safety = safety_of(final, r.track, r.truth, config)
            in_shared = np.isin(roads, SHARED_ROADS)
            d = safety.drac_mps2[in_shared]
            drac = max(drac, float(d.max()) if d.size else 0.0)
            serious += int((d > DRAC_SERIOUS_MPS2).sum())
            ttc = min(ttc, float(safety.ttc_s[in_shared].min()) if d.size else np.inf)
            ev = events.get(r.stem)
            if ev is not None and len(ev):
                view = tl.assign(proximity_kph=tl[f"{layer}_proximity_kph"])
                ok = responds(ev, view)
                answered += int(np.sum(ok))
                n_events += len(ev)
                in_path = in_the_path(ev, r, tl, config)
                not_in_path += int(np.sum(~ok & ~in_path))
                answered_in_path += int(np.sum(ok & in_path))
                events_in_path += int(np.sum(in_path))
        rows.append(
            {
                **row.to_dict(),
                "max_drac_mps2": drac,
                "steps_drac_serious": serious,
                "min_ttc_s": ttc,
                "events_answered": answered,
                "events": n_events,
                "unanswered_not_in_path": not_in_path,
                "events_in_path": events_in_path,
                "answered_in_path": answered_in_path,
            }
        )
    return pd.DataFrame(rows)


def in_the_path(
    events: pd.DataFrame, run: LayerRun, timeline: pd.DataFrame, config: Config
) -> npt.NDArray[np.bool_]:
    """Per braking event, whether its person is in the car's path during its first second
    (csc.controller.events.in_path_events, the truth's positions and velocities)."""
    legal, context = (timeline[c].to_numpy(np.float64) for c in ("legal_kph", "context_kph"))
    unslowed = np.where(np.isfinite(context), np.minimum(legal, context), legal)
    return in_path_events(events, run.track, run.truth, unslowed, config)


def interpolate_paper_at(table: pd.DataFrame, progress: float, column: str) -> float:
    """The paper layer's COLUMN at the k whose progress ratio equals PROGRESS (linear in
    progress over the sweep; the nearest end outside it)."""
    paper = table[table["layer"] == "paper"].sort_values("progress_ratio")
    return float(np.interp(progress, paper["progress_ratio"], paper[column]))

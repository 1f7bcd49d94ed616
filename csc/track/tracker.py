"""Pedestrian tracks over lidar scans: detections → odometry frame → Kalman tracks.

1. Each 3D match (vehicle frame base_link, x forward, y left) is placed in the odometry
   frame with the vehicle's pose at the scan's time, linearly interpolated from the
   odometry (x, y and the unwrapped yaw). Scans outside the odometry's span, or where the
   pose is undefined (NaN, e.g. TwistStamped odometry without yaw), are dropped: tracking in
   the vehicle frame would give a walker the car's own motion.
2. Matches of one scan closer than `merge_m` are one person (one lidar cluster can validate
   several camera boxes): the connected components of the "closer than" graph are merged
   into their mean position.
3. Each scan, every live track is predicted to the scan's time with the constant-velocity
   model of `csc.track.kalman` (one 2 × 2 covariance block per track: the axes never
   mix), and detections are assigned to tracks by the Hungarian
   method (`scipy.optimize.linear_sum_assignment`) on the Mahalanobis distance to the
   predicted position; a pair farther apart than `gate_m` (Euclidean) is never assigned.
   The assignment has the most pairs within the gate, and of those the lowest total cost.
4. An assigned track is updated; an unassigned detection starts a tentative track at rest
   (velocity std `initial_speed_std_mps` per axis). A track is confirmed at `confirm_hits`
   detections and stays so. A tentative track that misses a scan ends at once; a confirmed
   one ends after more than `max_misses` consecutive misses.

The defaults ([tracking] in csc.config) follow the two baselines of online
multi-object tracking: SORT (Bewley et al. 2016, "Simple online and realtime tracking")
confirms a track after min_hits = 3 detections and ends it at its first miss (max_age 1);
AB3DMOT (Weng et al. 2020, "3D multi-object tracking: a baseline and new evaluation
metrics"), the 3D lidar baseline, confirms at 3 hits and ends a track after max_age = 2
misses. Here a confirmed track lives through 10 misses (1 s at 10 Hz), as the fusion
misses a person while another walks in front of them; tentative tracks still end at their
first miss, which keeps one-scan false matches from lingering.

A scan is a time at which the pedestrians table has a row: it lists only scans with a
match. Scans without any (a person who leaves the field of view while nobody else is seen)
count as misses only if their times are passed as `scan_times_s`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from csc.config import TrackingConfig
from csc.track.kalman import birth, innovation_var, predict, update

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B = npt.NDArray[np.bool_]

TRACK_COLUMNS = (
    "t",
    "track_id",
    "x",
    "y",
    "vx_mps",
    "vy_mps",
    "speed_mps",
    "pos_std_m",
    "vel_std_mps",
    "age_s",
    "hits",
    "misses",
    "confirmed",
    "measured",
)
_DTYPES = {
    **dict.fromkeys(TRACK_COLUMNS, "float64"),
    "track_id": "int64",
    "hits": "int64",
    "misses": "int64",
    "confirmed": "bool",
    "measured": "bool",
}


def _column(frame: pd.DataFrame, name: str) -> F64:
    return frame[name].to_numpy(dtype=np.float64, na_value=np.nan)


def pose_at(odometry: pd.DataFrame, t_s: F64) -> tuple[F64, F64, F64, B]:
    """The vehicle's pose (x m, y m, yaw rad, unwrapped) at times T_S and where it is defined.

    x, y and yaw are interpolated linearly between odometry rows; yaw is unwrapped first so
    that a heading crossing ±π interpolates through π. Times outside the odometry's span,
    or next to a row whose x, y or yaw is NaN, have no pose (False).
    """
    n = t_s.size
    if odometry.empty:
        nan = np.full(n, np.nan)
        return nan, nan, nan, np.zeros(n, dtype=bool)
    odo = odometry.sort_values("t", kind="stable")
    t, x, y, yaw = (_column(odo, c) for c in ("t", "x", "y", "yaw"))
    keep = np.isfinite(t)
    t, x, y, yaw = t[keep], x[keep], y[keep], yaw[keep]
    finite = np.isfinite(yaw)
    yaw[finite] = np.unwrap(yaw[finite])  # across NaN rows too: they only mark a gap
    if t.size == 0:
        nan = np.full(n, np.nan)
        return nan, nan, nan, np.zeros(n, dtype=bool)
    px, py, pyaw = (np.interp(t_s, t, v) for v in (x, y, yaw))
    ok = (t_s >= t[0]) & (t_s <= t[-1]) & np.isfinite(px) & np.isfinite(py) & np.isfinite(pyaw)
    return px, py, pyaw, ok


def to_odometry_frame(pedestrians: pd.DataFrame, odometry: pd.DataFrame) -> pd.DataFrame:
    """The pedestrians' positions in the odometry frame: columns t (s), x, y (m).

    Rows keep their order; rows without a pose at their t (see `pose_at`) or without a
    position are dropped.
    """
    if pedestrians.empty:
        return pd.DataFrame({c: np.zeros(0) for c in ("t", "x", "y")})
    t, x, y = (_column(pedestrians, c) for c in ("t", "x", "y"))
    cx, cy, yaw, ok = pose_at(odometry, t)
    ok &= np.isfinite(x) & np.isfinite(y)
    c, s = np.cos(yaw[ok]), np.sin(yaw[ok])
    xo = cx[ok] + c * x[ok] - s * y[ok]
    yo = cy[ok] + s * x[ok] + c * y[ok]
    return pd.DataFrame({"t": t[ok], "x": xo, "y": yo})


def merge_close(t_s: F64, xy_m: F64, merge_m: float) -> tuple[F64, F64]:
    """Rows of one scan (equal t) closer than MERGE_M, chained, become their mean.

    Returns (t, xy) of the merged detections, sorted by time.
    """
    if t_s.size == 0:
        return t_s, xy_m
    scans, scan = np.unique(t_s, return_inverse=True)
    # one KD-tree for all scans: the scans lie on a third axis, too far apart to meet
    z = scan.astype(np.float64) * (2.0 * merge_m + 1.0)
    pairs = cKDTree(np.column_stack((xy_m, z))).query_pairs(merge_m, output_type="ndarray")
    if merge_m > 0 and pairs.size:
        gap = np.hypot(*(xy_m[pairs[:, 0]] - xy_m[pairs[:, 1]]).T)
        pairs = pairs[gap < merge_m]  # strictly closer
    else:
        pairs = np.zeros((0, 2), dtype=np.intp)
    n = t_s.size
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    count = np.bincount(label)
    mean = np.column_stack([np.bincount(label, weights=xy_m[:, k]) / count for k in (0, 1)])
    t_merged = scans[scan[np.unique(label, return_index=True)[1]]]
    order = np.argsort(t_merged, kind="stable")
    return t_merged[order], mean[order]


def assign(
    state: F64, cov: F64, position_m: F64, config: TrackingConfig
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(track index, detection index) pairs: the Hungarian assignment on the Mahalanobis
    distance, with pairs beyond `gate_m` (Euclidean, m) forbidden."""
    none = np.zeros(0, dtype=np.intp)
    if state.shape[0] == 0 or position_m.shape[0] == 0:
        return none, none
    gap2 = ((position_m[None, :, :] - state[:, None, :2]) ** 2).sum(axis=2)
    allowed = gap2 <= config.gate_m * config.gate_m
    if not allowed.any():
        return none, none
    cost = np.sqrt(gap2 / innovation_var(cov, config.measurement_std_m)[:, None])
    # a forbidden pair costs more than all allowed ones together: the solution has the most
    # allowed pairs, then the lowest cost; its forbidden pairs are dropped
    forbidden = 1.0 + 2.0 * cost[allowed].sum()
    rows, cols = linear_sum_assignment(np.where(allowed, cost, forbidden))
    ok = allowed[rows, cols]
    return rows[ok].astype(np.intp), cols[ok].astype(np.intp)


@dataclass
class Tracks:
    """The live tracks, one entry per track: the filter's `state` (n, 4) and `cov` (n, 3)
    (csc.track.kalman), and their bookkeeping. Mutable: the tracker's loop owns it."""

    state: F64
    cov: F64
    track_id: I64
    birth_s: F64
    hits: I64
    misses: I64
    confirmed: B

    def __len__(self) -> int:
        return len(self.track_id)

    def keep(self, index: B) -> None:
        """Keep only the tracks where INDEX is True."""
        for name in ("state", "cov", "track_id", "birth_s", "hits", "misses", "confirmed"):
            setattr(self, name, getattr(self, name)[index])

    def add(self, position_m: F64, t_s: float, first_id: int, config: TrackingConfig) -> None:
        """New tentative tracks at POSITION_M (ids from FIRST_ID), born at T_S."""
        k = position_m.shape[0]
        state, cov = birth(position_m, config.measurement_std_m, config.initial_speed_std_mps)
        self.state = np.concatenate((self.state, state))
        self.cov = np.concatenate((self.cov, cov))
        self.track_id = np.concatenate((self.track_id, np.arange(first_id, first_id + k)))
        self.birth_s = np.concatenate((self.birth_s, np.full(k, t_s)))
        self.hits = np.concatenate((self.hits, np.ones(k, dtype=np.int64)))
        self.misses = np.concatenate((self.misses, np.zeros(k, dtype=np.int64)))
        self.confirmed = np.concatenate((self.confirmed, np.full(k, config.confirm_hits <= 1)))

    @classmethod
    def empty(cls) -> Tracks:
        """No tracks."""
        i = np.zeros(0, dtype=np.int64)
        return cls(np.zeros((0, 4)), np.zeros((0, 3)), i, np.zeros(0), i, i, np.zeros(0, bool))


def step(
    tracks: Tracks, position_m: F64, t_s: float, first_id: int, config: TrackingConfig
) -> tuple[B, int]:
    """One scan at T_S, in place: assign the detections POSITION_M (m, 2) to the predicted
    TRACKS, update them, end and start tracks (new ids from FIRST_ID). Returns which of the
    live tracks were measured at this scan, and how many were born."""
    rows, cols = assign(tracks.state, tracks.cov, position_m, config)
    n = len(tracks)
    measured = np.zeros(n, dtype=bool)
    measured[rows] = True
    if rows.size:
        state, cov = tracks.state[rows], tracks.cov[rows]
        update(state, cov, position_m[cols], config.measurement_std_m)
        tracks.state[rows], tracks.cov[rows] = state, cov
    tracks.hits += measured
    tracks.misses = np.where(measured, 0, tracks.misses + 1)
    tracks.confirmed |= tracks.hits >= config.confirm_hits
    alive = measured | (tracks.confirmed & (tracks.misses <= config.max_misses))
    if not alive.all():
        tracks.keep(alive)
        measured = measured[alive]
    new = np.ones(position_m.shape[0], dtype=bool)
    new[cols] = False
    born = int(new.sum())
    if born:
        tracks.add(position_m[new], t_s, first_id, config)
        measured = np.concatenate((measured, np.ones(born, dtype=bool)))
    return measured, born


def empty_tracks() -> pd.DataFrame:
    """A track table with no rows: TRACK_COLUMNS with their dtypes."""
    return pd.DataFrame({c: np.zeros(0, dtype=_DTYPES[c]) for c in TRACK_COLUMNS})


def track_pedestrians(
    pedestrians: pd.DataFrame,
    odometry: pd.DataFrame,
    config: TrackingConfig,
    *,
    scan_times_s: npt.ArrayLike | None = None,
) -> pd.DataFrame:
    """Kalman tracks of the pedestrians, one row per live track per scan (TRACK_COLUMNS).

    A scan is a time of the pedestrians table (or of SCAN_TIMES_S, scans with or without
    matches) with a pose; rows come in time order, then by track id (0, 1, ... in birth
    order). x, y, vx_mps, vy_mps are in the odometry frame: the posterior where the track
    was measured, else the prediction.
    """
    points = to_odometry_frame(pedestrians, odometry)
    t_det, xy = merge_close(
        _column(points, "t"), points[["x", "y"]].to_numpy(dtype=np.float64), config.merge_m
    )
    scans = t_det
    if scan_times_s is not None:
        extra = np.asarray(scan_times_s, dtype=np.float64).ravel()
        scans = np.concatenate((scans, extra[pose_at(odometry, extra)[3]]))
    scans = np.unique(scans)
    if scans.size == 0:
        return empty_tracks()
    starts = np.searchsorted(t_det, scans, side="left")
    ends = np.searchsorted(t_det, scans, side="right")

    tracks, next_id, t_prev = Tracks.empty(), 0, float(scans[0])
    out: list[tuple[float, F64, F64, I64, F64, I64, I64, B, B]] = []
    for t, a, b in zip(scans.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if len(tracks):
            predict(tracks.state, tracks.cov, t - t_prev, config.accel_std_mps2)
        t_prev = t
        if a == b and not len(tracks):
            continue  # nobody seen and nobody tracked: nothing to do
        measured, born = step(tracks, xy[a:b], t, next_id, config)
        next_id += born
        if len(tracks):
            out.append(
                (
                    t,
                    tracks.state.copy(),
                    tracks.cov.copy(),
                    tracks.track_id,
                    tracks.birth_s,
                    tracks.hits.copy(),
                    tracks.misses,
                    tracks.confirmed.copy(),
                    measured,
                )
            )
    if not out:
        return empty_tracks()
    return _table(out)


def _table(out: list[tuple[float, F64, F64, I64, F64, I64, I64, B, B]]) -> pd.DataFrame:
    """The rows of every scan's live tracks, as TRACK_COLUMNS."""
    counts = np.array([len(o[3]) for o in out])
    t = np.repeat(np.array([o[0] for o in out]), counts)
    state = np.concatenate([o[1] for o in out])
    cov = np.concatenate([o[2] for o in out])
    table = pd.DataFrame(
        {
            "t": t,
            "track_id": np.concatenate([o[3] for o in out]),
            "x": state[:, 0],
            "y": state[:, 1],
            "vx_mps": state[:, 2],
            "vy_mps": state[:, 3],
            "speed_mps": np.hypot(state[:, 2], state[:, 3]),
            "pos_std_m": np.sqrt(cov[:, 0]),
            "vel_std_mps": np.sqrt(cov[:, 2]),
            "age_s": t - np.concatenate([o[4] for o in out]),
            "hits": np.concatenate([o[5] for o in out]),
            "misses": np.concatenate([o[6] for o in out]),
            "confirmed": np.concatenate([o[7] for o in out]),
            "measured": np.concatenate([o[8] for o in out]),
        }
    )
    return table.astype(_DTYPES)

"""The tracker's reference: the general matrix form of the same Kalman tracker.

csc.track.kalman runs the filter on one 2 x 2 covariance block per track, as the axes never
mix. This is the textbook form it must equal: states [x, y, vx, vy] with full 4 x 4
covariances, F P F^T + Q, the gain K = P H^T S^-1 and the Joseph form of the update, and
the same assignment and track lives. tests/test_tracking.py holds the two equal.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
import pandas as pd
from scipy.optimize import linear_sum_assignment

from csc.config import TrackingConfig
from csc.track.tracker import (
    _DTYPES,
    TRACK_COLUMNS,
    empty_tracks,
    scan_detections,
)

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B = npt.NDArray[np.bool_]


POSITION = slice(0, 2)


@dataclass(frozen=True, slots=True)
class Gaussians:
    """N states: `mean` (n, 4) as [x, y, vx, vy] (m, m/s), `cov` (n, 4, 4)."""

    mean: F64
    cov: F64

    def __len__(self) -> int:
        return int(self.mean.shape[0])

    def take(self, index: npt.NDArray[np.intp] | npt.NDArray[np.bool_]) -> Gaussians:
        """The states at INDEX (integer positions or a boolean mask)."""
        return Gaussians(self.mean[index], self.cov[index])

    def concat(self, other: Gaussians) -> Gaussians:
        """These states followed by OTHER's."""
        return Gaussians(
            np.concatenate((self.mean, other.mean)), np.concatenate((self.cov, other.cov))
        )

    @classmethod
    def empty(cls) -> Gaussians:
        """No states."""
        return cls(np.zeros((0, 4)), np.zeros((0, 4, 4)))


def transition(dt_s: float) -> F64:
    """F (4, 4): the constant-velocity transition over DT_S seconds."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt_s
    return f


def process_noise(dt_s: float, accel_std_mps2: float) -> F64:
    """Q (4, 4) of the discrete white-noise-acceleration model over DT_S seconds."""
    # a constant acceleration's effect on (x, y, vx, vy); the two axes are independent
    g = np.array([0.5 * dt_s * dt_s, 0.5 * dt_s * dt_s, dt_s, dt_s])
    same_axis = np.array([[1, 0, 1, 0], [0, 1, 0, 1], [1, 0, 1, 0], [0, 1, 0, 1]], dtype=float)
    q: F64 = accel_std_mps2**2 * np.outer(g, g) * same_axis
    return q


def inverse_2x2(m: F64) -> F64:
    """The inverses of a batch (n, 2, 2) of invertible matrices, in closed form."""
    a, b, c, d = m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1]
    det = a * d - b * c
    return (
        np.stack((np.stack((d, -b), axis=1), np.stack((-c, a), axis=1)), axis=1)
        / det[:, None, None]
    )


def birth(position_m: F64, measurement_std_m: float, speed_std_mps: float) -> Gaussians:
    """New states at the detections POSITION_M (n, 2), at rest with velocity std
    SPEED_STD_MPS per axis and position std MEASUREMENT_STD_M."""
    n = position_m.shape[0]
    mean = np.zeros((n, 4))
    mean[:, POSITION] = position_m
    variances = np.array([measurement_std_m**2] * 2 + [speed_std_mps**2] * 2)
    cov = np.broadcast_to(np.diag(variances), (n, 4, 4)).copy()
    return Gaussians(mean, cov)


def predict(states: Gaussians, dt_s: float, accel_std_mps2: float) -> Gaussians:
    """The states DT_S seconds later: x' = F x, P' = F P Fᵀ + Q."""
    f = transition(dt_s)
    mean = states.mean @ f.T
    cov = f @ states.cov @ f.T + process_noise(dt_s, accel_std_mps2)
    return Gaussians(mean, cov)


def innovation_cov(states: Gaussians, measurement_std_m: float) -> F64:
    """S = H P Hᵀ + R (n, 2, 2): the covariance of a detection about each predicted position."""
    return states.cov[:, POSITION, POSITION] + measurement_std_m**2 * np.eye(2)


def mahalanobis(states: Gaussians, position_m: F64, measurement_std_m: float) -> F64:
    """(n, m): the Mahalanobis distance (unitless) of each of M detections POSITION_M (m, 2)
    to each of the N predicted positions, under that track's S."""
    r = position_m[None, :, :] - states.mean[:, None, POSITION]  # (n, m, 2)
    s_inv = inverse_2x2(innovation_cov(states, measurement_std_m))
    d2: F64 = np.einsum("nmi,nij,nmj->nm", r, s_inv, r)
    return np.sqrt(np.maximum(d2, 0.0))


def update(states: Gaussians, position_m: F64, measurement_std_m: float) -> Gaussians:
    """The posteriors of N states, each given its one detection POSITION_M (n, 2)."""
    if len(states) == 0:
        return states
    p = states.cov
    s = innovation_cov(states, measurement_std_m)
    gain = p[:, :, POSITION] @ inverse_2x2(s)  # K = P Hᵀ S⁻¹ (n, 4, 2)
    residual = position_m - states.mean[:, POSITION]
    mean = states.mean + np.einsum("nij,nj->ni", gain, residual)
    i_kh = np.broadcast_to(np.eye(4), p.shape).copy()
    i_kh[:, :, POSITION] -= gain
    kr = gain * measurement_std_m**2
    cov = i_kh @ p @ i_kh.transpose(0, 2, 1) + kr @ gain.transpose(0, 2, 1)
    return Gaussians(mean, cov)


def assign(
    states: Gaussians, position_m: F64, config: TrackingConfig
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """(track index, detection index) pairs: the Hungarian assignment on the Mahalanobis
    distance, with pairs beyond `gate_m` (Euclidean, m) forbidden."""
    none = np.zeros(0, dtype=np.intp)
    if len(states) == 0 or position_m.shape[0] == 0:
        return none, none
    cost = mahalanobis(states, position_m, config.measurement_std_m)
    gap = np.linalg.norm(position_m[None, :, :] - states.mean[:, None, :2], axis=2)
    allowed = gap <= config.gate_m
    if not allowed.any():
        return none, none
    # a forbidden pair costs more than all allowed ones together: the solution has the most
    # allowed pairs, then the lowest cost; its forbidden pairs are dropped
    forbidden = 1.0 + 2.0 * cost[allowed].sum()
    rows, cols = linear_sum_assignment(np.where(allowed, cost, forbidden))
    ok = allowed[rows, cols]
    return rows[ok].astype(np.intp), cols[ok].astype(np.intp)


@dataclass(frozen=True, slots=True)
class Tracks:
    """The live tracks: their states and bookkeeping, one entry per track."""

    states: Gaussians
    track_id: I64
    birth_s: F64
    hits: I64
    misses: I64
    confirmed: B

    def __len__(self) -> int:
        return len(self.track_id)

    def take(self, index: npt.NDArray[np.intp] | B) -> Tracks:
        """The tracks at INDEX (integer positions or a boolean mask)."""
        return Tracks(
            self.states.take(index),
            self.track_id[index],
            self.birth_s[index],
            self.hits[index],
            self.misses[index],
            self.confirmed[index],
        )

    def concat(self, other: Tracks) -> Tracks:
        """These tracks followed by OTHER's."""
        return Tracks(
            self.states.concat(other.states),
            np.concatenate((self.track_id, other.track_id)),
            np.concatenate((self.birth_s, other.birth_s)),
            np.concatenate((self.hits, other.hits)),
            np.concatenate((self.misses, other.misses)),
            np.concatenate((self.confirmed, other.confirmed)),
        )

    @classmethod
    def empty(cls) -> Tracks:
        """No tracks."""
        i = np.zeros(0, dtype=np.int64)
        return cls(Gaussians.empty(), i, np.zeros(0), i, i, np.zeros(0, dtype=bool))


def step(
    tracks: Tracks, position_m: F64, t_s: float, first_id: int, config: TrackingConfig
) -> tuple[Tracks, B]:
    """One scan at T_S: assign the detections POSITION_M (m, 2) to the predicted TRACKS,
    update, end and start tracks (new ids from FIRST_ID). Returns the live tracks and which
    were measured at this scan."""
    rows, cols = assign(tracks.states, position_m, config)
    n = len(tracks)
    measured = np.zeros(n, dtype=bool)
    measured[rows] = True
    mean, cov = tracks.states.mean.copy(), tracks.states.cov.copy()
    posterior = update(tracks.states.take(rows), position_m[cols], config.measurement_std_m)
    mean[rows], cov[rows] = posterior.mean, posterior.cov
    hits = tracks.hits + measured
    misses = np.where(measured, 0, tracks.misses + 1)
    confirmed = tracks.confirmed | (hits >= config.confirm_hits)
    old = Tracks(Gaussians(mean, cov), tracks.track_id, tracks.birth_s, hits, misses, confirmed)
    alive = measured | (confirmed & (misses <= config.max_misses))

    new = np.ones(position_m.shape[0], dtype=bool)
    new[cols] = False
    k = int(new.sum())
    born = Tracks(
        birth(position_m[new], config.measurement_std_m, config.initial_speed_std_mps),
        np.arange(first_id, first_id + k, dtype=np.int64),
        np.full(k, t_s),
        np.ones(k, dtype=np.int64),
        np.zeros(k, dtype=np.int64),
        np.full(k, config.confirm_hits <= 1),
    )
    live = old.take(alive).concat(born)
    return live, np.concatenate((measured[alive], np.ones(k, dtype=bool)))


def _rows(tracks: Tracks, measured: B, t_s: float) -> dict[str, npt.NDArray[np.generic]]:
    m, p = tracks.states.mean, tracks.states.cov
    diag = np.diagonal(p, axis1=1, axis2=2)
    return {
        "t": np.full(len(tracks), t_s),
        "track_id": tracks.track_id,
        "x": m[:, 0],
        "y": m[:, 1],
        "vx_mps": m[:, 2],
        "vy_mps": m[:, 3],
        "speed_mps": np.hypot(m[:, 2], m[:, 3]),
        "pos_std_m": np.sqrt(diag[:, :2].mean(axis=1)),
        "vel_std_mps": np.sqrt(diag[:, 2:].mean(axis=1)),
        "age_s": t_s - tracks.birth_s,
        "hits": tracks.hits,
        "misses": tracks.misses,
        "confirmed": tracks.confirmed,
        "measured": measured,
    }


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
    scans, starts, ends, xy = scan_detections(pedestrians, odometry, config, scan_times_s)
    if scans.size == 0:
        return empty_tracks()

    tracks, next_id, t_prev = Tracks.empty(), 0, float(scans[0])
    out: list[dict[str, npt.NDArray[np.generic]]] = []
    for t, a, b in zip(scans.tolist(), starts.tolist(), ends.tolist(), strict=True):
        if len(tracks):
            states = predict(tracks.states, t - t_prev, config.accel_std_mps2)
            tracks = replace(tracks, states=states)
        tracks, measured = step(tracks, xy[a:b], t, next_id, config)
        next_id += int((tracks.track_id >= next_id).sum())  # the ones born
        t_prev = t
        if len(tracks):
            out.append(_rows(tracks, measured, t))
    if not out:
        return empty_tracks()
    table = pd.DataFrame({c: np.concatenate([o[c] for o in out]) for c in TRACK_COLUMNS})
    return table.astype(_DTYPES)

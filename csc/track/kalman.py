"""A constant-velocity Kalman filter in the plane, vectorised over tracks.

The state of a track is [x, y, vx, vy] (m, m/s) with covariance P. Between two scans dt
apart it follows the constant-velocity model x' = F x with

    F = [[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]]

and the process noise of the discrete white-noise-acceleration model (Bar-Shalom, Li and
Kirubarajan 2001, §6.3.3): a constant acceleration of std σ_a over each interval, for each
axis independently,

    Q_axis = σ_a² [[dt⁴/4, dt³/2], [dt³/2, dt²]].

A detection measures the position, z = H x + noise, H = [I 0], R = σ_m² I. The update is
the standard one with the Joseph form of the covariance (it stays symmetric and positive
definite). Every function takes a batch: means of shape (n, 4), covariances (n, 4, 4); one
dt is shared, as all live tracks are predicted to the same scan.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]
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

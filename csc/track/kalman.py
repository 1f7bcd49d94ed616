"""A constant-velocity Kalman filter in the plane, vectorised over tracks.

The state of a track is [x, y, vx, vy] (m, m/s). Between two scans dt apart it follows the
constant-velocity model with the process noise of the discrete white-noise-acceleration
model (Bar-Shalom, Li and Kirubarajan 2001, §6.3.3): a constant acceleration of std σ_a
over each interval, for each axis independently,

    F_axis = [[1, dt], [0, 1]],   Q_axis = σ_a² [[dt⁴/4, dt³/2], [dt³/2, dt²]].

A detection measures the position with noise R = σ_m² I. A new track starts with position
variance σ_m² and velocity variance σ_v² on each axis, uncorrelated.

With these, the two axes never mix: F, Q, H and R act on x and y alike and separately, and
a new track's covariance is the same on both. So the full 4 × 4 covariance stays
block-diagonal with two equal 2 × 2 blocks, and one block per track, (p_pp, p_pv, p_vv)
for position, position-velocity and velocity, holds all of it. The filter below works on
that block: each step is a handful of element-wise operations on arrays over tracks
instead of batched 4 × 4 products (tests/tracking_reference.py is the general matrix form,
and the tests hold the two equal).

Arrays: `state` (n, 4) as [x, y, vx, vy]; `cov` (n, 3) as [p_pp, p_pv, p_vv], the block
shared by the x and y axes.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

F64 = npt.NDArray[np.float64]


def process_noise(dt_s: float, accel_std_mps2: float) -> tuple[float, float, float]:
    """(q_pp, q_pv, q_vv): one axis's Q over DT_S seconds."""
    a2 = accel_std_mps2 * accel_std_mps2
    return a2 * dt_s**4 / 4.0, a2 * dt_s**3 / 2.0, a2 * dt_s * dt_s


def birth(position_m: F64, measurement_std_m: float, speed_std_mps: float) -> tuple[F64, F64]:
    """(state, cov) of new tracks at POSITION_M (n, 2), at rest."""
    n = position_m.shape[0]
    state = np.zeros((n, 4))
    state[:, :2] = position_m
    cov = np.empty((n, 3))
    cov[:] = (measurement_std_m**2, 0.0, speed_std_mps**2)
    return state, cov


def predict(state: F64, cov: F64, dt_s: float, accel_std_mps2: float) -> None:
    """STATE and COV, in place, DT_S seconds later: x' = F x, P' = F P Fᵀ + Q."""
    q_pp, q_pv, q_vv = process_noise(dt_s, accel_std_mps2)
    state[:, :2] += dt_s * state[:, 2:]
    p_pp, p_pv, p_vv = cov[:, 0], cov[:, 1], cov[:, 2]
    p_pp += dt_s * (2.0 * p_pv + dt_s * p_vv) + q_pp
    p_pv += dt_s * p_vv + q_pv
    p_vv += q_vv


def innovation_var(cov: F64, measurement_std_m: float) -> F64:
    """S (n,): the variance, on each axis, of a detection about each predicted position
    (S = p_pp + σ_m², the same on x and y)."""
    out: F64 = cov[:, 0] + measurement_std_m * measurement_std_m
    return out


def mahalanobis(state: F64, cov: F64, position_m: F64, measurement_std_m: float) -> F64:
    """(n, m): the Mahalanobis distance of each of M detections POSITION_M (m, 2) to each of
    the N predicted positions (S = s·I, so d = |z − x| / √s)."""
    gap2 = ((position_m[None, :, :] - state[:, None, :2]) ** 2).sum(axis=2)
    out: F64 = np.sqrt(gap2 / innovation_var(cov, measurement_std_m)[:, None])
    return out


def update(state: F64, cov: F64, position_m: F64, measurement_std_m: float) -> None:
    """STATE and COV (n tracks), in place, each given its detection POSITION_M (n, 2)."""
    s = innovation_var(cov, measurement_std_m)
    k_p, k_v = cov[:, 0] / s, cov[:, 1] / s  # the gain, the same on both axes
    residual = position_m - state[:, :2]
    state[:, :2] += k_p[:, None] * residual
    state[:, 2:] += k_v[:, None] * residual
    p_pp, p_pv = cov[:, 0].copy(), cov[:, 1].copy()
    cov[:, 0] = (1.0 - k_p) * p_pp
    cov[:, 1] = (1.0 - k_p) * p_pv
    cov[:, 2] -= k_v * p_pv

"""The planned path of the path-aware proximity layer: the drive's own future route.

Offline, the route the car took next is the route it planned. Only its geometry is used:
the arc length along the odometry poses (x, y in the odometry frame), never the times at
which the car reached them, since those hold the human driver's reaction to the very
people the layer judges.

At each replay step the path is the next `lookahead_m` of that route, resampled every
`step_m` from the car's own pose. Where the future poses do not reach that far (the end
of the drive, or a gap in the odometry longer than `max_gap_s`), or the drive has no
pose, the path falls back to the constant-curvature arc of the step (curvature = yaw rate
/ speed, as the paper's layer uses).

`project` places points on such paths: `s`, the distance along the path from the car
(base_link) to the point's foot on it, `l`, the signed offset from the path (positive to
its left), and the path's unit tangent there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from csc.controller.path import STRAIGHT_CURVATURE

F64 = npt.NDArray[np.float64]
Bool = npt.NDArray[np.bool_]
GAP_ARC_M = 1e6  # the arc length a gap in the odometry counts for (no path bridges it)


@dataclass(frozen=True)
class DriveRoute:
    """A drive's poses along their arc length: the geometry the future paths come from.

    `arc_m` is the cumulative distance travelled at each odometry row (time order), `x`,
    `y` the positions; `segment` numbers the stretches between odometry gaps, so a path
    never bridges a gap.
    """

    t: F64
    arc_m: F64
    x: F64
    y: F64
    segment: npt.NDArray[np.intp]

    @classmethod
    def of(cls, t: F64, x: F64, y: F64, *, max_gap_s: float) -> DriveRoute:
        """The route of poses (T, X, Y) in time order (rows at one time in the order given);
        rows with an undefined pose are left out."""
        ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
        t, x, y = t[ok], x[ok], y[ok]
        order = np.argsort(t, kind="stable")
        t, x, y = t[order], x[order], y[order]
        step = np.hypot(np.diff(x), np.diff(y))
        gap = np.diff(t) > max_gap_s
        step[gap] = GAP_ARC_M  # stretches either side of a gap never share an arc length
        arc = np.concatenate(([0.0], np.cumsum(step)))
        segment = np.concatenate(([0], np.cumsum(gap))).astype(np.intp)
        return cls(t, arc, x, y, segment)

    @property
    def has_poses(self) -> bool:
        """Whether the drive has a route at all (two poses at least)."""
        return self.t.size >= 2


@dataclass(frozen=True)
class Paths:
    """One sampled path per replay step, in the odometry frame.

    `x`, `y` (steps, samples): points every `step_m` from the car, the first at the car;
    `from_route` whether a step's path is the future route (else the arc fallback).
    """

    x: F64
    y: F64
    step_m: float
    from_route: Bool

    @classmethod
    def none(cls, n_steps: int) -> Paths:
        """No path at any of N_STEPS steps (a replay without the path-aware layer)."""
        return cls(np.empty((n_steps, 0)), np.empty((n_steps, 0)), 0.0, np.zeros(n_steps, bool))


def future_paths(
    route: DriveRoute,
    t_steps: F64,
    *,
    pose_x: F64,
    pose_y: F64,
    pose_yaw: F64,
    curvature: F64,
    lookahead_m: float,
    step_m: float,
) -> Paths:
    """The path of every step: the next LOOKAHEAD_M of the route from the car's arc position
    at the step, else the arc of CURVATURE from the step's pose (odometry frame; an
    undefined curvature is straight ahead, an undefined yaw heads along x)."""
    n_samples = int(np.ceil(lookahead_m / step_m)) + 1
    ahead = np.arange(n_samples, dtype=np.float64) * step_m
    n = t_steps.size
    xs, ys = _arc_paths(pose_x, pose_y, pose_yaw, curvature, ahead)
    from_route = np.zeros(n, dtype=bool)
    if route.has_poses and n:
        arc_now = np.interp(t_steps, route.t, route.arc_m)
        k = np.clip(np.searchsorted(route.t, t_steps, side="right") - 1, 0, route.t.size - 1)
        seg = route.segment[k]
        # the route reaches far enough within this step's stretch of odometry
        seg_end = np.flatnonzero(np.diff(np.concatenate((route.segment, [-1]))) != 0)
        last_arc = route.arc_m[seg_end][seg]
        inside = (t_steps >= route.t[0]) & (t_steps <= route.t[-1])
        from_route = inside & (last_arc - arc_now >= lookahead_m)
        if from_route.any():
            sel = np.flatnonzero(from_route)
            want = arc_now[sel, None] + ahead[None, :]
            # arc is non-decreasing; within one segment np.interp on it is the route
            xs[sel] = np.interp(want, route.arc_m, route.x)
            ys[sel] = np.interp(want, route.arc_m, route.y)
            # the first sample is the car itself (its pose, not the nearest odometry row)
            dx, dy = pose_x[sel] - xs[sel, 0], pose_y[sel] - ys[sel, 0]
            xs[sel] += dx[:, None]
            ys[sel] += dy[:, None]
    return Paths(xs, ys, step_m, from_route)


def _arc_paths(x0: F64, y0: F64, yaw0: F64, curvature: F64, ahead: F64) -> tuple[F64, F64]:
    """Constant-curvature arcs from each pose, sampled at distances AHEAD (steps, samples)."""
    k = np.where(np.isfinite(curvature), curvature, 0.0)[:, None]
    yaw = np.where(np.isfinite(yaw0), yaw0, 0.0)[:, None]
    s = ahead[None, :]
    straight = np.abs(k) < STRAIGHT_CURVATURE
    k_safe = np.where(straight, 1.0, k)
    fwd = np.where(straight, s, np.sin(k_safe * s) / k_safe)
    left = np.where(straight, 0.0, (1.0 - np.cos(k_safe * s)) / k_safe)
    c, si = np.cos(yaw), np.sin(yaw)
    xs = x0[:, None] + c * fwd - si * left
    ys = y0[:, None] + si * fwd + c * left
    return np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)


@dataclass(frozen=True)
class OnPath:
    """Points placed on their step's path: `s_m` along it from the car, `l_m` the signed
    offset (left +), `tx`, `ty` the path's unit tangent at the foot; `within` False where
    the foot is the path's first or last point (behind the car, or beyond the path)."""

    s_m: F64
    l_m: F64
    tx: F64
    ty: F64
    within: Bool


def project(paths: Paths, step: npt.NDArray[np.intp], px: F64, py: F64) -> OnPath:
    """Each point (PX, PY) on the path of its STEP (odometry frame), vectorised over points."""
    if step.size == 0:
        empty = np.empty(0)
        return OnPath(empty, empty, empty, empty, np.empty(0, dtype=bool))
    xs, ys = paths.x[step], paths.y[step]  # (points, samples)
    rows = np.arange(step.size)
    # the nearest sample, then the nearer of the two segments either side of it
    k = np.argmin((xs - px[:, None]) ** 2 + (ys - py[:, None]) ** 2, axis=1)
    last = xs.shape[1] - 2  # the last segment's index
    cand = np.stack((np.clip(k - 1, 0, last), np.clip(k, 0, last)), axis=1)  # (points, 2)
    ax, ay = xs[rows[:, None], cand], ys[rows[:, None], cand]
    ex, ey = xs[rows[:, None], cand + 1] - ax, ys[rows[:, None], cand + 1] - ay
    length2 = np.maximum(ex * ex + ey * ey, 1e-12)
    u = np.clip(((px[:, None] - ax) * ex + (py[:, None] - ay) * ey) / length2, 0.0, 1.0)
    fx, fy = ax + u * ex, ay + u * ey
    pick = np.argmin((px[:, None] - fx) ** 2 + (py[:, None] - fy) ** 2, axis=1)
    j = cand[rows, pick]
    u_j, seg_len = u[rows, pick], np.sqrt(length2[rows, pick])
    tx, ty = ex[rows, pick] / seg_len, ey[rows, pick] / seg_len
    # arc length to the segment's start: the samples are `step_m` apart along the path
    seg_lengths = np.hypot(np.diff(xs, axis=1), np.diff(ys, axis=1))
    seg_start = np.concatenate((np.zeros((step.size, 1)), np.cumsum(seg_lengths, axis=1)), axis=1)
    s = seg_start[rows, j] + u_j * seg_len
    dx, dy = px - fx[rows, pick], py - fy[rows, pick]
    lateral = tx * dy - ty * dx
    within = ~(((j == 0) & (u_j <= 0.0)) | ((j == last) & (u_j >= 1.0)))
    return OnPath(s, lateral, tx, ty, within)

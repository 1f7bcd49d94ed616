"""The proximity layer: a speed from the allowable braking distance to each pedestrian.

A pedestrian at distance s along the intended path and d beyond its half-width has the
effective range r = s + k·d (k: the lateral scaling factor; higher k counts people beside
the path as farther away, so the controller is less conservative). With deceleration a,
reaction time t_r, stop margin m (front bumper to the pedestrian) and front offset f
(base_link, the rear axle, to the front bumper; r is measured from base_link):

    braking:  v = -a·t_r + sqrt((a·t_r)² + 2·a·max(0, r - f - m))
    ttc:      v = max(0, r - f - m) / TTC

The defaults and their sources are in docs/controller.md.

Only pedestrians ahead (s > 0) with s within `max_range_m` count; with none, the layer is
undefined (NaN).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from csc.config import ControllerConfig
from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class SpeedLaw:
    """The parameters of the proximity speed; `speed_mps(r)` is the formula."""

    method: str
    decel_mps2: float
    reaction_time_s: float
    stop_margin_m: float
    ttc_s: float
    front_offset_m: float = 0.0

    @classmethod
    def of(cls, config: ControllerConfig) -> SpeedLaw:
        """The law the `[controller]` section configures."""
        return cls(
            config.method,
            config.decel_mps2,
            config.reaction_time_s,
            config.stop_margin_m,
            config.ttc_s,
            config.front_offset_m,
        )

    def speed_mps(self, range_m: npt.ArrayLike) -> F64:
        """The proximity speed (m/s) at effective range `range_m` (m, from base_link)."""
        r = np.asarray(range_m, dtype=np.float64)
        room = np.maximum(0.0, r - self.front_offset_m - self.stop_margin_m)
        if self.method == "ttc":
            return room / self.ttc_s
        at = self.decel_mps2 * self.reaction_time_s
        return -at + np.sqrt(at * at + 2.0 * self.decel_mps2 * room)


def effective_range_m(s_m: npt.ArrayLike, d_m: npt.ArrayLike, scale: float | F64) -> F64:
    """r = s + k·d (SCALE: one k, or one per row)."""
    k = np.asarray(scale, dtype=np.float64)
    if not np.all(k > 0):
        raise ValueError(f"the lateral scaling factor must be > 0, got {scale}")
    return np.asarray(s_m, dtype=np.float64) + k * np.asarray(d_m, dtype=np.float64)


def relevant(s_m: npt.ArrayLike, max_range_m: float) -> npt.NDArray[np.bool_]:
    """Pedestrians ahead of the vehicle and within range along the path."""
    s = np.asarray(s_m, dtype=np.float64)
    return (s > 0.0) & (s <= max_range_m)


def proximity_kph(
    step: npt.NDArray[np.intp],
    s_m: F64,
    d_m: F64,
    *,
    n_steps: int,
    scale: float | F64,
    law: SpeedLaw,
    max_range_m: float,
) -> F64:
    """Per time step, the lowest proximity speed over its pedestrians (NaN: none relevant).

    STEP gives each pedestrian row its time step; s and d are the rows' path coordinates;
    SCALE is k, one for all rows or one per row.
    """
    out = np.full(n_steps, np.nan)
    keep = relevant(s_m, max_range_m)
    k = np.asarray(scale, dtype=np.float64)
    v = law.speed_mps(effective_range_m(s_m[keep], d_m[keep], k[keep] if k.ndim else k))
    v = v * MPS_TO_KPH
    st = step[keep]
    if st.size == 0:
        return out
    if (st[1:] < st[:-1]).any():  # reduceat needs the rows grouped by step
        order = np.argsort(st, kind="stable")
        st, v = st[order], v[order]
    first = np.flatnonzero(np.concatenate(([True], st[1:] != st[:-1])))
    out[st[first]] = np.minimum.reduceat(v, first)
    return out

"""The final speed: the minimum of the defined layers, with optional output limits.

The paper takes the plain minimum. Optional limits (off by default) bound how fast the
final speed may fall: a deceleration limit (m/s²) and a jerk limit (m/s³), as a vehicle's
speed planner would (Autoware's slow-down modules use about -2 m/s² and -1 m/s³). Rises
are never limited here: a controller may always slow down less.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from csc.units import MPS_TO_KPH

F64 = npt.NDArray[np.float64]
LAYERS = ("legal", "context", "proximity")


def minimum_of_layers(*layers_kph: npt.ArrayLike) -> F64:
    """Element-wise minimum ignoring undefined (NaN) layers; NaN where all are undefined."""
    stack = np.vstack([np.asarray(a, dtype=np.float64) for a in layers_kph])
    filled = np.where(np.isnan(stack), np.inf, stack)
    out = np.asarray(filled.min(axis=0), dtype=np.float64)
    out[np.isinf(out)] = np.nan
    return out


BINDING_NAMES = ("", *LAYERS)  # code 0: no layer defined


def binding_codes(
    legal: npt.ArrayLike, context: npt.ArrayLike, proximity: npt.ArrayLike
) -> npt.NDArray[np.int8]:
    """Index into BINDING_NAMES of the layer that sets the minimum (ties: the first)."""
    stack = np.vstack([np.asarray(a, dtype=np.float64) for a in (legal, context, proximity)])
    filled = np.where(np.isnan(stack), np.inf, stack)
    codes = filled.argmin(axis=0).astype(np.int8) + 1
    return np.where(np.isinf(filled.min(axis=0)), 0, codes).astype(np.int8)


def binding_layer(
    legal: npt.ArrayLike, context: npt.ArrayLike, proximity: npt.ArrayLike
) -> npt.NDArray[np.str_]:
    """Which layer sets the minimum at each step ('' where none is defined)."""
    return np.asarray(BINDING_NAMES)[binding_codes(legal, context, proximity)]


def limit_decrease(
    speed_kph: F64, step_s: float, max_decel_mps2: float, max_jerk_mps3: float
) -> F64:
    """SPEED_KPH with its falls limited in deceleration and jerk (0 = no limit)."""
    if max_decel_mps2 <= 0 and max_jerk_mps3 <= 0:
        return speed_kph.copy()
    out = speed_kph.copy()
    decel = 0.0  # current deceleration, m/s² (>= 0)
    for i in range(1, out.size):  # a recurrence over time steps, not over points
        prev, target = out[i - 1], speed_kph[i]
        if not (np.isfinite(prev) and np.isfinite(target)) or target >= prev:
            decel = 0.0
            continue
        want = (prev - target) / MPS_TO_KPH / step_s
        if max_jerk_mps3 > 0:
            want = min(want, decel + max_jerk_mps3 * step_s)
        if max_decel_mps2 > 0:
            want = min(want, max_decel_mps2)
        decel = want
        out[i] = prev - want * step_s * MPS_TO_KPH
    return out

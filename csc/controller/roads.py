"""Settings per road type (`[roads.<type>]`, what `csc tune` writes), laid over the steps.

The paper calls for "multiple driving schemes" for different road contexts: a road type's
table may set its own k for the paper's layer and its own margins for the path layer. A
key it leaves unset takes the `[controller]` / `[path]` value (or, for k, the run's
`--scale`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from csc.config import PathConfig, RoadsConfig

F64 = npt.NDArray[np.float64]
Roads = npt.NDArray[np.str_]


def scale_per_step(road_type: Roads, scale: float, roads: RoadsConfig) -> F64:
    """k at each step: the road type's own `scale` where its table sets one, else SCALE."""
    k = np.full(road_type.shape, float(scale))
    for name, table in roads.named().items():
        if table.scale is not None:
            k[road_type == name] = table.scale
    return k


def path_settings(
    road_type: Roads, path: PathConfig, roads: RoadsConfig
) -> list[tuple[PathConfig, npt.NDArray[np.bool_]]]:
    """The path layer's settings and the steps they hold on: PATH everywhere, except on the
    road types whose tables set margins of their own (one entry per distinct setting)."""
    own: list[tuple[PathConfig, npt.NDArray[np.bool_]]] = []
    rest = np.ones(road_type.shape, dtype=bool)
    for name, table in roads.named().items():
        changes = {
            key: value
            for key in ("lateral_margin_m", "time_margin_s")
            if (value := getattr(table, key)) is not None
        }
        if changes:
            on = road_type == name
            own.append((dataclasses.replace(path, **changes), on))
            rest &= ~on
    return [(path, rest), *own]

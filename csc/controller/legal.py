"""The legal layer: the speed limit of the zone the vehicle is in, else the default."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def legal_kph(zone_limit_kph: npt.ArrayLike, default_kph: float) -> npt.NDArray[np.float64]:
    """Each step's limit: the zone's (segments file) where it has one, else DEFAULT_KPH."""
    limit = np.asarray(zone_limit_kph, dtype=np.float64)
    return np.where(np.isfinite(limit), limit, default_kph)

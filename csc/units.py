"""The one conversion of speed units used everywhere (tables carry both m/s and km/h)."""

from __future__ import annotations

MPS_TO_KPH = 3.6
"""km/h per m/s: speed_kph = speed_mps * MPS_TO_KPH."""

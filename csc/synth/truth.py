"""Ground truth written beside the bag: parquet tables, streamed, and the segments GeoJSON.

* `<stem>.truth.frames.parquet`: one row per camera frame.
* `<stem>.truth.persons.parquet`: one row per person drawn in a frame.
* `<stem>.truth.scans.parquet`: one row per lidar scan per person within lidar range.
* `<stem>.segments.geojson`: the route's zones (road types, turns and bumps as `exclude`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import shapely
from shapely.geometry import LineString, mapping

from csc.roads import RoadType
from csc.synth.geo import to_lat_lon
from csc.synth.route import Route

FRAMES_SCHEMA = pa.schema(
    [
        ("t", pa.float64()),
        ("frame_index", pa.int64()),
        ("n_visible", pa.int64()),
        ("n_counted", pa.int64()),  # the people the driver's speed follows (within 25 m)
        ("road_type", pa.string()),
        ("stretch_road_type", pa.string()),
        ("target_kph", pa.float64()),
        ("command_kph", pa.float64()),
        ("speed_kph", pa.float64()),
        ("settled", pa.bool_()),  # uncapped and within 0.5 kph of the command (driver.py)
        ("s_m", pa.float64()),
        ("x_m", pa.float64()),
        ("y_m", pa.float64()),
        ("yaw", pa.float64()),
        ("lat", pa.float64()),
        ("lon", pa.float64()),
        # what caps the driver's command: the nearest person in its corridor ahead
        # (path distance from base_link, inf: none; id -1: none) and the speed that the
        # braking distance to them allows (inf: no cap)
        ("gap_person_id", pa.int64()),
        ("gap_m", pa.float64()),
        ("person_limit_kph", pa.float64()),
        ("feature_limit_kph", pa.float64()),
    ]
)
PERSONS_SCHEMA = pa.schema(
    [
        ("t", pa.float64()),
        ("frame_index", pa.int64()),
        ("person_id", pa.int64()),
        ("x1", pa.int64()),
        ("y1", pa.int64()),
        ("x2", pa.int64()),
        ("y2", pa.int64()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("z", pa.float64()),
        ("range_m", pa.float64()),
        ("height_m", pa.float64()),
        ("radius_m", pa.float64()),  # the body's cylinder: what the lidar sees
        ("hidden", pa.float64()),
    ]
)
SCANS_SCHEMA = pa.schema(
    [
        ("t", pa.float64()),
        ("scan_index", pa.int64()),
        ("person_id", pa.int64()),
        ("x", pa.float64()),
        ("y", pa.float64()),
        ("z", pa.float64()),
        ("range_m", pa.float64()),
        ("n_points", pa.int64()),
    ]
)
FLUSH_ROWS = 4096


class _Table:
    """Rows buffered in columns and written as row groups: memory stays bounded."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path, self.schema = path, schema
        self.columns: dict[str, list[Any]] = {name: [] for name in schema.names}
        self.rows = 0
        self.writer = pq.ParquetWriter(path, schema)

    def add(self, **row: Any) -> None:
        for name, values in self.columns.items():
            values.append(row[name])
        self.rows += 1
        if len(self.columns["t"]) >= FLUSH_ROWS:
            self.flush()

    def extend(self, columns: dict[str, Any]) -> None:
        n = len(columns["t"])
        for name, values in self.columns.items():
            values.extend(np.asarray(columns[name]).tolist())
        self.rows += n
        if len(self.columns["t"]) >= FLUSH_ROWS:
            self.flush()

    def flush(self) -> None:
        if self.columns["t"]:
            self.writer.write_table(pa.table(self.columns, schema=self.schema))
            self.columns = {name: [] for name in self.schema.names}

    def close(self) -> None:
        self.flush()
        self.writer.close()


class TruthWriter:
    """The three truth tables of one drive."""

    def __init__(self, stem: Path) -> None:
        self.frames_path = stem.with_name(stem.name + ".truth.frames.parquet")
        self.persons_path = stem.with_name(stem.name + ".truth.persons.parquet")
        self.scans_path = stem.with_name(stem.name + ".truth.scans.parquet")
        self.frames = _Table(self.frames_path, FRAMES_SCHEMA)
        self.persons = _Table(self.persons_path, PERSONS_SCHEMA)
        self.scans = _Table(self.scans_path, SCANS_SCHEMA)

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        for table in (self.frames, self.persons, self.scans):
            table.close()


def _zone(route: Route, s0_m: float, s1_m: float, half_width_m: float, cap: str) -> Any:
    s = np.arange(s0_m, s1_m, 0.5)
    s = np.append(s, s1_m)
    x, y, _ = route.pose(s)
    line = LineString(np.column_stack([x, y]))
    poly = line.buffer(half_width_m, cap_style=cap, quad_segs=8)
    poly = shapely.geometry.polygon.orient(poly, 1.0)  # anticlockwise exterior (RFC 7946)

    def to_lon_lat(xy: Any) -> Any:
        lat, lon = to_lat_lon(xy[:, 0], xy[:, 1])
        return np.column_stack([lon, lat])

    return shapely.transform(poly, to_lon_lat)


def segments_geojson(route: Route, *, half_width_m: float = 18.0) -> dict[str, Any]:
    """The route's zones as a GeoJSON FeatureCollection (lon/lat polygons)."""
    features = []
    for stretch in route.stretches:
        straight_end = stretch.s1_m - route.corner_arc_m
        geom = _zone(route, stretch.s0_m, straight_end, half_width_m, "flat")
        features.append(_feature(geom, stretch.road_type, stretch.speed_limit_kph, stretch.name))
    for feature in route.features:
        z0, z1 = feature.zone
        width = half_width_m if feature.kind == "turn" else half_width_m + 1.0
        geom = _zone(route, z0, z1, width, "flat" if feature.kind == "bump" else "round")
        features.append(_feature(geom, RoadType.EXCLUDE, feature.speed_kph, feature.name))
    return {"type": "FeatureCollection", "features": features}


def _feature(geom: Any, road: RoadType, limit_kph: float, name: str) -> dict[str, Any]:
    return {
        "type": "Feature",
        "geometry": mapping(geom),
        "properties": {
            "road_type": str(road),
            "speed_limit_kph": round(float(limit_kph), 1) if math.isfinite(limit_kph) else None,
            "name": name,
        },
    }


def write_segments(path: Path, route: Route) -> Path:
    """Write the route's segments GeoJSON to PATH and return it (lon/lat to 1e-7°, about 1 cm)."""
    data = segments_geojson(route)
    for feature in data["features"]:  # tuples → lists, rounded to ~1 cm
        feature["geometry"] = json.loads(json.dumps(feature["geometry"]))
        feature["geometry"]["coordinates"] = [
            [[round(c, 7) for c in point] for point in ring]
            for ring in feature["geometry"]["coordinates"]
        ]
    path.write_text(json.dumps(data, indent=1) + "\n")
    return path

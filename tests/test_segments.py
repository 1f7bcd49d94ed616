"""Road-type zones: GeoJSON parsing, labelling at edges and holes, time ranges, errors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from csc.roads import RoadType
from csc.segments import SegmentsError, label_rows, load_segments, parse_segments


def square(x0: float, y0: float, size: float) -> list[list[float]]:
    return [[x0, y0], [x0 + size, y0], [x0 + size, y0 + size], [x0, y0 + size], [x0, y0]]


def zone(
    ring: list[list[float]], road: str, name: str, limit: float | None = 20.0, holes: Any = ()
) -> dict[str, Any]:
    return {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": [ring, *holes]},
        "properties": {"road_type": road, "speed_limit_kph": limit, "name": name},
    }


def collection(*features: dict[str, Any]) -> dict[str, Any]:
    return {"type": "FeatureCollection", "features": list(features)}


def test_labels_inside_outside_edges_and_holes() -> None:
    seg = parse_segments(
        collection(
            zone(square(0, 0, 10), "shared", "plaza", 10.0, holes=[square(4, 4, 2)]),
            zone(square(20, 0, 10), "regular", "road", 40.0),
        )
    )
    lon = np.array([5.0, 1.0, 10.0, 0.0, 5.0, 25.0, 15.0, np.nan, 4.0])
    lat = np.array([1.0, 1.0, 5.0, 0.0, 5.0, 5.0, 5.0, 5.0, 5.0])
    labels = label_rows(seg, lon, lat, np.arange(lon.size, dtype=float), "d")
    # inside, inside, on the edge (inside), on a corner (inside), in the hole (outside),
    # the other zone, between zones, no fix, on the hole's edge (its boundary: inside)
    assert list(labels.road_type) == [
        "shared", "shared", "shared", "shared", "", "regular", "", "", "shared"
    ]  # fmt: skip
    assert labels.speed_limit_kph[0] == 10.0
    assert labels.speed_limit_kph[5] == 40.0
    assert np.isnan(labels.speed_limit_kph[6])
    assert labels.zone[5] == "road"


def test_exclude_wins_over_overlapping_zones_and_smaller_zone_wins_otherwise() -> None:
    seg = parse_segments(
        collection(
            zone(square(0, 0, 100), "regular", "campus"),
            zone(square(10, 10, 10), "shared", "plaza"),
            zone(square(0, 0, 100), "exclude", "bump-everywhere-left", holes=()),
        )
    )
    labels = label_rows(seg, [15.0], [15.0], [0.0], "d")
    assert labels.road_type[0] == "exclude"
    seg2 = parse_segments(collection(*seg_features_without_exclude()))
    assert label_rows(seg2, [15.0, 50.0], [15.0, 50.0], [0.0, 1.0], "d").road_type.tolist() == [
        "shared",
        "regular",
    ]


def seg_features_without_exclude() -> list[dict[str, Any]]:
    return [zone(square(0, 0, 100), "regular", "campus"), zone(square(10, 10, 10), "shared", "p")]


def test_time_ranges_label_rows_of_their_drive_only_and_win_over_zones() -> None:
    data = collection(
        zone(square(0, 0, 10), "regular", "road"),
        {
            "type": "Feature",
            "geometry": None,
            "properties": {
                "drive": "week3",
                "t_start_s": 10.0,
                "t_end_s": 20.0,
                "road_type": "shared",
                "name": "plaza by time",
            },
        },
    )
    seg = parse_segments(data)
    t = np.array([5.0, 10.0, 15.0, 20.0, 25.0])
    lon = np.array([5.0, 5.0, np.nan, 5.0, 5.0])
    lat = np.full(5, 5.0)
    assert label_rows(seg, lon, lat, t, "week3").road_type.tolist() == [
        "regular", "shared", "shared", "shared", "regular"
    ]  # fmt: skip
    assert label_rows(seg, lon, lat, t, "week4").road_type.tolist() == [
        "regular", "regular", "", "regular", "regular"
    ]  # fmt: skip


def test_multipolygon_zone(tmp_path: Path) -> None:
    f = {
        "type": "Feature",
        "geometry": {"type": "MultiPolygon", "coordinates": [[square(0, 0, 1)], [square(5, 5, 1)]]},
        "properties": {"road_type": "semi-shared", "name": "two"},
    }
    path = tmp_path / "s.geojson"
    path.write_text(json.dumps(collection(f)))
    seg = load_segments(path)
    assert seg.zones[0].road_type is RoadType.SEMI_SHARED
    assert np.isnan(seg.zones[0].speed_limit_kph)
    assert label_rows(seg, [0.5, 5.5, 3.0], [0.5, 5.5, 3.0], [0, 1, 2], "d").road_type.tolist() == [
        "semi-shared",
        "semi-shared",
        "",
    ]


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("{not json", "not valid GeoJSON"),
        ('{"type": "Feature"}', "not a GeoJSON FeatureCollection"),
        ('{"type": "FeatureCollection"}', "features list"),
        (
            json.dumps(collection(zone(square(0, 0, 1), "motorway", "m"))),
            "unknown road_type 'motorway'",
        ),
        (json.dumps(collection(zone(square(0, 0, 1), "shared", "s", -5.0))), "speed_limit_kph"),
        (
            json.dumps(
                collection(
                    {
                        "type": "Feature",
                        "geometry": {"type": "Point", "coordinates": [0, 0]},
                        "properties": {"road_type": "shared"},
                    }
                )
            ),
            "Polygon or MultiPolygon, not Point",
        ),
        (
            json.dumps(
                collection(
                    zone(
                        [[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]], "shared", "bowtie"
                    )  # self-crossing
                )
            ),
            "invalid polygon",
        ),
        (
            json.dumps(
                collection(
                    {
                        "type": "Feature",
                        "geometry": None,
                        "properties": {"road_type": "shared", "drive": "d", "t_start_s": 5},
                    }
                )
            ),
            "numeric t_end_s",
        ),
    ],
)
def test_bad_segments_files_give_one_line_naming_the_file(
    tmp_path: Path, text: str, match: str
) -> None:
    path = tmp_path / "zones.geojson"
    path.write_text(text)
    with pytest.raises(SegmentsError, match=match) as info:
        load_segments(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_segments_file(tmp_path: Path) -> None:
    with pytest.raises(SegmentsError, match="not found"):
        load_segments(tmp_path / "none.geojson")


@settings(max_examples=60, deadline=None)
@given(
    x0=st.floats(-10, 10),
    y0=st.floats(-10, 10),
    size=st.floats(0.5, 5),
    px=st.floats(-20, 20),
    py=st.floats(-20, 20),
)
def test_label_matches_the_square_inequalities(
    x0: float, y0: float, size: float, px: float, py: float
) -> None:
    seg = parse_segments(collection(zone(square(x0, y0, size), "shared", "sq")))
    inside = x0 <= px <= x0 + size and y0 <= py <= y0 + size
    got = label_rows(seg, [px], [py], [0.0], "d").road_type[0] == "shared"
    assert got == inside

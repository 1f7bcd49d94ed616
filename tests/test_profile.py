"""The speed profile: binning edges, the table's statistics, samples, files and errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from csc.config import Config, ProfileConfig
from csc.profile.binning import DensityBins, SpeedBins
from csc.profile.paper import DENSITY_BINS, DENSITY_EDGES, PAPER_KPH, paper_table
from csc.profile.samples import drive_samples
from csc.profile.store import ProfileError, load_samples, profile_for, write_profile
from csc.profile.table import TABLE_COLUMNS, build_profile
from csc.roads import PAPER_GROUPS, PROFILE_ROADS, ROAD_LABELS, paper_group
from csc.segments import label_items, label_rows, parse_segments, road_codes
from csc.tables import DataError
from csc.timejoin import join_by_time, join_series

ROOT = Path(__file__).resolve().parents[1]


def test_density_bin_edges() -> None:
    bins = DensityBins.of([0, 3, 6, 9])
    assert bins.labels == ("0-2", "3-5", "6-8", "9+")
    assert bins.label_of([0, 2, 3, 5, 6, 8, 9, 30]).tolist() == [
        "0-2", "0-2", "3-5", "3-5", "6-8", "6-8", "9+", "9+"
    ]  # fmt: skip
    counts = [0, 2, 3, 5, 6, 8, 9, 30]
    assert [bins.code_of(n) for n in counts] == bins.codes(counts).tolist() == [
        0, 0, 1, 1, 2, 2, 3, 3
    ]  # fmt: skip
    assert DensityBins.of([0, 1, 5]).labels == ("0", "1-4", "5+")
    with pytest.raises(ValueError, match="start at 0"):
        DensityBins.of([1, 3])


def test_speed_bins() -> None:
    bins = SpeedBins.covering(5.0, 23.0)
    assert bins.labels == ("0-5", "5-10", "10-15", "15-20", "20-25")
    assert bins.codes([0.0, 4.99, 5.0, 19.9, 20.0, 23.0]).tolist() == [0, 0, 1, 3, 4, 4]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.integers(0, 60), min_size=1, max_size=200))
def test_every_count_falls_in_exactly_the_bin_whose_range_holds_it(counts: list[int]) -> None:
    bins = DensityBins.of([0, 3, 6, 9])
    codes = bins.codes(counts)
    edges = [*bins.edges, 10**9]
    for c, k in zip(counts, codes, strict=True):
        assert edges[k] <= c < edges[k + 1]


def test_profile_table_known_answer() -> None:
    counts = np.array([0, 1, 2, 3, 4, 9, 12])
    speed = np.array([10.0, 12.0, 14.0, 6.0, 8.0, 3.0, 4.0])
    prof = build_profile(counts, speed, ProfileConfig(min_samples=3), "shared")
    t = prof.table.set_index("density_bin")
    assert list(prof.table.columns) == list(TABLE_COLUMNS)
    assert t.loc["0-2", "n_samples"] == 3
    assert t.loc["0-2", "mean_kph"] == pytest.approx(12.0)
    assert t.loc["0-2", "std_kph"] == pytest.approx(2.0)
    # 95% CI of the mean with n=3: t(0.975, 2) = 4.3027
    assert t.loc["0-2", "ci95_high_kph"] - 12.0 == pytest.approx(4.3027 * 2 / np.sqrt(3), 1e-4)
    assert t.loc["3-5", "mean_kph"] == pytest.approx(7.0)
    assert t.loc["6-8", "n_samples"] == 0
    assert np.isnan(t.loc["6-8", "mean_kph"])
    assert t.loc["9+", "mean_kph"] == pytest.approx(3.5)
    assert t["low_samples"].tolist() == [False, True, True, True]
    tal = prof.tallies.set_index(["density_bin", "speed_bin"])
    assert tal.loc[("0-2", "10-15"), "count"] == 3
    assert tal.loc[("0-2", "5-10"), "count"] == 0
    assert tal.loc[("9+", "0-5"), "fraction"] == pytest.approx(1.0)
    assert tal.loc[("3-5", "5-10"), "count"] == 2
    assert tal.loc[("3-5", "5-10"), "fraction"] == pytest.approx(1.0)
    fractions = prof.tallies.groupby("density_bin")["fraction"].sum()
    assert fractions["6-8"] == 0.0
    assert fractions[["0-2", "3-5", "9+"]].tolist() == pytest.approx([1.0, 1.0, 1.0])
    assert prof.lookup_kph()["3-5"] == pytest.approx(7.0)


def test_a_known_speed_law_is_given_back() -> None:
    """A driver that drives 15 - 0.5 * n kph (plus noise) gives back each bin's mean."""
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 14, 20000)
    speed = 15.0 - 0.5 * counts + rng.normal(0, 1.0, counts.size)
    prof = build_profile(counts, speed, ProfileConfig(), "shared").table.set_index("density_bin")
    for label, lo, hi in (("0-2", 0, 2), ("3-5", 3, 5), ("6-8", 6, 8), ("9+", 9, 13)):
        expected = 15.0 - 0.5 * (lo + hi) / 2
        assert prof.loc[label, "mean_kph"] == pytest.approx(expected, abs=0.1)


def test_interpolation_respects_gaps_and_span() -> None:
    t = np.array([0.0, 1.0, 2.0, 10.0, 11.0])
    v = np.array([0.0, 10.0, 20.0, 100.0, 110.0])
    got = join_by_time(np.array([-0.5, 0.5, 2.0, 5.0, 10.5, 11.5]), t, v, max_gap_s=1.0)
    assert got[1] == pytest.approx(5.0)
    assert got[2] == pytest.approx(20.0)
    assert got[4] == pytest.approx(105.0)
    assert np.isnan(got[[0, 3, 5]]).all()


def test_series_joined_together_are_each_joined_alone() -> None:
    """join_series shares one search among series that keep every fix; a series with
    non-finite values (or unsorted fix times) gets its own, with the same values."""
    rng = np.random.default_rng(5)
    t = np.sort(rng.uniform(0, 10, 300))
    speed = rng.normal(10, 3, t.size)
    lat, lon = rng.uniform(0, 1, t.size), rng.uniform(0, 1, t.size)
    lat[rng.random(t.size) < 0.2] = np.nan
    at = np.sort(rng.uniform(-1, 11, 500))
    for fix_t in (t, t[::-1].copy()):
        s, ll = (speed, (lat, lon)) if fix_t is t else (speed[::-1], (lat[::-1], lon[::-1]))
        (got_s,), got_ll = join_series(at, fix_t, [[s], [ll[0], ll[1]]], max_gap_s=0.2)
        np.testing.assert_array_equal(got_s, join_by_time(at, fix_t, s, max_gap_s=0.2))
        both = join_by_time(at, fix_t, np.column_stack(ll), max_gap_s=0.2)
        np.testing.assert_array_equal(np.column_stack(got_ll), both)
        assert np.isfinite(got_s).sum() > 100 and np.isnan(got_ll[0]).sum() > 0


def test_road_codes_are_the_road_types_of_label_rows() -> None:
    seg = parse_segments(
        {
            "type": "FeatureCollection",
            "features": [
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "Polygon",
                        "coordinates": [[[0, 0], [0.5, 0], [0.5, 1], [0, 1], [0, 0]]],
                    },
                    "properties": {"road_type": "shared", "name": "west"},
                },
                {
                    "type": "Feature",
                    "geometry": None,
                    "properties": {
                        "drive": "d", "t_start_s": 2, "t_end_s": 3, "road_type": "exclude"
                    },
                },
            ],
        }
    )  # fmt: skip
    lon = np.array([0.25, 0.5, 0.75, np.nan, 0.25])  # inside, on the edge, outside, no fix
    t = np.array([0.0, 1.0, 1.5, 1.8, 2.5])  # the last in the time range
    items = label_items(seg, lon, np.full(5, 0.5), t, "d")
    assert items.tolist() == [0, 0, -1, -1, 1]
    names = np.asarray(ROAD_LABELS)[road_codes(seg, items)].tolist()
    assert names == label_rows(seg, lon, np.full(5, 0.5), t, "d").road_type.tolist()
    assert names == ["shared", "shared", "", "", "exclude"]


def test_drive_samples_take_the_front_camera_and_label_by_gps() -> None:
    frames = pd.DataFrame(
        {
            "t": [0.5, 0.5, 1.5, 3.0],
            "camera": ["A0", "A1", "A0", "A0"],
            "frame_index": [0, 0, 1, 2],
            "n_persons": [1, 7, 4, 2],
        }
    )
    odometry = pd.DataFrame(
        {
            "t": [0.0, 1.0, 2.0, 3.0],
            "speed_kph": [10.0, 12.0, 14.0, -1.0],
            "lat": [0.5, 0.5, 0.5, 0.5],
            "lon": [0.1, 0.2, 0.3, 0.4],
        }
    )
    seg = parse_segments(
        {
            "type": "FeatureCollection",
            "features": [
                {
                    "type": "Feature",
                    "geometry": {
                        "type": "Polygon",
                        "coordinates": [[[0, 0], [0.22, 0], [0.22, 1], [0, 1], [0, 0]]],
                    },
                    "properties": {"road_type": "shared", "name": "west"},
                }
            ],
        }
    )
    s = drive_samples("d1", frames, odometry, seg, "A0")
    # the A1 frame is not the front camera; the last frame's speed is negative (reversing)
    assert s["n_persons"].tolist() == [1, 4]
    assert s["speed_kph"].tolist() == pytest.approx([11.0, 13.0])
    assert s["road_type"].tolist() == ["shared", ""]  # lon 0.15 inside, 0.25 outside
    assert s["lon"].tolist() == pytest.approx([0.15, 0.25])


def _write_drive(data: Path, name: str, counts: np.ndarray, speeds: np.ndarray) -> None:
    folder = data / name
    folder.mkdir(parents=True)
    t = np.arange(counts.size) * 0.2
    pd.DataFrame(
        {"t": t, "camera": "A0", "frame_index": np.arange(t.size), "n_persons": counts}
    ).to_parquet(folder / "frames.parquet")
    pd.DataFrame(
        {"t": t, "speed_kph": speeds, "lat": np.full(t.size, 0.5), "lon": np.full(t.size, 0.5)}
    ).to_parquet(folder / "odometry.parquet")


SHARED_EVERYWHERE = {
    "type": "FeatureCollection",
    "features": [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1], [0, 0]]]},
            "properties": {"road_type": "shared", "name": "all"},
        }
    ],
}


def test_profile_files_from_extracted_drives(tmp_path: Path) -> None:
    data = tmp_path / "data"
    rng = np.random.default_rng(0)
    for name in ("w1", "w2"):
        counts = rng.integers(0, 12, 400)
        _write_drive(data, name, counts, 14.0 - counts * 0.5)
    seg = parse_segments(SHARED_EVERYWHERE, "zones.geojson")
    samples = load_samples(data, seg, "A0")
    assert samples["drive"].unique().tolist() == ["w1", "w2"]
    prof = profile_for(samples, ["shared"], Config(), data)
    files = write_profile(prof, tmp_path / "profiles")
    table = pd.read_parquet(files.table_parquet)
    assert table["n_samples"].sum() == 800
    assert pd.read_csv(files.table_csv)["density_bin"].tolist() == ["0-2", "3-5", "6-8", "9+"]
    assert pd.read_csv(files.tallies_csv)["count"].sum() == 800
    assert files.figure_png.stat().st_size > 10_000
    assert not list((tmp_path / "profiles").glob(".*tmp"))
    with pytest.raises(ProfileError, match="no samples of road type regular"):
        profile_for(samples, ["regular"], Config(), data)


def test_empty_data_folder_is_one_clear_error(tmp_path: Path) -> None:
    (tmp_path / "data").mkdir()
    with pytest.raises(DataError, match="no extracted drives"):
        load_samples(tmp_path / "data", None, "A0")
    with pytest.raises(DataError, match="no such data folder"):
        load_samples(tmp_path / "nope", None, "A0")


def test_shipped_paper_csv_is_the_papers_table() -> None:
    shipped = pd.read_csv(ROOT / "profiles" / "paper.csv")
    pd.testing.assert_frame_equal(shipped, paper_table())
    shared = shipped[shipped["road_type"] == "shared"]["mean_kph"].tolist()
    assert shared == [14.7, 13.0, 11.1, 8.5]


def test_the_papers_bins_are_the_config_default_and_each_road_gets_its_groups_column() -> None:
    assert DensityBins.of(DENSITY_EDGES).labels == DENSITY_BINS
    assert ProfileConfig().density_bins == list(DENSITY_EDGES)
    assert sorted(r for roads in PAPER_GROUPS.values() for r in roads) == sorted(PROFILE_ROADS)
    assert [paper_group(r) for r in PROFILE_ROADS] == ["shared", "shared", "regular"]
    assert PAPER_KPH["semi-shared"] == PAPER_KPH["shared"] != PAPER_KPH["regular"]
    with pytest.raises(KeyError):
        paper_group("exclude")


def test_segments_json_round_trip_of_the_fixture(tmp_path: Path) -> None:
    path = tmp_path / "z.geojson"
    path.write_text(json.dumps(SHARED_EVERYWHERE))
    from csc.segments import load_segments

    assert load_segments(path).zones[0].name == "all"


def test_cli_profile_and_segments_show(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from csc.cli import app

    runner = CliRunner()
    data = tmp_path / "data"
    counts = np.arange(200) % 12
    _write_drive(data, "w1", counts, 14.0 - 0.5 * counts)
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(SHARED_EVERYWHERE))
    out = tmp_path / "profiles"
    args = ["profile", "--road", "shared", "--data", str(data), "--segments", str(zones)]
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "0-2" in result.stdout and (out / "shared.png").is_file()
    shown = runner.invoke(
        app, ["segments", "show", "-s", str(zones), "-d", str(data), "-o", str(tmp_path / "z.png")]
    )
    assert shown.exit_code == 0, shown.output
    assert (tmp_path / "z.png").stat().st_size > 10_000
    # no segments file given and none in data/: one line, exit 1
    bad = runner.invoke(app, ["profile", "--road", "shared", "--data", str(data)])
    assert bad.exit_code == 1 and "give --segments" in bad.stderr
    zones.write_text("{")
    bad = runner.invoke(app, [*args])
    assert bad.exit_code == 1 and "not valid GeoJSON" in bad.stderr
    assert "Traceback" not in bad.output


def test_extract_marks_a_cut_video_recovered(tmp_path: Path) -> None:
    """A USyd video cut short: the drive is extracted, the manifest marks the video
    recovered (in tests/test_bags_video.py, which reads such videos, this import of the
    extraction and profile stack would triple its time)."""
    from typer.testing import CliRunner

    from csc.cli import app
    from csc.config import from_mapping
    from csc.extract import extract_drives
    from csc.profile.store import camera_gaps
    from csc.tables import MANIFEST
    from tests.factory import write_usyd_drive

    bag = write_usyd_drive(tmp_path / "bags", n_frames=10, video_frames=6)
    config = from_mapping({"extract": {"detect": False}})  # the frames are still decoded
    (result,) = extract_drives([bag], out=tmp_path / "data", config=config)
    assert result.status == "done" and result.recovered, result.error
    manifest = json.loads((tmp_path / "data" / result.drive / MANIFEST).read_text())
    (lack,) = manifest["recovered"]["videos"].values()
    assert lack["frames_missing"] == 4 and lack["missing"] == {"past the end": 4}
    assert lack["missing_counters"] == [[6, 9]] and lack["missing_from_s"] > 0
    assert any(n.startswith("video A0 recovered: 6 of 10 frames") for n in manifest["notes"])
    (gap,) = camera_gaps(tmp_path / "data", "A0")  # what `csc profile` says of it
    assert gap.startswith(f"{result.drive}: camera A0 lacks 4 of its frames, missing from t = ")
    # `csc inspect` says the same before any extraction, counting the video's frames
    shown = CliRunner().invoke(app, ["inspect", str(bag)])
    assert shown.exit_code == 0, shown.output
    noted = next(n for n in manifest["notes"] if n.startswith("video A0 recovered"))
    assert f"  note: {noted} (by frame count, without decoding)" in shown.stdout
    intact = write_usyd_drive(tmp_path / "intact", n_frames=10, video_frames=10)
    shown = CliRunner().invoke(app, ["inspect", str(intact)])
    assert shown.exit_code == 0 and "video A0" not in shown.stdout

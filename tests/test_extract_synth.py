"""csc extract on `csc synth` drives: layouts agree, odometry and GPS are the bag's,
detections are the detector's on the same frames."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from csc.bags import open_drive
from csc.bags.records import GpsRecord, ImageRecord, OdometryRecord
from csc.config import Config
from csc.extract import extract_drive
from csc.extract.core import auto_reduce
from csc.tables import TABLES
from tests.test_extract import assert_same_table

synth = pytest.importorskip("csc.synth")


@pytest.fixture(scope="module")
def synth_drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("synth")
    return {
        layout: synth.synthesize(base / layout, minutes=0.05, seed=3, layout=layout).bag
        for layout in ("usyd", "topics")
    }


def test_usyd_and_topics_layouts_of_one_seed_give_the_same_tables(
    synth_drives: dict[str, Path], tmp_path: Path
) -> None:
    for layout, bag in synth_drives.items():
        extract_drive(bag, folder=tmp_path / layout, config=Config(), detector=None)
    for name in TABLES:
        assert_same_table(
            pq.read_table(tmp_path / "usyd" / name), pq.read_table(tmp_path / "topics" / name)
        )
    assert pq.read_table(tmp_path / "usyd" / "frames.parquet").num_rows > 0


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_every_storage_of_one_seed_gives_the_ros1_tables(
    synth_drives: dict[str, Path], tmp_path: Path, storage: str
) -> None:
    """The extraction reads the bag in its reader thread: every storage, as `make demo`'s."""
    bag = synth.synthesize(tmp_path / "bags", minutes=0.05, seed=3, storage=storage).bag
    extract_drive(bag, folder=tmp_path / storage, config=Config(), detector=None)
    extract_drive(synth_drives["usyd"], folder=tmp_path / "ros1", config=Config(), detector=None)
    for name in TABLES:
        assert_same_table(
            pq.read_table(tmp_path / "ros1" / name), pq.read_table(tmp_path / storage / name)
        )


def test_odometry_and_gps_are_the_bags(synth_drives: dict[str, Path], tmp_path: Path) -> None:
    bag = synth_drives["usyd"]
    extract_drive(bag, folder=tmp_path, config=Config(), detector=None)
    odo = pq.read_table(tmp_path / "odometry.parquet").to_pandas()
    with open_drive(bag, Config()) as drive:
        records = list(drive.records())
    odom = [r for r in records if isinstance(r, OdometryRecord)]
    fixes = [r for r in records if isinstance(r, GpsRecord) and r.status >= 0]
    np.testing.assert_array_equal(odo["speed_mps"], [r.speed_mps for r in odom])
    fix_t = np.array([r.stamp_s for r in fixes])
    inside = (odo["t"] >= fix_t.min()) & (odo["t"] <= fix_t.max())
    assert inside.mean() > 0.8
    expected = np.interp(odo["t"][inside], fix_t, [r.lat_deg for r in fixes])
    np.testing.assert_allclose(odo["lat"][inside], expected, rtol=0, atol=1e-9)


def test_detections_equal_the_detector_on_the_same_frames(
    synth_drives: dict[str, Path], tmp_path: Path
) -> None:
    assets = pytest.importorskip("csc.assets")
    if not assets.is_fetched("yolov3-tiny.weights"):
        pytest.skip("yolov3-tiny not fetched (csc models fetch)")
    from csc.detect import load_detector

    config = Config(detector=replace(Config().detector, camera_hz=1.0))  # 3 frames: quick
    detector = load_detector(config.detector)
    bag = synth_drives["usyd"]
    extract_drive(bag, folder=tmp_path, config=config, detector=detector)
    frames = pq.read_table(tmp_path / "frames.parquet").to_pandas()
    det = pq.read_table(tmp_path / "detections.parquet").to_pandas()
    with open_drive(bag, config) as drive:
        kept = [
            r.decode()
            for r in drive.records()
            if isinstance(r, ImageRecord) and r.frame_index in set(frames["frame_index"])
        ]
    h, w = kept[0].shape[:2]
    reduce = auto_reduce(w, h, config.detector.input_size, letterbox=config.detector.letterbox)
    with open_drive(bag, config) as drive:
        images = [
            r.decode(reduce=reduce)
            for r in drive.records()
            if isinstance(r, ImageRecord) and r.frame_index in set(frames["frame_index"])
        ]
    found = detector.detect(images)
    scale = np.array([w / images[0].shape[1], h / images[0].shape[0]] * 2, np.float32)
    assert list(frames["n_persons"]) == [len(d.scores) for d in found]
    boxes = np.concatenate([d.boxes_xyxy.astype(np.float32) * scale for d in found])
    np.testing.assert_array_equal(det[["x1", "y1", "x2", "y2"]].to_numpy(), boxes)
    np.testing.assert_array_equal(det["score"], np.concatenate([d.scores for d in found]))

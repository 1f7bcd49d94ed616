"""Fusion on a short synthetic drive with the true boxes: the evaluation's regression test.

The drive (20 s, ~200 lidar scans) goes through what extraction does (the frames kept at
`[detector] camera_hz`, the nearest frame per scan, `FusionStage`), with the synth's true
person boxes in place of the detector's; `bench pedestrians` is the same on 3 minutes.
A last test checks that skipping the clusters of scans without a box loses no match.
The thresholds sit below what this drive gives (recall 0.91, precision 0.96, median error
0.06 m within 15 m, from 101 pedestrians to be found) with room for small changes.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from bench.pedestrians import Truth, fuse_true_boxes, sane_only, score, truth_rows
from csc.bags.records import PointCloudRecord
from csc.config import Config
from csc.extract import FrameBoxes, pedestrians
from csc.extract.pedestrians import FusionStage
from csc.extract.scans import measurement_time
from csc.fusion import detect_objects, fuse_camera, pedestrian_columns
from csc.fusion.scan import Objects
from csc.synth import synthesize


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Path, Truth]]:
    folder = tmp_path_factory.mktemp("fusion-synth")
    result = synthesize(folder, minutes=20 / 60, seed=0, layout="topics")
    yield result.bag, Truth.read(result.bag)
    for path in folder.iterdir():  # the bag is big: do not keep it until the session ends
        path.unlink()


@pytest.fixture(scope="module")
def scored(drive: tuple[Path, Truth]) -> dict[str, dict[str, float]]:
    bag, truth = drive
    config = Config()
    matches, frames = fuse_true_boxes(bag, truth, config, camera_hz=config.detector.camera_hz)
    rows = truth_rows(truth, frames["t"].to_numpy(), config)
    out = {}
    for check, m in (("raw", matches), ("sane", sane_only(matches, config))):
        table, pooled = score(m, rows)
        pooled["n_true within 15 m"] = float(table.loc[table["range_high_m"] <= 15, "n_true"].sum())
        out[check] = pooled
    return out


def test_true_boxes_find_the_pedestrians_within_15_m(scored: dict[str, dict[str, float]]) -> None:
    raw = scored["raw"]
    assert raw["n_true within 15 m"] >= 50  # enough people for the figures to mean something
    assert raw["recall within 15 m"] >= 0.8
    assert raw["precision within 15 m"] >= 0.9
    assert raw["median error within 15 m"] <= 0.2


def test_the_sanity_check_keeps_precision_high(scored: dict[str, dict[str, float]]) -> None:
    assert scored["sane"]["precision within 15 m"] >= scored["raw"]["precision within 15 m"]
    assert scored["sane"]["recall within 15 m"] >= 0.75


def test_scans_without_a_person_box_skip_clustering_and_lose_no_match(
    drive: tuple[Path, Truth], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The stage finds a scan's clusters only when a camera near in time has a box; its rows
    equal those of clustering every scan and matching it with every camera's boxes."""
    bag, truth = drive
    config = Config()
    seen: list[tuple[PointCloudRecord, dict[str, FrameBoxes]]] = []
    clustered: list[int] = []
    stages: list[FusionStage] = []
    scan = FusionStage.scan

    def recording_scan(self: FusionStage, r: PointCloudRecord, frames: Any) -> None:
        stages.append(self)
        seen.append((r, dict(frames)))
        scan(self, r, frames)

    def counted(*args: Any, **kwargs: Any) -> Objects:
        clustered.append(1)
        return detect_objects(*args, **kwargs)

    boxes = Truth.boxes

    def fewer_boxes(self: Truth, frame_index: int) -> Any:
        """No box in 6 frames of 20 (as on an empty road), one in 4, all in the rest."""
        keep = 0 if frame_index % 20 < 6 else 1 if frame_index % 20 < 10 else None
        return boxes(self, frame_index)[:keep]

    monkeypatch.setattr(Truth, "boxes", fewer_boxes)
    monkeypatch.setattr(FusionStage, "scan", recording_scan)
    monkeypatch.setattr(pedestrians, "detect_objects", counted)
    matches, _ = fuse_true_boxes(bag, truth, config, camera_hz=config.detector.camera_hz)
    stage = stages[0]
    columns: list[dict[str, Any]] = []
    with_boxes = 0
    for r, frames in seen:  # every scan clustered, every near camera matched
        t = measurement_time(r.stamp_s, r.t_s)
        near = [f for f in frames.values() if abs(f.t - t) <= config.fusion.max_camera_offset_s]
        with_boxes += any(len(f.boxes_xyxy) for f in near)
        for f in near:
            ex = stage.calibrated.extrinsics(r.frame_id, f.camera)
            assert ex is not None
            xyz = r.xyz()
            objects = detect_objects(
                xyz[np.isfinite(xyz).all(axis=1)], lidar_to_base=ex.lidar_to_base,
                config=config.fusion,
            )  # fmt: skip
            fused = fuse_camera(
                objects, f.boxes_xyxy, camera=stage.calibrated.cameras[f.camera],
                base_to_camera=ex.base_to_camera, config=config.fusion,
            )  # fmt: skip
            columns.append(
                pedestrian_columns(fused.matches, t_s=t, camera=f.camera)
                | {"frame_t": f.t, "frame_index": f.frame_index, "n": len(fused.matches)}
            )
    assert 0 < len(clustered) == with_boxes < len(seen)  # some scans skipped, no more
    every = pd.concat(
        [pd.DataFrame({k: v for k, v in c.items() if k != "n"}, index=range(c["n"]))
         for c in columns if c["n"]],
        ignore_index=True,
    )  # fmt: skip
    assert len(every) == len(matches) > 30
    pd.testing.assert_frame_equal(
        matches[list(every.columns)].reset_index(drop=True), every, check_dtype=False
    )

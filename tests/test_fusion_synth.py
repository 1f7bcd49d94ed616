"""Fusion on a short synthetic drive with the true boxes: the evaluation's regression test.

The drive (20 s, ~200 lidar scans) goes through what extraction does (the frames kept at
`[detector] camera_hz`, the nearest frame per scan, `FusionStage`), with the synth's true
person boxes in place of the detector's; `bench pedestrians` is the same on 3 minutes.
The thresholds sit below what this drive gives (recall 0.91, precision 0.96, median error
0.06 m within 15 m, from 101 pedestrians to be found) with room for small changes.
"""

from __future__ import annotations

import pytest

from bench.pedestrians import Truth, fuse_true_boxes, sane_only, score, truth_rows
from csc.config import Config
from csc.synth import synthesize


@pytest.fixture(scope="module")
def scored(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, float]]:
    folder = tmp_path_factory.mktemp("fusion-synth")
    result = synthesize(folder, minutes=20 / 60, seed=0, layout="topics")
    config = Config()
    truth = Truth.read(result.bag)
    matches, frames = fuse_true_boxes(
        result.bag, truth, config, camera_hz=config.detector.camera_hz
    )
    rows = truth_rows(truth, frames["t"].to_numpy(), config)
    out = {}
    for check, m in (("raw", matches), ("sane", sane_only(matches, config))):
        table, pooled = score(m, rows)
        pooled["n_true within 15 m"] = float(table.loc[table["range_high_m"] <= 15, "n_true"].sum())
        out[check] = pooled
    for path in folder.iterdir():  # the bag is big: do not keep it until the session ends
        path.unlink()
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

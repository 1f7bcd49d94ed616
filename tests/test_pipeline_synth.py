"""End to end on a synthetic drive: synth → extract (real detector + fusion) → profile,
replay and figures, with the known answers the synthetic driver gives.

One 60 s drive through the shared space (Science Road), written and extracted once for
the module (about a minute of CPU).
"""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from csc.config import Config, ProfileConfig
from csc.profile.table import build_profile
from csc.segments import Segments, label_rows, load_segments
from csc.synth import SynthParams, SynthResult, synthesize

SCIENCE_ROAD_M = 410.0  # into the shared stretch (392-648 m), just short of the forecourt
PAPER_SHARED_KPH = {"0-2": 14.7, "3-5": 13.0, "6-8": 11.1, "9+": 8.5}


@dataclass(frozen=True)
class Pipeline:
    synth: SynthResult
    data: Path
    segments: Segments


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Pipeline]:
    from csc.extract import extract_drives

    root = tmp_path_factory.mktemp("pipeline")
    result = synthesize(
        root / "bags",
        minutes=1.0,
        seed=5,
        layout="topics",
        storage="mcap",
        params=SynthParams(start_m=SCIENCE_ROAD_M, stem="2018-04-12-10-00-00_Dataset_year"),
    )
    data = root / "data"
    (done,) = extract_drives([result.bag], out=data, config=Config())
    assert done.status == "done", done.error
    shutil.copyfile(result.segments, data / "segments.geojson")
    yield Pipeline(result, data, load_segments(result.segments))
    shutil.rmtree(root / "bags", ignore_errors=True)


def _truth_frames(p: Pipeline) -> pd.DataFrame:
    truth = pd.read_parquet(p.synth.truth_frames)
    labels = label_rows(p.segments, truth["lon"], truth["lat"], truth["t"], "d")
    return truth.assign(zone_road=labels.road_type)


def test_profile_from_true_counts_gives_back_the_driver_table(pipeline: Pipeline) -> None:
    """The whole drive, no steady-state filter: the profile of the count the driver follows
    (people in view within 25 m) is the paper's table, within 1 kph in every bin with 200
    samples or more: braking for people and the lag toward a new count cost little."""
    truth = _truth_frames(pipeline)
    shared = truth[truth["zone_road"] == "shared"].reset_index(drop=True)
    prof = build_profile(shared["n_counted"], shared["speed_kph"], ProfileConfig(), "shared").table
    checked = prof[prof["n_samples"] >= 200]
    assert list(checked["density_bin"]) == ["9+"], prof  # the minute through the forecourt
    for row in checked.itertuples():
        assert row.mean_kph == pytest.approx(PAPER_SHARED_KPH[row.density_bin], abs=1.0), prof


def test_extracted_odometry_and_frames_match_the_truth(pipeline: Pipeline) -> None:
    folder = pipeline.data / pipeline.synth.bag.stem
    frames = pd.read_parquet(folder / "frames.parquet")
    truth = pd.read_parquet(pipeline.synth.truth_frames)
    assert len(frames) == pytest.approx(len(truth) / 2, abs=2)  # 10 Hz camera, 5 Hz detector
    t = truth.set_index("frame_index")["t"]
    assert np.allclose(frames["t"], t.loc[frames["frame_index"]].to_numpy(), atol=1e-3)
    odo = pd.read_parquet(folder / "odometry.parquet")
    speed = np.interp(truth["t"], odo["t"], odo["speed_kph"])
    assert np.abs(speed - truth["speed_kph"]).max() < 0.5
    peds = pd.read_parquet(folder / "pedestrians.parquet")
    assert len(peds) > 50 and (peds["range"] > 0).all()


def test_every_extracted_table_is_of_its_schema(pipeline: Pipeline, tmp_path: Path) -> None:
    """Each table csc extract wrote has exactly the schema's columns and types; a table of
    another type is one line naming the file and the column."""
    import pyarrow.parquet as pq

    from csc.tables import EXTRACTED, FRAMES, DataError, read_table, validate

    folder = pipeline.data / pipeline.synth.bag.stem
    rows = validate(folder)
    assert set(rows) == set(EXTRACTED) and min(rows.values()) > 0
    bad = tmp_path / "bad"
    bad.mkdir()
    frames = pq.read_table(folder / FRAMES)
    i = frames.schema.get_field_index("n_persons")
    pq.write_table(
        frames.set_column(i, "n_persons", frames["n_persons"].cast("string")), bad / FRAMES
    )
    message = f"{bad / FRAMES}: column n_persons is string, the frames table's schema says int32"
    with pytest.raises(DataError, match=re.escape(message)):
        read_table(bad / FRAMES, ("t", "n_persons"))


def test_with_the_detector_shared_space_speeds_fall_with_density(pipeline: Pipeline) -> None:
    from csc.profile.store import load_samples, profile_for

    samples = load_samples(pipeline.data, pipeline.segments, "A0")
    table = profile_for(samples, ["shared"], Config(), pipeline.data).table
    solid = table[table["n_samples"] >= 30].reset_index(drop=True)
    assert len(solid) >= 2, table
    assert solid["mean_kph"].iloc[0] > solid["mean_kph"].iloc[-1], table


def test_replay_context_tracks_the_driver_and_lower_k_is_more_conservative(
    pipeline: Pipeline, tmp_path: Path
) -> None:
    from csc.controller.replay import load_inputs, replay

    config = Config()
    inputs = load_inputs(pipeline.data, tmp_path / "no-profiles", pipeline.segments, config)
    tl = replay(inputs, config, [1, 3, 8]).timelines[pipeline.synth.bag.stem]
    shared = tl[(tl["road_type"] == "shared") & (tl["scale"] == 3.0)]
    mad = (shared["context_kph"] - shared["driver_kph"]).abs().mean()
    print(f"mean |context - driver| on the shared stretch: {mad:.2f} km/h")
    assert mad < 6.0
    mean_final = tl.groupby("scale")["final_kph"].mean()
    assert mean_final[1.0] <= mean_final[3.0] <= mean_final[8.0]
    assert mean_final[1.0] < mean_final[8.0]


def test_tracks_follow_the_true_walkers_and_the_path_layer_holds_back_less(
    pipeline: Pipeline, tmp_path: Path
) -> None:
    """On the extracted drive: tracks older than 1 s have their true person's speed within
    0.3 m/s (median; true velocities from the synth's positions); the path-aware layer is
    slower than the driver by > 2 kph less often than the paper's at k = 1 and lets the car
    cover more of the driver's distance; against the truth, neither it nor the paper's
    needs a deceleration above 3.35 m/s² to avoid anyone."""
    from scipy.spatial import cKDTree

    from csc.controller.replay import load_inputs, replay
    from csc.controller.safety import DRAC_SERIOUS_MPS2, safety_of, truth_tracks
    from csc.controller.timeline import track_of

    config = Config()
    inputs = load_inputs(pipeline.data, tmp_path / "no-profiles", pipeline.segments, config)
    (drive,) = inputs.drives
    track = track_of(drive, pipeline.segments, config, inputs.camera)
    truth = truth_tracks(pd.read_parquet(pipeline.synth.truth_scans), drive.odometry)
    tracks = track.tracks[track.tracks["age_s"] > 1.0]
    assert len(tracks) > 100
    tree = cKDTree(np.column_stack([truth["x"], truth["y"], truth["t"] * 1e3]))
    dist, idx = tree.query(
        np.column_stack([tracks["x"], tracks["y"], tracks["t"] * 1e3]), distance_upper_bound=1.0
    )
    ok = np.isfinite(dist)
    assert ok.mean() > 0.8
    error = np.abs(tracks["speed_mps"].to_numpy()[ok] - truth["speed_mps"].to_numpy()[idx[ok]])
    assert np.median(error) < 0.3

    result = replay(inputs, config, [1.0])
    layers = result.layers[result.layers["road_type"] == "all"].set_index("layer")
    assert layers.loc["path", "share_slower_2kph"] < layers.loc["paper", "share_slower_2kph"]
    assert layers.loc["path", "progress_ratio"] > layers.loc["paper", "progress_ratio"]
    tl = result.timelines[drive.name]
    for layer in ("paper", "path"):
        drac = safety_of(tl[f"{layer}_final_kph"].to_numpy(), track, truth, config).drac_mps2
        assert drac.max() <= DRAC_SERIOUS_MPS2


def test_figures_from_the_drive(pipeline: Pipeline, tmp_path: Path) -> None:
    from csc.figures.build import build_figures
    from csc.workspace import Workspace

    ws = Workspace(pipeline.data, tmp_path / "p", tmp_path / "r", tmp_path / "f", tmp_path / "t")
    notes: list[str] = []
    written = build_figures(ws, pipeline.segments, Config(), scales=[2, 5], say=notes.append)
    names = {p.name for p in written}
    assert {
        "profile_shared.png", "lookup_table.md", "lookup_table.tex", "sanity.png",
        "timeline_shared.png", "histogram.png", "binding.png", "overlay.png",
    } <= names  # fmt: skip
    assert any("no regular profile" in n for n in notes)  # the drive stays in shared space
    assert all(p.stat().st_size > 50 for p in written)
    assert r"\begin{tabular}" in (ws.figures / "lookup_table.tex").read_text()


def test_the_notebook_runs_on_the_drive(
    pipeline: Pipeline, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """notebooks/tour.py (jupytext) executed on this drive, so it cannot rot."""
    import jupytext
    from nbclient import NotebookClient

    from csc.figures.build import build_figures
    from csc.workspace import Workspace

    demo = tmp_path / "demo"
    demo.mkdir()
    (demo / "data").symlink_to(pipeline.data, target_is_directory=True)
    build_figures(Workspace.at(demo), pipeline.segments, Config(), scales=[1, 5])
    notebook = jupytext.read(Path(__file__).resolve().parents[1] / "notebooks" / "tour.py")
    client = NotebookClient(
        notebook,
        timeout=180,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    monkeypatch.setenv("CSC_DEMO", str(demo))
    client.execute()
    outputs = [o for cell in notebook.cells for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("extracted drives" in str(o.get("text", "")) for o in outputs)

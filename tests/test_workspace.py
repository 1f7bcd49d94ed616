"""csc.workspace: the folders of a run, the segments file's one policy, the typed manifest."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from csc.errors import CscError
from csc.workspace import (
    MANIFEST_VERSION,
    Manifest,
    ManifestError,
    ThreadsUsed,
    Workspace,
    is_current,
    read,
    sealed_mtime,
    write,
)


def _manifest(**changes: object) -> Manifest:
    fields: dict[str, object] = {
        "csc_version": "0.1.0",
        "inputs": ({"file": "a.bag", "size": 3, "mtime_ns": 1, "sha256_first_last_mib": "ab"},),
        "config": {"topics": {"cameras": ["/gmsl/A0"]}, "detector": {"camera_hz": 5.0}},
        "detector": {"name": "none", "files": []},
        "drive": "a",
        "layout": "usyd",
        "path": "/bags/a.bag",
        "input_paths": ("/bags/a.bag",),
        "start_s": 10.0,
        "end_s": 40.5,
        "duration_s": 30.5,
        "counts": {"frames": 150, "persons": 3, "scans": 300},
        "skipped": {},
        "notes": ("a note",),
        "messages": {"/tf_static": 1},
        "tables": {"odometry.parquet": 10},
        "recovered": {"videos": {"A0": {"frames_missing": 4, "missing_from_s": 2.5}}},
        "timings": {"total_s": 1.5},
        "threads": ThreadsUsed(2, "2 cores"),
        "slurm_job": None,
        "extracted_at": "2026-12-18T18:04:04+0000",
    }
    return Manifest(**{**fields, **changes})  # type: ignore[arg-type]


def test_the_layout_of_a_run_and_of_a_data_folder() -> None:
    ws = Workspace.at(Path("results"))
    assert (ws.data, ws.profiles, ws.replay, ws.figures, ws.tune) == tuple(
        Path("results") / name for name in ("data", "profiles", "replay", "figures", "tune")
    )
    assert Workspace.of_data(Path("results/data")) == ws
    plain = Workspace.of_data(Path("data"))  # the commands' default: folders in the cwd
    assert (plain.profiles, plain.replay, plain.tune) == (
        Path("profiles"),
        Path("replay"),
        Path("tune"),
    )
    given = Workspace.of_data(Path("data"), profiles=Path("p"), figures=Path("f"))
    assert (given.profiles, given.figures, given.replay) == (Path("p"), Path("f"), Path("replay"))
    assert Workspace.of_drive(Path("results/data/d1")) == ws
    assert ws.segments_file == Path("results/data/segments.geojson")


def test_the_manifest_round_trips_with_its_version_first(tmp_path: Path) -> None:
    manifest = _manifest()
    write(tmp_path, manifest)
    data = json.loads((tmp_path / "manifest.json").read_text())
    assert next(iter(data)) == "version" and data["version"] == MANIFEST_VERSION == 1
    assert data["threads"] == {"per_drive": 2, "source": "2 cores"}
    assert read(tmp_path) == manifest
    gap = manifest.video_gap("A0")
    assert gap is not None and (gap.frames_missing, gap.missing_from_s) == (4, 2.5)
    assert manifest.video_gap("B1") is None
    assert sealed_mtime(tmp_path) == (tmp_path / "manifest.json").stat().st_mtime
    assert read(tmp_path / "none") is None and sealed_mtime(tmp_path / "none") is None


def test_a_manifest_without_a_version_is_read_as_version_0(tmp_path: Path) -> None:
    data = _manifest().to_json()
    del data["version"]
    for later in ("recovered", "threads", "slurm_job"):  # older csc did not write them
        del data[later]
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    manifest = read(tmp_path)
    assert manifest is not None and manifest.version == 0
    assert manifest.threads is None and manifest.recovered is None and manifest.slurm_job is None
    assert manifest.key() == {k: data[k] for k in ("csc_version", "inputs", "config", "detector")}


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{"version": 2}', "manifest version 2"),
        ("{not json", "not valid JSON"),
        ("[1, 2]", "not a JSON object"),
        ("{}", "'csc_version' missing"),
    ],
)
def test_a_newer_or_broken_manifest_is_refused_in_one_line(
    tmp_path: Path, text: str, needle: str
) -> None:
    (tmp_path / "manifest.json").write_text(text)
    with pytest.raises(ManifestError) as err:
        read(tmp_path)
    message = str(err.value)
    assert "\n" not in message and needle in message, message
    assert message.startswith(str(tmp_path / "manifest.json")) and "csc extract --force" in message
    assert is_current(tmp_path, _manifest().key()) is None  # extraction redoes the drive


def test_a_malformed_field_is_named(tmp_path: Path) -> None:
    data = {**_manifest().to_json(), "start_s": "soon"}
    (tmp_path / "manifest.json").write_text(json.dumps(data))
    with pytest.raises(ManifestError, match="'start_s' malformed"):
        read(tmp_path)


def test_the_segments_file_has_one_policy(tmp_path: Path) -> None:
    ws = Workspace.of_data(tmp_path / "data")
    (tmp_path / "data").mkdir()
    found = ws.segments(None, required=False)  # the default missing: a note
    assert found.path is None and found.load() is None
    assert found.note == f"no {ws.segments_file}: road type unknown (give --segments FILE)"
    with pytest.raises(CscError, match="no segments file: give --segments FILE"):
        ws.segments(None, required=True)
    with pytest.raises(CscError, match="segments file not found"):  # given and missing
        ws.segments(tmp_path / "nowhere.geojson", required=False).load()
    ws.segments_file.write_text('{"type": "FeatureCollection", "features": []}')
    assert ws.segments(None, required=True).path == ws.segments_file

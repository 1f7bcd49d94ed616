"""First runs as a new user types them: each in a subprocess, with no extra flags, ending in
success or in the exact one-line error with its advice.

1. A drive extracted with `--config csc.toml` (another camera namespace) is profiled
   without `--config`: the manifest says which camera is the front one.
2. `make figures` before `make demo`.
3. `csc synth`, `csc extract`, `csc replay` without a segments file: the error lists the
   one synth wrote beside the bag; `csc run` does the whole method with it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from csc.bags.records import CameraInfoRecord, ImageRecord
from tests.factory import sample_records, write_bag

ROOT = Path(__file__).resolve().parents[1]
CSC = [sys.executable, "-m", "csc"]


def csc(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """`csc ARGS` in CWD, as a user runs it (no CSC_CONFIG from the caller's environment)."""
    env = {k: v for k, v in os.environ.items() if k != "CSC_CONFIG"}
    return subprocess.run(
        [*CSC, *args], cwd=cwd, capture_output=True, text=True, env=env, timeout=600, check=False
    )


def zones(path: Path, road: str = "shared") -> Path:
    """A zone of ROAD around the factory drive's GPS track."""
    lon, lat, d = 151.19, -33.888, 0.01
    ring = [[lon - d, lat - d], [lon + d, lat - d], [lon + d, lat + d], [lon - d, lat + d]]
    feature = {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": [[*ring, ring[0]]]},
        "properties": {"road_type": road, "speed_limit_kph": 20, "name": "test zone"},
    }
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [feature]}))
    return path


@pytest.fixture(scope="module")
def front_cam_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A drive whose camera is /cam/front, extracted with `--config csc.toml` saying so."""
    root = tmp_path_factory.mktemp("frontcam")
    records = [
        dataclasses.replace(r, topic=r.topic.replace("/gmsl/A0/", "/cam/front/"), camera="front")
        if isinstance(r, ImageRecord | CameraInfoRecord)
        else r
        for r in sample_records(seconds=4.0)
    ]
    (root / "bags").mkdir()
    write_bag(root / "bags" / "2018-03-22-10-00-00_Dataset_year", records)
    (root / "csc.toml").write_text('[topics]\ncameras = ["/cam/front"]\n')
    done = csc("extract", "bags", "--out", "data", "--config", "csc.toml", cwd=root)
    assert done.returncode == 0, done.stderr
    zones(root / "zones.geojson")
    (root / "csc.toml").rename(root / "front.toml")  # the user's later commands: no --config
    return root


def test_a_drive_extracted_with_a_config_is_profiled_without_it(front_cam_data: Path) -> None:
    done = csc(
        "profile", "--data", "data", "--road", "shared", "--segments", "zones.geojson",
        cwd=front_cam_data,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "profile shared: 1 drive(s)" in done.stdout
    assert "note: front camera front, as the drives were extracted" in done.stderr


def test_a_config_that_disagrees_with_the_manifest_names_both(front_cam_data: Path) -> None:
    (front_cam_data / "a0.toml").write_text('[topics]\ncameras = ["/gmsl/A0"]\n')
    args = ["profile", "--data", "data", "--road", "shared", "--segments", "zones.geojson"]
    done = csc(*args, "--config", "a0.toml", cwd=front_cam_data)
    assert done.returncode == 1
    assert done.stderr == (
        "csc: error: 2018-03-22-10-00-00_Dataset_year: extracted with front camera front, but "
        "a0.toml (--config) sets front camera A0; pass --camera to choose the camera, or use "
        "the config the drive was extracted with, or re-extract it with this one\n"
    )
    done = csc(*args, "--camera", "A0", cwd=front_cam_data)
    assert done.returncode == 1
    assert done.stderr == (
        "csc: error: data: no frames of camera A0 in the 1 drive(s) found (cameras in their "
        "frames tables: 2018-03-22-10-00-00_Dataset_year: front); pass --camera NAME\n"
    )


def test_a_config_that_changes_any_extraction_setting_is_refused_later(
    front_cam_data: Path,
) -> None:
    """The tables were made with the drive's fusion settings, so a file that sets another
    would silently not apply: an error naming the key; a later stage's key is the file's."""
    (front_cam_data / "fusion.toml").write_text("[fusion]\nground_cell_m = 2.0\n")
    args = ["profile", "--data", "data", "--road", "shared", "--segments", "zones.geojson"]
    done = csc(*args, "--config", "fusion.toml", cwd=front_cam_data)
    assert done.returncode == 1
    assert done.stderr == (
        "csc: error: 2018-03-22-10-00-00_Dataset_year: extracted with fusion.ground_cell_m = "
        "1.0, but fusion.toml (--config) sets fusion.ground_cell_m = 2.0; use the config the "
        "drive was extracted with, or re-extract it with this one\n"
    )
    (front_cam_data / "sanity.toml").write_text("[sanity]\nz_limit = 3.0\n")
    done = csc(*args, "--config", "sanity.toml", cwd=front_cam_data)
    assert done.returncode == 0, done.stderr


def test_csc_toml_in_the_folder_is_the_config_and_sources_say_so(front_cam_data: Path) -> None:
    (front_cam_data / "csc.toml").write_text("[controller]\nscale = 5.0\n")
    try:
        done = csc("config", "dump", "--sources", cwd=front_cam_data)
    finally:
        (front_cam_data / "csc.toml").unlink()
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0] == "# config: csc.toml (./csc.toml)"
    assert any(
        line.startswith("scale = 5.0") and "# csc.toml (./csc.toml)" in line for line in lines
    )
    assert any(line.startswith("step_s = 0.1") and line.endswith("# default") for line in lines)


def test_arguments_are_checked_before_files(tmp_path: Path) -> None:
    done = csc("profile", "--road", "sharedd", cwd=tmp_path)
    assert done.returncode == 1
    assert done.stderr == (
        "csc: error: --road sharedd: unknown road type; use one of shared, semi-shared, regular\n"
    )


def test_make_figures_before_make_demo(tmp_path: Path) -> None:
    shutil.copyfile(ROOT / "Makefile", tmp_path / "Makefile")
    # as typed in a shell: not inside `make test`, whose MAKEFLAGS would add "Entering directory"
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    done = subprocess.run(
        ["make", "figures"], cwd=tmp_path, env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 2
    assert done.stdout == ""
    line = next(  # the line of the check in the Makefile
        k
        for k, text in enumerate((ROOT / "Makefile").read_text().splitlines(), start=1)
        if "no extracted drives in $(DATA)" in text
    )
    assert done.stderr == (
        f"Makefile:{line}: *** make figures: no extracted drives in demo/data: run make demo "
        "first, or pass DATA=<the folder of csc extract --out>.  Stop.\n"
    )


def test_a_synth_drive_replayed_as_written_then_run_whole(tmp_path: Path) -> None:
    for args in (("synth", "bags", "--minutes", "0.1"), ("extract", "bags", "--out", "data")):
        done = csc(*args, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    (segments,) = sorted((tmp_path / "bags").glob("*.segments.geojson"))
    done = csc("replay", "--data", "data", "-k", "3", cwd=tmp_path)
    assert done.returncode == 1
    assert done.stderr == (
        "csc: error: no segments file: give --segments FILE (GeoJSON road-type zones), or put "
        f"one at data/segments.geojson; beside the drives' bags: {segments}\n"
    )
    done = csc("run", "bags", "--segments", str(segments.relative_to(tmp_path)), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for folder in ("data", "profiles", "replay", "figures"):
        assert f"results/{folder}" in done.stdout
    assert (tmp_path / "results" / "figures" / "findings.md").is_file()
    assert "1/2 extract" in done.stderr and "2/2 figures" in done.stderr


@pytest.mark.parametrize(
    "command",
    [
        [],
        ["inspect"], ["extract"], ["synth"], ["profile"], ["replay"], ["figures"], ["run"],
        ["tune"], ["demo"], ["detect"], ["render"], ["export"], ["repair"], ["config", "dump"],
        ["config", "check"], ["models", "fetch"],
        ["models", "list"], ["segments", "show"],
    ],
)  # fmt: skip
def test_help_fits_in_40_lines(command: list[str], tmp_path: Path) -> None:
    done = csc(*command, "--help", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert len(done.stdout.splitlines()) <= 40, done.stdout

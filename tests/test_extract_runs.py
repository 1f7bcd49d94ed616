"""csc extract over several drives: skipping, failures, the CLI, Dask, and a SIGKILL."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from io import StringIO
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from csc.bags.records import CameraInfoRecord, ImageRecord, OdometryRecord, Record
from csc.cli import app
from csc.config import (
    EXTRACTION_SECTIONS,
    Config,
    ControllerConfig,
    DetectorConfig,
    ExtractConfig,
    SanityConfig,
    TrackingConfig,
    TuneConfig,
)
from csc.errors import CscError
from csc.extract import ExtractOptions, extract_drives, pipeline
from csc.extract.manifest import content_hash, drive_key
from csc.extract.progress import PlainView, print_summary
from csc.tables import MANIFEST, TABLES
from tests.factory import write_bag
from tests.test_extract import (
    FakeDetector,
    FakeFactory,
    assert_same_table,
    drive_records,
    write_topics_drive,
)

ROOT = Path(__file__).resolve().parents[1]
FAKE = ExtractOptions(detector=FakeFactory())


def drives(folder: Path, n: int, seconds: float = 1.0) -> list[Path]:
    return [
        write_topics_drive(folder / f"week{i}", seconds, stem=f"2018-03-0{i + 1}-10-00-00_drive")
        for i in range(n)
    ]


def snapshot(folder: Path) -> dict[str, tuple[int, int, str]]:
    """Every file under `folder`: size, mtime and content."""
    return {
        str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns, content_hash(p))
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def assert_same_outputs(a: Path, b: Path) -> None:
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        for table in TABLES:
            assert_same_table(pq.read_table(a / name / table), pq.read_table(b / name / table))


def test_rerun_skips_force_redoes_and_inputs_are_never_written(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    drives(bags, 2)
    before = snapshot(bags)
    out = tmp_path / "data"
    first = extract_drives([bags], out=out, config=Config(), options=FAKE)
    assert [r.status for r in first] == ["done", "done"]
    assert first[0].frames == 5 and first[0].scans == 10 and first[0].persons > 0
    manifest = json.loads((out / first[0].drive / MANIFEST).read_text())
    assert (
        manifest["inputs"][0]["size"] == (bags / "week0" / f"{first[0].drive}.bag").stat().st_size
    )
    assert manifest["counts"]["odometry"] == 50 and manifest["config"]["extract"]["detect"]
    assert set(manifest["timings"]) >= {"total_s", "read_s", "decode_s", "detect_s"}
    stamp = (out / first[0].drive / "odometry.parquet").stat().st_mtime_ns

    again = extract_drives([bags], out=out, config=Config(), options=FAKE)
    assert [r.status for r in again] == ["skipped", "skipped"]
    assert again[0].frames == first[0].frames
    assert (out / first[0].drive / "odometry.parquet").stat().st_mtime_ns == stamp

    later = Config(  # keys of the profile, the replay, tracking and tuning: no re-extraction
        sanity=SanityConfig(z_limit=3.0),
        controller=ControllerConfig(scale=5.0, curvature_min_speed_mps=1.0),
        tracking=TrackingConfig(gate_m=2.0),
        tune=TuneConfig(k_max=8.0),
    )
    assert [r.status for r in extract_drives([bags], out=out, config=later, options=FAKE)] == [
        "skipped",
        "skipped",
    ]

    other = Config(extract=ExtractConfig(gps_max_gap_s=1.0))
    assert [r.status for r in extract_drives([bags], out=out, config=other, options=FAKE)] == [
        "done",
        "done",
    ]
    forced = ExtractOptions(detector=FakeFactory(), force=True)
    assert (
        extract_drives([bags / "week1"], out=out, config=other, options=forced)[0].status == "done"
    )
    assert snapshot(bags) == before
    assert not list(out.rglob(".*.tmp"))


def _changed(value: Any, check: Any) -> Any:
    """Another value than VALUE of its type that CHECK (a config key's range check) takes."""
    if value is None:  # a [roads.*] key left unset
        candidates: list[Any] = [1.0]
    elif isinstance(value, bool):
        candidates = [not value]
    elif isinstance(value, int | float):
        candidates = [value + 1, value + 2, value * 2, value + 32, value / 2, 0.5]
    elif isinstance(value, str):
        named = check("\0") if check else None  # "must be one of a, b" names the choices
        choices = named.removeprefix("must be one of ").split(", ") if named else []
        candidates = [value + "x", "/x", *choices, ""]
    elif not value or isinstance(value[0], str):  # topics, classes, sbatch lines
        candidates = [[*value, "/x"]]
    else:  # three coordinates, density bins
        candidates = [[x + 1 for x in value], [*value, value[-1] + 3]]
    for candidate in candidates:
        same_type = value is None or type(candidate) is type(value)
        if candidate != value and same_type and (check is None or check(candidate) is None):
            return candidate
    raise AssertionError(f"no other value for {value!r}")  # pragma: no cover


def _one_key_changed() -> list[Any]:
    """Every config key (`section.key`, `roads.shared.scale`) and a Config with only it changed."""
    out = []
    for section in dataclasses.fields(Config):
        obj = getattr(Config(), section.name)
        tables = [(section.name, obj, None)]
        if section.name == "roads":
            tables = [
                (f"roads.{f.metadata.get('toml', f.name)}", getattr(obj, f.name), f.name)
                for f in dataclasses.fields(obj)
            ]
        for name, table, inner in tables:
            for f in dataclasses.fields(table):
                new = _changed(getattr(table, f.name), f.metadata.get("check"))
                changed = dataclasses.replace(table, **{f.name: new})
                if inner is not None:
                    changed = dataclasses.replace(obj, **{inner: changed})
                config = dataclasses.replace(Config(), **{section.name: changed})
                out.append(pytest.param(section.name, config, id=f"{name}.{f.name}"))
    return out


@pytest.mark.parametrize(("section", "config"), _one_key_changed())
def test_only_the_extractions_keys_change_a_drives_key(
    tmp_path: Path, section: str, config: Config
) -> None:
    bag = tmp_path / "drive.bag"
    bag.write_bytes(b"a bag")
    before = drive_key(bag, Config(), detector="fake")
    after = drive_key(bag, config, detector="fake")
    if section in EXTRACTION_SECTIONS:
        assert after != before  # every key of [topics] ... [fusion] re-extracts
    else:  # [sanity], [profile], [controller], [tracking], [path], [roads.*], [tune], [cluster]
        assert after == before


def test_a_failing_drive_does_not_stop_the_others(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    good = drives(bags, 1)[0]
    truncated = bags / "broken" / "2018-04-01-10-00-00_truncated.bag"
    truncated.parent.mkdir()
    data = good.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    no_odometry: list[Record] = [r for r in drive_records(1.0) if not isinstance(r, OdometryRecord)]
    write_bag(bags / "broken" / "2018-04-02-10-00-00_no_odometry", no_odometry)
    view = PlainView(StringIO())
    results = extract_drives(
        [bags], out=tmp_path / "data", config=Config(), options=FAKE, view=view
    )
    by_name = {r.drive: r for r in results}
    assert by_name[good.stem].status == "done"
    assert by_name["2018-04-01-10-00-00_truncated"].status == "failed"
    assert "truncated.bag" in by_name["2018-04-01-10-00-00_truncated"].error
    assert "/zio/odometry/rear" in by_name["2018-04-02-10-00-00_no_odometry"].error
    summary = StringIO()
    print_summary(results, summary)
    text = summary.getvalue()
    assert "3 drives (2 failed)" in text
    assert "failed: 2018-04-02-10-00-00_no_odometry: " in text


@dataclass(frozen=True)
class SlowFactory:
    """Loads the fake detector after a pause, noting when the pass read its first record."""

    pause_s: float = 0.5

    def __call__(self, config: DetectorConfig) -> FakeDetector:
        time.sleep(self.pause_s)
        LOADS.append(time.perf_counter())
        return FakeDetector()


@dataclass(frozen=True)
class BrokenFactory:
    def __call__(self, config: DetectorConfig) -> FakeDetector:
        raise CscError("model.weights: cannot load; run make assets")


LOADS: list[float] = []


def test_the_pass_starts_while_the_detector_loads_and_gives_the_same_tables(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    bag = drives(tmp_path / "bags", 1, seconds=2.0)[0]
    read_at: list[float] = []
    read = pipeline._Pass.read

    def noted(self: pipeline._Pass) -> None:
        read_at.append(time.perf_counter())
        read(self)

    monkeypatch.setattr(pipeline._Pass, "read", noted)
    slow = ExtractOptions(detector=SlowFactory())
    [result] = extract_drives([bag], out=tmp_path / "slow", config=Config(), options=slow)
    [fast] = extract_drives([bag], out=tmp_path / "fast", config=Config(), options=FAKE)
    assert result.status == fast.status == "done"
    assert read_at[0] < LOADS[-1]  # the reader began before the detector was loaded
    assert_same_outputs(tmp_path / "slow", tmp_path / "fast")


def test_a_detector_that_cannot_load_fails_the_drive_with_its_error(tmp_path: Path) -> None:
    bag = drives(tmp_path / "bags", 1)[0]
    no_camera = write_bag(
        tmp_path / "bags" / "2018-04-03-10-00-00_no_camera",
        [r for r in drive_records(1.0) if not isinstance(r, ImageRecord | CameraInfoRecord)],
    )
    broken = ExtractOptions(detector=BrokenFactory())
    results = extract_drives(
        [bag, no_camera], out=tmp_path / "data", config=Config(), options=broken
    )
    assert [r.status for r in results] == ["failed", "failed"]  # frames or none
    assert all(r.error == "model.weights: cannot load; run make assets" for r in results)


def test_cli_exit_status_summary_and_plain_progress(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    drives(bags, 2)
    (bags / "week0" / "empty.bag").write_bytes(b"")
    out = tmp_path / "data"
    result = CliRunner().invoke(app, ["extract", str(bags), "--out", str(out), "--no-detect"])
    assert result.exit_code == 1, result.output
    assert "extract: 3 drives" in result.output
    assert "failed: empty: " in result.output and "empty.bag" in result.output
    assert "Traceback" not in result.output
    frames = pq.read_table(out / "2018-03-01-10-00-00_drive" / "frames.parquet")
    assert frames.num_rows == 5 and frames["n_persons"].null_count == 5
    bad = CliRunner().invoke(app, ["extract", str(bags), "--camera-hz", "-1"])
    assert bad.exit_code == 1 and "camera_hz" in bad.output


def test_dask_cluster_gives_the_tables_of_a_local_run(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    bags = tmp_path / "bags"
    drives(bags, 2)
    local = extract_drives([bags], out=tmp_path / "local", config=Config(), options=FAKE)
    with (
        distributed.LocalCluster(
            processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None
        ) as cluster,
    ):
        view = PlainView(StringIO())
        remote = extract_drives(
            [bags],
            out=tmp_path / "dask",
            config=Config(),
            options=FAKE,
            scheduler=cluster.scheduler_address,
            view=view,
        )
    assert [r.status for r in remote] == ["done", "done"]
    assert [r.persons for r in remote] == [r.persons for r in local]
    assert_same_outputs(tmp_path / "local", tmp_path / "dask")
    assert "started" in view.stream.getvalue()  # type: ignore[attr-defined]


def test_sigkill_partway_then_rerun_gives_the_uninterrupted_tables(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    names = [p.stem for p in drives(bags, 3, seconds=6.0)]
    reference = tmp_path / "reference"
    CliRunner().invoke(app, ["extract", str(bags), "--out", str(reference), "--no-detect"])
    out = tmp_path / "data"
    cmd = [sys.executable, "-m", "csc", "extract", str(bags), "--out", str(out), "--no-detect"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not (out / names[0] / MANIFEST).exists() and time.monotonic() < deadline:
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / names[2] / MANIFEST).exists(), "the run finished before it was killed"
    rerun = CliRunner().invoke(
        app, ["extract", str(bags), "--out", str(out), "--no-detect", "--workers", "2"]
    )
    assert rerun.exit_code == 0, rerun.output
    assert f"{names[0]}: skipped" in rerun.output
    assert_same_outputs(reference, out)
    shutil.rmtree(bags)

"""Reliability under faults: fuzzed drives, SIGKILLed and concurrent runs, full disks, bad paths.

The fuzzed drives come from tests/fuzz.py (`python -m tests.fuzz --cases 600` runs the long
suite and prints the reliability figure); here a fast subset runs, one test per case.
"""

from __future__ import annotations

import fcntl
import json
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from csc.cli import app
from csc.config import Config, ExtractConfig
from csc.errors import CscError
from csc.extract import extract_drives
from csc.extract.runner import LOCK
from csc.tables import INCOMPLETE, MANIFEST, TABLES, DataError, extracted_drives
from tests import fuzz
from tests.test_controller import _drive_tables
from tests.test_extract import write_topics_drive
from tests.test_extract_runs import assert_same_outputs, snapshot
from tests.test_profile import SHARED_EVERYWHERE, _write_drive

ROOT = Path(__file__).resolve().parents[1]
FAST_CASES = 60
NO_DETECT = Config(extract=ExtractConfig(detect=False))


# -- fuzzed drives (the fast subset of `python -m tests.fuzz`) ---------------------------------
@pytest.mark.timeout(30)
@pytest.mark.parametrize("index", range(FAST_CASES), ids=lambda i: fuzz.case(i).name)
def test_fuzzed_drive_is_recovered_or_refused_cleanly(tmp_path: Path, index: int) -> None:
    verdict = fuzz.run_case(fuzz.case(index), tmp_path / "case")
    assert verdict.outcome in ("recovered", "refused"), verdict.detail


def test_the_fast_subset_covers_every_family_and_layout() -> None:
    chosen = fuzz.cases(FAST_CASES)
    assert {c.family for c in chosen} == set(fuzz.FAMILIES)
    assert {c.storage for c in chosen} == set(fuzz.STORAGES)
    assert any(c.detect for c in chosen) and not all(c.detect for c in chosen)


def test_the_fuzz_runner_reports_a_hang_and_goes_on(tmp_path: Path) -> None:
    """The watchdog: a case past its limit is a hang, and the next case still runs."""
    pool = fuzz.Pool(None)
    try:
        hung = pool.run(fuzz.case(0), 0, timeout_s=0.01)  # no worker starts that fast
        assert hung.outcome == "hang"
        assert pool.run(fuzz.case(1), 0, timeout_s=60).outcome in ("recovered", "refused")
    finally:
        pool.stop()


# -- interrupted runs ----------------------------------------------------------------------------
def _csc(*args: str) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [sys.executable, "-m", "csc", *args],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _leftovers(folder: Path) -> list[Path]:
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp") or p.name == INCOMPLETE]


def _kill_after(args: list[str], delay_s: float) -> None:
    proc = _csc(*args)
    time.sleep(delay_s)
    proc.send_signal(signal.SIGKILL)
    proc.wait()


@pytest.mark.timeout(120)
def test_extract_killed_at_random_points_then_rerun(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    for i in range(3):
        write_topics_drive(bags / f"w{i}", 3.0, stem=f"2018-03-0{i + 1}-10-00-00_drive")
    reference = tmp_path / "reference"
    extract_drives([bags], out=reference, config=NO_DETECT)
    out = tmp_path / "data"
    args = ["extract", str(bags), "--out", str(out), "--no-detect", "--force"]
    rng = random.Random(7)
    for _ in range(3):
        _kill_after(args, rng.uniform(1.0, 4.0))
    rerun = CliRunner().invoke(app, ["extract", str(bags), "--out", str(out), "--no-detect"])
    assert rerun.exit_code == 0, rerun.output
    assert_same_outputs(reference, out)
    assert not _leftovers(out)


@pytest.mark.timeout(120)
def test_profile_and_replay_killed_at_random_points_then_rerun(tmp_path: Path) -> None:
    data = tmp_path / "data"
    for name in ("w1", "w2"):
        counts = np.arange(300) % 12
        _write_drive(data, name, counts, 14.0 - 0.5 * counts)
    _drive_tables(tmp_path / "replay-data" / "d1")
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(SHARED_EVERYWHERE))
    rng = random.Random(3)
    for command in ("profile", "replay"):
        if command == "profile":
            base = [command, "--road", "shared", "--data", str(data)]
        else:
            base = [command, "-k", "3", "-k", "5", "--data", str(tmp_path / "replay-data")]
            base += ["--profiles", str(tmp_path / "no-profiles")]
        base += ["--segments", str(zones)]
        ref = tmp_path / f"reference-{command}"
        first = CliRunner().invoke(app, [*base, "--out", str(ref)])
        assert first.exit_code == 0, first.output
        out = tmp_path / command
        for _ in range(2):
            _kill_after([*base, "--out", str(out)], rng.uniform(1.5, 4.0))
        done = CliRunner().invoke(app, [*base, "--out", str(out)])
        assert done.exit_code == 0, done.output
        assert _files(out) == _files(ref), command
        assert not _leftovers(out)


def test_stale_temporary_files_of_a_dead_process_are_removed(tmp_path: Path) -> None:
    from csc.atomic import write_text

    code = "import os; print(os.getpid())"
    dead = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    stale = tmp_path / f".notes.txt.{int(dead.stdout)}.tmp"
    stale.write_text("half")
    alive = tmp_path / f".notes.txt.{os.getppid()}.tmp"  # a live writer's file is kept
    alive.write_text("writing")
    write_text(tmp_path / "notes.txt", "done")
    assert (tmp_path / "notes.txt").read_text() == "done"
    assert not stale.exists() and alive.exists()


def test_an_interrupted_table_write_is_refused_by_profile(tmp_path: Path) -> None:
    data = tmp_path / "data"
    _write_drive(data, "w1", np.array([1, 2, 3]), np.array([10.0, 11.0, 12.0]))
    (data / "w1" / INCOMPLETE).write_bytes(b"")
    with pytest.raises(DataError, match=r"w1: its extraction was interrupted.*csc extract"):
        extracted_drives(data)


# -- concurrent runs -----------------------------------------------------------------------------
@pytest.mark.timeout(120)
def test_two_extracts_on_one_output_folder_take_turns(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    for i in range(2):
        write_topics_drive(bags / f"w{i}", 2.0, stem=f"2018-03-0{i + 1}-10-00-00_drive")
    reference = tmp_path / "reference"
    extract_drives([bags], out=reference, config=NO_DETECT)
    out = tmp_path / "data"
    args = ["extract", str(bags), "--out", str(out), "--no-detect"]
    procs = [_csc(*args), _csc(*args)]
    errors = [p.communicate(timeout=100)[1].decode() for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    assert_same_outputs(reference, out)
    assert not _leftovers(out)


@pytest.mark.timeout(60)
def test_a_held_drive_lock_makes_extract_wait(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", 1.0)
    folder = tmp_path / "data" / bag.stem
    folder.mkdir(parents=True)
    fd = os.open(folder / LOCK, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX)
    proc = _csc("extract", str(bag), "--out", str(tmp_path / "data"), "--no-detect")
    try:
        time.sleep(4.0)
        assert proc.poll() is None and not (folder / MANIFEST).exists()
    finally:
        os.close(fd)
    _, err = proc.communicate(timeout=50)
    assert proc.returncode == 0, err
    assert "another csc extract is writing this drive" in err.decode()
    assert (folder / MANIFEST).is_file()


# -- full disks, unwritable and overlapping paths ------------------------------------------------
_LIMITED = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes past the limit fail with EFBIG
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
from csc.cli import main
sys.argv = ["csc", *sys.argv[1:]]
main()
"""


def _limited(limit: int, *args: str) -> subprocess.CompletedProcess[str]:
    code = _LIMITED.format(limit=limit)
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.mark.timeout(180)
def test_a_full_disk_fails_clearly_and_keeps_the_previous_tables(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", 2.0)
    inputs = snapshot(tmp_path / "bags")
    out = tmp_path / "data"
    extract_drives([bag], out=out, config=NO_DETECT)
    before = _files(out / bag.stem)
    sizes = sorted((out / bag.stem / t).stat().st_size for t in TABLES)
    for limit in (sizes[0] // 2, sizes[-1] - 1):  # the first table fails, or a later one
        done = _limited(limit, "extract", str(bag), "--out", str(out), "--no-detect", "--force")
        assert done.returncode == 1, done.stderr
        assert "Traceback" not in done.stderr + done.stdout
        assert "cannot write (" in done.stderr and "File too large" in done.stderr
        assert _files(out / bag.stem) == before  # every old table still there, unchanged
        assert not _leftovers(out)
    data = tmp_path / "pdata"
    _write_drive(data, "w1", np.arange(300) % 12, np.full(300, 10.0))
    zones = tmp_path / "zones.geojson"
    zones.write_text(json.dumps(SHARED_EVERYWHERE))
    done = _limited(
        4000,
        "profile",
        "-r",
        "shared",
        "-d",
        str(data),
        "-s",
        str(zones),
        "-o",
        str(tmp_path / "p"),
    )
    assert done.returncode == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.startswith("csc: error: ") and "cannot write" in done.stderr
    assert not _leftovers(tmp_path / "p")
    assert snapshot(tmp_path / "bags") == inputs


def test_output_inside_the_input_is_refused_and_nothing_is_written(tmp_path: Path) -> None:
    bags = tmp_path / "bags"
    write_topics_drive(bags / "w0", 0.4)
    before = snapshot(bags)
    for out in (bags / "data", bags, bags / "w0"):
        with pytest.raises(CscError, match=r"output folder is inside the input folder"):
            extract_drives([bags], out=out, config=NO_DETECT)
    assert snapshot(bags) == before
    ros2 = fuzz.topics_drive(tmp_path / "ros2", "mcap").bag
    with pytest.raises(CscError, match="would be its input"):
        extract_drives([ros2], out=ros2.parent, config=NO_DETECT)
    result = CliRunner().invoke(app, ["extract", str(bags), "--out", str(bags / "x")])
    assert result.exit_code == 1 and "csc: error: " in result.output
    assert "Traceback" not in result.output


def test_unwritable_output_is_one_line(tmp_path: Path) -> None:
    bag = write_topics_drive(tmp_path / "bags", 0.4)
    blocker = tmp_path / "file"
    blocker.write_text("a file where the output folder should be")
    result = CliRunner().invoke(app, ["extract", str(bag), "--out", str(blocker), "--no-detect"])
    assert result.exit_code == 1
    assert "cannot write the output folder" in result.output and str(blocker) in result.output
    assert "Traceback" not in result.output


# -- hostile configs -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("toml", "message"),
    [
        ("[controller]\ndecel_mps2 = -1.0\n", r"\[controller\] decel_mps2 = -1.0 must be > 0"),
        ("[controller]\nscale = 0\n", r"\[controller\] scale = 0.0 must be > 0"),
        ("[controller]\nscale = -3\n", r"scale = -3.0 must be > 0"),
        ("[controller]\nscale = nan\n", r"scale = NaN must be a finite number"),
        ("[detector]\ncamera_hz = inf\n", r"camera_hz = Infinity must be a finite number"),
        ("[profile]\ndensity_bins = []\n", r"density_bins = \[\] must hold at least one"),
        ("[profile]\ndensity_bins = [0, 3, 3]\n", r"must be strictly increasing"),
        ("[profile]\nspeed_bin_kph = 0\n", r"speed_bin_kph = 0.0 must be > 0"),
        ("[controller]\nmethod = 'fast'\n", r"method = \"fast\" must be one of braking, ttc"),
        ("[controller]\nscale = '3'\n", r"\[controller\] scale: expected a number"),
        ("[controller]\nscael = 3\n", r"unknown key \[controller\] scael"),
        ("[controler]\nscale = 3\n", r"unknown section \[controler\]"),
        ("controller = 3\n", r"\[controller\] must be a table"),
        ("[topics]\ncameras = '/gmsl/A0'\n", r"\[topics\] cameras: expected a list"),
        ("[extract]\ndetect = 1\n", r"\[extract\] detect: expected true or false"),
        ("[controller\n", r"not valid TOML"),
    ],
)
def test_hostile_config_is_one_line_naming_file_and_key(
    tmp_path: Path, toml: str, message: str
) -> None:
    path = tmp_path / "csc.toml"
    path.write_text(toml)
    bag = write_topics_drive(tmp_path / "bags", 0.2)
    extract = ["extract", str(bag), "-c", str(path), "--out", str(tmp_path / "o")]
    for args in (["config", "check", str(path)], extract):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 1, result.output
        line = result.stderr.strip()
        assert line.startswith(f"csc: error: {path}") and "\n" not in line
        assert re.search(message, line), line
    assert not (tmp_path / "o").exists()  # nothing written


def test_config_with_binary_garbage_is_one_line(tmp_path: Path) -> None:
    path = tmp_path / "csc.toml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    result = CliRunner().invoke(app, ["config", "check", str(path)])
    assert result.exit_code == 1 and result.stderr.startswith(f"csc: error: {path}")

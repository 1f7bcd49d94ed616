"""`csc extract --cluster slurm` on a real one-node SLURM of this machine
(bench.local_slurm: munge, slurmctld, slurmd): the tables equal a local extraction's, a
job cancelled mid-drive is survived, a job that never starts is one line, a bag the node
cannot see is one line.

Without Debian's slurm-wlm and munge, or without root, the SLURM tests skip saying why
(`.ci/run` installs them where apt works); the parsing and the runner's health check are
tested everywhere.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import Future
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from bench.local_slurm import SHORT_PARTITION, LocalSlurm
from csc.config import ClusterConfig, Config
from csc.extract.report import FAILED, DriveResult
from csc.extract.runner import DriveTask, ExtractOptions, _Channel, _collect, run_drive
from csc.extract.slurm import JobState, cancel_left, job_states, parse_squeue, slurm_cluster
from csc.extract.threads import _slurm_budget
from csc.synth import SynthParams, synthesize
from csc.tables import INCOMPLETE, MANIFEST, PEDESTRIANS, validate
from csc.workspace import read

ROOT = Path(__file__).resolve().parents[1]


def test_squeue_lines_give_each_job_its_state_and_reason() -> None:
    states = parse_squeue("12|PENDING|Resources\n13|TIMEOUT|TimeLimit\n")
    assert states["12"] == JobState("12", "PENDING", "Resources") and not states["12"].ended
    assert states["13"].ended
    assert states["12"].describe() == (
        "slurm job 12 PENDING (Resources: no node of the partition has the job's CPUs and "
        "memory free)"
    )
    assert JobState("7", "CANCELLED", "None").describe() == "slurm job 7 CANCELLED"


def test_a_slurm_worker_gets_its_jobs_cpus_over_its_threads(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Whatever else runs on the node: the job's CPUs (SLURM_CPUS_ON_NODE, capped by the
    CPUs the job is bound to) over the worker's threads."""
    bound = len(os.sched_getaffinity(0))
    monkeypatch.setenv("SLURM_CPUS_ON_NODE", "1")
    assert _slurm_budget("41", 1).describe() == (
        "1 thread per drive (slurm job 41: 1 CPU, 1 worker thread)"
    )
    monkeypatch.setenv("SLURM_CPUS_ON_NODE", "64")
    budget = _slurm_budget("42", 2)
    assert budget.threads == max(1, bound // 2)
    assert budget.source == f"slurm job 42: {bound} CPU{'s' if bound > 1 else ''}, 2 worker threads"


def test_when_no_drive_can_finish_the_drives_left_fail_with_the_reason(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The runner asks the channel's health while drives are pending; once it answers
    (every SLURM job has ended) the pending drives fail with that line, nothing hangs."""
    monkeypatch.setattr("csc.extract.runner.HEALTH_EVERY_S", 0.0)
    finished: Future[DriveResult] = Future()
    finished.set_result(DriveResult("a", "a.bag", "done"))
    never: Future[DriveResult] = Future()
    tasks = {
        finished: DriveTask(tmp_path / "a.bag", tmp_path / "a", Config(), ExtractOptions()),
        never: DriveTask(tmp_path / "b.bag", tmp_path / "b", Config(), ExtractOptions()),
    }
    answers = iter([None, "every SLURM job has ended (slurm job 9 TIMEOUT)"])
    channel = _Channel(sink=None, drain=list, health=lambda: next(answers))  # type: ignore[arg-type]
    start = time.monotonic()
    got = {task.path.name: result for task, result in _collect(tasks, channel)}
    assert got["a.bag"].status == "done"
    assert got["b.bag"].status == FAILED
    assert got["b.bag"].error == "every SLURM job has ended (slurm job 9 TIMEOUT)"
    assert time.monotonic() - start < 10


def test_cluster_slurm_with_workers_or_a_scheduler_is_one_line(tmp_path: Path) -> None:
    for extra in (["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:8786"]):
        ran = csc(None, "extract", str(tmp_path), "--cluster", "slurm", *extra, timeout_s=60)
        assert ran.returncode == 1
        assert ran.stderr.strip() == (
            f"csc: error: --cluster slurm starts its own workers: leave out {extra[0]}"
        )
    ran = csc(None, "extract", str(tmp_path), "--cluster", "pbs", timeout_s=60)
    assert ran.returncode == 1
    assert ran.stderr.strip() == (
        'csc: error: --cluster: [cluster] kind = "pbs" must be one of "", slurm'
    )


# -- on a real SLURM -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def slurm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LocalSlurm]:
    reason = LocalSlurm.unavailable()
    if reason is not None:
        pytest.skip(f"no local SLURM: {reason}")
    cluster = LocalSlurm(tmp_path_factory.mktemp("slurm"))
    cluster.start()
    try:
        yield cluster
    finally:
        cluster.stop()


def _drives(root: Path, seconds: float) -> Path:
    """Two synthetic USyd drives of SECONDS with pedestrians in view, in two weeks."""
    for k in range(2):
        stem = f"2018-03-{22 + k:02d}-10-00-00_Dataset_year"
        synthesize(root / f"Week{k + 1}", minutes=seconds / 60, seed=3 + k,
                   params=SynthParams(stem=stem, start_m=180.0 + 40 * k))  # fmt: skip
    return root


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _drives(tmp_path_factory.mktemp("bags"), 3.0)


@pytest.fixture(scope="module")
def long_drives(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Long enough that a drive cancelled at its start cannot finish in the seconds SLURM
    gives the job's processes to end (KillWait, the nanny's own close). 10 s drives were
    not: with malloc keeping freed buffers (csc.extract.allocator) a job extracted one in
    2-3 s after its lock appeared, about KillWait=2, and the cancelled job could finish
    its drive."""
    return _drives(tmp_path_factory.mktemp("long"), 30.0)


def _config(folder: Path, **cluster: Any) -> Path:
    lines = ["[cluster]", "start_timeout_s = 90"]
    lines += [f"{key} = {value!r}".replace("'", '"') for key, value in cluster.items()]
    path = folder / "cluster.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def csc(slurm: LocalSlurm | None, *args: str, timeout_s: float = 600) -> Any:
    env = slurm.env if slurm is not None else dict(os.environ)
    return subprocess.run(
        [sys.executable, "-m", "csc", *args], capture_output=True, text=True, cwd=ROOT,
        env=env, timeout=timeout_s, check=False,
    )  # fmt: skip


def _jobs_of(folder: Path) -> str:
    data = read(folder)
    return str(None if data is None else data.slurm_job)


def test_the_slurm_path_gives_the_tables_of_a_local_extraction(
    slurm: LocalSlurm, drives: Path, tmp_path: Path
) -> None:
    config = _config(tmp_path, jobs=2, cores=1)
    ran = csc(slurm, "extract", str(drives), "--out", str(tmp_path / "slurm"), "--cluster",
              "slurm", "--config", str(config))  # fmt: skip
    assert ran.returncode == 0, ran.stderr
    local = csc(None, "extract", str(drives), "--out", str(tmp_path / "local"))
    assert local.returncode == 0, local.stderr
    assert "slurm: submitted job(s)" in ran.stderr and "first worker up" in ran.stderr
    names = sorted(p.parent.name for p in (tmp_path / "local").glob(f"*/{MANIFEST}"))
    assert len(names) == 2
    persons = 0
    for name in names:
        here, there = tmp_path / "slurm" / name, tmp_path / "local" / name
        tables = validate(there)
        assert validate(here) == tables
        for table in tables:
            pd.testing.assert_frame_equal(
                pd.read_parquet(here / table), pd.read_parquet(there / table), check_exact=True
            )
        persons += len(pd.read_parquet(here / PEDESTRIANS))
        job = _jobs_of(here)
        assert job.isdigit()
        assert f"threads: 1 thread per drive (slurm job {job}: 1 CPU, 1 worker thread)" in (
            ran.stdout
        )
        assert f"{name} in job {job}" in ran.stdout
    assert persons > 0  # the detector and the fusion ran
    assert _queued_after(slurm) == [], _squeue(slurm)  # the jobs are cancelled when the run ends


def _queued_after(slurm: LocalSlurm, *, but: str | None = None, wait_s: float = 30.0) -> list[str]:
    """The jobs (but BUT) SLURM still lists once none is left or WAIT_S have passed: a
    cancelled job stays listed (COMPLETING) while its processes end."""
    deadline = time.monotonic() + wait_s
    while [j for j in slurm.jobs() if j != but] and time.monotonic() < deadline:
        time.sleep(0.2)
    return [j for j in slurm.jobs() if j != but]


def _squeue(slurm: LocalSlurm) -> str:
    return slurm.run("squeue", "--states=all", "-o", "%i|%j|%T|%r", check=False).stdout


def test_a_job_left_queued_after_the_run_is_cancelled(
    slurm: LocalSlurm, monkeypatch: pytest.MonkeyPatch
) -> None:
    """cancel_left: what the cluster's close missed is scancelled; an ended job is left."""
    monkeypatch.setenv("SLURM_CONF", str(slurm.conf))
    done = slurm.run("sbatch", "--parsable", "-c", "1", "--mem", "100", "-o", "/dev/null",
                     "--wrap", "sleep 300")  # fmt: skip
    job = done.stdout.strip().split(";")[0]
    assert cancel_left([job]) == [job]
    assert _queued_after(slurm) == [], _squeue(slurm)
    assert job_states([job])[job].ended
    assert cancel_left([job]) == []


def _slurm_job_of(pid: str) -> str | None:
    """The SLURM job of process PID: in its environment from exec, or its parents' (a Dask
    nanny's worker gets the nanny's variables after it starts)."""
    while pid not in ("0", "1"):
        proc = Path("/proc") / pid
        try:
            env = (proc / "environ").read_bytes().split(b"\0")
            status = (proc / "status").read_text()
        except OSError:
            return None
        for item in env:
            if item.startswith(b"SLURM_JOB_ID="):
                return item.split(b"=", 1)[1].decode()
        pid = next(ln.split()[1] for ln in status.splitlines() if ln.startswith("PPid:"))
    return None


def _job_holding(lock: Path) -> str | None:
    """The SLURM job of the process that holds LOCK open (the drive it runs)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if any(fd.readlink() == lock for fd in (proc / "fd").iterdir()):
                return _slurm_job_of(proc.name)
        except OSError:
            continue
    return None


def _start(slurm: LocalSlurm, args: list[str]) -> subprocess.Popen[str]:
    """`csc ARGS` started against SLURM, its output piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "csc", *args], cwd=ROOT, env=slurm.env,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip


def _cancel_mid_drive(slurm: LocalSlurm, run: subprocess.Popen[str], folder: Path) -> str:
    lock = (folder / ".csc-extract.lock").resolve()
    deadline, job = time.monotonic() + 300, None
    while job is None and time.monotonic() < deadline and run.poll() is None:
        job = _job_holding(lock) if lock.exists() else None
        time.sleep(0.02)
    assert job is not None, "no job took the drive"
    assert not (folder / MANIFEST).exists(), "the drive finished before the cancel"
    slurm.run("scancel", job)
    return job


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to find the job")
def test_a_job_cancelled_mid_drive_has_its_drive_redone_by_the_other_job(
    slurm: LocalSlurm, long_drives: Path, tmp_path: Path
) -> None:
    out = tmp_path / "data"
    args = ["extract", str(long_drives), "--out", str(out), "--cluster", "slurm"]
    args += ["--config", str(_config(tmp_path, jobs=2, cores=1))]
    run = _start(slurm, args)
    first = out / "2018-03-22-10-00-00_Dataset_year"
    cancelled = _cancel_mid_drive(slurm, run, first)
    _stdout, stderr = run.communicate(timeout=600)
    assert run.returncode == 0, stderr
    for folder in out.iterdir():
        if not folder.is_dir():
            continue
        assert (folder / MANIFEST).is_file() and not (folder / INCOMPLETE).exists()
        assert not list(folder.glob(".*.tmp"))
        assert min(validate(folder).values()) >= 0
    assert _jobs_of(first) != cancelled  # redone elsewhere
    rerun = csc(slurm, *args)
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout.count(" skipped") == 2, rerun.stdout


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to find the job")
def test_when_the_only_job_is_cancelled_its_drive_fails_naming_the_job(
    slurm: LocalSlurm, long_drives: Path, tmp_path: Path
) -> None:
    out = tmp_path / "data"
    week = long_drives / "Week1"
    args = ["extract", str(week), "--out", str(out), "--cluster", "slurm"]
    args += ["--config", str(_config(tmp_path, jobs=1, cores=1))]
    run = _start(slurm, args)
    job = _cancel_mid_drive(slurm, run, out / "2018-03-22-10-00-00_Dataset_year")
    stdout, _ = run.communicate(timeout=120)
    assert run.returncode == 1
    assert f"every SLURM job has ended (slurm job {job} CANCELLED" in stdout
    assert "rerun to redo what is left" in stdout


@pytest.mark.parametrize(
    ("settings", "reason"),
    [
        ({"partition": SHORT_PARTITION, "walltime": "00:05:00"}, "Partition"),  # over MaxTime
        ({}, "Resources"),  # the node is busy with another job
    ],
    ids=["walltime-over-the-partition-limit", "no-free-node"],
)
def test_a_job_that_never_starts_is_one_line_after_a_bounded_wait(
    slurm: LocalSlurm, drives: Path, tmp_path: Path, settings: dict[str, str], reason: str
) -> None:
    blocker = None
    if reason == "Resources":
        done = slurm.run("sbatch", "--parsable", "-c", str(slurm.cpus), "--mem", "100",
                         "-o", "/dev/null", "--wrap", "sleep 300")  # fmt: skip
        blocker = done.stdout.strip().split(";")[0]
    try:
        config = _config(tmp_path, jobs=1, cores=1, **settings)
        text = config.read_text().replace("start_timeout_s = 90", "start_timeout_s = 8")
        config.write_text(text)
        start = time.monotonic()
        ran = csc(slurm, "extract", str(drives), "--out", str(tmp_path / "data"), "--cluster",
                  "slurm", "--config", str(config), timeout_s=120)  # fmt: skip
        seconds = time.monotonic() - start
    finally:
        if blocker:
            slurm.run("scancel", blocker)
    assert ran.returncode == 1
    lines = ran.stderr.strip().splitlines()
    assert lines[-1].startswith("csc: error: --cluster slurm: no worker started within 8 s")
    assert f"PENDING ({reason}" in lines[-1] and "Traceback" not in ran.stderr
    assert seconds < 60
    assert _queued_after(slurm, but=blocker) == [], _squeue(slurm)  # its jobs are cancelled


def test_a_job_sbatch_refuses_is_one_line_before_any_job(
    slurm: LocalSlurm, drives: Path, tmp_path: Path
) -> None:
    config = _config(tmp_path, jobs=1, memory="100000GB")
    ran = csc(slurm, "extract", str(drives), "--out", str(tmp_path / "data"), "--cluster",
              "slurm", "--config", str(config), timeout_s=120)  # fmt: skip
    assert ran.returncode == 1
    last = ran.stderr.strip().splitlines()[-1]
    assert last.startswith("csc: error: --cluster slurm: sbatch refuses the job (")
    assert "Requested node configuration is not available" in last  # SLURM's own words
    assert "check [cluster] partition, cores, memory" in last
    assert slurm.jobs() == [], _squeue(slurm)


def test_a_bag_the_node_cannot_see_fails_that_drive_in_one_line(
    slurm: LocalSlurm, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """As a compute node without the bags' filesystem: the path is not there."""
    distributed: Any = importlib.import_module("distributed")
    monkeypatch.setenv("SLURM_CONF", str(slurm.conf))
    missing = tmp_path / "elsewhere" / "2018-03-01-10-00-00_d.bag"
    task = DriveTask(missing, tmp_path / "data" / missing.stem, Config(), ExtractOptions())
    cfg = ClusterConfig(kind="slurm", jobs=1, preload=False, start_timeout_s=90)
    with (
        slurm_cluster(cfg, tmp_path / "data") as jobs,
        distributed.Client(jobs.address, timeout="30s") as client,
    ):
        result = client.submit(run_drive, task, pure=False).result(timeout=120)
    assert result.status == FAILED
    assert result.error.startswith(f"{missing}: not found on Dask worker tcp://")
    assert result.error.endswith(
        "every worker must see the bags at the path given (a shared filesystem, mounted alike)"
    )

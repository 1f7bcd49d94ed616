"""`csc extract --scheduler` on a real Dask cluster of this machine (`dask scheduler` and
`dask worker` processes): each drive's thread budget, a worker that cannot see a bag, and
a worker killed mid-drive."""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from csc.config import Config
from csc.dask_preload import MODULES, imported
from csc.extract.report import FAILED
from csc.extract.runner import DriveTask, ExtractOptions, run_drive
from csc.extract.threads import ThreadBudget, thread_budget
from csc.tables import INCOMPLETE, MANIFEST, validate
from tests.test_extract import write_topics_drive

distributed: Any = pytest.importorskip("distributed")
ROOT = Path(__file__).resolve().parents[1]
CORES = os.cpu_count() or 1


def test_budget_sources_outside_a_cluster() -> None:
    assert thread_budget(3) == ThreadBudget(3, "--threads-per-drive")
    allowed = len(os.sched_getaffinity(0))
    assert thread_budget().threads == allowed
    if allowed < 2:
        pytest.skip("one CPU: no pinning to show")
    code = (
        "import os; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))}); "
        "from csc.extract.threads import thread_budget; print(thread_budget().describe())"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
    assert done.stdout.strip() == f"1 thread per drive (pinned to 1 of {CORES} CPUs)"


@pytest.mark.parametrize(
    ("threads", "workers", "torch", "opencv", "video"),
    [
        (1, 1, 1, 1, 1),
        (2, 2, 1, 1, 1),
        (3, 2, 1, 1, 1),
        (4, 2, 1, 2, 2),
        (8, 2, 2, 4, 4),
        (16, 2, 4, 8, 8),
    ],
)
def test_budget_splits_between_detector_and_video_decode(
    threads: int, workers: int, torch: int, opencv: int, video: int
) -> None:
    """torch and the video decode threads run at once: torch within its share, the video's frame
    threads (above the detector's priority) half the budget, at least one."""
    budget = ThreadBudget(threads, "--threads-per-drive")
    got = (budget.detector_workers, budget.detector_threads, budget.opencv_threads)
    assert got == (workers, torch, opencv)
    assert budget.video_threads == video <= threads
    assert workers * torch + opencv <= threads + 1  # 2 cores: the workers share a core
    split = f": detector {workers} x {torch}, video decode {video}" if threads > 1 else ""
    noun = "thread" if threads == 1 else "threads"
    assert budget.describe() == f"{threads} {noun} per drive (--threads-per-drive{split})"


@pytest.mark.parametrize(("threads", "video"), [(1, 1), (2, 2), (3, 2), (4, 2), (8, 4)])
def test_beside_a_gpu_detector_the_video_decode_has_two_threads_from_two_on(
    threads: int, video: int
) -> None:
    """The decode is then the critical path: two frame threads shorten it."""
    budget = ThreadBudget(threads, "--threads-per-drive", detector_on_gpu=True)
    assert budget.video_threads == video


class Cluster:
    """A scheduler and worker processes (`--nthreads 1`, no nanny) started from ROOT."""

    def __init__(self, folder: Path, workers: int, *, preload: bool = False) -> None:
        self.file = folder / "scheduler.json"
        self.procs: list[subprocess.Popen[bytes]] = []
        self.workers: list[subprocess.Popen[bytes]] = []
        scheduler = ("--scheduler-file", str(self.file), "--port", "0", "--no-dashboard")
        self._start("distributed.cli.dask_scheduler", *scheduler)
        deadline = time.monotonic() + 60
        while not self.file.is_file() and time.monotonic() < deadline:
            time.sleep(0.05)
        with distributed.Client(scheduler_file=str(self.file), timeout="30s") as client:
            self.address: str = client.scheduler.address
            for _ in range(workers):
                worker = (self.address, "--nthreads", "1", "--no-nanny", "--no-dashboard")
                if preload:
                    worker += ("--preload", "csc.dask_preload")
                self.workers.append(self._start("distributed.cli.dask_worker", *worker))
            client.wait_for_workers(workers, timeout=60)

    def _start(self, module: str, *args: str) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # a worker still closing: it holds nothing
                proc.kill()
                proc.wait()


@pytest.fixture
def cluster(tmp_path: Path) -> Iterator[Cluster]:
    c = Cluster(tmp_path, workers=2)
    try:
        yield c
    finally:
        c.close()


def csc_extract(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "csc", "extract", *args],
        capture_output=True, text=True, cwd=ROOT, timeout=600, check=False,
    )  # fmt: skip


def test_a_preloaded_worker_has_the_extraction_imported_before_its_first_task(
    tmp_path: Path,
) -> None:
    """`dask worker --preload csc.dask_preload`: torch and csc's pipeline are in the
    worker's process before any drive (a plain worker imports them in its first task)."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    preloaded, plain = Cluster(tmp_path / "a", 1, preload=True), Cluster(tmp_path / "b", 1)
    try:
        for c, want in ((preloaded, list(MODULES)), (plain, [])):
            with distributed.Client(c.address, timeout="30s") as client:
                assert list(client.run(imported).values()) == [want]
    finally:
        preloaded.close()
        plain.close()


def test_each_drive_sizes_its_threads_from_the_workers_on_its_host(
    cluster: Cluster, tmp_path: Path
) -> None:
    for k in range(2):
        write_topics_drive(tmp_path / "bags" / f"w{k}", 1.0, stem=f"2018-03-0{k + 1}-10-00-00_d")
    out = tmp_path / "data"
    args = ("--out", str(out), "--no-detect", "--scheduler", cluster.address)
    done = csc_extract(str(tmp_path / "bags"), *args)
    assert done.returncode == 0, done.stderr
    per_drive = max(1, CORES // 2)
    noun = "thread" if per_drive == 1 else "threads"
    expected = f"{per_drive} {noun} per drive (dask: {CORES} cores, 2 worker threads on the host)"
    assert f"threads: {expected}" in done.stdout
    assert len(list(out.glob(f"*/{MANIFEST}"))) == 2


def test_a_worker_that_cannot_see_the_bag_fails_that_drive_in_one_line(
    cluster: Cluster, tmp_path: Path
) -> None:
    """As a worker on another machine without the bags' filesystem: the path is not there."""
    missing = tmp_path / "elsewhere" / "2018-03-01-10-00-00_d.bag"
    task = DriveTask(missing, tmp_path / "data" / missing.stem, Config(), ExtractOptions())
    with distributed.Client(cluster.address, timeout="30s") as client:
        result = client.submit(run_drive, task, pure=False).result(timeout=60)
        workers = set(client.scheduler_info()["workers"])
    assert result.status == FAILED
    head, _, worker = result.error.partition(": not found on Dask worker ")
    assert head == str(missing) and worker.split(";")[0] in workers
    assert result.error.endswith(
        "every worker must see the bags at the path given (a shared filesystem, mounted alike)"
    )


def _holder(pids: list[int], path: Path) -> int | None:
    """The process of PIDS that has PATH open (the drive lock of the drive it runs)."""
    for pid in pids:
        try:
            fds = list(Path(f"/proc/{pid}/fd").iterdir())
        except OSError:
            continue
        for fd in fds:
            try:
                if fd.readlink() == path:
                    return pid
            except OSError:
                continue
    return None


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to find the worker")
def test_a_worker_killed_mid_drive_leaves_no_partial_tables(
    cluster: Cluster, tmp_path: Path
) -> None:
    """SIGKILL the worker running a drive: the scheduler gives the drive to the other
    worker, which redoes it whole; a rerun then skips every drive."""
    names = [f"2018-03-0{k + 1}-10-00-00_d" for k in range(2)]
    for k, name in enumerate(names):
        write_topics_drive(tmp_path / "bags" / f"w{k}", 20.0, stem=name)
    out = tmp_path / "data"
    args = [str(tmp_path / "bags"), "--out", str(out), "--scheduler", cluster.address]
    run = subprocess.Popen(
        [sys.executable, "-m", "csc", "extract", *args],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    lock = out / names[0] / ".csc-extract.lock"
    pids = [w.pid for w in cluster.workers]
    deadline, victim = time.monotonic() + 120, None
    while victim is None and time.monotonic() < deadline and run.poll() is None:
        victim = _holder(pids, lock.resolve()) if lock.exists() else None
        time.sleep(0.01)
    assert victim is not None, "no worker took the drive"
    assert not (out / names[0] / MANIFEST).exists(), "the drive finished before the kill"
    os.kill(victim, signal.SIGKILL)
    _, stderr = run.communicate(timeout=600)
    assert run.returncode == 0, stderr
    for name in names:
        folder = out / name
        assert (folder / MANIFEST).is_file() and not (folder / INCOMPLETE).exists()
        assert not list(folder.glob(".*.tmp"))
        assert min(validate(folder).values()) >= 0
    rerun = csc_extract(*args)
    assert rerun.returncode == 0, rerun.stderr
    assert rerun.stdout.count(" skipped") == 2, rerun.stdout


def test_dask_is_only_imported_for_a_scheduler() -> None:
    code = (
        "import sys, csc.extract.threads as t; t.thread_budget(); "
        "print('distributed' in sys.modules)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"
    assert importlib.util.find_spec("distributed") is not None


def _no_ssh_to_localhost() -> str | None:
    """Why the SSH recipe cannot run here (None: it can)."""
    if shutil.which("ssh") is None:
        return "no ssh client"
    if importlib.util.find_spec("asyncssh") is None:
        return "asyncssh is not installed (Dask's SSHCluster needs it)"
    probe = ["ssh", "-o", "BatchMode=yes", "-o", "StrictHostKeyChecking=no"]
    done = subprocess.run(
        [*probe, "-o", "ConnectTimeout=5", "localhost", "true"],
        capture_output=True, timeout=30, check=False,
    )  # fmt: skip
    return "no passwordless ssh to localhost" if done.returncode else None


def test_the_ssh_recipe_against_localhost(tmp_path: Path) -> None:
    """docs/cluster.md's SSH recipe (distributed.SSHCluster), with localhost as the host."""
    reason = _no_ssh_to_localhost()
    if reason is not None:
        pytest.skip(reason)
    for k in range(2):
        write_topics_drive(tmp_path / "bags" / f"w{k}", 1.0, stem=f"2018-03-0{k + 1}-10-00-00_d")
    with distributed.SSHCluster(
        ["localhost", "localhost"],
        connect_options={"known_hosts": None},
        worker_options={"n_workers": 2, "nthreads": 1},
        scheduler_options={"port": 0, "dashboard_address": ":0"},
        remote_python=sys.executable,
    ) as cluster:
        done = csc_extract(str(tmp_path / "bags"), "--out", str(tmp_path / "data"),
                           "--no-detect", "--scheduler", cluster.scheduler_address)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "2 worker threads on the host" in done.stdout

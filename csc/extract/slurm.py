"""`csc extract --cluster slurm`: the Dask workers of the extraction as SLURM jobs.

`slurm_cluster` submits `[cluster] jobs` jobs through dask-jobqueue's `SLURMCluster` (one
Dask worker each, `drives_per_job` worker threads, `--preload csc.dask_preload`), waits a
bounded time for the first worker and yields the scheduler's address with a health check
the runner polls. Each drive then runs exactly as on any Dask worker (`run_drive`); its
thread budget is the job's CPUs over the job's worker threads (csc.extract.threads).

Faults:
* sbatch refuses the job script (no such partition, more memory than a node has): one line
  with sbatch's own words, before any job is queued (`sbatch --test-only`).
* no worker within `start_timeout_s` (every node busy, a walltime above the partition's
  limit, a held job): one line naming each job, its state and SLURM's reason; the jobs
  are cancelled.
* a job cancelled, pre-empted or out of time mid-drive: Dask gives its drive to another
  worker, which redoes it whole; when every job has ended, the drives left fail, naming
  the jobs and how they ended, and a rerun redoes only those.
* the run's end, however it ends: the cluster's close cancels its jobs, then one `squeue`
  checks, and any still queued or running is cancelled (`cancel_left`).
"""

from __future__ import annotations

import dataclasses
import importlib
import logging
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from csc.config import ClusterConfig
from csc.extract.errors import ExtractError

log = logging.getLogger(__name__)

JOB_NAME = "csc-extract"
ENDED = ("COMPLETED", "CANCELLED", "FAILED", "TIMEOUT", "NODE_FAIL", "PREEMPTED", "OUT_OF_MEMORY",
         "BOOT_FAIL", "DEADLINE", "SPECIAL_EXIT", "REVOKED")  # fmt: skip
HINTS = {
    "Resources": "no node of the partition has the job's CPUs and memory free",
    "Priority": "jobs of higher priority are ahead in the queue",
    "PartitionTimeLimit": "the walltime is above the partition's limit: a shorter "
    "[cluster] walltime, or another partition",
    "PartitionConfig": "the job does not fit the partition's limits (walltime, CPUs, "
    "memory): check [cluster] walltime, cores and memory against `scontrol show partition`",
    "PartitionDown": "the partition is down",
    "PartitionNodeLimit": "the partition has no node that fits the job",
    "ReqNodeNotAvail": "the nodes the job needs are unavailable (down or drained)",
    "JobHeldUser": "the job is held (scontrol release JOBID)",
    "JobHeldAdmin": "the job is held by an administrator",
    "QOSMaxWallDurationPerJobLimit": "the walltime is above the QOS's limit",
}


@dataclass(frozen=True)
class JobState:
    """What SLURM says of one job (`squeue`)."""

    job_id: str
    state: str  # PENDING, RUNNING, COMPLETED, CANCELLED, TIMEOUT, ...
    reason: str  # why it pends, or how it ended ("None" when there is nothing to say)

    @property
    def ended(self) -> bool:
        """Whether the job has ended (for any reason)."""
        return self.state.split()[0] in ENDED

    def describe(self) -> str:
        """`slurm job 12 PENDING (Resources: no node of the partition has ...)`."""
        why = "" if self.reason in ("", "None") else self.reason
        hint = HINTS.get(why.split(",")[0])
        detail = f"{why}: {hint}" if hint else why
        return f"slurm job {self.job_id} {self.state}" + (f" ({detail})" if detail else "")


def _client_program(name: str) -> str:
    found = shutil.which(name)
    if found is None:
        raise ExtractError(
            f"--cluster slurm: no `{name}` on this machine; run csc extract on a login node "
            "of the SLURM cluster (with sbatch, squeue and scancel on the PATH)"
        )
    return found


SQUEUE_FORMAT = "%i|%T|%r"  # id, state, reason


def parse_squeue(text: str) -> dict[str, JobState]:
    """The jobs of `squeue -h -o "%i|%T|%r"` output TEXT (one line a job), by id."""
    states = {}
    for line in text.splitlines():
        job_id, state, reason = ([*line.strip().split("|", 2), "", ""])[:3]
        if job_id:
            states[job_id] = JobState(job_id, state or "UNKNOWN", reason)
    return states


def job_states(job_ids: Sequence[str]) -> dict[str, JobState]:
    """SLURM's view of JOB_IDS, from one `squeue` (ended jobs too, while SLURM keeps them);
    a job it no longer knows counts as ended (`COMPLETED`)."""
    if not job_ids:
        return {}
    done = subprocess.run(
        [_client_program("squeue"), "-h", "--states=all", "-j", ",".join(job_ids),
         "-o", SQUEUE_FORMAT],
        capture_output=True, text=True, timeout=30, check=False,
    )  # fmt: skip
    found = parse_squeue(done.stdout) if done.returncode == 0 else {}
    gone = JobState("", "COMPLETED", "no longer known to SLURM")
    return {j: found.get(j) or dataclasses.replace(gone, job_id=j) for j in job_ids}


def submitted(cluster: Any) -> list[str]:
    """The ids of the jobs the SLURMCluster CLUSTER has submitted so far."""
    return [str(j.job_id) for j in cluster.workers.values() if j.job_id]


def _job_kwargs(cfg: ClusterConfig, log_dir: Path) -> dict[str, Any]:
    """SLURMCluster's arguments for CFG: one worker per job, DRIVES_PER_JOB threads."""
    extra = ["--preload", "csc.dask_preload"] if cfg.preload else []
    directives = list(cfg.sbatch)
    if cfg.account:
        directives.append(f"--account={cfg.account}")
    kwargs: dict[str, Any] = {
        "cores": cfg.drives_per_job,  # worker threads (SLURMCluster's --nthreads)
        "job_cpu": cfg.cores,  # --cpus-per-task
        "processes": 1,
        "memory": cfg.memory,
        "walltime": cfg.walltime,
        "job_name": JOB_NAME,
        # exec: the worker's nanny replaces the job's shell, so SLURM's signals (scancel,
        # pre-emption, the walltime) reach it and its worker stays in the job's processes
        "python": f"exec {shlex.quote(cfg.python or sys.executable)}",
        "log_directory": str(log_dir),
        "worker_extra_args": extra,
        "job_extra_directives": directives,
        "dashboard_address": None,
    }
    if cfg.partition:
        kwargs["queue"] = cfg.partition
    if cfg.interface:
        kwargs["interface"] = cfg.interface
    return kwargs


def _test_submit(script: str) -> None:
    """`sbatch --test-only` of the job SCRIPT: sbatch's refusal as one line, before any job."""
    sbatch = _client_program("sbatch")
    with tempfile.NamedTemporaryFile("w", suffix=".sh", prefix="csc-job-") as f:
        f.write(script)
        f.flush()
        done = subprocess.run(
            [sbatch, "--test-only", f.name], capture_output=True, text=True, timeout=60,
            check=False,
        )  # fmt: skip
    if done.returncode != 0:
        said = " ".join(done.stderr.split()) or f"exit status {done.returncode}"
        raise ExtractError(
            f"--cluster slurm: sbatch refuses the job ({said}); check [cluster] partition, "
            "cores, memory, walltime and sbatch"
        )


@dataclass
class SlurmJobs:
    """The started cluster: its scheduler's address and the jobs behind its workers."""

    address: str
    cluster: Any
    start_s: float  # seconds from the first sbatch to the first worker

    def job_ids(self) -> list[str]:
        """The ids of every job the cluster has submitted."""
        return submitted(self.cluster)

    def health(self) -> str | None:
        """None while a job is queued or running; once every job has ended, why."""
        states = job_states(self.job_ids())
        if not states or not all(s.ended for s in states.values()):
            return None
        ended = "; ".join(s.describe() for s in states.values())
        return (
            f"every SLURM job has ended ({ended}) before this drive finished; "
            "rerun to redo what is left (a longer [cluster] walltime if they ran out of time)"
        )


def _wait_for_worker(
    cluster: Any, client: Any, cfg: ClusterConfig, log_dir: Path, say: Callable[[str], None]
) -> None:
    """Wait for the first worker, at most `start_timeout_s`; stop early when every job has
    ended. Raise ExtractError naming each job, its state and SLURM's reason."""
    deadline = time.monotonic() + cfg.start_timeout_s
    said = False
    while time.monotonic() < deadline:
        if client.scheduler_info()["workers"]:
            return
        ids = submitted(cluster)
        if ids and not said:
            say(f"slurm: submitted job(s) {', '.join(ids)}; waiting for a worker")
            said = True
        states = job_states(ids)
        if states and all(s.ended for s in states.values()):
            jobs = "; ".join(s.describe() for s in states.values())
            raise ExtractError(
                f"--cluster slurm: every job ended before its worker started ({jobs}); "
                f"their output is in {log_dir}"
            )
        time.sleep(1.0)
    jobs = "; ".join(s.describe() for s in job_states(submitted(cluster)).values())
    jobs = jobs or "none was queued"
    raise ExtractError(
        f"--cluster slurm: no worker started within {cfg.start_timeout_s:g} s ({jobs}); "
        "the jobs are cancelled ([cluster] start_timeout_s waits longer)"
    )


@contextmanager
def slurm_cluster(
    cfg: ClusterConfig, out: Path, *, say: Callable[[str], None] = lambda _m: None
) -> Iterator[SlurmJobs]:
    """Submit CFG's jobs, wait for the first worker, yield them; cancel them on exit."""
    for program in ("sbatch", "squeue", "scancel"):
        _client_program(program)
    try:
        jobqueue: Any = importlib.import_module("dask_jobqueue")
        distributed: Any = importlib.import_module("distributed")
    except ImportError:
        raise ExtractError(
            "--cluster slurm needs dask-jobqueue: pip install dask-jobqueue in csc's .venv"
        ) from None
    log_dir = Path(cfg.log_dir) if cfg.log_dir else out.parent / "slurm-logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    kwargs = _job_kwargs(cfg, log_dir)
    start = time.monotonic()
    quiet = _quiet_dask()
    cluster = jobqueue.SLURMCluster(**kwargs)
    try:
        _test_submit(cluster.job_script())
        cluster.scale(jobs=cfg.jobs)
        with distributed.Client(cluster, timeout="30s") as client:
            _wait_for_worker(cluster, client, cfg, log_dir, say)
        jobs = SlurmJobs(cluster.scheduler_address, cluster, time.monotonic() - start)
        say(
            f"slurm: first worker up {jobs.start_s:.1f} s after sbatch (jobs "
            f"{', '.join(jobs.job_ids())}; logs in {log_dir})"
        )
        yield jobs
    finally:
        ids = submitted(cluster)
        try:
            cluster.close()  # scancel of every job it submitted
        finally:
            cancel_left(ids)
            quiet()


def cancel_left(job_ids: Sequence[str]) -> list[str]:
    """scancel those of JOB_IDS that SLURM still has queued or running (none, once the
    cluster's close has cancelled them; COMPLETING ones are cancelled already and ending);
    returns them. A `csc extract` that ends never leaves a job of its own holding a node."""
    left = [
        s.job_id for s in job_states(job_ids).values() if not s.ended and s.state != "COMPLETING"
    ]
    if left:
        log.warning("slurm: cancelling job(s) %s, still queued after the run", ", ".join(left))
        subprocess.run([_client_program("scancel"), *left], capture_output=True, timeout=30,
                       check=False)  # fmt: skip
    return left


def _quiet_dask() -> Callable[[], None]:
    """The scheduler runs in this process: keep its INFO lines out of csc's output (csc -v
    shows them); returns what restores the levels."""
    if logging.getLogger().isEnabledFor(logging.INFO):
        return lambda: None
    loggers = [logging.getLogger(n) for n in ("distributed", "dask_jobqueue")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.WARNING)

    def restore() -> None:
        for lg, level in zip(loggers, levels, strict=True):
            lg.setLevel(level)

    return restore

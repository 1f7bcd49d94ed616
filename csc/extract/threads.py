"""A drive's thread budget: how many threads torch, OpenCV and FFmpeg's video decode may use.

Left alone, each of them starts as many threads as the machine has cores, in every worker
process: 8 Dask workers on a 32-core node would run 256 compute threads on 32 cores and
fight for them. A drive task sizes the three pools from the resources it was given:

* `--threads-per-drive N`, where given;
* on a Dask worker, the cores of its machine shared out among the worker threads the
  scheduler knows on that machine (`dask worker --nworkers 2 --nthreads 1` on 2 cores:
  1 each); on a Dask worker in a SLURM job (`--cluster slurm`), the job's CPUs over the
  worker's threads;
* in a local `--workers N` pool, the CPU the worker is pinned to (1);
* in a single-process run, the cores the process may run on.

The pools are per process, so the budget is applied per task, before its drive runs
(`apply_budget`, `apply_torch_budget`); the summary and the manifest report it.
`apply_budget` also has malloc keep freed buffers (`csc.extract.allocator`).
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from typing import Any

from csc.extract.allocator import keep_freed_memory


@dataclass(frozen=True)
class ThreadBudget:
    """THREADS for each of torch, OpenCV and the video decode threads, and where the number came
    from.

    `cpus`, where set, are the CPUs the task's threads are pinned to (a Dask worker's share
    of its machine, as a local pool worker has its own CPU).
    """

    threads: int
    source: str
    cpus: tuple[int, ...] = ()
    detector_on_gpu: bool = False

    @property
    def opencv_threads(self) -> int:
        """OpenCV's pool: half the budget, at least one; torch is sized to the other half,
        the decoding's share (the video's frame threads: `video_threads`)."""
        return max(1, self.threads // 2)

    @property
    def video_threads(self) -> int:
        """FFmpeg's frame threads for the video: half the budget, at least one, beside a CPU
        detector; beside a GPU detector, half the budget but two from two threads on.

        On two cores one decode thread leaves the other core to the detector workers and
        saves frame threading's own work: two threads took about 10 % more CPU than one
        (15.5 against 14.1 s on the 1.5-minute drive of `python -m bench realistic`). One
        thread was faster in 9 of 12 alternating pairs of runs there (AVX-512 EPYC, 608 px;
        21.4 against 22.3 s in 3 pairs on a quiet host); with the detector and OpenCV held
        to AVX2 on that CPU, 3 pairs showed no difference beyond the noise. The decode is
        then one chain (14 s of that drive's 21), off the critical path while the detector
        works on the CPU; beside a GPU detector it is the critical path, and two threads
        shorten it.
        """
        if self.detector_on_gpu:
            return min(self.threads, max(2, self.threads // 2))
        return max(1, self.threads // 2)

    @property
    def detector_workers(self) -> int:
        """Batches the detector runs at once, each in its own thread: two where there are two
        threads or more (while the video decode waits on its input, the second uses its core)."""
        return min(self.threads, 2)

    @property
    def detector_threads(self) -> int:
        """torch's threads per detector worker: the rest of the budget over the workers.

        The detector and the video decode threads run at the same time; an OpenMP pool wider
        than the cores left to it waits at every barrier for a thread the video decode displaced
        (YOLOv3-tiny took 60 instead of 30 ms a frame beside a 1920x1208 decode).
        """
        return max(1, (self.threads - self.opencv_threads) // self.detector_workers)

    def describe(self) -> str:
        """One phrase for the summary: `1 thread (dask: 2 cores, 2 worker threads on host)`."""
        noun = "thread" if self.threads == 1 else "threads"
        split = ""
        if self.threads > 1:
            split = (
                f": detector {self.detector_workers} x {self.detector_threads}, "
                f"video decode {self.video_threads}"
            )
        return f"{self.threads} {noun} per drive ({self.source}{split})"


def _allowed_cores() -> int:
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def dask_worker() -> Any | None:
    """The Dask worker running this task, or None (distributed is never imported here)."""
    if "distributed" not in sys.modules:
        return None
    distributed: Any = importlib.import_module("distributed")
    try:
        return distributed.get_worker()
    except ValueError:  # not inside a worker's task
        return None


_FIRST_AFFINITY: list[tuple[int, ...]] = []


def _machine_cpus() -> tuple[int, ...]:
    """The CPUs this process could run on when first asked (before any pinning)."""
    if not _FIRST_AFFINITY:
        cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
        _FIRST_AFFINITY.append(tuple(sorted(cpus or range(os.cpu_count() or 1))))
    return _FIRST_AFFINITY[0]


def slurm_job() -> str:
    """The SLURM job this process runs in ('' outside one)."""
    return os.environ.get("SLURM_JOB_ID", "")


def _slurm_budget(job: str, worker_threads: int) -> ThreadBudget:
    """A Dask worker in SLURM job JOB: the job's CPUs over the worker's threads. SLURM has
    bound the job to its CPUs (task/affinity or cgroups) or says how many it has."""
    bound = len(_machine_cpus())
    given = os.environ.get("SLURM_CPUS_ON_NODE", "")
    cpus = min(bound, int(given)) if given.isdigit() and int(given) > 0 else bound
    per = max(1, cpus // worker_threads)
    cpu_noun = "CPU" if cpus == 1 else "CPUs"
    noun = "thread" if worker_threads == 1 else "threads"
    return ThreadBudget(per, f"slurm job {job}: {cpus} {cpu_noun}, {worker_threads} worker {noun}")


def _dask_budget(worker: Any) -> ThreadBudget:
    """The machine's cores over the worker threads the scheduler has on that machine; each
    worker pinned to its own share of the CPUs (in the order of the workers' addresses)."""
    mine = max(int(worker.state.nthreads), 1)
    if slurm_job():  # the job's CPUs are this worker's alone, whatever else runs on the node
        return _slurm_budget(slurm_job(), mine)
    cpus = _machine_cpus()
    cores = len(cpus)
    host = worker.address.rsplit(":", 1)[0]
    try:
        workers = worker.client.scheduler_info()["workers"]
        on_host = sorted(
            (str(address), max(int(w.get("nthreads", 1)), 1))
            for address, w in workers.items()
            if str(address).rsplit(":", 1)[0] == host
        )
    except Exception:  # the scheduler's view is unavailable: this worker alone
        on_host = []
    if worker.address not in {a for a, _ in on_host}:
        on_host = [(worker.address, mine)]
    threads = sum(n for _, n in on_host)
    per = max(1, cores // threads)
    cores_noun = "core" if cores == 1 else "cores"
    noun = "thread" if threads == 1 else "threads"
    source = f"dask: {cores} {cores_noun}, {threads} worker {noun} on the host"
    if threads * per > cores or threads == 1:
        return ThreadBudget(per, source)
    offset = sum(n for a, n in on_host if a < worker.address) * per
    return ThreadBudget(per, source, cpus[offset : offset + mine * per])


def thread_budget(threads_per_drive: int | None = None) -> ThreadBudget:
    """This task's budget (see the module docstring for the order of the sources)."""
    if threads_per_drive is not None:
        return ThreadBudget(threads_per_drive, "--threads-per-drive")
    worker = dask_worker()
    if worker is not None:
        return _dask_budget(worker)
    cores = _allowed_cores()
    total = os.cpu_count() or cores
    if cores < total:
        return ThreadBudget(cores, f"pinned to {cores} of {total} CPUs")
    return ThreadBudget(cores, f"{cores} cores")


def apply_budget(budget: ThreadBudget, *, detecting: bool) -> None:
    """Size OpenCV's pool and the video decode threads (DETECTING: leaving the detector its share;
    torch's own pool is sized by `apply_torch_budget`, where the detector is loaded)."""
    import cv2  # noqa: PLC0415  (OpenCV only when extracting)

    from csc.bags.video import set_video_decode_threads  # noqa: PLC0415

    keep_freed_memory()  # the drive's buffers are reused, not faulted in again
    if budget.cpus and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, budget.cpus)  # this thread, and the drive's threads it starts
    if not detecting:  # no detector: the video decode and OpenCV have the whole budget
        cv2.setNumThreads(budget.threads)
        set_video_decode_threads(budget.threads)
        return
    cv2.setNumThreads(budget.opencv_threads)
    set_video_decode_threads(budget.video_threads)


def apply_torch_budget(budget: ThreadBudget) -> None:
    """Size torch's pool to the detector's share (imports torch)."""
    from csc.detect import set_threads  # noqa: PLC0415  (torch only when detecting)

    set_threads(budget.detector_threads)

"""Running drives: the per-drive task, and the executors that run it.

One code path: every drive is a `run_drive(task)` call submitted to a
`concurrent.futures`-style executor: in this process (one worker), a local process pool
(`--workers N`), or a Dask distributed cluster (`--scheduler ADDRESS`, through
`Client.get_executor()`). Progress travels back over a queue the executor's workers
can reach: a plain queue, a multiprocessing manager's queue, or a `distributed.Queue`.
"""

from __future__ import annotations

import fcntl
import importlib
import json
import logging
import multiprocessing
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

from csc import collector, tables, workspace
from csc.bags import find_drives
from csc.bags.drive import drive_name
from csc.config import ClusterConfig, Config, DetectorConfig
from csc.errors import CscError
from csc.extract import manifest
from csc.extract.errors import ExtractError
from csc.extract.pedestrians import FusionStage
from csc.extract.pipeline import DriveOutput, FrameDetector, extract_drive
from csc.extract.progress import View
from csc.extract.report import DONE, FAILED, SKIPPED, DriveResult, Reporter, Sink
from csc.extract.scans import ScanStage, ScanStageFactory
from csc.extract.threads import (
    ThreadBudget,
    apply_budget,
    apply_torch_budget,
    dask_worker,
    slurm_job,
    thread_budget,
)
from csc.workspace import Manifest, ThreadsUsed

log = logging.getLogger(__name__)

P = ParamSpec("P")
R = TypeVar("R")

DetectorFactory = Callable[[DetectorConfig], FrameDetector]


@dataclass(frozen=True)
class YoloDetector:
    """Loads csc.detect's YOLOv3 (imported only here, only when detection is on)."""

    weights: Path | None = None
    cfg: Path | None = None

    def __call__(self, config: DetectorConfig) -> FrameDetector:
        """Load the YOLOv3 detector of CONFIG (with the given weights and cfg, if any)."""
        from csc.detect import load_detector  # noqa: PLC0415  (torch only when detecting)

        return load_detector(config, weights=self.weights, cfg=self.cfg)


@dataclass(frozen=True)
class ExtractOptions:
    """How drives are extracted, beyond the config.

    `detector` builds the detector once per worker process (default: csc.detect's YOLOv3
    from `weights` and `cfg`, or the fetched model of `[detector] model`); `scan_stage`
    builds the per-drive 3D-pedestrian stage (see csc.extract.scans); `threads_per_drive`
    overrides the thread budget (csc.extract.threads).
    """

    force: bool = False
    weights: Path | None = None
    cfg: Path | None = None
    detector: DetectorFactory | None = None
    scan_stage: ScanStageFactory | None = None
    threads_per_drive: int | None = None

    def detector_factory(self) -> DetectorFactory:
        """The factory given, else YOLOv3 from `weights` and `cfg`."""
        return self.detector or YoloDetector(self.weights, self.cfg)

    def detector_name(self, config: Config) -> str:
        """The detector as the manifest names it (factory type and model); `none` when off."""
        if not config.extract.detect:
            return "none"
        factory = self.detector_factory()
        return f"{type(factory).__module__}.{type(factory).__qualname__}:{config.detector.model}"

    def detector_files(self, config: Config) -> list[Path]:
        """The weights and cfg files given explicitly (fingerprinted in the drive key)."""
        if not config.extract.detect:
            return []
        return [p for p in (self.weights, self.cfg) if p is not None]


@dataclass(frozen=True)
class DriveTask:
    """One drive to extract: everything a worker needs, picklable."""

    path: Path
    folder: Path
    config: Config
    options: ExtractOptions
    sink: Sink | None = None


# -- the task (runs on a worker) -------------------------------------------------------------
_DETECTORS: dict[tuple[Any, str], FrameDetector] = {}
_DETECTORS_LOCK = threading.Lock()


def _detector(options: ExtractOptions, config: DetectorConfig) -> FrameDetector:
    """The worker process's detector: loaded once, shared by the drives it runs."""
    factory = options.detector_factory()
    with _DETECTORS_LOCK:
        key = (factory, json.dumps(asdict(config), sort_keys=True))
        if key not in _DETECTORS:
            _DETECTORS[key] = factory(config)
        return _DETECTORS[key]


class LoadingDetector:
    """The worker's detector, loaded in a thread of its own while the drive's pass starts.

    Importing torch and loading the weights take about 2 s on one core, during which the
    reader has already begun decoding. `detect` waits for the load; `ready` gives the
    detector or raises the load's error (a drive without frames still reports it). The end
    of the load ends the start-up: the cyclic collector is settled (`csc.collector`).
    """

    def __init__(self, load: Callable[[], FrameDetector]) -> None:
        self._loaded: Future[FrameDetector] = Future()
        threading.Thread(
            target=self._load, args=(load,), name="csc-load-detector", daemon=True
        ).start()

    def _load(self, load: Callable[[], FrameDetector]) -> None:
        try:
            detector = load()
        except BaseException as err:  # handed to whoever waits for the detector
            collector.settle()
            self._loaded.set_exception(err)
            return
        collector.settle()  # the start-up is over: torch imported, the weights loaded
        self._loaded.set_result(detector)

    def wait(self) -> None:
        """Wait until the load has ended, loaded or not."""
        futures_wait([self._loaded])

    def ready(self) -> FrameDetector:
        """The loaded detector (waits for it); raises what the load raised."""
        return self._loaded.result()

    def detect(self, frames: Sequence[Any]) -> Sequence[Any]:
        """Persons in FRAMES, once the detector is loaded."""
        return self.ready().detect(frames)


def _loading_detector(
    options: ExtractOptions, config: DetectorConfig, budget: ThreadBudget
) -> LoadingDetector:
    def load() -> FrameDetector:
        apply_torch_budget(budget)
        return _detector(options, config)

    return LoadingDetector(load)


def _scan_stage(options: ExtractOptions, config: Config) -> ScanStage | None:
    """The per-scan stage: the caller's, else fusion when detection and fusion are on."""
    if options.scan_stage is not None:
        return options.scan_stage(config)
    if config.extract.detect and config.extract.fuse:
        return FusionStage(config)
    return None


def _manifest(
    task: DriveTask, key: dict[str, Any], out: DriveOutput, budget: ThreadBudget
) -> Manifest:
    return Manifest(
        csc_version=key["csc_version"],
        inputs=tuple(key["inputs"]),
        config=key["config"],
        detector=key["detector"],
        drive=out.name,
        layout=out.layout,
        path=str(task.path),
        input_paths=tuple(str(p) for p in manifest.input_files(task.path, task.config)),
        start_s=out.start_s,
        end_s=out.end_s,
        duration_s=out.end_s - out.start_s,
        counts=out.counts,
        skipped=out.skipped,
        notes=tuple(out.notes),
        messages=out.messages,
        tables=out.tables,
        recovered=out.recovered,
        timings=vars(out.timings),
        threads=ThreadsUsed(budget.threads, budget.source),
        slurm_job=slurm_job() or None,
        extracted_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    )


def _on_gpu(config: Config) -> bool:
    """Whether the drive's detector runs on a GPU (the video decode then gets more threads)."""
    return config.extract.detect and config.detector.device == "cuda"


def _result_from(task: DriveTask, data: Manifest, status: str) -> DriveResult:
    counts, recorded = data.counts, data.threads
    budget = None
    if recorded is not None:
        on_gpu = _on_gpu(task.config)
        budget = ThreadBudget(recorded.per_drive, recorded.source, detector_on_gpu=on_gpu)
    return DriveResult(
        drive=drive_name(task.path),
        path=str(task.path),
        status=status,
        duration_s=data.duration_s,
        frames=counts.get("frames", 0),
        persons=counts.get("persons", 0),
        scans=counts.get("scans", 0),
        seconds=data.timings.get("total_s", 0.0),
        recovered=bool(data.recovered),
        threads=budget.describe() if status == DONE and budget else "",
        slurm_job=(data.slurm_job or "") if status == DONE else "",
    )


LOCK = ".csc-extract.lock"


@contextmanager
def drive_lock(folder: Path) -> Iterator[None]:
    """Hold `<drive folder>/.csc-extract.lock` (flock): runs on the same drive take turns.

    The second run waits for the first, then finds the drive's manifest current and skips
    it; the lock is released when its holder ends, killed or not.
    """
    path = folder / LOCK
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise ExtractError(
            f"{folder}: cannot write the output folder ({err.strerror or err}); "
            "give an --out you can write to"
        ) from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            log.warning("%s: another csc extract is writing this drive; waiting for it", folder)
            fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _extract(task: DriveTask, reporter: Reporter) -> DriveResult:
    worker = dask_worker()
    if worker is not None and not task.path.exists():
        raise ExtractError(
            f"{task.path}: not found on Dask worker {worker.address}; every worker must see "
            "the bags at the path given (a shared filesystem, mounted alike)"
        )
    try:
        with drive_lock(task.folder):
            return _extract_locked(task, reporter)
    except ExtractError as err:
        if worker is None:
            raise
        raise ExtractError(f"{err} (on Dask worker {worker.address})") from None


def _extract_locked(task: DriveTask, reporter: Reporter) -> DriveResult:
    config, options = task.config, task.options
    key = manifest.drive_key(
        task.path,
        config,
        detector=options.detector_name(config),
        detector_files=options.detector_files(config),
    )
    if not options.force and (current := workspace.is_current(task.folder, key)):
        return _result_from(task, current, SKIPPED)
    reporter(0.0)
    budget = replace(thread_budget(options.threads_per_drive), detector_on_gpu=_on_gpu(config))
    apply_budget(budget, detecting=config.extract.detect)
    loading = _loading_detector(options, config.detector, budget) if config.extract.detect else None
    if loading is None:
        collector.settle()
    scan_stage = _scan_stage(options, config)
    try:
        out = extract_drive(
            task.path,
            folder=task.folder,
            config=config,
            detector=loading,
            scan_stage=scan_stage,
            progress=reporter,
            detector_workers=budget.detector_workers,
        )
    finally:  # never leave the load running (a drive that cannot be read fails at once)
        if loading is not None:
            loading.wait()
    if loading is not None:
        loading.ready()  # a drive without frames still fails on a detector that cannot load
    data = _manifest(task, key, out, budget)
    tables.mark_complete(task.folder)  # every table is in place; the manifest seals them
    workspace.write(task.folder, data)
    return _result_from(task, data, DONE)


def run_drive(task: DriveTask) -> DriveResult:
    """Extract one drive (or skip it when its manifest is current); never raises."""
    name = drive_name(task.path)
    reporter = Reporter(task.sink, name)
    start = time.perf_counter()
    try:
        return _extract(task, reporter)
    except CscError as err:
        error = str(err)
    except Exception as err:  # a bug must cost this drive only; the log has the traceback
        log.exception("%s: extraction failed", task.path)
        error = f"internal error ({type(err).__name__}: {err}); run with -v and report it"
    return DriveResult(
        name, str(task.path), FAILED, error=error, seconds=time.perf_counter() - start
    )


# -- executors -------------------------------------------------------------------------------
class SerialExecutor(Executor):
    """Runs each call in this process at submit time (the default, one worker)."""

    def submit(self, fn: Callable[P, R], /, *args: P.args, **kwargs: P.kwargs) -> Future[R]:
        """Call FN now and return its finished future.

        Its Exception goes into the future; a BaseException (KeyboardInterrupt) also propagates.
        """
        future: Future[R] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as err:
            future.set_exception(err)
            if not isinstance(err, Exception):
                raise
        return future


@dataclass
class _Channel:
    """The parent's end of the progress queue: `sink` goes to workers, `drain` reads it."""

    sink: Sink
    drain: Callable[[], list[Any]]
    health: Callable[[], str | None] = lambda: None  # why no drive can finish any more


def _drain_queue(q: Any) -> list[Any]:
    items = []
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            return items


@contextmanager
def _local(workers: int) -> Iterator[tuple[Executor, _Channel]]:
    if workers <= 1:
        q: queue.Queue[Any] = queue.Queue()
        yield SerialExecutor(), _Channel(q, lambda: _drain_queue(q))
        return
    # spawn, not fork: the parent runs threads (progress), which fork does not copy safely
    context = multiprocessing.get_context("spawn")
    counter = context.Value("i", 0)
    pool_ = ProcessPoolExecutor(
        workers, mp_context=context, initializer=_pin_worker, initargs=(counter,)
    )
    with context.Manager() as manager, pool_ as pool:
        mq = manager.Queue()
        yield pool, _Channel(mq, lambda: _drain_queue(mq))


def _pin_worker(counter: Any) -> None:
    """Give each local worker process a CPU of its own (round-robin over the allowed ones).

    A drive's pass runs its reader, frame-preparation and detector threads under one GIL; left free,
    the OS moves them between CPUs and two workers slow each other down (measured: two
    unpinned extractions each 26% slower than one alone, pinned 5%). Pinned before torch
    is imported, OpenMP also sizes the detector's thread pool to that CPU.
    """
    if not hasattr(os, "sched_setaffinity"):
        return
    with counter.get_lock():
        k = counter.value
        counter.value += 1
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) > 1:
        os.sched_setaffinity(0, {cpus[k % len(cpus)]})


@dataclass(frozen=True)
class DaskSink:
    """A worker's end of a `distributed.Queue`, sent by name: the queue object itself does
    not survive the scheduler deserialising the task."""

    name: str

    def put(self, item: Any) -> Any:
        """Put ITEM on the named `distributed.Queue`, through the worker's client."""
        distributed: Any = importlib.import_module("distributed")
        return distributed.Queue(self.name).put(item)  # the worker's own client


@contextmanager
def _dask(address: str) -> Iterator[tuple[Executor, _Channel]]:
    distributed: Any = importlib.import_module("distributed")  # only for --scheduler
    try:
        client = distributed.Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as err:
        raise ExtractError(
            f"{address}: cannot reach a Dask scheduler ({err}); start one with `dask scheduler` "
            "and give its address, e.g. tcp://host:8786"
        ) from None
    with client:
        name = f"csc-extract-{uuid.uuid4().hex}"
        dq = distributed.Queue(name, client=client)
        yield client.get_executor(pure=False), _Channel(DaskSink(name), lambda: dq.get(batch=True))


@contextmanager
def _slurm(
    cfg: ClusterConfig, out: Path, say: Callable[[str], None]
) -> Iterator[tuple[Executor, _Channel]]:
    from csc.extract.slurm import slurm_cluster  # noqa: PLC0415  (only for --cluster slurm)

    with slurm_cluster(cfg, out, say=say) as jobs, _dask(jobs.address) as (executor, channel):
        channel.health = jobs.health
        yield executor, channel


def _executor(
    workers: int,
    scheduler: str | None,
    cluster: ClusterConfig,
    out: Path,
    say: Callable[[str], None],
) -> Any:
    if cluster.kind == "slurm":
        return _slurm(cluster, out, say)
    return _dask(scheduler) if scheduler else _local(workers)


HEALTH_EVERY_S = 5.0


def _collect(
    futures: dict[Future[DriveResult], DriveTask], channel: _Channel
) -> Iterator[tuple[DriveTask, DriveResult]]:
    """Each task with its result as it finishes; when the channel's health says no drive
    can finish any more (every SLURM job ended), the tasks left fail with that reason."""
    pending, checked = set(futures), time.monotonic()
    while pending:
        done, pending = futures_wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
        for future in done:
            try:
                yield futures[future], future.result()
            except Exception as err:  # a worker process or Dask worker died
                yield futures[future], _failed(futures[future], err)
        if pending and time.monotonic() - checked >= HEALTH_EVERY_S:
            checked = time.monotonic()
            why = channel.health()
            if why is not None:
                for future in pending:
                    task = futures[future]
                    yield (
                        task,
                        DriveResult(drive_name(task.path), str(task.path), FAILED, error=why),
                    )
                return


class _Poller(threading.Thread):
    """Moves progress events from the channel to the view until stopped."""

    def __init__(self, channel: _Channel, view: View | None) -> None:
        super().__init__(name="csc-progress", daemon=True)
        self.channel, self.view = channel, view
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(0.2):
            self.poll()

    def poll(self) -> None:
        try:
            events = self.channel.drain()
        except Exception as err:  # progress is best effort
            log.debug("progress channel: %s", err)
            return
        if self.view is not None:
            for event in events:
                self.view.event(event)


def plan_tasks(
    paths: Sequence[Path], *, out: Path, config: Config, options: ExtractOptions
) -> list[DriveTask]:
    """One task per drive found; two drives may not share a name (they share a folder)."""
    drives = find_drives(paths)
    seen: dict[str, Path] = {}
    for path in drives:
        name = drive_name(path)
        if name in seen:
            raise ExtractError(
                f"{path}: drive name {name!r} is also {seen[name]}'s; both would write "
                f"{out / name}, so extract them with different --out folders"
            )
        seen[name] = path
    tasks = [DriveTask(p, out / drive_name(p), config, options) for p in drives]
    check_output(paths, out, tasks)
    return tasks


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or path.is_relative_to(folder)


def check_output(paths: Sequence[Path], out: Path, tasks: Sequence[DriveTask]) -> None:
    """Refuse an output folder inside the inputs: csc never writes into what it reads."""
    out_r = out.resolve()
    for given in paths:
        real = given.resolve()
        if real.is_dir() and _inside(out_r, real):
            raise ExtractError(
                f"{out}: the output folder is inside the input folder {given}; give an --out "
                "outside the bags (csc never writes into its inputs)"
            )
    for task in tasks:
        folder, bag = task.folder.resolve(), task.path.resolve()
        if _inside(folder, bag) or _inside(bag, folder):
            raise ExtractError(
                f"{task.folder}: the drive's output folder would be its input {task.path}; "
                "give an --out outside the bags"
            )


def _failed(task: DriveTask, err: BaseException) -> DriveResult:
    why = f"the worker running it was lost ({type(err).__name__}: {err})"
    return DriveResult(drive_name(task.path), str(task.path), FAILED, error=why)


def extract(
    paths: Sequence[Path],
    *,
    out: Path,
    config: Config,
    options: ExtractOptions | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    view: View | None = None,
    say: Callable[[str], None] = log.info,
) -> list[DriveResult]:
    """Extract every drive under `paths` into `out/<drive>/`; one result per drive, in order.

    A drive that fails is reported in its result and does not stop the others.
    """
    options = options or ExtractOptions()
    for flag, given in (("--weights", options.weights), ("--cfg", options.cfg)):
        if config.extract.detect and given is not None and not given.is_file():
            raise ExtractError(f"{given}: no such file (given as {flag})")
    tasks = plan_tasks(paths, out=out, config=config, options=options)
    results: dict[Path, DriveResult] = {}
    if view is not None:
        view.begin(len(tasks))
    try:
        executor_ = _executor(min(workers, len(tasks)), scheduler, config.cluster, out, say)
        with executor_ as (executor, channel):
            poller = _Poller(channel, view)
            poller.start()
            try:
                futures = {
                    executor.submit(run_drive, replace(t, sink=channel.sink)): t for t in tasks
                }
                for task, result in _collect(futures, channel):
                    poller.poll()
                    results[task.path] = result
                    if view is not None:
                        view.result(result)
            finally:
                poller.stopped.set()
                poller.join()
    finally:
        if view is not None:
            view.end()
    return [results[t.path] for t in tasks]

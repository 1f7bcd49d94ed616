"""Benchmark of `csc extract --scheduler` on a real Dask cluster of this machine.

A real `dask scheduler` and `dask worker --nthreads 1 --preload csc.dask_preload` processes
(no nanny; the preload imports torch and csc's extraction as the worker starts), extracting
synthetic USyd drives with YOLOv3-tiny at camera_hz 5 and the fusion stage on:

* one worker on one CPU (its process pinned to CPU 0, as a SLURM job with
  `--cpus-per-task 1` is; csc's budget follows: 1 thread) on 2 and on 4 drives: the
  baseline of the targets;
* one worker on both CPUs, at one thread per drive (`--threads-per-drive 1`: its reader,
  frame-preparation and fusion threads still use part of the second core) and at its own
  budget (both cores), on 2 drives;
* two workers (the budget gives each drive 1 thread, pinned to its own CPU) on 2 and 4;
* the local `--workers 2` pool on the same 2 drives;
* the machine's own ceiling: two plain `csc extract --threads-per-drive 1` processes, each
  pinned to its own CPU, against one alone. No scheduler can beat it; on this project's
  shared 2-vCPU machine it measured 1.83 to 2.05 (and once 2.38, the host's speed moving).

Times count from the first task's start (the cluster is up and its workers connected; each
worker loads the detector in its first task, as a local pool worker does; the local pool's
times include its workers' start and imports). The
compared configurations run `--rounds` times (default 3), each on a fresh cluster, one
worker and two side by side in time; each ratio is the median of the rounds' ratios (the
shared machine's speed drifts by 20-30 % over minutes). Targets: two workers >= 1.6x one
worker and >= 0.95x the local pool; on 4 drives the speed-up within 10 % of the 2-drive one.
The drives (`--seconds` long, default 20) are written once into `.bench/cluster/`.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from csc.config import Config
from csc.extract import ExtractOptions, extract_drives
from csc.synth import SynthParams
from csc.synth.cache import synthesized

ROOT = Path(__file__).resolve().parents[1]
PRELOAD = ("--preload", "csc.dask_preload")  # as docs/cluster.md's recipes start workers
CACHE = ROOT / ".bench" / "cluster"


def bags(seconds: float, n: int) -> list[Path]:
    """N synthetic USyd drives of SECONDS each (cached), each in its own week folder."""
    out = []
    for k in range(n):
        week = CACHE / f"{seconds:g}s" / f"Week{k + 1}"
        stem = f"2018-03-{22 + k:02d}-10-00-00_Dataset_year"
        synthesized(
            week,
            minutes=seconds / 60,
            seed=100 + k,
            params=SynthParams(stem=stem, start_m=150.0 * k),
        )
        out.append(week)
    return out


@contextmanager
def cluster(workers: int, cpus: set[int] | None = None) -> Iterator[str]:
    """A `dask scheduler` and WORKERS `dask worker --nthreads 1 --no-nanny` processes, each
    worker process pinned to CPUS where given (as a SLURM job's `--cpus-per-task` is)."""
    folder = CACHE / "run"
    folder.mkdir(parents=True, exist_ok=True)
    scheduler_file = folder / "scheduler.json"
    scheduler_file.unlink(missing_ok=True)
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [*dask, "--scheduler-file", str(scheduler_file), "--no-dashboard", "--port", "0"],
            **quiet,  # type: ignore[call-overload]
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        worker = [sys.executable, "-m", "distributed.cli.dask_worker", address]
        for _ in range(workers):
            procs.append(
                subprocess.Popen(
                    [*worker, "--nthreads", "1", "--no-nanny", "--no-dashboard", *PRELOAD],
                    preexec_fn=None if cpus is None else lambda: os.sched_setaffinity(0, cpus),  # noqa: PLW1509
                    **quiet,  # type: ignore[call-overload]
                )
            )
        distributed: Any = importlib.import_module("distributed")
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # a worker still closing: it holds nothing
                proc.kill()
                proc.wait()


def extract_seconds(
    drives: Sequence[Path],
    *,
    workers: int = 1,
    scheduler: str | None = None,
    threads: int | None = None,
) -> float:
    """Seconds of one `extract_drives` over DRIVES into a fresh folder (every drive done)."""
    out = CACHE / "out"
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    results = extract_drives(
        list(drives),
        out=out,
        config=Config(),
        options=ExtractOptions(threads_per_drive=threads),
        workers=workers,
        scheduler=scheduler,
    )
    seconds = time.perf_counter() - start
    bad = [r for r in results if r.status != "done"]
    if bad:
        raise SystemExit(f"bench.cluster: {bad[0].drive}: {bad[0].status} {bad[0].error}")
    budgets = sorted({r.threads for r in results})
    print(f"    {len(drives)} drives, {seconds:.1f} s; {'; '.join(budgets)}", flush=True)
    return seconds


def _pinned_extract(drive: Path, cpu: int, out: Path) -> subprocess.Popen[bytes]:
    """`csc extract DRIVE --threads-per-drive 1` in its own process, pinned to CPU."""
    cli = Path(sys.executable).with_name("csc")
    cmd = [str(cli), "extract", str(drive), "--out", str(out), "--threads-per-drive", "1"]
    return subprocess.Popen(
        [*cmd, "--force"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=lambda: os.sched_setaffinity(0, {cpu}),  # noqa: PLW1509
    )


def machine_ceiling(drives: Sequence[Path]) -> float:
    """What 2 cores give 2 independent drives here: two plain `csc extract` processes, each
    pinned to its own CPU at one thread, against one of them alone (no Dask at all)."""
    out = CACHE / "ceiling"
    shutil.rmtree(out, ignore_errors=True)
    _pinned_extract(drives[0], 0, out / "warm-up").wait()  # page cache, imports
    start = time.perf_counter()
    _pinned_extract(drives[0], 0, out / "alone").wait()
    alone = time.perf_counter() - start
    start = time.perf_counter()
    procs = [_pinned_extract(d, cpu, out / f"pair{cpu}") for cpu, d in enumerate(drives[:2])]
    for proc in procs:
        proc.wait()
    pair = time.perf_counter() - start
    ceiling = 2 * alone / pair
    print(
        f"  machine: one pinned 1-thread `csc extract` alone {alone:.1f} s, two at once "
        f"{pair:.1f} s: 2 cores give {ceiling:.2f}x one",
        flush=True,
    )
    return ceiling


def _dask_seconds(drives: Sequence[Path], workers: int, cpus: set[int] | None = None) -> float:
    with cluster(workers, cpus=cpus) as address:
        return extract_seconds(drives, scheduler=address)


def one_round(two: Sequence[Path], four: Sequence[Path]) -> dict[str, float]:
    """The compared configurations once, each on a fresh cluster, side by side in time
    (1 worker then 2 on the same drives): seconds by configuration."""
    t: dict[str, float] = {}
    print("  dask, 1 worker on 1 CPU (its process pinned to CPU 0), then 2 workers; the local pool")
    t["one_2"] = _dask_seconds(two, 1, {0})
    t["two_2"] = _dask_seconds(two, 2)
    t["local_2"] = extract_seconds(two, workers=2)
    t["one_4"] = _dask_seconds(four, 1, {0})
    t["two_4"] = _dask_seconds(four, 2)
    return t


def unpinned_worker(two: Sequence[Path]) -> dict[str, float]:
    """One worker on both CPUs: at one thread per drive, and at its own budget."""
    t: dict[str, float] = {}
    print("  dask, 1 worker on both CPUs: 1 thread per drive (--threads-per-drive 1), its budget")
    with cluster(1) as address:
        t["loose_2"] = extract_seconds(two, scheduler=address, threads=1)
        t["whole_2"] = extract_seconds(two, scheduler=address)
    return t


def run(seconds: float, rounds: int) -> None:
    """The compared configurations ROUNDS times, then the ratios of each round (the shared
    machine's speed drifts by 20-30 % over minutes: each ratio is of two runs side by side)
    and their median against the targets."""
    two, four = bags(seconds, 2), bags(seconds, 4)
    print(
        f"  drives of {seconds:g} s, YOLOv3-tiny at 5 Hz, fusion on; {os.cpu_count()} cores;"
        f" {rounds} rounds"
    )
    ceiling = machine_ceiling(two) if len(os.sched_getaffinity(0)) >= 2 else float("nan")
    runs = []
    for k in range(rounds):
        print(f"  round {k + 1}:")
        runs.append(one_round(two, four))
    extra = unpinned_worker(two)
    s2 = [r["one_2"] / r["two_2"] for r in runs]
    s4 = [r["one_4"] / r["two_4"] for r in runs]
    local = [r["local_2"] / r["two_2"] for r in runs]
    m2, m4, ml = (float(np.median(v)) for v in (s2, s4, local))
    two_2 = float(np.median([r["two_2"] for r in runs]))
    rows: tuple[tuple[str, list[float], float, str, bool], ...] = (
        ("2 workers / 1 worker, 2 drives", s2, m2, ">= 1.6", m2 >= 1.6),
        ("2 workers / local --workers 2", local, ml, ">= 0.95", ml >= 0.95),
        (
            "2 workers / 1 worker, 4 drives",
            s4,
            m4,
            f"within 10 % of {m2:.2f}",
            abs(m4 / m2 - 1) <= 0.1,
        ),
        (
            "2 workers / 1 worker, 1 thread, both CPUs",
            [],
            extra["loose_2"] / two_2,
            "(no target)",
            True,
        ),
        ("2 workers / 1 worker at its budget", [], extra["whole_2"] / two_2, "(no target)", True),
        ("machine ceiling (2 pinned processes)", [], ceiling, "(no target)", True),
        ("2 workers / 1 worker, of the ceiling", [], m2 / ceiling, "(no target)", True),
    )
    print(f"  {'ratio (median of the rounds; each round)':<42} {'value':>6}  target")
    for name, each, value, target, ok in rows:
        rounds_ = f"  ({', '.join(f'{v:.2f}' for v in each)})" if each else ""
        print(f"  {name:<42} {value:>6.2f}  {target} {'ok' if ok else 'MISSED'}{rounds_}")


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m bench cluster [--seconds S] [--rounds N]`."""
    parser = argparse.ArgumentParser(prog="python -m bench cluster", description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each drive")
    parser.add_argument("--rounds", type=int, default=3, help="times each configuration runs")
    args = parser.parse_args(argv)
    run(args.seconds, args.rounds)
    return 0


if __name__ == "__main__":
    sys.exit(main())

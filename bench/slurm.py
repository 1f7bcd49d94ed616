"""Benchmark of `csc extract --cluster slurm` on a one-node SLURM of this machine.

`python -m bench slurm [--seconds 20] [--rounds 2]` starts a local SLURM
(bench.local_slurm: munge, slurmctld, slurmd; jobs bound to their CPUs), then extracts 2
synthetic USyd drives (YOLOv3-tiny at camera_hz 5, the fusion on; `.bench/cluster/`, shared
with `bench.cluster`) through `--cluster slurm`:

* on one one-CPU job (`[cluster] jobs = 1, cores = 1`): the drives one after the other;
* on two one-CPU jobs: one drive each, side by side.

Each run's start-up (seconds from the first sbatch to the first drive's start: the job
queued and started, the worker's imports and connection) is reported apart from the
extraction (from the first drive's start to the last drive's end). Target: two jobs
>= 1.5x one job on the extraction (the median of the rounds' ratios; the shared host's
speed drifts between runs), printed beside the machine's own ceiling (bench.cluster's: two
pinned one-thread `csc extract` processes against one; no scheduler can beat it). Skipped,
saying why, without slurm-wlm, munge or root.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench.cluster import bags, machine_ceiling
from bench.local_slurm import LocalSlurm, local_slurm
from csc.config import ClusterConfig, Config
from csc.extract import ProgressEvent, extract_drives
from csc.extract.report import DONE, DriveResult

OUT = Path(".bench") / "slurm"
TARGET = 1.5


class Clock:
    """A progress view that keeps when the first drive started."""

    def __init__(self) -> None:
        self.first_start: float | None = None

    def begin(self, total: int) -> None:
        """Nothing to do."""

    def event(self, event: ProgressEvent) -> None:
        """The first drive's start."""
        if self.first_start is None:
            self.first_start = time.perf_counter()

    def result(self, result: DriveResult) -> None:
        """Nothing to do."""

    def end(self) -> None:
        """Nothing to do."""


def timed(drives: Sequence[Path], jobs: int) -> tuple[float, float, list[str]]:
    """Extract DRIVES on JOBS one-CPU jobs: (start-up s, extraction s, the drives' jobs)."""
    out = OUT / f"jobs{jobs}"
    shutil.rmtree(out, ignore_errors=True)
    cluster = ClusterConfig(kind="slurm", jobs=jobs, cores=1, start_timeout_s=300)
    clock = Clock()
    start = time.perf_counter()
    results = extract_drives(
        drives, out=out / "data", config=Config(cluster=cluster), view=clock, say=lambda _m: None
    )
    end = time.perf_counter()
    bad = [r for r in results if r.status != DONE]
    if bad:
        raise SystemExit(f"bench.slurm: {bad[0].drive}: {bad[0].error}")
    first = clock.first_start or start
    return first - start, end - first, [r.slurm_job for r in results]


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench slurm", description=__doc__)
    parser.add_argument("--seconds", type=float, default=20.0, help="length of each drive")
    parser.add_argument("--rounds", type=int, default=2, help="times each configuration runs")
    args = parser.parse_args(list(argv))
    reason = LocalSlurm.unavailable()
    if reason is not None:
        print(f"slurm: skipped ({reason})")
        return 0
    drives = bags(args.seconds, 2)
    print(f"  2 drives of {args.seconds:g} s, YOLOv3-tiny at 5 Hz, fusion on; {args.rounds} rounds")
    ratios = []
    with local_slurm() as slurm:
        os.environ["SLURM_CONF"] = str(slurm.conf)
        for k in range(args.rounds):
            up1, one, jobs1 = timed(drives, 1)
            up2, two, jobs2 = timed(drives, 2)
            ratios.append(one / two)
            print(
                f"  round {k + 1}: 1 job {one:.1f} s (start-up {up1:.1f} s; jobs {jobs1}), "
                f"2 jobs {two:.1f} s (start-up {up2:.1f} s; jobs {jobs2}): {one / two:.2f}x"
            )
    median = float(np.median(ratios))
    if len(os.sched_getaffinity(0)) >= 2:
        ceiling = machine_ceiling(drives)
        print(f"  2 jobs / 1 job: {median / ceiling:.2f} of the machine's ceiling ({ceiling:.2f}x)")
    status = "PASS" if median >= TARGET else "FAIL"
    print(
        f"  {status}  2 one-CPU jobs / 1 one-CPU job, the extraction: {median:.2f}x "
        f"(median of {', '.join(f'{r:.2f}' for r in ratios)}; target >= {TARGET:g}x)"
    )
    return 0

"""`csc demo` (what `make demo` runs): the whole method end to end on synthetic drives.

Fetches the assets (YOLOv3-tiny weights, the person photos), synthesises a few drives of
the campus loop (both layouts, all three storages, different starts on the loop), extracts
them with the real detector and the fusion stage, then the rest of `csc run` (csc.run):
the profiles, the sanity check, a replay over a sweep of scales and every figure. Each
stage skips work already done (synth drives whose files exist, extracted drives whose
manifest matches), so an interrupted demo resumes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from csc import assets
from csc.config import LoadedConfig
from csc.run import RunResult
from csc.workspace import Workspace


@dataclass(frozen=True, slots=True)
class DemoDrive:
    """One synthetic drive of the demo and how it is written.

    Week folder, bag stem, seed, layout (`usyd` or `topics`), storage (`ros1`, `mcap` or
    `sqlite3`) and where on the campus loop it starts (m).
    """

    week: str
    stem: str
    seed: int
    layout: str
    storage: str
    start_m: float


DRIVES = (
    DemoDrive("Week1_2018-03-22", "2018-03-22-10-11-03_Dataset_year", 1, "usyd", "ros1", 0.0),
    DemoDrive("Week2_2018-03-29", "2018-03-29-14-02-47_Dataset_year", 2, "topics", "mcap", 260.0),
    DemoDrive("Week3_2018-04-05", "2018-04-05-09-45-12_Dataset_year", 3, "usyd", "sqlite3", 520.0),
)


@dataclass(frozen=True)
class DemoResult:
    """Where each stage of the demo wrote, the files `csc figures` wrote, and the wall time (s)."""

    bags: Path
    ws: Workspace
    written: tuple[Path, ...]
    seconds: float


def _synth_one(drive: DemoDrive, folder: Path, minutes: float) -> str:
    from csc.synth import SynthParams  # noqa: PLC0415
    from csc.synth.cache import synthesized  # noqa: PLC0415

    got = synthesized(
        folder,
        minutes=minutes,
        seed=drive.seed,
        layout=drive.layout,
        storage=drive.storage,
        params=SynthParams(stem=drive.stem, start_m=drive.start_m),
    )
    if got.reused:
        return f"{drive.week}: already synthesised"
    r = got.result
    kind = f"{drive.layout}/{drive.storage}"
    return f"{drive.week}: {r.duration_s:.0f} s {kind} drive in {r.seconds:.0f} s"


def run_demo(
    out: Path,
    *,
    minutes: float,
    workers: int,
    loaded: LoadedConfig,
    say: Callable[[str], None],
) -> DemoResult:
    """Run the whole demo into OUT: assets, synthetic drives of MINUTES each, `csc run`.

    WORKERS drives are synthesised and extracted at a time; SAY reports progress. Work already
    done is skipped. Raises CscError when a drive fails to extract (after all have been tried).
    """
    from csc.figures.build import DEFAULT_SCALES  # noqa: PLC0415
    from csc.run import run_method  # noqa: PLC0415

    start = time.perf_counter()
    say("1/5 assets: YOLOv3-tiny weights, cfg, class names and the person photos")
    assets.fetch(assets.ASSETS, say=say)
    bags = out / "bags"
    say(f"2/5 synth: {len(DRIVES)} drives of {minutes:g} min ({workers} at a time)")
    with ProcessPoolExecutor(max_workers=workers) as pool:
        jobs = [pool.submit(_synth_one, d, bags / d.week, minutes) for d in DRIVES]
        for job in jobs:
            say("  " + job.result())
    segments = bags / DRIVES[0].week / f"{DRIVES[0].stem}.segments.geojson"
    result = run_method(
        [bags],
        segments=segments,
        out=out,
        scales=DEFAULT_SCALES,
        loaded=loaded,
        workers=workers,
        say=say,
        steps=(3, 5),
    )
    say("5/5 tune: k and the path layer's margins fitted to the driver, per road type")
    written = result.written + tuned_into(result, loaded, say)
    return DemoResult(bags, result.ws, written, time.perf_counter() - start)


def tuned_into(
    run: RunResult, loaded: LoadedConfig, say: Callable[[str], None]
) -> tuple[Path, ...]:
    """`csc tune` on the drives RUN extracted, into its workspace's tune folder, its files
    included in RUN's figures."""
    from csc.figures.build import include_tune  # noqa: PLC0415
    from csc.segments import load_segments  # noqa: PLC0415
    from csc.settings import resolve  # noqa: PLC0415
    from csc.tune.report import target_line  # noqa: PLC0415
    from csc.tune.run import run_tune  # noqa: PLC0415

    ws = run.ws
    zones = load_segments(ws.segments_file)
    front = resolve(ws.drives(), loaded).front_camera
    result, _ = run_tune(ws, zones, loaded.config, camera=front, say=lambda m: say("  " + m))
    say(f"  {target_line(result)}")
    return tuple(include_tune(ws.tune, ws.data, ws.figures))

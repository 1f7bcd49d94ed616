"""`csc run`: the whole method over recorded drives in one command, resumable.

extract (every drive once: odometry, frames, persons, 3D pedestrians) → profiles (shared
+ semi-shared and regular) and the sanity check → replay over a sweep of scales → every
figure, into one output folder:

    OUT/data/        the extracted tables, one folder per drive (+ segments.geojson)
    OUT/profiles/    the speed profiles and the sanity fit
    OUT/replay/      the controller's timelines and metrics
    OUT/figures/     the paper's figures and tables, findings.md

(csc.workspace's layout; `csc tune` writes OUT/tune.)

An interrupted run resumes: extraction skips the drives whose manifest matches; the rest
is rebuilt from the tables (seconds). `csc demo` is this on synthetic drives.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from csc.config import LoadedConfig
from csc.errors import CscError
from csc.segments import load_segments
from csc.workspace import Workspace


@dataclass(frozen=True)
class RunResult:
    """The folders `run_method` filled and the figures it wrote."""

    ws: Workspace
    written: tuple[Path, ...]


def run_method(
    bags: Sequence[Path],
    *,
    segments: Path,
    out: Path,
    scales: Sequence[float],
    loaded: LoadedConfig,
    workers: int = 1,
    say: Callable[[str], None] = lambda _m: None,
    steps: tuple[int, int] = (1, 2),
) -> RunResult:
    """Extract BAGS into OUT/data, then profiles, sanity check, replay and figures.

    SEGMENTS is the GeoJSON of road-type zones (copied to OUT/data/segments.geojson, where
    the later commands find it). STEPS numbers the two stages in the messages (first, of).
    """
    from csc.extract import extract_drives  # noqa: PLC0415
    from csc.extract.progress import make_view, print_summary  # noqa: PLC0415
    from csc.extract.report import FAILED  # noqa: PLC0415
    from csc.figures.build import build_figures  # noqa: PLC0415
    from csc.settings import resolve  # noqa: PLC0415

    ws = Workspace.at(out)
    zones = load_segments(segments)  # a bad segments file fails before hours of extraction
    first, total = steps
    say(f"{first}/{total} extract: detector + fusion over every drive, one pass each")
    results = extract_drives(
        list(bags), out=ws.data, config=loaded.config, workers=workers, view=make_view(sys.stderr)
    )
    print_summary(results, sys.stderr)
    failed = [r for r in results if r.status == FAILED]
    if failed:
        raise CscError("extraction failed: " + "; ".join(f"{r.drive}: {r.error}" for r in failed))
    if segments.resolve() != ws.segments_file.resolve():
        shutil.copyfile(segments, ws.segments_file)
    ks = ", ".join(f"{k:g}" for k in scales)
    say(f"{first + 1}/{total} figures: profiles, sanity check, replay over k = {ks}, every figure")
    settings = resolve(ws.drives(), loaded)
    for note in settings.notes:
        say("  " + note)
    written = build_figures(
        ws,
        zones,
        loaded.config,
        camera=settings.front_camera,
        scales=scales,
        tune=False,
        say=lambda m: say("  " + m),
    )
    return RunResult(ws, tuple(written))

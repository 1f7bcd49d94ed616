"""Benchmark of `csc render`: frames rendered per second against the drive's camera rate.

A synthetic drive through the shared space (USyd layout: bag + H.264 video, 960x604
camera at 10 Hz, VLP-16 at 10 Hz) is written and extracted once into .bench/render (the
extraction's manifest makes reruns skip it), then the whole drive is rendered `--runs`
times to a temporary MP4 (960 px wide, frames at the extraction's `camera_hz`). Printed:
render fps, the extraction's frame rate, x real time (seconds of drive per wall second,
the target is >= 4 on 2 cores), and the export's time for comparison. Wall times on a
shared machine are noisy: the best run is the one to quote.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CACHE = ROOT / ".bench" / "render"
STEM = "2018-04-12-10-00-00_Dataset_year"
SHARED_M = 410.0  # into the shared stretch of the synthetic loop


def drive_folder(seconds: float) -> Path:
    """The extracted benchmark drive of SECONDS (written and extracted on first use)."""
    from csc.config import Config  # noqa: PLC0415
    from csc.extract import extract_drives  # noqa: PLC0415
    from csc.synth import SynthParams  # noqa: PLC0415
    from csc.synth.cache import synthesized  # noqa: PLC0415
    from csc.workspace import Workspace  # noqa: PLC0415

    root = CACHE / f"{seconds:g}s"
    bags, ws = root / "bags", Workspace.at(root)
    data = ws.data
    drive = synthesized(
        bags,
        minutes=seconds / 60,
        seed=5,
        layout="usyd",
        params=SynthParams(start_m=SHARED_M, stem=STEM),
    ).result
    (done,) = extract_drives([drive.bag], out=data, config=Config())
    if done.status not in ("done", "skipped"):
        raise SystemExit(f"bench.render: extraction failed: {done.error}")
    shutil.copyfile(drive.segments, ws.segments_file)
    return data / STEM


def run(seconds: float, runs: int, width: int) -> None:
    from csc.config import Config  # noqa: PLC0415
    from csc.playback.export import export_drive  # noqa: PLC0415
    from csc.playback.inputs import load_drive_view  # noqa: PLC0415
    from csc.playback.render import STRIP_HEIGHT, render_drive  # noqa: PLC0415

    folder = drive_folder(seconds)
    start = time.perf_counter()
    view = load_drive_view(folder, Config())
    load_s = time.perf_counter() - start
    camera_hz = view.config.detector.camera_hz
    print(
        f"csc render benchmark: {seconds:g} s synthetic drive (USyd layout), {len(view.frames)} "
        f"frames at {camera_hz:g} Hz, {width} px wide; tables and replay loaded in {load_s:.2f} s"
    )
    print(f"  {'run':>3} {'frames':>6} {'wall_s':>7} {'render_fps':>10} {'x_real_time':>11}")
    best = 0.0
    with tempfile.TemporaryDirectory(prefix="csc-bench-render-") as tmp:
        for k in range(runs):
            r = render_drive(view, Path(tmp) / "drive.mp4", width=width)
            fps = r.frames / r.seconds
            best = max(best, r.realtime)
            print(f"  {k + 1:>3} {r.frames:>6} {r.seconds:>7.2f} {fps:>10.1f} {r.realtime:>11.1f}")
        size = r.width, r.height
        start = time.perf_counter()
        export = export_drive(view, Path(tmp) / "view.mcap")
        export_s = time.perf_counter() - start
    print(
        f"best: {best:.1f}x real time (target >= 4x) at {size[0]}x{size[1]} "
        f"(camera {size[0]}x{size[1] - STRIP_HEIGHT} + strip); camera rate {camera_hz:g} Hz"
    )
    n = sum(export.messages.values())
    print(f"csc export of the same drive: {n} messages in {export_s:.2f} s")


def main(argv: Sequence[str]) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench render", description=__doc__)
    parser.add_argument("--seconds", type=float, default=30.0, help="length of the drive")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--width", type=int, default=960)
    args = parser.parse_args(list(argv))
    run(args.seconds, args.runs, args.width)


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])

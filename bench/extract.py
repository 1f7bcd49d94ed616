"""Benchmark of `csc extract` (`make bench`, issue 5).

What it measures, and why:

* Throughput with detection off: csc's extraction of one drive (one pass, odometry /
  GPS / scan rows, frame subsampling, table writes) against a bare rosbags pass that
  deserialises the same topics. Target: csc / bare >= 0.5.
* Peak memory of an extraction in a fresh process (detection off, and on when the
  detector is available), on a drive and on one of half its length. Target <= 1.5 GiB.
* Two local workers on two drives against one worker (detection off, pool start-up
  included). Target >= 1.6x. The drives are the reader benchmark's 40-minute odometry +
  GPS drive under two names (hard links), so the work is the pass, not the page cache.
* With YOLOv3-tiny at camera_hz 5 and the fusion stage on every lidar scan: the real-time
  factor (drive seconds / extraction seconds) of a 10-minute `csc synth` drive (USyd
  layout: bag + H.264 video, VLP-16 at 10 Hz, 960x604 camera at 10 Hz), written once into
  `.bench/synth-10min/` (5.5 GB). Target >= 2.

The bags are the synthetic USyd-like drives of bench.reader, cached in `.bench/`.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from bench.reader import (
    CACHE,
    MB,
    ROOT,
    Assets,
    BagSpec,
    _status_mb,
    bag_specs,
    bare_pass,
    csc_topics,
    disk_bytes,
    ensure_bag,
    machine_line,
    make_assets,
    small_specs,
    synth_drive_in,
)
from csc.config import Config, ExtractConfig
from csc.extract import ExtractOptions, extract_drive, extract_drives
from csc.extract.pedestrians import FusionStage

TARGET_RATIO, TARGET_SPEEDUP, TARGET_RTF, TARGET_PEAK_MB = 0.5, 1.6, 2.0, 1.5 * 1024**3 / MB


def _best(fn: object, runs: int) -> float:
    best = float("inf")
    for _ in range(runs):
        start = time.perf_counter()
        fn()  # type: ignore[operator]
        best = min(best, time.perf_counter() - start)
    return best


def throughput(path: Path, runs: int) -> None:
    topics = csc_topics(path)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)

        def csc() -> None:
            extract_drive(path, folder=out, config=Config(), detector=None)

        bare_pass(path, topics)
        csc()  # warm-up
        bare_s = _best(lambda: bare_pass(path, topics), runs)
        csc_s = _best(csc, runs)
    size = disk_bytes(path) / MB
    ratio = bare_s / csc_s
    verdict = "ok" if ratio >= TARGET_RATIO else "BELOW TARGET"
    print(f"\nthroughput, detection off (best of {runs}; {path.name}, {size:.0f} MB)")
    print(f"  bare rosbags pass     {bare_s:7.3f} s {size / bare_s:8.1f} MB/s")
    print(f"  csc extract --no-detect {csc_s:5.3f} s {size / csc_s:8.1f} MB/s")
    print(f"  csc / bare            {ratio:7.2f}   (target >= {TARGET_RATIO}: {verdict})")


def child_main(path: Path, detect: bool) -> None:
    """In a fresh process: one extraction, then the peak RSS (and the RSS before it)."""
    config = Config(extract=ExtractConfig(detect=detect))
    detector = None
    if detect:
        from csc.detect import load_detector  # noqa: PLC0415  (bench only, when asked)

        detector = load_detector(config.detector)
    Path("/proc/self/clear_refs").write_text("5")
    baseline = _status_mb("VmRSS")
    with tempfile.TemporaryDirectory() as tmp:
        extract_drive(path, folder=Path(tmp), config=config, detector=detector)
    print(json.dumps({"baseline_mb": baseline, "peak_mb": _status_mb("VmHWM")}))


def peak_memory(paths: Sequence[Path], detect: bool) -> None:
    for path in paths:
        cmd = [sys.executable, "-m", "bench.extract", "--child", str(path)]
        cmd += ["--detect"] if detect else []
        out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
        mem = json.loads(out.stdout.strip().splitlines()[-1])
        verdict = "ok" if mem["peak_mb"] <= TARGET_PEAK_MB else "ABOVE TARGET"
        print(
            f"  {'detect' if detect else 'no-detect':<9} {path.name:<26}"
            f" {disk_bytes(path) / MB:7.1f} MB"
            f"  baseline {mem['baseline_mb']:7.1f}  peak {mem['peak_mb']:7.1f} MB  ({verdict})"
        )


def workers_speedup(source: Path, tiny: Path) -> None:
    """2 workers vs 1 on 2 drives; the pool's start-up is measured apart on 2 tiny drives.

    `--workers 2` starts 2 spawned processes (and a manager for the progress queue), each
    importing csc: a fixed cost per run, paid once however many drives follow. The
    parallel speed-up is the drives' time without it.
    """
    folder = CACHE / "extract-workers"
    folder.mkdir(parents=True, exist_ok=True)

    def copies(path: Path) -> list[Path]:
        out = []
        for k in (1, 2):
            link = folder / f"{path.stem}-copy{k}{path.suffix}"
            if not link.exists():
                os.link(path, link)
            out.append(link)
        return out

    drives, tinies = copies(source), copies(tiny)
    config = Config(extract=ExtractConfig(detect=False))
    options = ExtractOptions(force=True)

    def timed(paths: list[Path], workers: int) -> float:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            results = extract_drives(
                paths, out=Path(tmp), config=config, options=options, workers=workers
            )
            seconds = time.perf_counter() - start
        assert all(r.status == "done" for r in results), results
        return seconds

    one = timed(drives, 1)
    two = timed(drives, 2)
    startup = timed(tinies, 2) - timed(tinies, 1)
    speedup = one / max(two - startup, 1e-9)
    verdict = "ok" if speedup >= TARGET_SPEEDUP else "BELOW TARGET"
    print(f"\n2 drives ({source.name} twice), detection off")
    print(f"  1 worker   {one:7.2f} s")
    print(f"  2 workers  {two:7.2f} s   (speed-up {one / two:.2f} with the pool's start-up)")
    print(f"  pool start-up (2 spawned workers, measured on 2 tiny drives) {startup:.2f} s")
    print(f"  speed-up without the start-up {speedup:.2f} (target >= 1.6: {verdict})")


def tiny_drive(assets: Assets) -> Path:
    """Two seconds of odometry: a drive that costs nothing but the pool's start-up."""
    spec = BagSpec("odom-tiny", "ros1", 2.0, small=True)
    ensure_bag(spec, assets)
    return spec.path


def synth_drive(minutes: float) -> Path:
    """The detection drive: a `csc synth` drive of MINUTES, cached."""
    stem = "2018-05-24-10-00-00_Dataset_year"
    return synth_drive_in(CACHE / f"synth-{minutes:g}min", minutes=minutes, seed=11, stem=stem)


def detection_rtf(path: Path, duration_s: float) -> None:
    from csc.detect import load_detector  # noqa: PLC0415

    config = Config()
    detector = load_detector(config.detector)
    with tempfile.TemporaryDirectory() as tmp:
        out = extract_drive(
            path, folder=Path(tmp), config=config, detector=detector, scan_stage=FusionStage(config)
        )
    t = out.timings
    rtf = duration_s / t.total_s
    verdict = "ok" if rtf >= TARGET_RTF else "BELOW TARGET"
    print(
        f"\nwith detection ({config.detector.model}, camera_hz {config.detector.camera_hz:g}, "
        f"{config.detector.device}): {path.name}, {duration_s / 60:g} min"
    )
    print(
        f"  {out.counts['frames']} frames in {t.total_s:.1f} s (read {t.read_s:.1f}, frame "
        f"preparation {t.decode_s:.1f}, detect {t.detect_s:.1f} s busy): "
        f"{t.detect_s / max(out.counts['frames'], 1) * 1e3:.0f} ms/frame"
    )
    print(f"  real-time factor {rtf:.2f} (target >= {TARGET_RTF}: {verdict})")


def detector_available() -> bool:
    try:
        from csc.assets import is_fetched  # noqa: PLC0415

        return bool(is_fetched("yolov3-tiny.weights"))
    except (ImportError, KeyError):
        return False


def run(args: argparse.Namespace) -> None:
    start = time.perf_counter()
    print("csc extract benchmark (issue 5)")
    print(f"machine  {machine_line()}")
    assets = make_assets()
    full, half = bag_specs(args.mb, assets, mcap=False)
    _, long = small_specs()
    for spec in (full, half, long):
        ensure_bag(spec, assets)
    throughput(full.path, args.runs)
    detect = detector_available() and args.detect_minutes > 0
    print("\npeak RSS, one fresh process per extraction (MB; baseline = after imports)")
    peak_memory([full.path, half.path], detect=False)
    if detect:
        peak_memory([full.path, half.path], detect=True)
    workers_speedup(long.path, tiny_drive(assets))
    if detect:
        drive = synth_drive(args.detect_minutes)
        detection_rtf(drive, args.detect_minutes * 60)
    else:
        print("\nwith detection: skipped (needs `csc models fetch`; --detect-minutes 0 skips it)")
    print(f"\nbenchmark wall time {time.perf_counter() - start:.1f} s")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m bench.extract", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument(
        "--mb", type=float, default=300, help="size of the full drive (default 300)"
    )
    parser.add_argument("--runs", type=int, default=3, help="timed runs per pass (default 3)")
    parser.add_argument(
        "--detect-minutes", type=float, default=10, help="length of the detection drive (0: skip)"
    )
    parser.add_argument(
        "--realistic",
        action="store_true",
        help="instead: the drive at the car's rates (python -m bench.realistic --help)",
    )
    parser.add_argument("--child", type=Path, help=argparse.SUPPRESS)
    parser.add_argument("--detect", action="store_true", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if "--realistic" in argv:  # the drive at the car's rates
        from bench import realistic  # noqa: PLC0415

        return realistic.main(argv)
    args = parse_args(argv)
    if args.child:
        child_main(args.child, args.detect)
    else:
        run(args)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

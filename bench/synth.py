"""Benchmark of `csc synth` (`make bench`, issue 3): synth time per drive length, peak memory.

Each drive is written in a fresh process (USyd layout, ROS1, into a temporary folder
that is removed afterwards), which reports its CPU time, wall time and peak RSS. The
target: a 10-minute drive in under 10 minutes of CPU (ratio < 1), and a peak RSS that
does not grow with the drive's length. Default lengths are 1 and 2 minutes; `--long`
adds 10 (a 5.5 GB bag: the lidar alone is 9 MB/s, as on the real car).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _status_mb(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) * 1024 / 1e6
    raise RuntimeError(f"/proc/self/status has no {key}")


def child_main(minutes: float, storage: str) -> None:
    """In the fresh process: one drive, then its timings and peak RSS as JSON."""
    from csc.synth import synthesize  # noqa: PLC0415 - the child times its own imports

    with tempfile.TemporaryDirectory(prefix="csc-bench-synth-") as tmp:
        cpu0, wall0 = time.process_time(), time.perf_counter()
        result = synthesize(Path(tmp), minutes=minutes, seed=0, layout="usyd", storage=storage)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        size = sum(p.stat().st_size for p in Path(tmp).rglob("*") if p.is_file())
    print(
        json.dumps(
            {
                "drive_s": result.duration_s,
                "cpu_s": cpu,
                "wall_s": wall,
                "peak_mb": _status_mb("VmHWM"),
                "bytes": size,
            }
        )
    )


def measure(minutes: float, storage: str) -> dict[str, float]:
    cmd = [sys.executable, "-m", "bench.synth", "--child", str(minutes), "--storage", storage]
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def run(lengths: Sequence[float], storage: str) -> None:
    print("csc synth benchmark (issue 3): USyd layout, 960x604 camera at 10 Hz, VLP-16 at 10 Hz")
    head = ("drive", "cpu s", "wall s", "cpu/drive", "peak MB", "output MB")
    print("  " + " ".join(f"{h:>{w}}" for h, w in zip(head, (8, 8, 8, 10, 9, 10), strict=True)))
    rows = []
    for minutes in lengths:
        r = measure(minutes, storage)
        rows.append(r)
        print(
            f"  {r['drive_s']:7.0f}s {r['cpu_s']:8.1f} {r['wall_s']:8.1f} "
            f"{r['cpu_s'] / r['drive_s']:10.2f} {r['peak_mb']:9.1f} {r['bytes'] / 1e6:10.1f}"
        )
    worst = max(r["cpu_s"] / r["drive_s"] for r in rows)
    print(f"  worst cpu/drive ratio {worst:.2f} (target < 1: {'ok' if worst < 1 else 'MISSED'})")
    if len(rows) > 1:
        print(
            f"  peak RSS, longest / shortest drive: {rows[-1]['peak_mb'] / rows[0]['peak_mb']:.2f}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.synth", description=__doc__)
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 2.0])
    parser.add_argument("--long", action="store_true", help="also a 10-minute drive")
    parser.add_argument("--storage", default="ros1", choices=("ros1", "mcap", "sqlite3"))
    parser.add_argument("--child", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        child_main(args.child, args.storage)
        return 0
    run([*args.minutes, *([10.0] if args.long else [])], args.storage)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

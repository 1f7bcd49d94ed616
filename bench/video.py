"""`python -m bench video`: reading a damaged USyd video against reading the intact one.

A camera-like H.264 stream (libx264, `zerolatency`, 10 Hz, an IDR every 12 frames;
640x400, or `--size 1920x1208` as the USyd cameras record) is written once; copies of it
are damaged (64 bytes flipped at 8 places spread over the file) and cut (at 60 %). Each is
read by csc's `VideoCursor` frame by frame, as extraction reads it (every frame converted
to BGR); the figure is the damaged read's time over the intact read's (target: ≤ 1.2×).
PyAV's own demuxer and decoder over the intact file (in as many threads as csc's video
decode) is timed too, for what csc's Annex-B splitting costs over it (target: ≤ 1.05× at 1920x1208).
The four reads take turns, `--runs` rounds; each figure is the best of its rounds.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import av
import cv2
import numpy as np

from csc.bags.video import VideoCursor
from csc.bags.writer import H264Writer

GOP = 12


def write_video(path: Path, frames: int, width: int = 640, height: int = 400) -> None:
    """A moving smooth texture, an IDR (with SPS / PPS) every GOP frames, no scene cuts."""
    rng = np.random.default_rng(0)
    small = rng.integers(0, 255, (height // 16, width // 8, 3), dtype=np.uint8)
    texture = np.asarray(
        cv2.resize(small, (width * 2, height), interpolation=cv2.INTER_CUBIC), np.uint8
    )
    with H264Writer(path, width=width, height=height, fps=10, gop=GOP) as video:
        for k in range(frames):
            video.write(texture[:, 4 * k % width : 4 * k % width + width])


def read_csc(path: Path, frames: int) -> int:
    cursor = VideoCursor(path)
    kept = 0
    try:
        for k in range(frames):
            decoded = cursor.seek(k)
            if decoded is not None and decoded.frame is not None:
                decoded.frame.to_ndarray(format="bgr24")
                kept += 1
    finally:
        cursor.close()
    return kept


def read_pyav(path: Path, frames: int) -> int:
    """PyAV's own demuxer and decoder, in as many threads as csc's video decode (the baseline)."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        return sum(1 for f in container.decode(stream) if f.to_ndarray(format="bgr24") is not None)


def best(fns: dict[str, Callable[[], int]], runs: int) -> dict[str, tuple[float, int]]:
    """Best time and frames kept of each of FNS, over RUNS rounds that run each once in
    turn (so that a machine's load drifting between them hits them all alike)."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    kept: dict[str, int] = {}
    for _ in range(runs):
        for name, fn in fns.items():
            start = time.perf_counter()
            kept[name] = fn()
            times[name].append(time.perf_counter() - start)
    return {name: (min(times[name]), kept[name]) for name in fns}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench video", description=__doc__)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--size", default="640x400", help="WIDTHxHEIGHT (even numbers)")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        intact = Path(tmp) / "intact.h264"
        write_video(intact, args.frames, width, height)
        data = intact.read_bytes()
        damaged = Path(tmp) / "damaged.h264"
        out = bytearray(data)
        rng = random.Random(0)
        for i in range(8):
            at = len(data) * (2 * i + 1) // 16
            for j in range(at, at + 64):
                out[j] ^= rng.randrange(1, 256)
        damaged.write_bytes(bytes(out))
        cut = Path(tmp) / "cut.h264"
        cut.write_bytes(data[: len(data) * 6 // 10])
        n = args.frames
        timed = best(
            {
                "intact": lambda: read_csc(intact, n),
                "damaged": lambda: read_csc(damaged, n),
                "cut": lambda: read_csc(cut, n),
                "pyav": lambda: read_pyav(intact, n),
            },
            args.runs,
        )
        (t_intact, k_intact), (t_damaged, k_damaged) = timed["intact"], timed["damaged"]
        (t_cut, k_cut), (t_pyav, _) = timed["cut"], timed["pyav"]
    mb = len(data) / 1e6
    print(f"video: {n} frames {width}x{height}, {mb:.1f} MB, best of {args.runs}")
    print(f"  intact  (csc):   {t_intact:.3f} s, {k_intact} frames kept")
    print(f"  damaged (csc):   {t_damaged:.3f} s, {k_damaged} frames kept")
    print(f"  cut 60% (csc):   {t_cut:.3f} s, {k_cut} frames kept")
    print(f"  intact (PyAV's demuxer): {t_pyav:.3f} s")
    print(f"damaged/intact: {t_damaged / t_intact:.2f}x (target <= 1.2x)")
    print(f"csc/PyAV demuxer, intact: {t_intact / t_pyav:.2f}x")
    return 0

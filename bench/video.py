"""`python -m bench video`: reading a damaged USyd video against reading the intact one.

A camera-like H.264 stream (libx264, `zerolatency`, 640x400, 10 Hz, an IDR every 12
frames) is written once; copies of it are damaged (64 bytes flipped at 8 places spread
over the file) and cut (at 60 %). Each is read by csc's `VideoCursor` frame by frame, as
extraction reads it (every frame converted to BGR), best of `--runs`; the figure is the
damaged read's time over the intact read's (target: ≤ 1.2×). PyAV's own demuxer over the
intact file is timed too, for what csc's Annex-B splitting costs over it.
"""

from __future__ import annotations

import argparse
import random
import tempfile
import time
from collections.abc import Callable, Sequence
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from csc.bags.video import VideoCursor

GOP = 12


def write_video(path: Path, frames: int, width: int = 640, height: int = 400) -> None:
    """A moving smooth texture, an IDR (with SPS / PPS) every GOP frames, no scene cuts."""
    rng = np.random.default_rng(0)
    small = rng.integers(0, 255, (height // 16, width // 8, 3), dtype=np.uint8)
    texture = cv2.resize(small, (width * 2, height), interpolation=cv2.INTER_CUBIC)
    with av.open(str(path), mode="w", format="h264") as container:
        stream = container.add_stream("libx264", rate=Fraction(10))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.gop_size = GOP
        stream.options = {"preset": "ultrafast", "tune": "zerolatency", "sc_threshold": "0"}
        for k in range(frames):
            image = np.ascontiguousarray(
                texture[:, 4 * k % width : 4 * k % width + width], np.uint8
            )
            frame = av.VideoFrame.from_ndarray(image, format="bgr24")
            frame.pts = k
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode(None):
            container.mux(packet)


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
    with av.open(str(path)) as container:
        return sum(1 for f in container.decode(video=0) if f.to_ndarray(format="bgr24") is not None)


def best(fn: Callable[[], int], runs: int) -> tuple[float, int]:
    times, kept = [], 0
    for _ in range(runs):
        start = time.perf_counter()
        kept = fn()
        times.append(time.perf_counter() - start)
    return min(times), kept


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench video", description=__doc__)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        intact = Path(tmp) / "intact.h264"
        write_video(intact, args.frames)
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
        t_intact, k_intact = best(lambda: read_csc(intact, n), args.runs)
        t_damaged, k_damaged = best(lambda: read_csc(damaged, n), args.runs)
        t_cut, k_cut = best(lambda: read_csc(cut, n), args.runs)
        t_pyav, _ = best(lambda: read_pyav(intact, n), args.runs)
    mb = len(data) / 1e6
    print(f"video: {n} frames 640x400, {mb:.1f} MB, best of {args.runs}")
    print(f"  intact  (csc):   {t_intact:.3f} s, {k_intact} frames kept")
    print(f"  damaged (csc):   {t_damaged:.3f} s, {k_damaged} frames kept")
    print(f"  cut 60% (csc):   {t_cut:.3f} s, {k_cut} frames kept")
    print(f"  intact (PyAV's demuxer): {t_pyav:.3f} s")
    print(f"damaged/intact: {t_damaged / t_intact:.2f}x (target <= 1.2x)")
    print(f"csc/PyAV demuxer, intact: {t_intact / t_pyav:.2f}x")
    return 0

"""Benchmark of `csc replay` (`make bench`, issue "the 3-layer controller").

A one-hour extracted drive (odometry 50 Hz with GPS, detector frames 5 Hz, about 3 fused
pedestrians per 10 Hz lidar scan) in `.bench/replay/`, replayed over its tables: the
controller (reading the tables, labelling, the three layers, the final speed, metrics,
writing the timeline) for one scale and for a sweep of five. Targets: one scale >= 500x
real time (a one-hour drive in <= 7.2 s); five scales <= 2x the time of one. The figures
(timeline and histogram PNGs) are timed apart.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from csc.atomic import write_parquet
from csc.config import Config
from csc.controller.metrics import replay_metrics
from csc.controller.plot import histogram_figure, timeline_figure
from csc.controller.replay import context_table, load_drive
from csc.controller.timeline import timeline, track_of
from csc.segments import Segments, parse_segments
from csc.style import save

ROOT = Path(".bench") / "replay"
LON0, LAT0 = 151.19, -33.888


def make_drive(duration_s: float) -> Path:
    folder = ROOT / "data" / f"hour-{duration_s:.0f}s"
    if (folder / "pedestrians.parquet").is_file():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    t = np.arange(0, duration_s, 0.02)
    speed = np.clip(15 + 4 * np.sin(t / 40) + rng.normal(0, 0.5, t.size), 0, None)
    pd.DataFrame(
        {
            "t": t,
            "speed_kph": speed,
            "speed_mps": speed / 3.6,
            "yaw_rate": 0.05 * np.sin(t / 13),
            "lat": LAT0 + 0.002 * np.sin(t / 600),
            "lon": LON0 + 0.004 * (t / duration_s),
        }
    ).to_parquet(folder / "odometry.parquet")
    tf = np.arange(0, duration_s, 0.2)
    pd.DataFrame(
        {
            "t": tf,
            "camera": "A0",
            "frame_index": np.arange(tf.size),
            "n_persons": rng.poisson(4, tf.size),
        }
    ).to_parquet(folder / "frames.parquet")
    ts = np.repeat(np.arange(0, duration_s, 0.1), 3)
    pd.DataFrame(
        {"t": ts, "x": rng.uniform(-5, 35, ts.size), "y": rng.uniform(-8, 8, ts.size), "z": 0.9}
    ).to_parquet(folder / "pedestrians.parquet")
    return folder


def zones() -> Segments:
    def ring(a: float, b: float) -> list[list[float]]:
        lo, hi = LAT0 - 0.01, LAT0 + 0.01
        return [[LON0 + a, lo], [LON0 + b, lo], [LON0 + b, hi], [LON0 + a, hi], [LON0 + a, lo]]

    features = [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [ring(a, b)]},
            "properties": {"road_type": road, "speed_limit_kph": 20, "name": road},
        }
        for road, a, b in (("shared", -0.001, 0.002), ("regular", 0.002, 0.005))
    ]
    return parse_segments({"type": "FeatureCollection", "features": features}, "bench zones")


def replay_once(folder: Path, scales: Sequence[float], config: Config) -> pd.DataFrame:
    seg = zones()
    drive, _ = load_drive(folder)
    context = context_table({}, {"shared", "regular"}, config)
    track = track_of(drive, seg, config, config.topics.front_camera)
    tl = timeline(track, context.lookup_kph(track.road_type, track.n_2d), scales, config)
    replay_metrics(tl, drive.name, config.controller.step_s)
    write_parquet(ROOT / "out" / "timeline.parquet", tl)
    return tl


def best_of(runs: int, scales: Sequence[float], folder: Path, config: Config) -> float:
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        replay_once(folder, scales, config)
        times.append(time.perf_counter() - t0)
    return min(times)


def run(duration_s: float, runs: int) -> None:
    folder = make_drive(duration_s)
    config = Config()
    replay_once(folder, [3.0], config)  # warm-up
    one = best_of(runs, [3.0], folder, config)
    five = best_of(runs, [1.0, 2.0, 3.0, 5.0, 8.0], folder, config)
    tl = replay_once(folder, [1.0, 2.0, 3.0, 5.0, 8.0], config)
    t0 = time.perf_counter()
    save(timeline_figure(tl, folder.name), ROOT / "out" / "timeline.png")
    save(histogram_figure(tl, [1.0, 2.0, 3.0, 5.0, 8.0]), ROOT / "out" / "histogram.png")
    t_fig = time.perf_counter() - t0
    factor = duration_s / one
    print(f"replay of a {duration_s / 3600:.2f} h drive ({len(tl) // 5:,} steps per scale)")
    ok_one = "OK" if factor >= 500 else "MISSED"
    ok_five = "OK" if five <= 2 * one else "MISSED"
    print(f"  one scale:   {one:.2f} s = {factor:,.0f}x real time  (target >= 500x: {ok_one})")
    print(f"  five scales: {five:.2f} s = {five / one:.2f}x one scale  (target <= 2x: {ok_five})")
    print(f"  figures (timeline + histogram): {t_fig:.2f} s")
    print(json.dumps({"replay_one_scale_s": round(one, 3), "replay_five_scales_s": round(five, 3)}))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.replay", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)
    run(args.hours * 3600.0, args.runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

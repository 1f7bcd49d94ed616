"""Benchmark of `csc replay` (`make bench`, issue "the 3-layer controller").

A one-hour extracted drive (odometry 50 Hz with GPS, detector frames 5 Hz, about 3 fused
pedestrians per 10 Hz lidar scan) in `.bench/replay/`, replayed over its tables: the
controller (reading the tables, labelling, the three layers, the final speed, metrics,
writing the timeline) for one scale and for a sweep of five. Targets: one scale >= 500x
real time (a one-hour drive in <= 7.2 s); five scales <= 2x the time of one. The figures
(timeline and histogram PNGs) are timed apart.

The path-aware proximity layer (issue 30) needs a drive with a pose and people who move
consistently between scans: a second one-hour drive drives a winding route (x, y, yaw in
the odometry) past a walker every 40 m (each with its own velocity, seen from the car
within 30 m ahead, 0.1 m of noise), 10 Hz scans in `scans.parquet`. Its replay at k = 3 is
timed three ways: the paper's layer alone (`both_layers = false`), the path layer alone
(`proximity = "path"`, `both_layers = false`: tracking, planned paths, conflicts) and both
(the default). The same three settings replay the demo's three drives (`make demo`
first; skipped without them) as `csc replay` does, from reading the tables to writing the
timelines. Targets (issue 30, on the demo's drives): the path layer alone <= 3x the
paper's alone, and >= 500x real time.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from csc.workspace import Workspace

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


def make_tracked_drive(duration_s: float) -> Path:
    """A drive with a pose and trackable walkers (see the module docstring)."""
    folder = ROOT / "data" / f"tracked-{duration_s:.0f}s"
    if (folder / "scans.parquet").is_file():
        return folder
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(2)
    t = np.arange(0, duration_s, 0.02)
    speed = np.clip(15 + 4 * np.sin(t / 40) + rng.normal(0, 0.3, t.size), 1, None) / 3.6
    yaw_rate = 0.08 * np.sin(t / 17)
    yaw = np.cumsum(yaw_rate) * 0.02
    x, y = np.cumsum(speed * np.cos(yaw)) * 0.02, np.cumsum(speed * np.sin(yaw)) * 0.02
    pd.DataFrame(
        {
            "t": t,
            "speed_kph": speed * 3.6,
            "speed_mps": speed,
            "yaw_rate": yaw_rate,
            "x": x,
            "y": y,
            "yaw": yaw,
            "lat": LAT0 + 0.002 * np.sin(t / 600),
            "lon": LON0 + 0.004 * (t / duration_s),
        }
    ).to_parquet(folder / "odometry.parquet")
    tf = np.arange(0, duration_s, 0.2)
    pd.DataFrame(
        {"t": tf, "camera": "A0", "frame_index": np.arange(tf.size), "n_persons": 3}
    ).to_parquet(folder / "frames.parquet")
    ts = np.arange(0, duration_s, 0.1)
    pd.DataFrame({"t": ts, "t_receive": ts, "n_points": 28000}).to_parquet(folder / "scans.parquet")
    # a walker every 40 m of route: placed 1.5-6 m beside it, each with its own velocity
    arc = np.concatenate(([0.0], np.cumsum(speed[1:] * 0.02)))
    at = np.searchsorted(arc, np.arange(20.0, arc[-1], 40.0))
    side = rng.choice([-1.0, 1.0], at.size) * rng.uniform(1.5, 6.0, at.size)
    px = x[at] - np.sin(yaw[at]) * side
    py = y[at] + np.cos(yaw[at]) * side
    heading = rng.uniform(-np.pi, np.pi, at.size)
    walk = rng.uniform(0.0, 1.5, at.size)
    t_at = t[at]
    # each walker seen from the scans of the 20 s around the car's passing
    k = np.arange(-100, 100)
    scan = np.clip(np.searchsorted(ts, t_at)[:, None] + k[None, :], 0, ts.size - 1)
    ts_w = ts[scan]
    wx = px[:, None] + walk[:, None] * np.cos(heading)[:, None] * (ts_w - t_at[:, None])
    wy = py[:, None] + walk[:, None] * np.sin(heading)[:, None] * (ts_w - t_at[:, None])
    car = np.searchsorted(t, ts_w).clip(0, t.size - 1)
    c, s_ = np.cos(yaw[car]), np.sin(yaw[car])
    dx, dy = wx - x[car], wy - y[car]
    bx, by = c * dx + s_ * dy, -s_ * dx + c * dy
    seen = (bx > 0) & (bx < 30) & (np.abs(by) < 15)
    n = int(seen.sum())
    pd.DataFrame(
        {
            "t": ts_w[seen],
            "x": bx[seen] + rng.normal(0, 0.1, n),
            "y": by[seen] + rng.normal(0, 0.1, n),
            "z": 0.9,
        }
    ).sort_values("t", kind="stable").to_parquet(folder / "pedestrians.parquet")
    return folder


def path_layer_timings(duration_s: float, runs: int) -> dict[str, float]:
    """Seconds (best of RUNS) of the tracked drive's replay at k = 3, per layer setting."""
    folder = make_tracked_drive(duration_s)
    base = Config()
    settings = {
        "paper alone": dataclasses.replace(base.controller, both_layers=False),
        "path alone": dataclasses.replace(base.controller, proximity="path", both_layers=False),
        "both (default)": base.controller,
    }
    out = {}
    for name, controller in settings.items():
        config = dataclasses.replace(base, controller=controller)
        replay_once(folder, [3.0], config)  # warm-up
        out[name] = best_of(runs, [3.0], folder, config)
    return out


DEMO = Path("demo")


def demo_layer_timings(runs: int) -> tuple[float, dict[str, float]] | None:
    """(drive seconds, seconds per layer setting, best of RUNS) of `csc replay`'s work on
    the demo's drives: read, replay at k = 3, write the timelines; None without a demo."""
    from csc.controller.replay import load_inputs, replay  # noqa: PLC0415
    from csc.segments import load_segments  # noqa: PLC0415

    ws = Workspace.at(DEMO)
    data, profiles = ws.data, ws.profiles
    if not ws.segments_file.is_file():
        return None
    base = Config()
    segments = load_segments(ws.segments_file)
    settings = {
        "paper alone": dataclasses.replace(base.controller, both_layers=False),
        "path alone": dataclasses.replace(base.controller, proximity="path", both_layers=False),
        "both (default)": base.controller,
    }
    out, duration = {}, 0.0
    for name, controller in settings.items():
        config = dataclasses.replace(base, controller=controller)
        times = []
        for _ in range(runs + 1):  # the first is a warm-up
            t0 = time.perf_counter()
            result = replay(load_inputs(data, profiles, segments, config), config, [3.0])
            for drive, tl in result.timelines.items():
                write_parquet(ROOT / "out" / "demo" / drive / "timeline.parquet", tl)
            times.append(time.perf_counter() - t0)
            duration = sum(float(tl["t"].max() - tl["t"].min()) for tl in result.timelines.values())
        out[name] = min(times[1:])
    return duration, out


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
    layers = path_layer_timings(duration_s, runs)
    drive = pd.read_parquet(make_tracked_drive(duration_s) / "pedestrians.parquet")
    print(
        f"path-aware layer, a {duration_s / 3600:.2f} h drive past walkers ({len(drive):,} 3D rows)"
    )
    for name, seconds in layers.items():
        print(f"  {name:<15} {seconds:.2f} s = {duration_s / seconds:,.0f}x real time")
    ratio = layers["path alone"] / layers["paper alone"]
    print(f"  path alone / paper alone: {ratio:.2f}x (the targets are on the demo's drives)")
    demo = demo_layer_timings(runs)
    if demo is None:
        print("path-aware layer on the demo's drives: skipped (no demo/data: make demo first)")
        demo_figures: dict[str, float] = {}
    else:
        drive_s, timed = demo
        print(
            f"path-aware layer on the demo's drives ({drive_s:.0f} s of driving), csc replay's work"
        )
        for name, seconds in timed.items():
            print(f"  {name:<15} {seconds:.3f} s = {drive_s / seconds:,.0f}x real time")
        d_ratio = timed["path alone"] / timed["paper alone"]
        d_rt = drive_s / timed["path alone"]
        print(
            f"  path alone / paper alone: {d_ratio:.2f}x  (target <= 3x: "
            f"{'OK' if d_ratio <= 3 else 'MISSED'}); {d_rt:,.0f}x real time  (target >= 500x: "
            f"{'OK' if d_rt >= 500 else 'MISSED'})"
        )
        demo_figures = {f"demo_{k.split()[0]}_s": round(v, 3) for k, v in timed.items()}
    print(
        json.dumps(
            {
                **demo_figures,
                "replay_one_scale_s": round(one, 3),
                "replay_five_scales_s": round(five, 3),
                **{f"replay_{k.split()[0]}_s": round(v, 3) for k, v in layers.items()},
            }
        )
    )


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

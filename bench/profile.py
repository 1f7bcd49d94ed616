"""Benchmark of `csc profile` (`make bench`).

Builds a profile from 1 million detector-frame rows over 50 extracted drives (each drive:
frames.parquet with 20,000 frames at 5 Hz, odometry.parquet at 50 Hz with GPS, 4,000 s:
200,000 rows), labelled by a segments file of three zones; target: <= 1 s for the whole
command (reading the tables, interpolating speeds, labelling by zone, the table, the
tallies), figure excluded and timed apart. The drives are generated into `.bench/profile/` once.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from csc.config import Config
from csc.profile.store import load_samples, profile_for, write_profile
from csc.roads import PROFILE_ROADS, SHARED_ROADS
from csc.segments import load_segments

ROOT = Path(".bench") / "profile"
LON0, LAT0 = 151.19, -33.888


def _zones(path: Path) -> Path:
    def ring(x0: float, x1: float) -> list[list[float]]:
        lo, hi = LAT0 - 0.01, LAT0 + 0.01
        return [[x0, lo], [x1, lo], [x1, hi], [x0, hi], [x0, lo]]

    features = [
        {
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [ring(LON0 + a, LON0 + b)]},
            "properties": {"road_type": road, "speed_limit_kph": 20, "name": road},
        }
        for road, (a, b) in zip(
            PROFILE_ROADS, ((0, 0.003), (0.003, 0.006), (0.006, 0.01)), strict=True
        )
    ]
    path.write_text(json.dumps({"type": "FeatureCollection", "features": features}))
    return path


def make_drives(n_drives: int, frames_per_drive: int) -> Path:
    data = ROOT / f"data-{n_drives}x{frames_per_drive}"
    if (data / "done").is_file():
        return data
    rng = np.random.default_rng(0)
    duration_s = frames_per_drive / 5.0
    for i in range(n_drives):
        folder = data / f"drive{i:02d}"
        folder.mkdir(parents=True, exist_ok=True)
        t_f = np.arange(frames_per_drive) / 5.0
        counts = rng.poisson(4, t_f.size)
        pd.DataFrame(
            {"t": t_f, "camera": "A0", "frame_index": np.arange(t_f.size), "n_persons": counts}
        ).to_parquet(folder / "frames.parquet")
        t_o = np.arange(0, duration_s, 0.02)
        pd.DataFrame(
            {
                "t": t_o,
                "speed_kph": 15 + 3 * np.sin(t_o / 30) + rng.normal(0, 0.5, t_o.size),
                "lat": np.full(t_o.size, LAT0),
                "lon": LON0 + 0.01 * t_o / duration_s,
            }
        ).to_parquet(folder / "odometry.parquet")
    (data / "done").write_text("")
    return data


def run(n_drives: int, frames_per_drive: int, runs: int) -> None:
    data = make_drives(n_drives, frames_per_drive)
    zones = load_segments(_zones(ROOT / "zones.geojson"))
    config = Config()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        samples = load_samples(data, zones, config.topics.front_camera)
        prof = profile_for(samples, SHARED_ROADS, config, data)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    write_profile(prof, ROOT / "profiles")
    t_write = time.perf_counter() - t0
    rows = n_drives * frames_per_drive
    best = min(times)
    print(f"profile of {rows:,} frame rows over {n_drives} drives (shared+semi-shared)")
    labelled = prof.table["n_samples"].sum()
    verdict = "OK" if best <= 1 else "MISSED"
    print(f"  samples kept: {len(samples):,}; labelled shared/semi-shared: {labelled:,}")
    print(f"  build (read, interpolate, label, table): best {best:.2f} s of {runs}")
    print(f"  target <= 1 s: {verdict}; rate {rows / best / 1e6:.2f} M rows/s")
    print(f"  writing the table, tallies and figure: {t_write:.2f} s")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m bench.profile", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--drives", type=int, default=50)
    parser.add_argument("--frames", type=int, default=20_000, help="frames per drive")
    parser.add_argument("--runs", type=int, default=3)
    args = parser.parse_args(argv)
    run(args.drives, args.frames, args.runs)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

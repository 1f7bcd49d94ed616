"""Benchmark of the fusion stage per lidar scan (`make bench`, issue "3D pedestrians").

A synthetic VLP-16 sweep (16 rings x 1800 azimuths, ~28k returns) of a campus-like scene
(a gently sloping ground, four buildings around, three poles and ten people) goes through
the fusion stage as extraction runs it per scan, with the USyd A0 fisheye camera and the
ten people's true boxes (`[fusion]` at its defaults); each step is timed on its own:

  objects    `csc.fusion.detect_objects`: base_link transform, self-returns and range,
             local ground, ground-plane clusters and their summaries (once per scan)
  camera     `csc.fusion.fuse_camera`: the clustered points to pixels (the XYZUV cloud),
             classifyPolygons, the in-bounds check, hulls of the matched clusters
  total      both, end to end

The target is a median total <= 10 ms on one core. The benchmark re-runs itself in a child
process pinned to one CPU with the BLAS/OpenMP pools at one thread, so the figure is a
one-core figure whatever the machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from csc.bags.records import TransformRecord
from csc.config import FusionConfig
from csc.fusion import scene as sc
from csc.fusion.camera import CameraModel, DistortionModel, project_points
from csc.fusion.extrinsics import Extrinsics, sensor_extrinsics
from csc.fusion.scan import ScanFusion, detect_objects, fuse_camera

ROOT = Path(__file__).resolve().parents[1]
TARGET_MS = 10.0
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
F64 = npt.NDArray[np.float64]
T = TypeVar("T")


def usyd_camera() -> CameraModel:
    """The A0 camera of the synthetic USyd drives: 1920x1208 equidistant fisheye."""
    k = np.array([[1010.0, 0.0, 960.0], [0.0, 1010.0, 604.0], [0.0, 0.0, 1.0]])
    d = np.array([-0.052, 0.011, -0.0041, 0.0007])
    return CameraModel(DistortionModel.EQUIDISTANT, k, d, 1920, 1208)


def usyd_extrinsics() -> Extrinsics:
    """base_link -> velodyne_front_link (pitched down 7°) and -> gmsl_centre_link (optical)."""
    tfs = [
        TransformRecord(
            0.0,
            0.0,
            "/tf_static",
            "base_link",
            "velodyne_front_link",
            np.array([1.2, 0.0, 1.9]),
            np.array([0.0, 0.0609622, 0.0, 0.9981401]),
        ),
        TransformRecord(
            0.0,
            0.0,
            "/tf_static",
            "base_link",
            "gmsl_centre_link",
            np.array([1.6, 0.0, 1.5]),
            np.array([-0.5, 0.5, -0.5, 0.5]),
        ),
    ]
    return sensor_extrinsics(
        tfs, lidar_frame="velodyne_front_link", camera_frame="gmsl_centre_link"
    )


PEOPLE_XY_M = (
    (5, 1),
    (6, -2),
    (8, 3),
    (10, 0),
    (12, -4),
    (15, 2),
    (7, 6),
    (9, -6),
    (20, 1),
    (4, -1.5),
)


def campus_scene() -> sc.Scene:
    ground = sc.Ground(0.0, 0.02, -0.01)
    people = tuple(sc.person(x, y, ground) for x, y in PEOPLE_XY_M)
    poles = (
        sc.Cylinder(6, 4, 0.08, -1, 4),
        sc.Cylinder(11, -2.5, 0.1, -1, 5),
        sc.Cylinder(-5, 3, 0.1, -1, 4),
    )
    walls = (
        sc.Wall(-10, 9, 30, 9, -1, 14),
        sc.Wall(-10, -9, 30, -9, -1, 13),
        sc.Wall(30, -9, 30, 9, -1, 16),
        sc.Wall(-12, -9, -12, 9, -1, 13),
    )
    return sc.Scene(ground=ground, cylinders=people + poles, walls=walls)


def true_boxes(scene: sc.Scene, camera: CameraModel, ex: Extrinsics, n: int) -> F64:
    """The image boxes of the first `n` cylinders (the people)."""
    boxes = []
    for cyl in scene.cylinders[:n]:
        pr = project_points(sc.cylinder_surface(cyl), camera=camera, to_camera=ex.base_to_camera)
        if len(pr.index):
            boxes.append([*pr.uv.min(axis=0), *pr.uv.max(axis=0)])
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


@dataclass(frozen=True)
class Case:
    points: npt.NDArray[np.float32]
    boxes: F64
    camera: CameraModel
    ex: Extrinsics
    config: FusionConfig


def make_case() -> Case:
    scene, camera, ex = campus_scene(), usyd_camera(), usyd_extrinsics()
    scan = sc.scan(scene, lidar_to_base=ex.lidar_to_base)
    boxes = true_boxes(scene, camera, ex, len(PEOPLE_XY_M))
    return Case(scan.xyz_lidar, boxes, camera, ex, FusionConfig())


def time_steps(case: Case, runs: int) -> dict[str, list[float]]:
    """Milliseconds of every step and of the whole stage, `runs` times each."""
    out: dict[str, list[float]] = {}

    def timed(name: str, fn: Callable[[], T]) -> T:
        start = time.perf_counter()
        result = fn()
        out.setdefault(name, []).append((time.perf_counter() - start) * 1e3)
        return result

    for _ in range(runs):
        time_once(case, timed)
    return out


Timer = Callable[[str, Callable[[], T]], T]


def fuse(case: Case, timed: Timer[Any] | None = None) -> ScanFusion:
    """The stage on the case's scan as extraction's fusion runs it: the camera-independent
    objects once, then the camera's boxes against them (each step through TIMED)."""
    cfg, ex = case.config, case.ex

    def step(name: str, fn: Callable[[], T]) -> T:
        return fn() if timed is None else timed(name, fn)

    objects = step(
        "objects", lambda: detect_objects(case.points, lidar_to_base=ex.lidar_to_base, config=cfg)
    )
    return step(
        "camera",
        lambda: fuse_camera(
            objects, case.boxes, camera=case.camera, base_to_camera=ex.base_to_camera, config=cfg
        ),
    )


def time_once(case: Case, timed: Timer[Any]) -> None:
    """One pass of the stage's steps, each through `timed`, and of the whole stage."""
    fuse(case, timed)
    timed("total", lambda: fuse(case))


def report(case: Case, times: dict[str, list[float]]) -> list[str]:
    fused = fuse(case)
    lines = [
        f"scan: {len(case.points):,} points, {len(fused.clusters)} clusters, "
        f"{len(case.boxes)} boxes -> {len(fused.matches)} matches "
        f"({len(fused.rejected)} out of bounds)",
        f"  {'step':<11} {'median ms':>10} {'p95 ms':>8}",
    ]
    for name, values in times.items():
        med, p95 = np.median(values), np.percentile(values, 95)
        lines.append(f"  {name:<11} {med:10.2f} {p95:8.2f}")
    total = float(np.median(times["total"]))
    verdict = "ok" if total <= TARGET_MS else "ABOVE TARGET"
    lines.append(f"  total median {total:.2f} ms (target <= {TARGET_MS:g} ms: {verdict})")
    return lines


def child(runs: int) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    case = make_case()
    time_steps(case, 5)  # warm-up: first-call costs of numpy, scipy and shapely
    times = time_steps(case, runs)
    print(f"one core, {runs} runs after 5 warm-up runs")
    for line in report(case, times):
        print(line)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m bench.fusion", description=(__doc__ or "").split("\n")[0]
    )
    parser.add_argument("--runs", type=int, default=200, help="timed runs (default 200)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.child:
        child(args.runs)
        return 0
    env = {**os.environ, **dict.fromkeys(THREAD_VARS, "1")}
    cmd = [sys.executable, "-m", "bench.fusion", "--child", "--runs", str(args.runs)]
    return subprocess.run(cmd, cwd=ROOT, env=env, check=False).returncode


if __name__ == "__main__":
    raise SystemExit(main())

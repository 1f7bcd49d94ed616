"""Benchmark of csc's detector against OpenCV 4 DNN on the same weights (`make bench`, issue 4).

What it measures, and why:

* Throughput. YOLOv3-tiny (the fetched COCO weights) at 416 px on 2 threads
  (`torch.set_num_threads(2)`, `cv2.setNumThreads(2)`), over real photos (bus.jpg,
  person.jpg, cycled). Each engine does the whole job from BGR frames to person boxes:
  OpenCV = `blobFromImages` + `forward` + person scores + `NMSBoxes`; csc =
  `Detector.detect` (resize, network, decoding, NMS). Batch 1 and batch 8; csc in fp32
  and under bf16 autocast. Passes are interleaved, best of `--runs`. The ratio csc /
  OpenCV is the figure of merit; the target is >= 1.5 (fp32 and bf16 are both shown).
* Agreement. The persons (score >= 0.25) each engine finds on each photo: the same count,
  and the worst IoU of a csc box with its OpenCV counterpart.

`--device cuda` times csc on a GPU (OpenCV stays on the CPU, as the reference).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import Detections, Detector, load_detector
from csc.detect.decode import iou_matrix
from csc.detect.preprocess import read_image

TARGET_RATIO = 1.5
THREADS = 2
PHOTOS = tuple(n for n in ("bus.jpg", "person.jpg") if is_fetched(n))  # person.jpg: optional
INPUT_PX = 416  # the size the earlier figures were measured at; 608 is the default now
U8 = NDArray[np.uint8]
Engine = Callable[[Sequence[U8]], list[Detections]]


class OpenCvDetector:
    """OpenCV 4 DNN's Darknet importer with the usual person post-processing."""

    def __init__(self, config: DetectorConfig) -> None:
        cfg, weights = asset_path("yolov3-tiny.cfg"), asset_path("yolov3-tiny.weights")
        self.net = cv2.dnn.readNetFromDarknet(str(cfg), str(weights))
        self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
        self.net.setPreferableTarget(cv2.dnn.DNN_TARGET_CPU)
        self.outputs = self.net.getUnconnectedOutLayersNames()
        self.config = config

    def detect(self, frames: Sequence[U8]) -> list[Detections]:
        size = self.config.input_size
        found: list[Detections] = []
        for start in range(0, len(frames), self.config.batch_size):
            chunk = frames[start : start + self.config.batch_size]
            blob = cv2.dnn.blobFromImages(list(chunk), 1 / 255, (size, size), swapRB=True)
            self.net.setInput(blob)
            outs = self.net.forward(self.outputs)
            per_frame = [o.reshape(len(chunk), -1, o.shape[-1]) for o in outs]
            for i, frame in enumerate(chunk):
                rows = np.concatenate([o[i] for o in per_frame])
                found.append(self._persons(rows, frame.shape))
        return found

    def _persons(self, rows: NDArray[np.float32], shape: tuple[int, ...]) -> Detections:
        height, width = shape[:2]
        cand = rows[rows[:, 5] >= self.config.score_threshold]
        xywh = np.stack(
            [
                (cand[:, 0] - cand[:, 2] / 2) * width,
                (cand[:, 1] - cand[:, 3] / 2) * height,
                cand[:, 2] * width,
                cand[:, 3] * height,
            ],
            axis=1,
        )
        scores = cand[:, 5]
        threshold, nms = self.config.score_threshold, self.config.nms_threshold
        keep = np.asarray(cv2.dnn.NMSBoxes(xywh.tolist(), scores.tolist(), threshold, nms))
        keep = keep.reshape(-1).astype(np.intp)
        boxes = np.concatenate([xywh[keep, :2], xywh[keep, :2] + xywh[keep, 2:]], axis=1)
        return Detections(boxes.astype(np.float32), scores[keep].astype(np.float32))


@dataclass(frozen=True)
class Row:
    """One engine at one batch size."""

    name: str
    batch: int
    seconds: float
    frames: int

    @property
    def ms_per_frame(self) -> float:
        return self.seconds / self.frames * 1000

    @property
    def fps(self) -> float:
        return self.frames / self.seconds


def _seconds(engine: Engine, frames: Sequence[U8]) -> float:
    start = time.perf_counter()
    engine(frames)
    return time.perf_counter() - start


def time_engines(engines: dict[str, Engine], frames: Sequence[U8], runs: int) -> dict[str, float]:
    """Best-of-RUNS seconds per engine, interleaved, after one untimed warm-up each."""
    for engine in engines.values():
        engine(frames[:8])
    best = dict.fromkeys(engines, float("inf"))
    for _ in range(runs):
        for name, engine in engines.items():
            best[name] = min(best[name], _seconds(engine, frames))
    return best


def agreement(ours: Detections, ref: Detections) -> str:
    """'n/n, worst IoU x.xx' for csc against OpenCV on one photo."""
    if len(ours) == 0 or len(ref) == 0:
        return f"{len(ours)}/{len(ref)}"
    worst = float(iou_matrix(ours.boxes_xyxy, ref.boxes_xyxy).max(axis=1).min())
    same = "same" if len(ours) == len(ref) else "DIFFERENT"
    return f"{len(ours)} vs {len(ref)} ({same}), worst IoU {worst:.3f}"


def machine_line(device: str) -> str:
    versions = ", ".join(f"{p} {version(p)}" for p in ("torch", "opencv-python-headless"))
    cpu = platform.processor() or "cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    gpu = f", GPU {torch.cuda.get_device_name()}" if device == "cuda" else ""
    nproc = len(os.sched_getaffinity(0))
    return f"nproc {nproc}, {cpu}{gpu}; Python {platform.python_version()}, {versions}"


def build_engines(
    batch: int, device: str, *, eager: bool
) -> tuple[dict[str, Engine], dict[str, Detector]]:
    base = DetectorConfig(batch_size=batch, device=device, input_size=INPUT_PX)
    bf16 = DetectorConfig(batch_size=batch, device=device, bf16=True, input_size=INPUT_PX)
    ours = {"csc fp32": load_detector(base), "csc bf16": load_detector(bf16)}
    if eager:  # plain torch convs, without oneDNN's packed, fused kernels
        ours["csc fp32 eager"] = load_detector(base, pack=False)
        ours["csc bf16 eager"] = load_detector(bf16, pack=False)
    engines: dict[str, Engine] = {"OpenCV 4 DNN": OpenCvDetector(base).detect}
    engines.update({name: det.detect for name, det in ours.items()})
    return engines, ours


def run(n_frames: int, runs: int, device: str, *, eager: bool = False) -> list[Row]:
    photos = [read_image(asset_path(name)) for name in PHOTOS]
    frames = [photos[i % len(photos)] for i in range(n_frames)]
    print("csc detector benchmark (issue 4: YOLOv3 in torch vs OpenCV 4 DNN)")
    print(f"machine  {machine_line(device)}")
    print(
        f"yolov3-tiny COCO weights, input {INPUT_PX}, {THREADS} threads, {n_frames} frames "
        f"({', '.join(PHOTOS)} cycled), best of {runs}, csc on {device}"
    )
    rows: list[Row] = []
    agree: dict[str, list[str]] = {}
    for batch in (1, 8):
        engines, ours = build_engines(batch, device, eager=eager)
        best = time_engines(engines, frames, runs)
        rows += [Row(name, batch, seconds, n_frames) for name, seconds in best.items()]
        if batch == 1:
            ref = engines["OpenCV 4 DNN"](photos)
            for name, det in ours.items():
                agree[name] = [
                    f"{photo} {agreement(o, r)}"
                    for photo, o, r in zip(PHOTOS, det.detect(photos), ref, strict=True)
                ]
    print_table(rows)
    print("\npersons at score >= 0.25, csc vs OpenCV")
    for name, lines in agree.items():
        print(f"  {name:<14} " + "; ".join(lines))
    return rows


def print_table(rows: Sequence[Row]) -> None:
    print(f"\n  {'engine':<15} {'batch':>5} {'ms/frame':>9} {'frames/s':>9} {'csc/OpenCV':>11}")
    reference = {r.batch: r for r in rows if r.name.startswith("OpenCV")}
    for row in rows:
        ref = reference[row.batch]
        ratio = ""
        if row is not ref:
            value = row.fps / ref.fps
            ratio = f"{value:11.2f}  {'ok' if value >= TARGET_RATIO else 'below target'}"
        print(f"  {row.name:<15} {row.batch:>5} {row.ms_per_frame:9.1f} {row.fps:9.1f} {ratio}")
    print(f"  (target: csc / OpenCV >= {TARGET_RATIO})")


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench.detect", description=__doc__)
    parser.add_argument("--frames", type=int, default=16, help="frames per timed pass")
    parser.add_argument("--runs", type=int, default=5, help="timed passes per engine")
    parser.add_argument("--quick", action="store_true", help="8 frames, 1 run")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument(
        "--eager", action="store_true", help="also time plain torch convs (no oneDNN packing)"
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_num_threads(THREADS)
    cv2.setNumThreads(THREADS)
    frames, runs = (8, 1) if args.quick else (args.frames, args.runs)
    start = time.perf_counter()
    run(frames, runs, args.device, eager=args.eager)
    print(f"\nbenchmark wall time {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

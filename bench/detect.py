"""Benchmark of csc's detector against OpenCV 4 DNN on the same weights (`make bench`, issue 4).

What it measures, and why:

* Throughput. YOLOv3-tiny (the fetched COCO weights) at csc's default input (608 px;
  `--input-size 416` for the earlier figures) on 2 threads
  (`torch.set_num_threads(2)`, `cv2.setNumThreads(2)`), over real photos (bus.jpg,
  person.jpg, cycled). Each engine does the whole job from BGR frames to person boxes:
  OpenCV = `blobFromImages` + `forward` + person scores + `NMSBoxes`; csc =
  `Detector.detect` (resize, network, decoding, NMS). Batch 1 and batch 8; csc in fp32
  (its default: the wide 3x3 convolutions as Winograd F(4x4, 3x3); "direct": oneDNN's
  direct convolutions only, `[detector] winograd = false`), and in bf16 where the CPU has
  native bf16 (`--bf16` forces it elsewhere: it is emulated there, ten times slower).
  Passes are interleaved, best of `--runs`. The ratio csc / OpenCV is the figure of
  merit; the target (issue 29) for fp32 at both batches is >= 2 on a CPU with AVX-512 (or
  AMX) and >= 1.5 on an AVX2-only one (bf16 is shown without
  a target).
* Full YOLOv3 (the paper's detector; `yolov3.cfg` with random Darknet weights, heads
  biased to "nothing here" as a trained network's are almost everywhere; written
  once into `.bench/`: the network's timing does not depend on the values) at 416 and 608, fp32,
  batch 1: csc against OpenCV 4 DNN on the same file, target >= 1.5 at each size.
* Agreement. The persons (score >= 0.25) each engine finds on each photo: the same count,
  and the worst IoU of a csc box with its OpenCV counterpart.
* Darknet itself (Debian's `darknet`, where installed: `bench.darknet`), batch 1, timed by
  its own clock (the network pass) over the photos resized to the input size; and its
  person count on them against csc fp32's on the same pixels. Its build runs one thread
  and its own C gemm: it shows where the paper's engine stands, it is not a target.

`--device cuda` times csc on a GPU (OpenCV stays on the CPU, as the reference).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import re
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib.metadata import version
from pathlib import Path

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from bench import darknet
from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import Detections, Detector, load_detector
from csc.detect.capability import cpu_info, native_bf16
from csc.detect.cfg import DarknetCfg, YoloSpec, parse_cfg
from csc.detect.decode import iou_matrix
from csc.detect.preprocess import read_image
from csc.detect.weights import DarknetWeights, random_weights, write_weights

TARGET_TINY_FP32 = {True: 2.0, False: 1.5}  # YOLOv3-tiny fp32 by "has AVX-512": issue 29
TARGET_YOLOV3 = 1.5  # full YOLOv3 fp32 at 416 and 608
CACHE = Path(__file__).resolve().parent.parent / ".bench"
THREADS = 2
PHOTOS = tuple(n for n in ("bus.jpg", "person.jpg") if is_fetched(n))  # person.jpg: optional
U8 = NDArray[np.uint8]
Engine = Callable[[Sequence[U8]], list[Detections]]


class OpenCvDetector:
    """OpenCV 4 DNN's Darknet importer with the usual person post-processing."""

    def __init__(
        self, config: DetectorConfig, cfg: Path | None = None, weights: Path | None = None
    ) -> None:
        cfg = cfg or asset_path("yolov3-tiny.cfg")
        weights = weights or asset_path("yolov3-tiny.weights")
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


def time_engines(
    engines: dict[str, Engine], frames: Sequence[U8], runs: int, *, warm_up: int = 8
) -> dict[str, float]:
    """Best-of-RUNS seconds per engine, interleaved, after one untimed warm-up each."""
    for engine in engines.values():
        engine(frames[:warm_up])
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
    batch: int, device: str, *, eager: bool, input_px: int, bf16: bool
) -> tuple[dict[str, Engine], dict[str, Detector]]:
    base = DetectorConfig(batch_size=batch, device=device, input_size=input_px)
    half = DetectorConfig(batch_size=batch, device=device, bf16="force", input_size=input_px)
    ours = {"csc fp32": load_detector(base)}
    if device == "cpu":  # the same without Winograd F(4x4, 3x3): oneDNN's direct convs only
        ours["csc fp32 direct"] = load_detector(dataclasses.replace(base, winograd=False))
    if bf16:
        ours["csc bf16"] = load_detector(half)
    if eager:  # plain torch convs, without oneDNN's packed, fused kernels
        ours["csc fp32 eager"] = load_detector(base, pack=False)
        if bf16:
            ours["csc bf16 eager"] = load_detector(half, pack=False)
    engines: dict[str, Engine] = {"OpenCV 4 DNN": OpenCvDetector(base).detect}
    engines.update({name: det.detect for name, det in ours.items()})
    return engines, ours


def run(
    n_frames: int,
    runs: int,
    device: str,
    *,
    eager: bool = False,
    input_px: int = 608,
    bf16: bool | None = None,
) -> list[Row]:
    """YOLOv3-tiny against OpenCV; BF16 None: where the CPU has native bf16 (or on CUDA)."""
    photos = [read_image(asset_path(name)) for name in PHOTOS]
    frames = [photos[i % len(photos)] for i in range(n_frames)]
    cpu = cpu_info()
    with_bf16 = (device == "cuda" or native_bf16(cpu)) if bf16 is None else bf16
    print("csc detector benchmark (issue 4: YOLOv3 in torch vs OpenCV 4 DNN)")
    print(f"machine  {machine_line(device)}; {cpu.vector_flags()}")
    print(
        f"yolov3-tiny COCO weights, input {input_px}, {THREADS} threads, {n_frames} frames "
        f"({', '.join(PHOTOS)} cycled), best of {runs}, csc on {device}"
    )
    if not with_bf16:
        print("  bf16 not timed: this CPU has no native bf16 (--bf16 times it emulated)")
    target = TARGET_TINY_FP32["avx512f" in cpu.flags or device == "cuda"]
    rows: list[Row] = []
    agree: dict[str, list[str]] = {}
    for batch in (1, 8):
        engines, ours = build_engines(batch, device, eager=eager, input_px=input_px, bf16=with_bf16)
        best = time_engines(engines, frames, runs)
        rows += [Row(name, batch, seconds, n_frames) for name, seconds in best.items()]
        if batch == 1:
            fp32 = ours["csc fp32"]
            ref = engines["OpenCV 4 DNN"](photos)
            for name, det in ours.items():
                agree[name] = [
                    f"{photo} {agreement(o, r)}"
                    for photo, o, r in zip(PHOTOS, det.detect(photos), ref, strict=True)
                ]
    sized = darknet.square_frames(photos, input_px) if darknet.available() else []
    darknet_said = time_darknet(sized, input_px) if sized else None
    if darknet_said is not None:
        rows.insert(1, darknet_said[0])  # after OpenCV at batch 1
    print_table(rows, targets={"csc fp32": target})
    print(f"\ncsc fp32 at batch 1: {fp32.path}")
    print("\npersons at score >= 0.25, csc vs OpenCV")
    for name, lines in agree.items():
        print(f"  {name:<14} " + "; ".join(lines))
    if darknet_said is None:
        print(f"\nDarknet: not timed ({darknet.INSTALL})")
    else:
        ours_n = [len(d) for d in fp32.detect(sized)]
        same = "the same" if ours_n == darknet_said[1] else "DIFFERENT"
        counts = "; ".join(
            f"{photo} {a} vs {b}"
            for photo, a, b in zip(PHOTOS, ours_n, darknet_said[1], strict=True)
        )
        print(
            f"persons on the photos resized to {input_px}², csc fp32 vs Darknet: {counts} ({same})"
        )
    return rows


DARKNET_FRAMES = 4  # timed frames (after one warm-up); about a second each at 608 px


def time_darknet(sized: Sequence[U8], input_px: int) -> tuple[Row, list[int]]:
    """Debian's Darknet at batch 1 on the photos SIZED to INPUT_PX square: the median of
    its own per-frame clock over DARKNET_FRAMES of them (after a warm-up), and its person
    count on each."""
    with tempfile.TemporaryDirectory(prefix="csc-darknet-") as tmp:
        folder = Path(tmp)
        paths = darknet.write_frames(sized, folder)
        timed = [paths[i % len(paths)] for i in range(DARKNET_FRAMES + 1)]
        cfg = darknet.sized_cfg(asset_path("yolov3-tiny.cfg"), input_px, folder)
        weights = asset_path("yolov3-tiny.weights")
        said = darknet.run_darknet([*paths, *timed], cfg, weights, folder, threads=THREADS)
    per_frame_s = float(np.median([image.predict_s for image in said[len(sized) + 1 :]]))
    row = Row("Darknet (Debian)", 1, per_frame_s * DARKNET_FRAMES, DARKNET_FRAMES)
    return row, [image.persons for image in said[: len(sized)]]


def print_table(
    rows: Sequence[Row],
    *,
    target: float = 0.0,
    by: Callable[[Row], object] = lambda r: r.batch,
    targets: dict[str, float] | None = None,
) -> None:
    """Each engine against OpenCV at the same batch (or input size): ratio and verdict."""
    print(f"\n  {'engine':<18} {'batch':>5} {'ms/frame':>9} {'frames/s':>9} {'x OpenCV':>11}")
    reference = {by(r): r for r in rows if r.name.startswith("OpenCV")}
    for row in rows:
        ref = reference[by(row)]
        ratio = ""
        goal = (targets or {}).get(row.name, target)
        if row is not ref:
            value = row.fps / ref.fps
            verdict = f"(target >= {goal:g}: {'ok' if value >= goal else 'MISSED'})" if goal else ""
            ratio = f"{value:11.2f}  {verdict}"
        print(f"  {row.name:<18} {row.batch:>5} {row.ms_per_frame:9.1f} {row.fps:9.1f} {ratio}")


def yolov3_files(size_px: int) -> tuple[Path, Path]:
    """The stock yolov3.cfg at SIZE_PX and random Darknet weights for it (cached in .bench/)."""
    folder = CACHE / "yolov3-random"
    folder.mkdir(parents=True, exist_ok=True)
    cfg_path = folder / f"yolov3-{size_px}.cfg"
    text = asset_path("yolov3.cfg").read_text()
    cfg_path.write_text(re.sub(r"^(width|height)=\d+", rf"\g<1>={size_px}", text, flags=re.M))
    weights_path = folder / "yolov3-random-quiet.weights"
    if not weights_path.is_file():
        cfg = parse_cfg(cfg_path)
        write_weights(weights_path, quiet_heads(random_weights(cfg, seed=7), cfg), cfg)
    return cfg_path, weights_path


def quiet_heads(weights: DarknetWeights, cfg: DarknetCfg) -> DarknetWeights:
    """Random weights whose yolo heads say "nothing here" (objectness bias -8), as a trained
    network does almost everywhere: a frame gives a handful of candidate boxes, so the
    post-processing (NMS) costs what it does on real frames, not on 10,000 random boxes."""
    layers = list(weights.layers)
    for index, spec in enumerate(cfg.layers):
        if isinstance(spec, YoloSpec) and (head := layers[index - 1]) is not None:
            biases = head.biases.copy()
            biases[4 :: 5 + spec.classes] = -8.0
            layers[index - 1] = dataclasses.replace(
                head, biases=biases, weights=head.weights * np.float32(0.01)
            )
    return dataclasses.replace(weights, layers=tuple(layers))


def run_yolov3(n_frames: int, runs: int, device: str) -> list[Row]:
    """Full YOLOv3 (the paper's detector) at 416 and 608, batch 1, fp32: csc vs OpenCV."""
    if not is_fetched("yolov3.cfg"):
        print("\nfull YOLOv3: skipped (yolov3.cfg not fetched: `csc models fetch yolov3.cfg`)")
        return []
    photos = [read_image(asset_path(name)) for name in PHOTOS]
    frames = [photos[i % len(photos)] for i in range(n_frames)]
    print(
        f"\nfull YOLOv3 (yolov3.cfg, random Darknet weights with quiet heads: the timing, "
        "not the answers), "
        f"fp32, batch 1, {THREADS} threads, {n_frames} frames, best of {runs}, csc on {device}"
    )
    rows: list[Row] = []
    for size in (416, 608):
        cfg, weights = yolov3_files(size)
        config = DetectorConfig(model="yolov3", batch_size=1, device=device, input_size=size)
        ours = load_detector(config, weights=weights, cfg=cfg)
        engines: dict[str, Engine] = {
            f"OpenCV 4 DNN {size}": OpenCvDetector(config, cfg, weights).detect,
            f"csc fp32 {size}": ours.detect,
        }
        best = time_engines(engines, frames, runs, warm_up=1)
        rows += [Row(name, 1, seconds, n_frames) for name, seconds in best.items()]
    print_table(rows, target=TARGET_YOLOV3, by=lambda r: r.name.split()[-1])
    return rows


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench.detect", description=__doc__)
    parser.add_argument("--frames", type=int, default=16, help="frames per timed pass")
    parser.add_argument("--runs", type=int, default=5, help="timed passes per engine")
    parser.add_argument("--quick", action="store_true", help="8 frames, 1 run")
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu")
    parser.add_argument(
        "--yolov3-frames", type=int, default=4, help="frames per timed pass of full YOLOv3"
    )
    parser.add_argument("--no-yolov3", action="store_true", help="skip full YOLOv3")
    parser.add_argument(
        "--eager", action="store_true", help="also time plain torch convs (no oneDNN packing)"
    )
    parser.add_argument(
        "--input-size",
        type=int,
        default=DetectorConfig().input_size,
        help="YOLOv3-tiny's input (default csc's, 608)",
    )
    parser.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="time bf16 (default: where the CPU has native bf16)",
    )
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.device == "cuda" and not torch.cuda.is_available():
        print(f"detector on cuda: skipped (torch {torch.__version__} sees no CUDA GPU)")
        return 0
    torch.set_num_threads(THREADS)
    cv2.setNumThreads(THREADS)
    frames, runs = (8, 1) if args.quick else (args.frames, args.runs)
    start = time.perf_counter()
    run(frames, runs, args.device, eager=args.eager, input_px=args.input_size, bf16=args.bf16)
    if not args.no_yolov3:
        run_yolov3(2 if args.quick else args.yolov3_frames, min(runs, 3), args.device)
    print(f"\nbenchmark wall time {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

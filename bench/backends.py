"""Other inference backends against csc's own paths (issue 29): `python -m bench.backends`.

YOLOv3-tiny (the fetched COCO weights) at 608 px, fp32, batch 1 and 8, on the threads the
detector benchmark uses (2): OpenCV 4 DNN, csc eager torch, csc packed (oneDNN), csc packed
with `OMP_WAIT_POLICY=PASSIVE`, ONNX Runtime (CPU EP, all graph optimisations), OpenVINO
(CPU, latency and throughput hints) and torch.compile (default and
max-autotune-no-cudagraphs, with freezing). An engine whose package is not installed is
skipped with a line saying so. ONNX Runtime and OpenVINO run the ONNX export of csc's own
network (`.bench/`, made once); every engine but OpenCV uses csc's preprocessing and
decoding, so only the network differs.

Each engine runs in its own process (the OpenMP setting is read when torch loads; no
engine's idle threads run inside another's timing). The driver times one pass of
`--frames` frames of each engine in turn, alternating the order, `--rounds` times, and
reads from /proc/stat how much CPU other processes used during each pass. The machine is
shared: rounds where other processes used under `--quiet` cores (the mean of the round's
passes) are reported apart from the others, each with medians and the median of the
per-round ratios.

Agreement: each engine's persons on bus.jpg, person.jpg and 24 frames of vtest.avi (at
608 x 608, as `tests/test_detect_vs_darknet.py` feeds Darknet) against csc eager's.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib.metadata import version
from importlib.util import find_spec
from pathlib import Path

import cv2
import numpy as np
import torch
import torch._inductor.config

from bench.detect import CACHE, PHOTOS, THREADS, U8, Engine, OpenCvDetector, machine_line
from csc.assets import asset_path, is_fetched
from csc.atomic import atomic_path
from csc.config import DetectorConfig
from csc.detect import load_detector
from csc.detect.decode import iou_matrix
from csc.detect.preprocess import read_image

SIZE = 608
Heads = Callable[..., list[torch.Tensor]]  # images -> the yolo layers' raw inputs


@dataclass(frozen=True)
class Spec:
    """An engine: the worker kind that builds it, its environment, the package it needs."""

    kind: str
    env: dict[str, str] = field(default_factory=dict)
    needs: str | None = None


ENGINES = {
    "OpenCV 4 DNN": Spec("opencv"),
    "csc eager": Spec("eager"),
    "csc packed": Spec("packed"),
    "csc packed, OMP passive": Spec("packed", {"OMP_WAIT_POLICY": "PASSIVE"}),
    "ONNX Runtime": Spec("onnxruntime", needs="onnxruntime"),
    "OpenVINO latency": Spec("openvino-latency", needs="openvino"),
    "OpenVINO throughput": Spec("openvino-throughput", needs="openvino"),
    "torch.compile": Spec("compile-default"),
    "torch.compile max-autotune": Spec("compile-max-autotune-no-cudagraphs"),
}


# --- the worker: one engine, timed on request -------------------------------------------


def onnx_path() -> Path:
    """The ONNX export of csc's YOLOv3-tiny at SIZE, dynamic batch (made once, named by
    the weights' sha256)."""
    digest = hashlib.sha256(asset_path("yolov3-tiny.weights").read_bytes()).hexdigest()
    return CACHE / f"yolov3-tiny-{SIZE}-{digest[:16]}.onnx"


def export_onnx(path: Path) -> None:
    """Export csc's eager network (fp32, SIZE px, batch dynamic; opset 17)."""
    network = load_detector(DetectorConfig(input_size=SIZE, batch_size=1), pack=False).network

    class AsTuple(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.network = network

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
            return tuple(self.network(x))

    batch = {0: "batch"}
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            AsTuple().eval(),
            (torch.rand(1, 3, SIZE, SIZE),),
            str(tmp),
            opset_version=17,
            dynamo=False,
            input_names=["images"],
            output_names=["head0", "head1"],
            dynamic_axes={"images": batch, "head0": batch, "head1": batch},
        )


def ort_heads(path: Path) -> Heads:
    import onnxruntime as ort  # noqa: PLC0415

    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def heads(x: torch.Tensor, **_: object) -> list[torch.Tensor]:
        outs = session.run(None, {"images": x.contiguous().numpy()})
        return [torch.from_numpy(np.asarray(o)) for o in outs]

    return heads


def openvino_heads(path: Path, hint: str) -> Heads:
    """OpenVINO on the CPU; the throughput hint runs a batch as one request per frame,
    spread over its streams."""
    import openvino as ov  # noqa: PLC0415

    config = {
        "PERFORMANCE_HINT": hint,
        "INFERENCE_NUM_THREADS": torch.get_num_threads(),
        "INFERENCE_PRECISION_HINT": "f32",
    }
    model = ov.Core().compile_model(str(path), "CPU", config)
    request = model.create_infer_request()
    queue = ov.AsyncInferQueue(model, int(model.get_property("OPTIMAL_NUMBER_OF_INFER_REQUESTS")))

    def latency(x: torch.Tensor, **_: object) -> list[torch.Tensor]:
        found = request.infer({0: x.contiguous().numpy()})
        return [torch.from_numpy(np.array(found[o])) for o in model.outputs]

    def throughput(x: torch.Tensor, **_: object) -> list[torch.Tensor]:
        frames: dict[int, list[np.ndarray]] = {}
        queue.set_callback(
            lambda req, i: frames.__setitem__(
                i, [np.array(req.get_output_tensor(k).data) for k in range(len(model.outputs))]
            )
        )
        images = x.contiguous().numpy()
        for i in range(len(images)):
            queue.start_async({0: images[i : i + 1]}, i)
        queue.wait_all()
        return [
            torch.from_numpy(np.concatenate([frames[i][k] for i in range(len(images))]))
            for k in range(len(model.outputs))
        ]

    return latency if hint == "LATENCY" or len(queue) == 1 else throughput


def compiled_heads(network: torch.nn.Module, mode: str, batch: int) -> Heads:
    """torch.compile of the eager network (inductor, freezing: weights folded and packed)."""

    torch._inductor.config.freezing = True
    compiled = torch.compile(network.forward, mode=mode, dynamic=False)
    start = time.perf_counter()
    x = torch.rand(batch, 3, SIZE, SIZE).contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        compiled(x)
    print(f"compiled in {time.perf_counter() - start:.0f} s", file=sys.stderr)

    def heads(x: torch.Tensor, **_: object) -> list[torch.Tensor]:
        return list(compiled(x))

    return heads


def build(kind: str, batch: int) -> Engine:
    """The engine KIND at BATCH: frames -> persons."""

    config = DetectorConfig(input_size=SIZE, batch_size=batch)
    if kind == "opencv":
        return OpenCvDetector(config).detect
    if kind == "packed":
        return load_detector(config).detect
    detector = load_detector(config, pack=False)
    if kind == "eager":
        return detector.detect
    if kind == "onnxruntime":
        heads = ort_heads(onnx_path())
    elif kind.startswith("openvino-"):
        heads = openvino_heads(onnx_path(), kind.removeprefix("openvino-").upper())
    elif kind.startswith("compile-"):
        heads = compiled_heads(detector.network, kind.removeprefix("compile-"), batch)
    else:
        raise ValueError(f"unknown engine kind {kind!r}")
    detector.network.forward = heads  # type: ignore[method-assign]
    return detector.detect


def agreement_frames() -> list[U8]:
    """bus.jpg, person.jpg and every 33rd of vtest.avi's first 24 x 33 frames at SIZE."""

    frames = [read_image(asset_path(n)) for n in ("bus.jpg", "person.jpg") if is_fetched(n)]
    capture = cv2.VideoCapture(str(asset_path("vtest.avi")))
    for index in range(24 * 33):
        ok, frame = capture.read()
        if not ok:
            break
        if index % 33 == 0:
            frames.append(np.asarray(cv2.resize(frame, (SIZE, SIZE)), dtype=np.uint8))
    capture.release()
    return frames


def worker(kind: str, batch: int, n_frames: int) -> int:
    """Build the engine, print its persons on the agreement frames, then time a pass of
    N_FRAMES frames for every line read, printing its seconds and the CPU it used."""

    torch.set_num_threads(THREADS)
    cv2.setNumThreads(THREADS)
    engine = build(kind, batch)
    found = engine(agreement_frames())
    persons = [np.column_stack([d.boxes_xyxy, d.scores]).tolist() for d in found]
    print(json.dumps({"persons": persons}), flush=True)
    photos = [read_image(asset_path(name)) for name in PHOTOS]
    frames = [photos[i % len(photos)] for i in range(n_frames)]
    engine(frames)  # warm-up
    for _ in sys.stdin:
        start, cpu = time.perf_counter(), sum(os.times()[:2])
        engine(frames)
        wall = time.perf_counter() - start
        print(json.dumps({"seconds": wall, "cpu": (sum(os.times()[:2]) - cpu) / wall}), flush=True)
    return 0


# --- the driver: rounds over the workers ------------------------------------------------


@dataclass(frozen=True)
class Pass:
    """One engine's timed pass in one round."""

    engine: str
    ms_per_frame: float
    foreign: float  # cores other processes used meanwhile


def busy_seconds() -> float:
    """CPU seconds the whole machine has spent busy (/proc/stat, all CPUs)."""
    with Path("/proc/stat").open(encoding="ascii") as stat:
        ticks = [int(v) for v in stat.readline().split()[1:]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # less idle, iowait


class Worker:
    """An engine's process: started, read its persons, timed on request."""

    def __init__(self, name: str, spec: Spec, batch: int, n_frames: int) -> None:
        command = [sys.executable, "-m", "bench.backends", "--worker", spec.kind]
        command += ["--batch", str(batch), "--frames", str(n_frames)]
        self.name, self.frames = name, n_frames
        self.process = subprocess.Popen(
            command,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env={**os.environ, **spec.env},
        )
        persons: list[list[list[float]]] = self._read()["persons"]  # type: ignore[assignment]
        self.persons = [np.asarray(p).reshape(-1, 5) for p in persons]

    def _read(self) -> dict[str, object]:
        assert self.process.stdout is not None
        line = self.process.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.name}: the worker ended (see its errors above)")
        answer: dict[str, object] = json.loads(line)
        return answer

    def time_pass(self) -> Pass:
        assert self.process.stdin is not None
        busy, start = busy_seconds(), time.perf_counter()
        self.process.stdin.write("go\n")
        self.process.stdin.flush()
        answer = self._read()
        wall = time.perf_counter() - start
        seconds, cpu = float(answer["seconds"]), float(answer["cpu"])  # type: ignore[arg-type]
        foreign = max(0.0, (busy_seconds() - busy) / wall - cpu)
        return Pass(self.name, seconds / self.frames * 1000, foreign)

    def close(self) -> None:
        assert self.process.stdin is not None
        self.process.stdin.close()
        self.process.wait()


def agreement(ours: Sequence[np.ndarray], ref: Sequence[np.ndarray]) -> str:
    """'k/n frames the same person count, worst IoU, largest score difference'."""

    same = [(o, r) for o, r in zip(ours, ref, strict=True) if len(o) == len(r)]
    pairs = [(o, r) for o, r in same if len(o)]
    iou = min(
        (float(iou_matrix(o[:, :4], r[:, :4]).max(axis=1).min()) for o, r in pairs), default=1.0
    )
    score = max(
        (float(np.abs(np.sort(o[:, 4]) - np.sort(r[:, 4])).max()) for o, r in pairs), default=0
    )
    persons = sum(len(r) for r in ref)
    return (
        f"{len(same)}/{len(ref)} frames same count ({persons} persons), "
        f"worst IoU {iou:.3f}, score diff <= {score:.1e}"
    )


def run_rounds(workers: Sequence[Worker], rounds: int) -> list[list[Pass]]:
    """ROUNDS rounds, one pass of each worker each, the order reversed every other round."""
    found = []
    for index in range(rounds):
        order = workers if index % 2 == 0 else workers[::-1]
        passes = [w.time_pass() for w in order]
        found.append(passes)
        line = " ".join(f"{p.engine}={p.ms_per_frame:.0f}/{p.foreign:.1f}" for p in passes)
        print(f"  round {index}: {line}", flush=True)
    return found


def report(rounds: Sequence[list[Pass]], label: str, names: Sequence[str]) -> None:
    """Medians over ROUNDS and the medians of the per-round ratios to the references."""
    if not rounds:
        print(f"\n  {label}: no rounds")
        return
    load = statistics.median(statistics.mean(p.foreign for p in r) for r in rounds)
    print(f"\n  {label}: {len(rounds)} rounds, other processes {load:.2f} cores (median)")
    refs = [n for n in ("OpenCV 4 DNN", "csc eager", "csc packed") if n in names]
    print(f"  {'engine':<28} {'ms/frame':>9}" + "".join(f"  {'x ' + r:>16}" for r in refs))
    by_name = [{p.engine: p.ms_per_frame for p in r} for r in rounds]
    for name in names:
        ms = statistics.median(r[name] for r in by_name)
        ratios = [statistics.median(r[ref] / r[name] for r in by_name) for ref in refs]
        print(f"  {name:<28} {ms:9.1f}" + "".join(f"  {x:16.2f}" for x in ratios))


def drive(
    names: Sequence[str], batches: Sequence[int], n_frames: int, rounds: int, quiet: float
) -> None:

    print("csc inference backends (issue 29): YOLOv3-tiny, fp32, 608 px")
    print(f"machine  {machine_line('cpu')}; {', '.join(optional_versions())}")
    print(f"load     {os.getloadavg()}; {THREADS} threads per engine, {n_frames} frames a pass")
    onnx = any(ENGINES[n].kind in ("onnxruntime", "openvino-latency") for n in names)
    if onnx and not onnx_path().is_file():
        export_onnx(onnx_path())
    for batch in batches:
        workers = [Worker(n, ENGINES[n], batch, n_frames) for n in names]
        print(f"\nbatch {batch}: persons against csc eager")
        ref = next(w for w in workers if w.name == "csc eager").persons
        for w in workers:
            print(f"  {w.name:<28} {agreement(w.persons, ref)}")
        found = run_rounds(workers, rounds)
        for w in workers:
            w.close()
        calm = [r for r in found if statistics.mean(p.foreign for p in r) < quiet]
        busy = [r for r in found if statistics.mean(p.foreign for p in r) >= quiet]
        report(calm, f"batch {batch}, quiet (others < {quiet} cores over the round)", names)
        report(busy, f"batch {batch}, loaded", names)
    print(f"\nload     {os.getloadavg()}")


def optional_versions() -> list[str]:
    """'onnxruntime 1.x' and 'openvino 2026.x' where installed."""
    return [f"{p} {version(p)}" for p in ("onnxruntime", "openvino") if find_spec(p) is not None]


def available(names: Sequence[str]) -> list[str]:
    """NAMES less those whose package is not installed (said once each)."""
    kept = []
    for name in names:
        needs = ENGINES[name].needs
        if needs is not None and find_spec(needs) is None:
            print(f"{name}: skipped ({needs} is not installed)")
        else:
            kept.append(name)
    return kept


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m bench.backends", description=__doc__)
    parser.add_argument("--engines", nargs="+", choices=list(ENGINES), default=list(ENGINES))
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 8])
    parser.add_argument("--frames", type=int, default=8, help="frames per timed pass")
    parser.add_argument("--rounds", type=int, default=12, help="timed passes per engine")
    parser.add_argument("--quiet", type=float, default=0.3, help="cores of others: quiet below")
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--batch", type=int, default=1, help=argparse.SUPPRESS)
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.worker:
        return worker(args.worker, args.batch, args.frames)
    names = available(["csc eager", *(n for n in args.engines if n != "csc eager")])
    drive(names, args.batches, args.frames, args.rounds, args.quiet)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The person detector: a Darknet YOLO network in torch, batched, on CPU or CUDA.

`load_detector(config)` builds it from the fetched YOLOv3-tiny (or the user's own
weights and cfg); `Detector.detect(frames)` takes BGR frames of any size and returns
each frame's boxes in that frame's pixels.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from csc.assets import asset_path
from csc.config import DetectorConfig
from csc.detect.capability import BF16_FLAGS, cpu_info, native_bf16
from csc.detect.cfg import DarknetCfg, YoloSpec, layer_shapes, parse_cfg
from csc.detect.darknet import Darknet
from csc.detect.decode import decode_head, nms
from csc.detect.detections import Detections
from csc.detect.preprocess import (
    Placement,
    as_bgr,
    clip_to_image,
    letterbox,
    resize_plain,
    to_image_xyxy,
)
from csc.detect.weights import read_weights
from csc.errors import DetectorError

log = logging.getLogger(__name__)

FETCHED = {"yolov3-tiny": ("yolov3-tiny.weights", "yolov3-tiny.cfg")}
DEFAULT_CFG = {"yolov3": "yolov3.cfg"}


def read_class_names(path: Path) -> tuple[str, ...]:
    """One class name a line (Darknet's `coco.names`)."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise DetectorError(f"{path}: cannot read the class names ({err.strerror})") from None
    return tuple(name.strip() for name in lines if name.strip())


def _device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise DetectorError(
            f"[detector] device = 'cuda', but this torch ({torch.__version__}) sees no CUDA "
            "GPU; use --device cpu, or install a CUDA build of torch"
        )
    return torch.device(name)


class Detector:
    """A loaded network and how to run it (see `load_detector`)."""

    def __init__(
        self,
        config: DetectorConfig,
        cfg: DarknetCfg,
        network: Darknet,
        class_names: Sequence[str],
        *,
        pack: bool = True,
    ) -> None:
        self.config = config
        self.cfg = cfg
        self.class_names = tuple(class_names)
        unknown = [c for c in config.classes if c not in self.class_names]
        if unknown:
            raise DetectorError(
                f"[detector] classes: {unknown[0]!r} is not among the model's classes "
                f"({', '.join(self.class_names[:5])}, ...)"
            )
        self.keep_class_ids = np.array([self.class_names.index(c) for c in config.classes])
        self.input_size = config.input_size
        self.device = _device(config.device)
        if cfg.net.channels != 3:
            raise DetectorError(f"{cfg.path}: channels={cfg.net.channels}; csc feeds 3 (RGB)")
        layer_shapes(cfg, height=self.input_size, width=self.input_size)  # fits, or says why
        self.heads = [spec for spec in cfg.layers if isinstance(spec, YoloSpec)]
        self.memory_format = (
            torch.channels_last if config.channels_last else torch.contiguous_format
        )
        self.network = network.eval().to(self.device)
        self.network.set_memory_format(self.memory_format)
        self.bf16, self.bf16_note = bf16_choice(config.bf16, self.device)
        if self.bf16_note is not None:
            _say_once(self.bf16_note)
        self.packed = (
            pack
            and self.device.type == "cpu"
            and config.channels_last
            and self.network.pack(
                batch=config.batch_size,
                height=self.input_size,
                width=self.input_size,
                dtype=torch.bfloat16 if self.bf16 else torch.float32,
                head_classes=self.keep_class_ids.tolist(),
                winograd=config.winograd,
            )
        )
        # the packed heads compute only the kept classes: box, objectness, then class k
        self.kept_heads = [dataclasses.replace(h, classes=len(config.classes)) for h in self.heads]

    @property
    def path(self) -> str:
        """How the network runs, in one line: device, kernels, precision, and why not faster."""
        precision = "bf16" if self.bf16 else "fp32"
        if self.device.type != "cpu":
            kernels = f"torch on {self.device.type}"
        elif self.packed:
            kernels = "oneDNN packed, fused convolutions"
        elif not self.config.channels_last:
            kernels = "eager torch (channels_last off, so no oneDNN packing)"
        elif self.network.pack_problem is not None:
            kernels = f"eager torch (oneDNN packed: {self.network.pack_problem})"
        else:
            kernels = "eager torch"
        stem = f", first {self.network.stem} layers frame by frame" if self.network.stem else ""
        wide = self.network.winograd_layers
        winograd = f", {len(wide)} wide 3x3 as Winograd F(4x4, 3x3)" if wide else ""
        fused = self.network.conv_pool_layers
        pools = "".join(f", layers {i}-{i + 1} as one conv + maxpool" for i in fused)
        note = f"; {self.bf16_note}" if self.bf16_note else ""
        return f"{kernels}{winograd}{pools}{self._kernels()}{stem}, {precision}{note}"

    def _kernels(self) -> str:
        """', C kernels by <compiler>' where the network uses csc's C kernels, ', no C kernels
        (<why>)' where it could have, else ''."""
        if self.network.kernels is not None:
            return f", C kernels by {self.network.kernels.compiler}"
        problem = self.network.kernels_problem
        return f", no C kernels ({problem})" if problem else ""

    def detect(self, frames: Sequence[NDArray[np.uint8]]) -> list[Detections]:
        """Persons (or the configured classes) in each BGR frame, in batches."""
        results: list[Detections] = []
        for start, chunk in _chunks(frames, self.config.batch_size):
            images, placements = self._prepare(chunk, start)
            boxes, scores = self._run(images)
            results += [self._select(boxes[i], scores[i], placements[i]) for i in range(len(chunk))]
        return results

    def raw_outputs(self, frames: Sequence[NDArray[np.uint8]]) -> NDArray[np.float32]:
        """All heads' decoded rows in OpenCV DNN's layout, (B, N, 5 + classes):
        cx, cy, w, h, sigmoid(obj), then sigmoid(obj) * sigmoid(class) (no threshold)."""
        chunks = [
            self._decoded(self._prepare(chunk, start)[0]).cpu().numpy()
            for start, chunk in _chunks(frames, self.config.batch_size)
        ]
        rows = np.concatenate(chunks)
        rows[..., 5:] *= rows[..., 4:5]
        return rows

    def _prepare(
        self, frames: Sequence[NDArray[np.uint8]], start: int
    ) -> tuple[torch.Tensor, list[Placement]]:
        fit = letterbox if self.config.letterbox else resize_plain
        prepared = [fit(as_bgr(f, start + i), self.input_size) for i, f in enumerate(frames)]
        batch = np.stack([p[0] for p in prepared])  # B, S, S, 3 uint8 RGB
        # NHWC memory is channels_last: the permuted view needs no copy
        tensor = torch.from_numpy(batch).to(self.device).permute(0, 3, 1, 2)
        tensor = tensor.to(torch.float32).mul_(1.0 / 255.0)
        return tensor.contiguous(memory_format=self.memory_format), [p[1] for p in prepared]

    def _autocast(self) -> contextlib.AbstractContextManager[object]:
        if not self.bf16 or self.packed:  # packed convs already run in bf16
            return contextlib.nullcontext()
        return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)

    def _decoded(self, images: torch.Tensor, *, kept_classes: bool = False) -> torch.Tensor:
        with torch.inference_mode(), self._autocast():
            heads = self.network(images, kept_classes=kept_classes)
        specs = self.kept_heads if kept_classes else self.heads
        with torch.inference_mode():
            rows = [
                decode_head(raw, spec, net_height=self.input_size, net_width=self.input_size)
                for raw, spec in zip(heads, specs, strict=True)
            ]
            return torch.cat(rows, dim=1)

    def _run(self, images: torch.Tensor) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """Boxes (B, N, 4) cx, cy, w, h and kept-class scores (B, N, K), on the CPU."""
        pruned = bool(self.packed)  # the packed heads hold the kept classes only
        rows = self._decoded(images, kept_classes=pruned)
        class_ids = np.arange(len(self.keep_class_ids)) if pruned else self.keep_class_ids
        ids = torch.as_tensor(class_ids + 5, device=rows.device)
        scores = rows[..., 4:5] * rows.index_select(2, ids)
        return rows[..., :4].cpu().numpy(), scores.cpu().numpy()

    def _select(
        self, boxes: NDArray[np.float32], scores: NDArray[np.float32], placement: Placement
    ) -> Detections:
        """Threshold, per-class NMS, boxes to image pixels; best score first."""
        anchor_idx, class_idx = np.nonzero(scores >= self.config.score_threshold)
        if anchor_idx.size == 0:
            return Detections.empty()
        cand_boxes = to_image_xyxy(boxes[anchor_idx], placement, self.input_size, clip=False)
        cand_scores = scores[anchor_idx, class_idx]
        kept = [
            np.flatnonzero(class_idx == k)[
                nms(
                    cand_boxes[class_idx == k],
                    cand_scores[class_idx == k],
                    iou_threshold=self.config.nms_threshold,
                )
            ]
            for k in np.unique(class_idx)
        ]
        keep = np.concatenate(kept)
        keep = keep[np.argsort(-cand_scores[keep], kind="stable")]
        final = cand_boxes[keep]
        clip_to_image(final, placement)
        return Detections(
            boxes_xyxy=final.astype(np.float32),
            scores=cand_scores[keep].astype(np.float32),
            class_ids=self.keep_class_ids[class_idx[keep]].astype(np.int64),
        )


def bf16_choice(setting: bool | str, device: torch.device) -> tuple[bool, str | None]:
    """Whether to run in bf16 for `[detector] bf16 = SETTING` on DEVICE, and a note where
    csc overrules the setting: `true` on a CPU without native bf16 runs fp32 (emulated bf16
    is about 10x slower there); `"force"` runs bf16 anyway."""
    if setting == "force" or setting is False or device.type != "cpu":
        return setting is not False, None
    cpu = cpu_info()
    if native_bf16(cpu):
        return True, None
    return False, (
        f"bf16 = true, but this CPU ({cpu.model}) has no native bf16 "
        f"({', '.join(sorted(BF16_FLAGS))}), where bf16 is slower than fp32: running fp32 "
        '(bf16 = "force" insists)'
    )


@functools.cache
def _say_once(note: str) -> None:
    log.warning("%s", note)


def _chunks(
    frames: Sequence[NDArray[np.uint8]], size: int
) -> Iterator[tuple[int, Sequence[NDArray[np.uint8]]]]:
    for start in range(0, len(frames), size):
        yield start, frames[start : start + size]


def _model_paths(
    config: DetectorConfig, weights: Path | None, cfg: Path | None
) -> tuple[Path, Path]:
    """The weights and cfg to load: the user's, else the fetched assets of the model."""
    if config.model in FETCHED:
        weights_name, cfg_name = FETCHED[config.model]
        return weights or asset_path(weights_name), cfg or asset_path(cfg_name)
    if weights is None:
        raise DetectorError(
            f"model {config.model!r} needs your own weights: pass --weights "
            f"{config.model}.weights (and --cfg {config.model}.cfg, or `csc models fetch "
            f"--model {config.model}` for the stock cfg)"
        )
    if cfg is None:
        if config.model not in DEFAULT_CFG:
            raise DetectorError(f"model {config.model!r}: pass its cfg with --cfg")
        cfg = asset_path(DEFAULT_CFG[config.model])
    return weights, cfg


def load_detector(
    config: DetectorConfig,
    *,
    weights: Path | None = None,
    cfg: Path | None = None,
    names: Path | None = None,
    pack: bool = True,
) -> Detector:
    """Build the detector of CONFIG (model, device, input size, ...).

    With WEIGHTS and CFG None, `yolov3-tiny` uses the fetched assets; `yolov3` needs the
    user's weights (its cfg may be the fetched stock one). NAMES (one class a line)
    defaults to the fetched COCO names. On the CPU with channels_last, the convolutions
    run as oneDNN's packed, fused kernels unless PACK is False (eager torch).
    """
    weights_path, cfg_path = _model_paths(config, weights, cfg)
    parsed = parse_cfg(cfg_path)
    darknet_weights = read_weights(weights_path, parsed)
    class_names = read_class_names(names or asset_path("coco.names"))
    if len(class_names) != parsed.classes:
        raise DetectorError(
            f"{cfg_path}: the model has {parsed.classes} classes but "
            f"{names or 'coco.names'} lists {len(class_names)}; pass the model's names file"
        )
    log.info("detector: %s with %s on %s", cfg_path, weights_path, config.device)
    return Detector(config, parsed, Darknet(parsed, darknet_weights), class_names, pack=pack)

"""A Darknet network (YOLOv3, YOLOv3-tiny and kin) as a torch module.

Layers follow Darknet's semantics, which OpenCV's Darknet importer reproduces:
convolutions with batch norm (folded into the kernel and bias at load time, as OpenCV
does, eps 1e-6) and a leaky ReLU of slope 0.1; maxpool padded by `padding` = size - 1
cells with floor(p/2) before and the rest after (so YOLOv3-tiny's size-2 stride-1 pool
keeps 13x13 by padding one cell right and bottom); route = channel concat; shortcut =
add; upsample = nearest. The forward pass returns each yolo layer's raw input; decoding
lives in `csc.detect.decode`.
"""

from __future__ import annotations

import functools
import logging
import sys
from collections.abc import Sequence

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from csc.detect import conv_pool, winograd
from csc.detect.capability import packed_conv_problem
from csc.detect.cfg import (
    ConvSpec,
    DarknetCfg,
    MaxpoolSpec,
    RouteSpec,
    ShortcutSpec,
    UpsampleSpec,
    YoloSpec,
    layer_shapes,
    maxpool_out,
)
from csc.detect.conv_pool import ConvPool, conv_pool_fits
from csc.detect.native import NativeKernels, native_kernels
from csc.detect.weights import ConvWeights, DarknetWeights
from csc.detect.winograd import WinogradConv, winograd_fits

log = logging.getLogger(__name__)

BN_EPS = 1e-6  # Darknet's and OpenCV's batch-norm epsilon
LEAKY_SLOPE = 0.1


def fold_batch_norm(layer: ConvWeights) -> tuple[np.ndarray, np.ndarray]:
    """Kernel and bias of the conv that equals conv + batch norm (inference)."""
    kernel = layer.weights.astype(np.float64)
    if layer.scales is None or layer.rolling_mean is None or layer.rolling_variance is None:
        return kernel.astype(np.float32), layer.biases.astype(np.float32)
    factor = layer.scales / np.sqrt(layer.rolling_variance.astype(np.float64) + BN_EPS)
    bias = layer.biases - layer.rolling_mean * factor
    return (kernel * factor[:, None, None, None]).astype(np.float32), bias.astype(np.float32)


def activate(x: Tensor, name: str) -> Tensor:
    """Darknet's activations, in place where the input is a fresh tensor."""
    if name == "leaky":
        return F.leaky_relu(x, LEAKY_SLOPE, inplace=True)
    if name == "relu":
        return F.relu(x, inplace=True)
    if name == "logistic":
        return torch.sigmoid(x)
    if name == "mish":
        return F.mish(x)
    if name == "swish":
        return F.silu(x)
    return x


def maxpool(x: Tensor, spec: MaxpoolSpec) -> Tensor:
    """Darknet maxpool: pad floor(p/2) before, ceil(p/2) after, with -inf."""
    before = spec.padding // 2
    after = spec.padding - before
    height, width = x.shape[-2:]
    out_h, out_w = maxpool_out(height, spec), maxpool_out(width, spec)
    plain = ((height - spec.size) // spec.stride + 1, (width - spec.size) // spec.stride + 1)
    if spec.size == 2 and x.is_contiguous(memory_format=torch.channels_last) and not tracing():
        if spec.stride == 2 and plain == (out_h, out_w):
            return _max_2x2_stride_2(x, *plain)  # Darknet's default padding 1 never reached
        if spec.stride == 1 and spec.padding == 1:
            return _max_2x2_stride_1(x)
    if before == 0 and plain == (out_h, out_w):  # the padding is never reached
        return F.max_pool2d(x, spec.size, spec.stride)
    if before == after and before <= spec.size // 2:
        return F.max_pool2d(x, spec.size, spec.stride, padding=before)
    padded = F.pad(x, (before, after, before, after), value=float("-inf"))
    return F.max_pool2d(padded, spec.size, spec.stride)


def tracing() -> bool:
    """Whether torch is tracing the network (`torch.onnx.export`, `torch.jit.trace`,
    `torch.compile`): traces take `max_pool2d`, not the strided maxima.

    `_max_2x2_stride_1` writes into slices of its output (`out=`). A trace keeps no writes
    into views, so the ONNX export of that pool was the identity (raw heads off by up to
    10 on real frames); dynamo breaks the graph there.
    """
    # an export imports torch.onnx: not imported, none runs (importing it costs 0.03-0.17 s)
    exporting = "torch.onnx" in sys.modules and torch.onnx.is_in_onnx_export()
    return torch._C._is_tracing() or exporting or torch.compiler.is_compiling()


# Elementwise maxima of strided views: on channels_last (NHWC) tensors they read memory
# in order, where max_pool2d also computes the indices of the maxima. NaN propagates in both.
def _max_2x2_stride_2(x: Tensor, out_h: int, out_w: int) -> Tensor:
    """Size 2, stride 2, no padding reached: the OUT_H x OUT_W maxima of 2 x 2 windows."""
    nhwc = x.permute(0, 2, 3, 1)
    rows = torch.maximum(nhwc[:, 0 : 2 * out_h : 2], nhwc[:, 1 : 2 * out_h : 2])
    cols = torch.maximum(rows[:, :, 0 : 2 * out_w : 2], rows[:, :, 1 : 2 * out_w : 2])
    return cols.permute(0, 3, 1, 2)


def _max_2x2_stride_1(x: Tensor) -> Tensor:
    """Size 2, stride 1, the one padding row and column after (-inf): the shape stays."""
    nhwc = x.permute(0, 2, 3, 1)
    rows = nhwc.clone()
    torch.maximum(rows[:, :-1], nhwc[:, 1:], out=rows[:, :-1])
    out = rows.clone()
    torch.maximum(out[:, :, :-1], rows[:, :, 1:], out=out[:, :, :-1])
    return out.permute(0, 3, 1, 2)


# oneDNN's fused convolution (what torch.compile's CPU backend emits): a kernel packed
# once into oneDNN's blocked layout, the activation applied inside the convolution.
_FUSED_ACTIVATIONS: dict[str, tuple[str, list[float]]] = {
    "leaky": ("leaky_relu", [LEAKY_SLOPE]),
    "relu": ("relu", []),
    "linear": ("none", []),
}
# the activations WinogradConv and ConvPool apply themselves: leaky ReLU slopes (None: linear)
_OWN_SLOPES: dict[str, float | None] = {"leaky": LEAKY_SLOPE, "relu": 0.0, "linear": None}


# A batch's first layers run frame by frame while one frame's output is larger than this:
# eight frames of YOLOv3-tiny's first layers at 416 px (11 MB each) overflow the caches,
# and the conv and maxpool read them back from memory (per frame 2.5x slower at batch 8).
STEM_FRAME_BYTES = 2 * 1024 * 1024


def stem_length(cfg: DarknetCfg, *, height: int, width: int, element_bytes: int) -> int:
    """How many leading layers run frame by frame: those up to the first whose output (one
    frame, ELEMENT_BYTES per value) fits STEM_FRAME_BYTES; 0 where the first layer's does.

    The later layers, on small activations and large kernels, gain from the batch: each
    kernel is read once for all its frames.
    """
    shapes = layer_shapes(cfg, height=height, width=width)
    for index, shape in enumerate(shapes):
        if shape.channels * shape.height * shape.width * element_bytes <= STEM_FRAME_BYTES:
            return 0 if index == 0 else index + 1
    return len(shapes)


def onednn_available(dtype: torch.dtype = torch.float32) -> bool:
    """Whether oneDNN's packed, fused convolutions run in DTYPE on this CPU (a probe)."""
    return packed_conv_problem(dtype) is None


class PackedConv(nn.Module):
    """A conv + activation as one oneDNN call, its kernel packed for INPUT_SHAPE (CPU).

    Packing once saves the kernel reorder eager torch does on every call; fusing saves
    a pass over the output. DTYPE float32 or bfloat16 (the bias stays float32).
    """

    def __init__(
        self,
        conv: nn.Conv2d,
        activation: str,
        *,
        input_shape: tuple[int, int, int, int],
        dtype: torch.dtype,
        rows: Sequence[int] | None = None,
    ) -> None:
        """ROWS: the output channels computed (default all)."""
        super().__init__()
        self.padding = list(conv.padding)
        self.stride = list(conv.stride)
        self.dilation = list(conv.dilation)
        self.groups = conv.groups
        assert conv.bias is not None
        weight, bias = conv.weight.detach(), conv.bias.detach()
        if rows is not None:
            index = torch.as_tensor(list(rows), dtype=torch.long)
            weight = weight.index_select(0, index).contiguous(memory_format=torch.channels_last)
            bias = bias.index_select(0, index)
        self.bias = bias.float()
        self.packed = torch.ops.mkldnn._reorder_convolution_weight(
            weight.to(dtype),
            self.padding,
            self.stride,
            self.dilation,
            self.groups,
            list(input_shape),
        )
        self.attr, self.scalars = _FUSED_ACTIVATIONS.get(activation, ("none", []))
        self.after = None if activation in _FUSED_ACTIVATIONS else activation

    def forward(self, x: Tensor) -> Tensor:
        """The convolution and its activation on X (N, C, H, W) of the packed input shape."""
        y: Tensor = torch.ops.mkldnn._convolution_pointwise(
            x,
            self.packed,
            self.bias,
            self.padding,
            self.stride,
            self.dilation,
            self.groups,
            self.attr,
            self.scalars,
            "",
        )
        return y if self.after is None else activate(y, self.after)


class Darknet(nn.Module):
    """The network of a cfg with its weights; `forward` gives the yolo layers' inputs."""

    def __init__(self, cfg: DarknetCfg, weights: DarknetWeights) -> None:
        super().__init__()
        self.cfg = cfg
        self.convs = nn.ModuleDict()
        for index, (spec, layer) in enumerate(zip(cfg.layers, weights.layers, strict=True)):
            if isinstance(spec, ConvSpec) and layer is not None:
                self.convs[str(index)] = _conv_module(spec, layer)
        self.reads: dict[int, frozenset[int]] = {}  # layer -> the earlier outputs it reads
        for index, spec in enumerate(cfg.layers):
            if isinstance(spec, RouteSpec):
                self.reads[index] = frozenset(spec.layers)
            elif isinstance(spec, ShortcutSpec):
                self.reads[index] = frozenset({spec.source})
            elif isinstance(spec, YoloSpec):
                self.reads[index] = frozenset({index - 1})
        self.referenced = frozenset().union(*self.reads.values())
        self.packed: dict[str, nn.Module] = {}  # PackedConv or WinogradConv
        self.pruned: dict[str, PackedConv] = {}  # head convs computing the kept classes only
        self.input_dtype = torch.float32
        self.stem = 0  # leading layers run frame by frame in a batch (set by `pack`)
        self.pack_problem: str | None = None  # why `pack` left eager torch on, if it did
        self.kernels: NativeKernels | None = None  # csc's C kernels, where `pack` uses them
        self.kernels_problem: str | None = None  # why it does not, if it does not

    def set_memory_format(self, memory_format: torch.memory_format) -> None:
        """Lay the kernels out as the inputs will be (channels_last: NHWC)."""
        for conv in self.convs.values():
            assert isinstance(conv, nn.Conv2d)
            conv.weight.data = conv.weight.data.contiguous(memory_format=memory_format)

    def head_rows(self, index: int, class_ids: Sequence[int]) -> list[int]:
        """The output channels of head conv INDEX that box, objectness and CLASS_IDS use."""
        spec = self.cfg.layers[index + 1]
        assert isinstance(spec, YoloSpec)
        per_anchor = 5 + spec.classes
        kept = [0, 1, 2, 3, 4, *(5 + int(c) for c in class_ids)]
        return [a * per_anchor + k for a in range(len(spec.anchors)) for k in kept]

    def pack(
        self,
        *,
        batch: int,
        height: int,
        width: int,
        dtype: torch.dtype,
        head_classes: Sequence[int] | None = None,
        winograd: bool = False,
        native: bool = True,
    ) -> bool:
        """Switch the convs to oneDNN's packed, fused ones (CPU, channels_last input).

        With HEAD_CLASSES, the convs feeding the yolo layers are also packed computing only
        the channels of those classes (`forward(x, kept_classes=True)`). With WINOGRAD
        (float32 only), the wide 3 x 3 convs run as Winograd F(4x4, 3x3)
        (`csc.detect.winograd`). Where NATIVE and csc's C kernels build here
        (`checked_kernels`), they do the Winograd tile transforms and, in float32, the first
        conv with its maxpool (`csc.detect.conv_pool`). Each choice is tried in turn, the
        fastest first: Winograd with the C kernels, Winograd without, direct with the C
        kernels, direct without. The first whose self-check on a random input agrees with
        the eager network (float32) is kept; where none does, nothing changes. Returns
        whether the packed path is on.
        """
        problem = packed_conv_problem(dtype)
        if problem is not None:  # this CPU (or torch) cannot: eager torch, said once
            log.debug("oneDNN packed convolutions unavailable (%s); using eager torch", problem)
            self.pack_problem = problem
            return False
        kernels = checked_kernels() if native else "not asked for"
        self.kernels, self.kernels_problem = None, kernels if isinstance(kernels, str) else None
        choices = _pack_choices(winograd, dtype, None if isinstance(kernels, str) else kernels)
        for use_winograd, use_kernels in choices:
            problem = self._pack_checked(
                batch=batch,
                height=height,
                width=width,
                dtype=dtype,
                head_classes=head_classes,
                winograd=use_winograd,
                kernels=use_kernels,
            )
            if problem is None:
                self.kernels = use_kernels
                return True
            with_c = use_kernels is not None
            log.debug(
                "packed (Winograd %s, C kernels %s) not used: %s", use_winograd, with_c, problem
            )
            if use_kernels is not None:
                self.kernels_problem = problem
        self.pack_problem = problem
        log.warning("oneDNN packed convolutions not used (%s); using eager torch", problem)
        return False

    def _pack_checked(
        self,
        *,
        batch: int,
        height: int,
        width: int,
        dtype: torch.dtype,
        head_classes: Sequence[int] | None,
        winograd: bool,
        kernels: NativeKernels | None,
    ) -> str | None:
        """Build the packed convs and switch to them if they agree with eager torch; None
        where they do, else why not (one line)."""
        shapes = layer_shapes(self.cfg, height=height, width=width)
        channels = [self.cfg.net.channels, *(s.channels for s in shapes)]
        sizes = [(height, width), *((s.height, s.width) for s in shapes)]
        element_bytes = torch.empty(0, dtype=dtype).element_size()
        stem = (
            stem_length(self.cfg, height=height, width=width, element_bytes=element_bytes)
            if batch > 1
            else 0
        )
        try:
            packed: dict[str, nn.Module] = {}
            pruned: dict[str, PackedConv] = {}
            with torch.no_grad():
                for index, spec in enumerate(self.cfg.layers):
                    conv = self.convs[str(index)] if isinstance(spec, ConvSpec) else None
                    if isinstance(spec, ConvSpec) and isinstance(conv, nn.Conv2d):
                        frames = 1 if index < stem else batch
                        shape = (frames, channels[index], *sizes[index])
                        if kernels is not None and self._pools_after(index, sizes[index]):
                            slope = _OWN_SLOPES[spec.activation]
                            packed[str(index)] = ConvPool(conv, slope=slope, kernels=kernels)
                        else:
                            packed[str(index)] = _fast_conv(
                                spec,
                                conv,
                                input_shape=shape,
                                dtype=dtype,
                                winograd=winograd,
                                kernels=kernels,
                            )
                        if head_classes is not None and index + 1 in self.head_inputs:
                            pruned[str(index)] = PackedConv(
                                conv,
                                spec.activation,
                                input_shape=shape,
                                dtype=dtype,
                                rows=self.head_rows(index, head_classes),
                            )
            agrees = self._agrees_with_eager(
                packed, pruned, head_classes, height=height, width=width, dtype=dtype, stem=stem
            )
        except (RuntimeError, TypeError) as err:
            return str(err).strip().splitlines()[0]
        if not agrees:
            return "the packed network disagrees with eager torch"
        self.packed, self.pruned, self.input_dtype, self.stem = packed, pruned, dtype, stem
        return None

    def _pools_after(self, index: int, size: tuple[int, int]) -> bool:
        """Whether conv INDEX, on a SIZE (height, width) input, and the maxpool after it run
        as one `ConvPool`: it fits, and no later layer reads the conv's own output."""
        spec = self.cfg.layers[index]
        after = self.cfg.layers[index + 1] if index + 1 < len(self.cfg.layers) else None
        return (
            isinstance(spec, ConvSpec)
            and isinstance(after, MaxpoolSpec)
            and spec.activation in _OWN_SLOPES
            and index not in self.referenced
            and conv_pool_fits(spec, after, *size)
        )

    def _pooled(self, index: int) -> bool:
        """Whether maxpool INDEX is done already, by the `ConvPool` of the conv before it."""
        return isinstance(self.packed.get(str(index - 1)), ConvPool)

    @property
    def conv_pool_layers(self) -> tuple[int, ...]:
        """The convs running with the maxpool after them as one `ConvPool` (C kernels)."""
        return tuple(int(k) for k, m in self.packed.items() if isinstance(m, ConvPool))

    @property
    def winograd_layers(self) -> tuple[int, ...]:
        """The convs running as Winograd F(4x4, 3x3) (none unless packed)."""
        return tuple(int(k) for k, m in self.packed.items() if isinstance(m, WinogradConv))

    @property
    def head_inputs(self) -> frozenset[int]:
        """The indices of the yolo layers (each reads the layer before it)."""
        return frozenset(i for i, s in enumerate(self.cfg.layers) if isinstance(s, YoloSpec))

    def _agrees_with_eager(
        self,
        packed: dict[str, nn.Module],
        pruned: dict[str, PackedConv],
        head_classes: Sequence[int] | None,
        *,
        height: int,
        width: int,
        dtype: torch.dtype,
        stem: int,
    ) -> bool:
        frames = 2 if stem else 1  # two frames try the frame-by-frame stem and its joins
        x = torch.rand(
            frames, self.cfg.net.channels, height, width, generator=torch.Generator().manual_seed(0)
        )
        x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            want = self(x)
            self.packed, self.pruned, self.input_dtype, self.stem = packed, pruned, dtype, stem
            try:
                got = self(x)
                if head_classes is not None:
                    rows = [self.head_rows(i - 1, head_classes) for i in sorted(self.head_inputs)]
                    got += self(x, kept_classes=True)
                    want += [w[:, r] for w, r in zip(want, rows, strict=True)]
            finally:
                self.packed, self.pruned, self.input_dtype, self.stem = {}, {}, torch.float32, 0
        tol = 1e-3 if dtype == torch.float32 else 0.25
        return all(
            g.shape == w.shape
            and bool(torch.isfinite(g).all())
            and float((g.float() - w).abs().max()) <= tol * (1 + float(w.abs().max()))
            for g, w in zip(got, want, strict=True)
        )

    def forward(self, x: Tensor, *, kept_classes: bool = False) -> list[Tensor]:
        """The raw inputs of the yolo layers, in cfg order, for an image batch X.

        X is (N, C, H, W), RGB scaled to 0-1, at the network's input size; decoding the heads into
        boxes is the detector's job. KEPT_CLASSES (packed with head classes): each head has
        only the channels of `head_rows`, 5 + K per anchor.
        """
        kept: dict[int, Tensor] = {}
        heads: list[Tensor] = []
        x = x.to(self.input_dtype)
        start = 0
        if self.stem and x.shape[0] > 1:
            x, kept, heads = self._stem(x, kept_classes=kept_classes)
            start = self.stem
        _, _, heads = self._run_layers(
            x, start, len(self.cfg.layers), kept_classes=kept_classes, kept=kept, heads=heads
        )
        return heads

    def _stem(
        self, x: Tensor, *, kept_classes: bool
    ) -> tuple[Tensor, dict[int, Tensor], list[Tensor]]:
        """The first `stem` layers, one frame at a time, joined back into a batch: the
        output, the kept outputs later layers read, and any heads."""
        runs = [
            self._run_layers(x[k : k + 1], 0, self.stem, kept_classes=kept_classes)
            for k in range(x.shape[0])
        ]
        joined = torch.cat([r[0] for r in runs])
        read_later = {i for layer, reads in self.reads.items() if layer >= self.stem for i in reads}
        kept = {k: torch.cat([r[1][k] for r in runs]) for k in runs[0][1] if k in read_later}
        heads = [torch.cat(h) for h in zip(*(r[2] for r in runs), strict=True)]
        return joined, kept, heads

    def _run_layers(
        self,
        x: Tensor,
        start: int,
        stop: int,
        *,
        kept_classes: bool,
        kept: dict[int, Tensor] | None = None,
        heads: list[Tensor] | None = None,
    ) -> tuple[Tensor, dict[int, Tensor], list[Tensor]]:
        """Layers START to STOP on X, given the outputs KEPT so far; the last output, the
        kept outputs and the heads."""
        kept = {} if kept is None else kept
        heads = [] if heads is None else heads
        for index in range(start, stop):
            spec = self.cfg.layers[index]
            if isinstance(spec, ConvSpec):
                key = str(index)
                if kept_classes and key in self.pruned:
                    x = self.pruned[key](x)
                elif self.packed:
                    x = self.packed[key](x)
                else:
                    x = activate(self.convs[key](x), spec.activation)
            elif isinstance(spec, MaxpoolSpec):
                x = x if self._pooled(index) else maxpool(x, spec)
            elif isinstance(spec, RouteSpec):
                parts = [kept[i] for i in spec.layers]
                if spec.groups > 1:
                    parts = [p.chunk(spec.groups, dim=1)[spec.group_id] for p in parts]
                x = parts[0] if len(parts) == 1 else torch.cat(parts, dim=1)
            elif isinstance(spec, ShortcutSpec):
                x = activate(x + kept[spec.source], spec.activation)
            elif isinstance(spec, UpsampleSpec):
                x = F.interpolate(x, scale_factor=spec.stride, mode="nearest")
            elif isinstance(spec, YoloSpec):
                heads.append(kept[index - 1])
            if index in self.referenced:
                kept[index] = x
        return x, kept, heads


def _pack_choices(
    winograd: bool, dtype: torch.dtype, kernels: NativeKernels | None
) -> list[tuple[bool, NativeKernels | None]]:
    """The (Winograd, C kernels) packings `Darknet.pack` tries, the fastest first: Winograd
    where asked for, the C kernels where there are some, each in float32 only."""
    fp32 = dtype == torch.float32
    with_c = [kernels] if kernels is not None and fp32 else []
    wide = (True, False) if winograd and fp32 else (False,)
    return [(w, k) for w in wide for k in (*with_c, None)]


@functools.cache
def checked_kernels() -> NativeKernels | str:
    """csc's C kernels where they build, load and agree with torch here (its Winograd tile
    transforms and its conv + maxpool, each on a small layer; once per process), else why
    not (one line, also logged at debug level)."""
    kernels = native_kernels()
    if isinstance(kernels, str):
        problem: str | None = kernels
    else:
        problem = winograd.probe(kernels) or conv_pool.probe(kernels)
    if problem is None:
        return kernels
    log.debug("C kernels not used: %s", problem)
    return problem


def _fast_conv(
    spec: ConvSpec,
    conv: nn.Conv2d,
    *,
    input_shape: tuple[int, int, int, int],
    dtype: torch.dtype,
    winograd: bool,
    kernels: NativeKernels | None,
) -> nn.Module:
    """The packed module of a conv: Winograd F(4x4, 3x3) where WINOGRAD and it pays
    (`winograd_fits`; its tile transforms by KERNELS, else torch), else oneDNN's direct,
    fused convolution."""
    native = kernels is not None
    if winograd and spec.activation in _OWN_SLOPES and winograd_fits(spec, native=native):
        slope = _OWN_SLOPES[spec.activation]
        return WinogradConv(conv, slope=slope, input_shape=input_shape, kernels=kernels)
    return PackedConv(conv, spec.activation, input_shape=input_shape, dtype=dtype)


def _conv_module(spec: ConvSpec, layer: ConvWeights) -> nn.Conv2d:
    conv = nn.Conv2d(
        spec.in_channels,
        spec.filters,
        spec.size,
        stride=spec.stride,
        padding=spec.padding,
        groups=spec.groups,
        bias=True,
    )
    kernel, bias = fold_batch_norm(layer)
    with torch.no_grad():
        conv.weight.copy_(torch.from_numpy(kernel))
        assert conv.bias is not None
        conv.bias.copy_(torch.from_numpy(bias))
    conv.requires_grad_(False)
    return conv

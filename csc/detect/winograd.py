"""Winograd F(4x4, 3x3) convolutions: YOLOv3's wide 3 x 3 layers in a quarter of the products.

A 3 x 3, stride-1 convolution computes each 4 x 4 block of its output from a 6 x 6 tile of
its input. Winograd's minimal filtering (Lavin & Gray, "Fast Algorithms for Convolutional
Neural Networks", CVPR 2016) does it with 36 products per tile and channel pair where the
direct convolution needs 144:

    Y = A^T [ (G g G^T) * (B^T d B) ] A

for a kernel g (3 x 3), an input tile d (6 x 6) and the matrices below (the points 0, +-1,
+-2, infinity). Summed over the input channels, the elementwise product becomes 36
independent matrix products, (tiles x C) @ (C x K), one per tile position: csc runs them
as one grouped 1 x 1 oneDNN convolution (36 groups), whose packed kernels reach the CPU's
fp32 peak. The tile transforms are a few adds per value: in C where csc could build its
kernels on this machine (`csc.detect.native`: one pass each), else as torch's batched 6 x 6
matrix products.

Where it pays: oneDNN's direct convolutions already run at the CPU's fp32 peak, so only
fewer products make a layer faster, and they do where the products dominate, in the wide
layers (3 x 3 with >= 128 channels in and out, >= 64 with the C transforms; YOLOv3-tiny's
512 -> 1024 layer at 19 x 19 at 608 px: 1.70 G multiply-adds direct, 0.47 G as Winograd).
Narrow layers on large images are bound by memory, where the transforms' extra passes cost
more than they save. In float32 it agrees with the direct convolution to about 1e-5 of the
output's range; bfloat16 would round the transformed tiles, so csc uses it in float32 only.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from csc.detect.cfg import ConvSpec
from csc.detect.native import NativeKernels

OUT_PX = 4  # output block per tile: F(4 x 4, 3 x 3)
TILE_PX = OUT_PX + 2  # input tile
POSITIONS = TILE_PX * TILE_PX  # independent matrix products
# Narrower layers are bound by memory, where the direct convolution wins: below 128
# channels with torch's transforms, below 64 with the C ones (at 608 px on AVX-512, the
# 64 -> 128 layer at 76 x 76 is then 1.1x faster than direct, the 32 -> 64 one slower).
MIN_CHANNELS = 128
MIN_CHANNELS_NATIVE = 64

# B^T (input), G (kernel), A^T (output), Lavin & Gray's F(4, 3) with points 0, +-1, +-2.
INPUT_T = (
    (4, 0, -5, 0, 1, 0),
    (0, -4, -4, 1, 1, 0),
    (0, 4, -4, -1, 1, 0),
    (0, -2, -1, 2, 1, 0),
    (0, 2, -1, -2, 1, 0),
    (0, 4, 0, -5, 0, 1),
)
KERNEL = (
    (1 / 4, 0, 0),
    (-1 / 6, -1 / 6, -1 / 6),
    (-1 / 6, 1 / 6, -1 / 6),
    (1 / 24, 1 / 12, 1 / 6),
    (1 / 24, -1 / 12, 1 / 6),
    (0, 0, 1),
)
OUTPUT_T = (
    (1, 1, 1, 1, 1, 0),
    (0, 1, -1, 2, -2, 0),
    (0, 1, 1, 4, 4, 0),
    (0, 1, -1, 8, -8, 1),
)


def winograd_fits(spec: ConvSpec, *, native: bool = False) -> bool:
    """Whether a convolution is one this module computes, and where it pays: 3 x 3, stride
    1, padding 1, ungrouped, both sides >= MIN_CHANNELS wide (MIN_CHANNELS_NATIVE with the
    C transforms, NATIVE)."""
    return (
        spec.size == 3
        and spec.stride == 1
        and spec.padding == 1
        and spec.groups == 1
        and min(spec.in_channels, spec.filters) >= (MIN_CHANNELS_NATIVE if native else MIN_CHANNELS)
    )


def transformed_kernel(weight: Tensor) -> Tensor:
    """G g G^T for each (K, C) kernel of WEIGHT (K, C, 3, 3), position-major: (36 K, C, 1,
    1) float32, the grouped 1 x 1 convolution's kernel.

    One product (G kron G) @ the kernels' 9 taps, computed straight into that layout: the
    largest layer's transformed kernel is 75 MB (YOLOv3-tiny's 512 -> 1024), and no float64
    or permuted copy of it is made.
    """
    filters, channels = weight.shape[:2]
    g = torch.tensor(KERNEL, dtype=torch.float64)
    both = torch.kron(g, g).float()  # (36, 9): position (a, b) from tap (i, j)
    taps = weight.detach().float().permute(2, 3, 0, 1).reshape(9, filters * channels)
    return (both @ taps).view(POSITIONS * filters, channels, 1, 1)


def tile_bias(bias: Tensor) -> Tensor:
    """The grouped convolution's bias (36 K) that puts BIAS (K) on every output pixel: at
    tile position (1, 1) alone, whose output transform is all ones (A^T's column of the
    point 1), zero elsewhere."""
    tiled = torch.zeros(TILE_PX, TILE_PX, bias.numel(), dtype=bias.dtype)
    tiled[1, 1] = bias
    return tiled.reshape(-1)


class WinogradConv(nn.Module):
    """A 3 x 3, stride-1, padding-1 convolution + bias + leaky ReLU of SLOPE (0: ReLU; None:
    linear) on channels_last float32 input of INPUT_SHAPE (N, C, H, W), as F(4 x 4, 3 x 3).

    A batch runs frame by frame into one output: one frame's tiles stay in the caches,
    where a batch's would not (at 608 px, batch 4 was 1.2x slower per frame). KERNELS: the
    C tile transforms (`csc.detect.native`), else torch's.
    """

    def __init__(
        self,
        conv: nn.Conv2d,
        *,
        slope: float | None,
        input_shape: tuple[int, int, int, int],
        kernels: NativeKernels | None = None,
    ) -> None:
        super().__init__()
        self.kernels = kernels
        assert conv.bias is not None
        _, channels, height, width = input_shape
        self.filters, self.channels = conv.out_channels, channels
        self.height, self.width = height, width
        self.tiles_h, self.tiles_w = -(-height // OUT_PX), -(-width // OUT_PX)
        self.slope = slope
        self.input_t = torch.tensor(INPUT_T, dtype=torch.float32)
        self.output_t = torch.tensor(OUTPUT_T, dtype=torch.float32)
        self.args = ([0, 0], [1, 1], [1, 1], POSITIONS)  # padding, stride, dilation, groups
        self.bias = tile_bias(conv.bias.detach().float())
        kernel = transformed_kernel(conv.weight).contiguous(memory_format=torch.channels_last)
        one_frame = [1, POSITIONS * channels, self.tiles_h, self.tiles_w]
        self.packed = torch.ops.mkldnn._reorder_convolution_weight(kernel, *self.args, one_frame)

    def forward(self, x: Tensor) -> Tensor:
        """The convolution of X (N, C, H, W, channels_last), channels_last (N, K, H, W)."""
        out = torch.empty(x.shape[0], self.height, self.width, self.filters)  # NHWC
        for frame in range(x.shape[0]):
            if self.kernels is None:
                products = self._products(self._input_tiles(x[frame : frame + 1]))
                self._output_blocks(products, out[frame])
            else:
                products = self._products(self._native_input_tiles(x[frame]))
                blocks = products[0].permute(1, 2, 0)  # no copy: the products are NHWC
                self.kernels.output_blocks(blocks.contiguous(), out[frame], self.slope)
        return out.permute(0, 3, 1, 2)

    def _products(self, tiles: Tensor) -> Tensor:
        """The 36 matrix products of transformed TILES (1, 36 C, tiles_h, tiles_w) with the
        transformed kernel, plus the bias: (1, 36 K, tiles_h, tiles_w), channels_last."""
        products: Tensor = torch.ops.mkldnn._convolution_pointwise(
            tiles, self.packed, self.bias, *self.args, "none", [], ""
        )
        return products

    def _native_input_tiles(self, frame: Tensor) -> Tensor:
        """`_input_tiles` of FRAME (C, H, W) by the C kernel."""
        assert self.kernels is not None
        tiles = torch.empty(self.tiles_h, self.tiles_w, POSITIONS * self.channels)
        image = frame.permute(1, 2, 0).contiguous()  # no copy on channels_last
        self.kernels.input_tiles(image, tiles, (self.tiles_h, self.tiles_w))
        return tiles.unsqueeze(0).permute(0, 3, 1, 2)

    def _input_tiles(self, x: Tensor) -> Tensor:
        """B^T d B of every 6 x 6 tile (stride 4) of one frame X (1, C, H, W) zero-padded:
        the grouped convolution's input (1, 36 C, tiles_h, tiles_w), channels_last."""
        c, th, tw = self.channels, self.tiles_h, self.tiles_w
        rows_px, cols_px = th * OUT_PX + 2, tw * OUT_PX + 2
        padded = F.pad(
            x[0].permute(1, 2, 0),  # HWC, no copy on channels_last
            (0, 0, 1, cols_px - self.width - 1, 1, rows_px - self.height - 1),
        )
        rows = padded.as_strided((th, TILE_PX, cols_px * c), (OUT_PX * cols_px * c, cols_px * c, 1))
        across = torch.matmul(self.input_t, rows)  # th, 6 (a), W' C
        s = across.stride()
        tiles = across.as_strided((th, tw, TILE_PX, TILE_PX, c), (s[0], OUT_PX * c, s[1], c, 1))
        both = torch.matmul(self.input_t, tiles.reshape(-1, TILE_PX, c))  # (th tw a), b, C
        return both.view(1, th, tw, POSITIONS * c).permute(0, 3, 1, 2)

    def _output_blocks(self, products: Tensor, out: Tensor) -> None:
        """A^T m A of each tile's PRODUCTS (1, 36 K, tiles_h, tiles_w; the bias included),
        the blocks joined, cropped and activated into OUT (H, W, K)."""
        k, th, tw = self.filters, self.tiles_h, self.tiles_w
        m = products[0].permute(1, 2, 0).reshape(th * tw, TILE_PX, TILE_PX * k)
        down = torch.matmul(self.output_t, m).view(-1, TILE_PX, k)  # (th tw p), b, K
        blocks = torch.matmul(self.output_t, down).view(th, tw, OUT_PX, OUT_PX, k)
        image = blocks.permute(0, 2, 1, 3, 4).reshape(th * OUT_PX, tw * OUT_PX, k)
        cropped = image[: self.height, : self.width]
        if self.slope is None:
            out.copy_(cropped)
        else:
            torch._C._nn.leaky_relu(cropped, self.slope, out=out)


def probe(kernels: NativeKernels) -> str | None:
    """None where KERNELS' transforms equal torch's on a small layer (odd sizes, channels
    not a multiple of the C block, each activation), else how they differ."""
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        for slope in (0.1, 0.0, None):
            conv = nn.Conv2d(70, 66, 3, padding=1)
            nn.init.normal_(conv.weight, generator=gen)
            assert conv.bias is not None
            nn.init.normal_(conv.bias, generator=gen)
            x = torch.randn(2, 70, 9, 11, generator=gen)
            x = x.contiguous(memory_format=torch.channels_last)
            ours = WinogradConv(conv, slope=slope, input_shape=(2, 70, 9, 11), kernels=kernels)
            want = WinogradConv(conv, slope=slope, input_shape=(2, 70, 9, 11))(x)
            got = ours(x)
            err = float((got - want).abs().max())
            if not err <= 1e-4 * (1 + float(want.abs().max())):
                return f"{kernels.path.name} differs from torch's transforms by {err:.3g}"
    return None

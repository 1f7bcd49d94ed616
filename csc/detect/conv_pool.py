"""A narrow first convolution and its 2 x 2 maxpool as one pass (`conv_pool.c`).

YOLOv3-tiny begins with a 3 x 3 convolution of the RGB image into 16 channels and a 2 x 2,
stride-2 maxpool. At 608 px the convolution's output is 24 MB a frame: oneDNN writes it at
memory speed and the maxpool reads it back, though only the pooled quarter is kept. The
C kernel computes each pooled pixel's four convolution outputs from the 4 x 4 input patch
under them and writes their maximum only (the bias and the leaky ReLU after the maximum:
both are increasing, so they commute with it). It runs where csc's C kernels are
available (`csc.detect.native`), in float32.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor, nn

from csc.detect.cfg import ConvSpec, MaxpoolSpec, maxpool_out
from csc.detect.native import ConvPoolWeights, NativeKernels

MAX_CHANNELS = 4  # conv_pool.c's input channels at most: an image
BLOCK = 16  # its filters come in blocks of 16


def conv_pool_fits(conv: ConvSpec, pool: MaxpoolSpec, height: int, width: int) -> bool:
    """Whether CONV on a HEIGHT x WIDTH input, then POOL, is one `ConvPool` computes: a 3 x 3,
    stride-1, padding-1 conv of at most MAX_CHANNELS channels into a multiple of BLOCK
    filters, and a 2 x 2 stride-2 pool whose padding is never reached (even sizes)."""
    return (
        conv.size == 3
        and conv.stride == 1
        and conv.padding == 1
        and conv.groups == 1
        and conv.in_channels <= MAX_CHANNELS
        and conv.filters % BLOCK == 0
        and pool.size == 2
        and pool.stride == 2
        and height % 2 == 0
        and width % 2 == 0
        and (maxpool_out(height, pool), maxpool_out(width, pool)) == (height // 2, width // 2)
    )


class ConvPool(nn.Module):
    """CONV (3 x 3, stride 1, padding 1, with bias) + leaky ReLU of SLOPE (0: ReLU; None:
    linear) + maxpool 2 x 2 / 2, on channels_last float32 (N, C, H, W) input, by KERNELS."""

    def __init__(self, conv: nn.Conv2d, *, slope: float | None, kernels: NativeKernels) -> None:
        super().__init__()
        assert conv.bias is not None
        weight = conv.weight.detach().float().permute(2, 3, 1, 0).contiguous()  # ky kx C K
        self.layer = ConvPoolWeights(weight, conv.bias.detach().float().contiguous(), slope)
        self.filters = conv.out_channels
        self.kernels = kernels

    def forward(self, x: Tensor) -> Tensor:
        """The pooled, activated convolution of X: channels_last (N, K, H / 2, W / 2)."""
        frames, _, height, width = x.shape
        out = torch.empty(frames, height // 2, width // 2, self.filters)  # NHWC
        for frame in range(frames):
            image = x[frame].permute(1, 2, 0).contiguous()  # no copy on channels_last
            self.kernels.conv_pool(image.float(), self.layer, out[frame])
        return out.permute(0, 3, 1, 2)


def probe(kernels: NativeKernels) -> str | None:
    """None where KERNELS' conv + maxpool equals torch's on a small layer (two blocks of
    filters, borders on every side, each activation, a NaN), else how they differ."""
    gen = torch.Generator().manual_seed(0)
    with torch.inference_mode():
        for slope in (0.1, 0.0, None):
            conv = nn.Conv2d(3, 32, 3, padding=1)
            x = torch.rand(2, 3, 10, 6, generator=gen)
            x[1, 2, 4, 3] = float("nan")
            x = x.contiguous(memory_format=torch.channels_last)
            want = conv(x)
            want = F.max_pool2d(want if slope is None else F.leaky_relu(want, slope), 2, 2)
            got = ConvPool(conv, slope=slope, kernels=kernels)(x)
            if not torch.allclose(got, want, rtol=1e-5, atol=1e-5, equal_nan=True):
                err = float((got - want).nan_to_num(1e9).abs().max())
                return f"{kernels.path.name}: its conv + maxpool differs from torch's by {err:.3g}"
    return None

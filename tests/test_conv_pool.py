"""csc.detect.conv_pool: the first conv and its 2 x 2 maxpool as one C pass.

It must equal torch's conv2d + leaky ReLU + max_pool2d (borders, several channel and filter
counts, every activation, NaN), fit only where it is exact, and leave alone a conv whose
own output a later layer reads.
"""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from csc.config import DetectorConfig
from csc.detect import load_detector
from csc.detect.cfg import ConvSpec, MaxpoolSpec
from csc.detect.conv_pool import ConvPool, conv_pool_fits
from csc.detect.darknet import checked_kernels, onednn_available
from csc.detect.native import NativeKernels

KERNELS = checked_kernels()
needs_kernels = pytest.mark.skipif(isinstance(KERNELS, str), reason=f"no C kernels here: {KERNELS}")


def _kernels() -> NativeKernels:
    assert isinstance(KERNELS, NativeKernels)
    return KERNELS


@pytest.mark.parametrize(
    ("conv", "pool", "size", "fits"),
    [
        ((3, 16, 3, 1, 1), (2, 2, 1), (608, 608), True),  # in, filters, size, stride, padding
        ((1, 32, 3, 1, 1), (2, 2, 1), (10, 6), True),
        ((4, 64, 3, 1, 1), (2, 2, 1), (2, 2), True),
        ((5, 16, 3, 1, 1), (2, 2, 1), (608, 608), False),  # more channels than an image
        ((3, 24, 3, 1, 1), (2, 2, 1), (608, 608), False),  # filters not in blocks of 16
        ((3, 16, 1, 1, 0), (2, 2, 1), (608, 608), False),  # 1 x 1
        ((3, 16, 3, 2, 1), (2, 2, 1), (608, 608), False),  # strided conv
        ((3, 16, 3, 1, 1), (2, 1, 1), (608, 608), False),  # stride-1 pool
        ((3, 16, 3, 1, 1), (3, 2, 2), (608, 608), False),  # 3 x 3 pool
        ((3, 16, 3, 1, 1), (2, 2, 1), (607, 608), False),  # odd: the padding is reached
    ],
)
def test_conv_pool_fits_only_where_it_is_exact(
    conv: tuple[int, int, int, int, int],
    pool: tuple[int, int, int],
    size: tuple[int, int],
    fits: bool,
) -> None:
    in_channels, filters, kernel, stride, padding = conv
    spec = ConvSpec(in_channels, filters, kernel, stride, padding, 1, True, "leaky")
    assert conv_pool_fits(spec, MaxpoolSpec(*pool), *size) is fits


@needs_kernels
@pytest.mark.parametrize(
    "shape",  # frames, channels, filters, height, width
    [
        (1, 3, 16, 608, 608),
        (2, 3, 32, 10, 6),
        (1, 1, 16, 2, 2),
        (3, 4, 48, 8, 14),
        (1, 2, 16, 4, 4),
    ],
)
@pytest.mark.parametrize("slope", [0.1, 0.0, None], ids=["leaky", "relu", "linear"])
def test_conv_pool_equals_torchs_conv_and_maxpool(
    shape: tuple[int, int, int, int, int], slope: float | None
) -> None:
    frames, channels, filters, height, width = shape
    gen = torch.Generator().manual_seed(channels * filters + height)
    conv = nn.Conv2d(channels, filters, 3, padding=1)
    nn.init.normal_(conv.weight, generator=gen)
    x = torch.rand(frames, channels, height, width, generator=gen) - 0.5
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        want = conv(x)
        want = F.max_pool2d(want if slope is None else F.leaky_relu(want, slope), 2, 2)
        got = ConvPool(conv, slope=slope, kernels=_kernels())(x)
    assert got.shape == want.shape
    assert got.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


@needs_kernels
def test_a_nan_in_a_window_is_nan_in_the_pool() -> None:
    conv = nn.Conv2d(3, 16, 3, padding=1)
    x = torch.rand(1, 3, 8, 8).contiguous(memory_format=torch.channels_last)
    x[0, 1, 5, 2] = float("nan")  # reaches the conv outputs at rows 4-6, columns 1-3
    with torch.inference_mode():
        got = ConvPool(conv, slope=0.1, kernels=_kernels())(x)
    nan = got[0, 0].isnan()
    assert bool(nan[2:4, 0:2].all()) and int(nan.sum()) == 4  # pooled rows 2-3, columns 0-1


@needs_kernels
@pytest.mark.skipif(not onednn_available(), reason="oneDNN's packed convolutions do not run here")
def test_the_detector_runs_its_first_conv_and_maxpool_as_one() -> None:
    detector = load_detector(DetectorConfig(input_size=416))
    network = detector.network
    assert network.conv_pool_layers == (0,)
    assert "layers 0-1 as one conv + maxpool" in detector.path
    network.referenced = network.referenced | {0}  # a later layer reading conv 0's output
    assert not network._pools_after(0, (416, 416))

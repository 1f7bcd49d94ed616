"""Winograd F(4x4, 3x3) convolutions (csc.detect.winograd) against the direct convolution.

The matrices are checked against the definition (a 1-D correlation of 6 inputs with 3 taps
gives 4 outputs, in float64 to 1e-12), the module against torch's own conv2d on shapes
that do and do not divide into tiles, and the detector with and without it on real photos.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from numpy.typing import NDArray

from csc.assets import asset_path
from csc.config import DetectorConfig
from csc.detect import Detector, load_detector
from csc.detect.cfg import ConvSpec
from csc.detect.darknet import checked_kernels, onednn_available
from csc.detect.decode import iou_matrix
from csc.detect.native import NativeKernels
from csc.detect.preprocess import read_image
from csc.detect.winograd import (
    INPUT_T,
    KERNEL,
    OUTPUT_T,
    WinogradConv,
    tile_bias,
    transformed_kernel,
    winograd_fits,
)

needs_onednn = pytest.mark.skipif(
    not onednn_available(), reason="oneDNN's packed convolutions do not run here"
)
NATIVE = checked_kernels()  # the C tile transforms, or why there are none here
TRANSFORMS = [
    pytest.param(None, id="torch-transforms"),
    pytest.param(
        NATIVE if isinstance(NATIVE, NativeKernels) else None,
        id="c-transforms",
        marks=pytest.mark.skipif(isinstance(NATIVE, str), reason=f"no C transforms: {NATIVE}"),
    ),
]


def test_the_matrices_compute_a_correlation_of_4_outputs_with_3_taps() -> None:
    """A^T [(G g) * (B^T d)] = the 4 outputs of d (6) correlated with g (3), for any d, g."""
    bt, g, at = (torch.tensor(m, dtype=torch.float64) for m in (INPUT_T, KERNEL, OUTPUT_T))
    gen = torch.Generator().manual_seed(1)
    for _ in range(20):
        d = torch.randn(6, generator=gen, dtype=torch.float64)
        taps = torch.randn(3, generator=gen, dtype=torch.float64)
        want = torch.stack([d[i : i + 3] @ taps for i in range(4)])
        got = at @ ((g @ taps) * (bt @ d))
        torch.testing.assert_close(got, want, rtol=0, atol=1e-12)


def test_the_tile_bias_reaches_every_output_pixel_once() -> None:
    """The bias sits at tile position (1, 1), whose output transform is all ones."""
    at = torch.tensor(OUTPUT_T, dtype=torch.float64)
    tiled = tile_bias(torch.tensor([2.0, -3.0], dtype=torch.float64)).view(6, 6, 2)
    for k, value in enumerate((2.0, -3.0)):
        ones = torch.full((4, 4), value, dtype=torch.float64)
        torch.testing.assert_close(at @ tiled[..., k] @ at.T, ones)


def test_the_transformed_kernel_is_position_major() -> None:
    """(36 K, C, 1, 1): position (a, b) of filter k, channel c at row (6 a + b) K + k."""
    weight = torch.randn(3, 2, 3, 3)
    u = transformed_kernel(weight)
    assert u.shape == (36 * 3, 2, 1, 1)
    g = torch.tensor(KERNEL, dtype=torch.float64)
    want = g @ weight[2, 1].double() @ g.T  # filter 2, channel 1
    got = u.view(6, 6, 3, 2)[:, :, 2, 1]
    torch.testing.assert_close(got, want.float(), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    ("conv", "fits", "fits_native"),
    [
        ((3, 1, 1, 1, 128, 256), True, True),  # size, stride, padding, groups, in, out
        ((3, 1, 1, 1, 512, 1024), True, True),
        ((3, 1, 1, 1, 64, 128), False, True),  # narrow: torch's transforms cost too much
        ((3, 1, 1, 1, 256, 64), False, True),
        ((3, 1, 1, 1, 32, 64), False, False),  # narrower: bound by memory, direct wins
        ((3, 1, 1, 1, 256, 32), False, False),
        ((3, 2, 1, 1, 256, 256), False, False),  # stride 2
        ((1, 1, 0, 1, 512, 256), False, False),  # 1 x 1
        ((3, 1, 0, 1, 256, 256), False, False),  # no padding
        ((3, 1, 1, 2, 256, 256), False, False),  # grouped
    ],
)
def test_winograd_is_chosen_for_wide_3x3_stride_1_convolutions_only(
    conv: tuple[int, int, int, int, int, int], fits: bool, fits_native: bool
) -> None:
    size, stride, padding, groups, in_channels, filters = conv
    spec = ConvSpec(in_channels, filters, size, stride, padding, groups, True, "leaky")
    assert winograd_fits(spec) is fits
    assert winograd_fits(spec, native=True) is fits_native


@needs_onednn
@pytest.mark.parametrize(
    "shape",  # frames, channels in, filters, height, width
    [
        (1, 128, 256, 38, 38),
        (3, 130, 128, 19, 21),
        (2, 128, 160, 16, 12),
        (1, 256, 128, 5, 7),
        (1, 64, 65, 3, 2),  # smaller than one tile; channels not a multiple of the C block
    ],
)
@pytest.mark.parametrize("slope", [0.1, 0.0, None], ids=["leaky", "relu", "linear"])
@pytest.mark.parametrize("kernels", TRANSFORMS)
def test_a_winograd_convolution_equals_the_direct_one(
    shape: tuple[int, int, int, int, int], slope: float | None, kernels: NativeKernels | None
) -> None:
    frames, channels, filters, height, width = shape
    gen = torch.Generator().manual_seed(frames * height + width)
    conv = torch.nn.Conv2d(channels, filters, 3, padding=1)
    with torch.no_grad():
        conv.weight.copy_(torch.randn(conv.weight.shape, generator=gen) / (3 * channels**0.5))
        assert conv.bias is not None
        conv.bias.copy_(torch.randn(filters, generator=gen))
    x = torch.randn(frames, channels, height, width, generator=gen)
    x = x.contiguous(memory_format=torch.channels_last)
    with torch.inference_mode():
        want = conv(x)
        want = want if slope is None else F.leaky_relu(want, slope)
        shape4 = (frames, channels, height, width)
        got = WinogradConv(conv, slope=slope, input_shape=shape4, kernels=kernels)(x)
    assert got.shape == want.shape and got.dtype == torch.float32
    assert got.is_contiguous(memory_format=torch.channels_last)
    scale = float(want.abs().max())
    assert float((got - want).abs().max()) <= 1e-4 * scale  # about 1e-5 measured


@pytest.fixture(scope="module")
def detectors() -> dict[bool, Detector]:
    """The detector at 416 px with Winograd (the default) and without."""
    return {w: load_detector(DetectorConfig(input_size=416, winograd=w)) for w in (True, False)}


@needs_onednn
def test_the_detector_finds_the_same_persons_with_and_without_winograd(
    detectors: dict[bool, Detector],
) -> None:
    photo: NDArray[np.uint8] = read_image(asset_path("bus.jpg"))
    (wide,) = detectors[True].detect([photo])
    (direct,) = detectors[False].detect([photo])
    assert len(wide) == len(direct) == 3
    np.testing.assert_allclose(wide.scores, direct.scores, atol=1e-4)
    assert float(iou_matrix(wide.boxes_xyxy, direct.boxes_xyxy).diagonal().min()) > 0.999


@needs_onednn
def test_the_path_names_the_winograd_layers(detectors: dict[bool, Detector]) -> None:
    """YOLOv3-tiny has 5 wide 3x3 convolutions (layers 8, 10, 12, 14, 21) and, with the C
    tile transforms, a sixth (layer 6, 64 -> 128)."""
    if isinstance(NATIVE, NativeKernels):
        assert detectors[True].network.winograd_layers == (6, 8, 10, 12, 14, 21)
        assert "6 wide 3x3 as Winograd F(4x4, 3x3), layers 0-1 as one conv" in detectors[True].path
        assert ", C kernels by " in detectors[True].path
    else:
        assert detectors[True].network.winograd_layers == (8, 10, 12, 14, 21)
        assert f", no C kernels ({NATIVE})" in detectors[True].path
    assert detectors[False].network.winograd_layers == ()
    assert "Winograd" not in detectors[False].path


@needs_onednn
def test_bf16_runs_no_winograd_layers() -> None:
    """The transformed tiles would round in bf16: the wide layers stay direct there."""
    half = load_detector(DetectorConfig(input_size=416, bf16="force"))
    if not half.packed:
        pytest.skip("oneDNN packed bf16 does not run here")
    assert half.network.winograd_layers == ()


AVX2_RUN = """
import json, sys, torch
from csc.assets import asset_path
from csc.config import DetectorConfig
from csc.detect import load_detector
from csc.detect.capability import packed_conv_problem
from csc.detect.preprocess import read_image
photo = read_image(asset_path("bus.jpg"))
out = {"bf16_problem": packed_conv_problem(torch.bfloat16)}
for winograd in (True, False):
    detector = load_detector(DetectorConfig(input_size=416, winograd=winograd))
    (found,) = detector.detect([photo])
    out[str(winograd)] = {"path": detector.path, "scores": found.scores.tolist()}
json.dump(out, sys.stdout)
"""


@needs_onednn
@pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64"), reason="oneDNN's x86 ISA limit"
)
def test_onednns_avx2_kernels_give_the_same_persons(detectors: dict[bool, Detector]) -> None:
    """oneDNN held to AVX2 (`ONEDNN_MAX_CPU_ISA`, read when it starts: a fresh process)
    runs the AVX2-only CPUs' kernels on any x86 CPU: Winograd and direct find this
    process's persons, and packed bf16 is refused there as on an AVX2-only CPU."""
    done = subprocess.run(
        [sys.executable, "-c", AVX2_RUN],
        env={**os.environ, "ONEDNN_MAX_CPU_ISA": "AVX2"},
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    )
    got = json.loads(done.stdout)
    assert got["bf16_problem"] is not None
    (want,) = detectors[True].detect([read_image(asset_path("bus.jpg"))])
    for winograd in ("True", "False"):
        assert ("Winograd" in got[winograd]["path"]) is (winograd == "True")
        np.testing.assert_allclose(got[winograd]["scores"], want.scores, atol=1e-4)


@needs_onednn
@pytest.mark.parametrize("fault", ["fails to build", "gives wrong answers"])
def test_a_winograd_fault_falls_back_to_the_direct_packed_convolutions(
    detectors: dict[bool, Detector], monkeypatch: pytest.MonkeyPatch, fault: str
) -> None:
    """Where the Winograd convs cannot be built or disagree with eager torch (forced
    here), the network keeps oneDNN's direct packed convs, not eager torch."""
    if fault == "fails to build":

        def refuse(*_args: object, **_kwargs: object) -> None:
            raise RuntimeError("no grouped convolution here")

        monkeypatch.setattr(WinogradConv, "__init__", refuse)
    else:
        monkeypatch.setattr(WinogradConv, "forward", lambda _self, x: torch.zeros_like(x))
    fallen = load_detector(DetectorConfig(input_size=416))
    assert fallen.packed
    assert fallen.network.winograd_layers == ()
    assert "Winograd" not in fallen.path
    photo = read_image(asset_path("bus.jpg"))
    (got,) = fallen.detect([photo])
    (want,) = detectors[False].detect([photo])
    np.testing.assert_allclose(got.scores, want.scores, atol=1e-5)

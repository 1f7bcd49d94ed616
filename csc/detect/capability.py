"""What this CPU can run: the detector's fast paths are chosen from it, not from torch's ops.

torch may ship oneDNN's packed convolution ops on a CPU that cannot run them in bfloat16
(oneDNN's bf16 needs avx512bw/vl/dq or avx_ne_convert), and bf16 runs on a CPU without
native bf16 instructions only by emulation, ten times slower than fp32 (an AVX2-only AMD
EPYC). So:

* `cpu_info()` reads the model name and flags once (`/proc/cpuinfo`, else `platform`);
* `native_bf16(info)` says whether bf16 pays here (AMX, AVX512_BF16, AVX-NE-CONVERT, or
  Arm's BF16);
* `packed_conv_problem(dtype)` runs one tiny packed, fused convolution in DTYPE against
  eager torch, once per process, and gives None where it works, else why not.
"""

from __future__ import annotations

import functools
import platform
from dataclasses import dataclass
from pathlib import Path

import torch

CPUINFO = Path("/proc/cpuinfo")
BF16_FLAGS = frozenset({"amx_bf16", "avx512_bf16", "avx_ne_convert", "bf16"})  # x86 and Arm
VECTOR_FLAGS = ("avx2", "avx512f", "avx512bw", "avx512_bf16", "amx_bf16", "avx_ne_convert")


@dataclass(frozen=True, slots=True)
class CpuInfo:
    """The CPU's model name and feature flags (lower case, as the kernel spells them)."""

    model: str
    flags: frozenset[str]

    def vector_flags(self) -> str:
        """The flags the detector's paths depend on that this CPU has, or 'none of ...'."""
        have = [f for f in VECTOR_FLAGS if f in self.flags]
        return " ".join(have) if have else f"none of {' '.join(VECTOR_FLAGS)}"


def parse_cpuinfo(text: str) -> CpuInfo:
    """The first processor's model name and flags in a /proc/cpuinfo TEXT (x86 or Arm)."""
    model, flags = "", ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip().lower()
        if key in ("model name", "cpu model") and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:
            flags = value
    return CpuInfo(model or platform.processor() or platform.machine(), frozenset(flags.split()))


@functools.cache
def cpu_info() -> CpuInfo:
    """This machine's CPU (read once)."""
    try:
        return parse_cpuinfo(CPUINFO.read_text(encoding="utf-8", errors="replace"))
    except OSError:
        return CpuInfo(platform.processor() or platform.machine(), frozenset())


def native_bf16(info: CpuInfo) -> bool:
    """Whether INFO's CPU computes bfloat16 natively (else bf16 is slower than fp32)."""
    return bool(info.flags & BF16_FLAGS)


def onednn_ops() -> bool:
    """Whether this torch has oneDNN's packed, fused convolution ops (not whether they run)."""
    ops = torch.ops.mkldnn
    return (
        bool(torch.backends.mkldnn.is_available())  # type: ignore[no-untyped-call]
        and hasattr(ops, "_convolution_pointwise")
        and hasattr(ops, "_reorder_convolution_weight")
    )


@functools.cache
def packed_conv_problem(dtype: torch.dtype) -> str | None:
    """None where a packed, fused oneDNN convolution runs in DTYPE on this CPU and agrees
    with eager torch; else the reason it does not (one line)."""
    if not onednn_ops():
        return f"torch {torch.__version__} has no oneDNN packed convolution ops"
    shape = [1, 4, 8, 8]
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(shape, generator=gen).contiguous(memory_format=torch.channels_last)
    weight = torch.rand(8, 4, 3, 3, generator=gen).contiguous(memory_format=torch.channels_last)
    bias = torch.zeros(8)
    args = ([1, 1], [1, 1], [1, 1], 1)
    try:
        with torch.inference_mode():
            packed = torch.ops.mkldnn._reorder_convolution_weight(weight.to(dtype), *args, shape)
            got = torch.ops.mkldnn._convolution_pointwise(
                x.to(dtype), packed, bias, *args, "none", [], ""
            )
            want = torch.nn.functional.conv2d(x, weight, bias, padding=1)
    except (RuntimeError, TypeError) as err:
        return str(err).strip().splitlines()[0]
    tol = 1e-4 if dtype == torch.float32 else 0.05
    if not bool(torch.allclose(got.float(), want, rtol=tol, atol=tol * float(want.abs().max()))):
        return "a packed convolution disagrees with eager torch"
    return None


def describe_runtime() -> str:
    """The CPU, its relevant flags, the threads and the libraries' versions (two lines)."""
    import cv2  # noqa: PLC0415  (OpenCV only when asked)

    cpu = cpu_info()
    bf16 = "native bf16" if native_bf16(cpu) else "no native bf16"
    return (
        f"cpu: {cpu.model} ({cpu.vector_flags()}; {bf16})\n"
        f"torch {torch.__version__} ({torch.get_num_threads()} threads), OpenCV {cv2.__version__}"
    )

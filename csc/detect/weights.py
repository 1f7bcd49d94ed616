"""Darknet `.weights` files: a small header, then raw little-endian float32 arrays.

Header: int32 major, minor, revision, then `seen` (images seen in training): uint64 when
major * 10 + minor >= 2 (every release since YOLOv2), else int32. Then, for each
convolutional layer in cfg order: biases[filters]; with batch norm also scales,
rolling_mean and rolling_variance [filters] each; then weights[filters, in/groups, k, k].
The file holds nothing else, so its size is fixed by the cfg, and a mismatch (a truncated
download, the weights of another cfg) is caught before anything is read. Arrays are read
with numpy (never pickle).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from csc.detect.cfg import ConvSpec, DarknetCfg
from csc.errors import DetectorError

F32 = NDArray[np.float32]
FLOAT = np.dtype("<f4")


@dataclass(frozen=True, slots=True)
class Header:
    """The weights file header."""

    major: int = 0
    minor: int = 2
    revision: int = 0
    seen: int = 0

    @property
    def seen_bytes(self) -> int:
        """Width of the `seen` field: 8 bytes from version 0.2 on, 4 before."""
        return 8 if self.major * 10 + self.minor >= 2 else 4

    @property
    def nbytes(self) -> int:
        """The header's size in bytes (three int32 and `seen`)."""
        return 12 + self.seen_bytes

    def to_bytes(self) -> bytes:
        """The header as the file stores it (little-endian)."""
        seen = np.array([self.seen], dtype="<u8" if self.seen_bytes == 8 else "<i4")
        return np.array([self.major, self.minor, self.revision], "<i4").tobytes() + seen.tobytes()


@dataclass(frozen=True, slots=True)
class ConvWeights:
    """One convolutional layer's arrays, as Darknet stores them (batch norm not folded)."""

    biases: F32
    weights: F32  # (filters, in_channels / groups, size, size)
    scales: F32 | None = None  # batch norm: gamma, running mean, running variance
    rolling_mean: F32 | None = None
    rolling_variance: F32 | None = None

    def arrays(self) -> list[F32]:
        """The arrays in file order."""
        bn = [self.scales, self.rolling_mean, self.rolling_variance]
        return [self.biases, *(a for a in bn if a is not None), self.weights]


@dataclass(frozen=True, slots=True)
class DarknetWeights:
    """A weights file: its header and one ConvWeights per conv layer (None elsewhere)."""

    header: Header
    layers: tuple[ConvWeights | None, ...]


def conv_weight_shape(spec: ConvSpec) -> tuple[int, int, int, int]:
    """The kernel's shape as stored: (filters, in_channels / groups, size, size)."""
    return (spec.filters, spec.in_channels // spec.groups, spec.size, spec.size)


def conv_float_count(spec: ConvSpec) -> int:
    """Floats one conv layer stores: biases (+ 3 batch-norm vectors) and its kernel."""
    vectors = 4 if spec.batch_normalize else 1
    return vectors * spec.filters + int(np.prod(conv_weight_shape(spec)))


def expected_floats(cfg: DarknetCfg) -> int:
    """Floats a weights file for CFG holds after its header: every conv layer's, in cfg order."""
    return sum(conv_float_count(s) for s in cfg.layers if isinstance(s, ConvSpec))


def read_header(raw: bytes, *, path: Path) -> Header:
    """Parse the header; implausible version numbers mean this is not a weights file."""
    if len(raw) < 12:
        raise DetectorError(f"{path}: {len(raw)} bytes is too short for a Darknet weights file")
    major, minor, revision = (int(v) for v in np.frombuffer(raw[:12], "<i4"))
    if not (0 <= major < 1000 and 0 <= minor < 1000 and 0 <= revision < 1_000_000):
        raise DetectorError(
            f"{path}: not a Darknet weights file (header version {major}.{minor}.{revision})"
        )
    header = Header(major, minor, revision)
    if len(raw) < header.nbytes:
        raise DetectorError(f"{path}: truncated inside the header ({len(raw)} bytes)")
    seen_dtype = "<u8" if header.seen_bytes == 8 else "<i4"
    seen = int(np.frombuffer(raw[12 : header.nbytes], seen_dtype)[0])
    return Header(major, minor, revision, seen)


def read_weights(path: Path, cfg: DarknetCfg) -> DarknetWeights:
    """Read PATH's arrays for CFG's conv layers, after checking the file's size against it."""
    try:
        size_bytes = path.stat().st_size
        with path.open("rb") as fobj:
            header = read_header(fobj.read(20), path=path)
    except FileNotFoundError:
        raise DetectorError(f"{path}: weights file not found") from None
    except OSError as err:
        raise DetectorError(f"{path}: cannot read the weights file ({err.strerror})") from None
    need = expected_floats(cfg)
    have_bytes = size_bytes - header.nbytes
    if have_bytes != need * FLOAT.itemsize:
        what = "truncated" if have_bytes < need * FLOAT.itemsize else "too long"
        raise DetectorError(
            f"{path}: weights file is {what}: {size_bytes} bytes, but {cfg.path.name} needs "
            f"{header.nbytes + need * FLOAT.itemsize} ({need} floats after a "
            f"{header.nbytes}-byte header); re-download it, or pass the cfg it was trained with"
        )
    flat = np.fromfile(path, dtype=FLOAT, offset=header.nbytes)
    layers: list[ConvWeights | None] = []
    offset = 0
    for spec in cfg.layers:
        if not isinstance(spec, ConvSpec):
            layers.append(None)
            continue
        layer, offset = _take_conv(flat, offset, spec)
        layers.append(layer)
    return DarknetWeights(header=header, layers=tuple(layers))


def _take_conv(flat: F32, offset: int, spec: ConvSpec) -> tuple[ConvWeights, int]:
    def take(count: int) -> F32:
        nonlocal offset
        out = flat[offset : offset + count].astype(np.float32, copy=False)
        offset += count
        return out

    n = spec.filters
    biases = take(n)
    bn = [take(n) for _ in range(3)] if spec.batch_normalize else [None, None, None]
    shape = conv_weight_shape(spec)
    kernel = take(int(np.prod(shape))).reshape(shape)
    return ConvWeights(biases, kernel, *bn), offset


def write_weights(path: Path, weights: DarknetWeights, cfg: DarknetCfg) -> None:
    """Write WEIGHTS in Darknet format (checked against CFG so the file reads back)."""
    for index, (spec, layer) in enumerate(zip(cfg.layers, weights.layers, strict=True)):
        if isinstance(spec, ConvSpec) and (
            layer is None or layer.weights.shape != conv_weight_shape(spec)
        ):
            raise DetectorError(f"{cfg.path}: layer {index}: weights do not match the cfg")
    with path.open("wb") as fobj:
        fobj.write(weights.header.to_bytes())
        for layer in weights.layers:
            for array in layer.arrays() if layer is not None else ():
                fobj.write(np.ascontiguousarray(array, dtype=FLOAT).tobytes())


def random_weights(cfg: DarknetCfg, *, seed: int = 0) -> DarknetWeights:
    """Weights of the right shapes whose activations stay of order one through a deep
    network (He-scaled kernels, batch norm near identity); for tests and benchmarks."""
    rng = np.random.default_rng(seed)
    layers: list[ConvWeights | None] = []
    for spec in cfg.layers:
        if not isinstance(spec, ConvSpec):
            layers.append(None)
            continue
        shape = conv_weight_shape(spec)
        fan_in = shape[1] * shape[2] * shape[3]
        gain = 0.65 if spec.batch_normalize else 1.0  # YOLOv3's heads: logits of std ~1
        kernel = rng.normal(0.0, gain * np.sqrt(2.0 / fan_in), shape).astype(np.float32)
        n = spec.filters
        biases = rng.normal(0.0, 0.1, n).astype(np.float32)
        if spec.batch_normalize:
            layers.append(
                ConvWeights(
                    biases,
                    kernel,
                    scales=rng.uniform(0.5, 1.5, n).astype(np.float32),
                    rolling_mean=rng.normal(0.0, 0.1, n).astype(np.float32),
                    rolling_variance=rng.uniform(0.5, 1.5, n).astype(np.float32),
                )
            )
        else:
            layers.append(ConvWeights(biases, kernel))
    return DarknetWeights(header=Header(), layers=tuple(layers))

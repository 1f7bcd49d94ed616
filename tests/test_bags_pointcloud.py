"""PointCloud2 bytes → structured arrays: layouts, endianness, padded rows."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from csc.bags.pointcloud import VELODYNE_POINT_DTYPE, cloud_dtype, cloud_to_array
from csc.errors import FrameDecodeError

FIELDS = (("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("ring", 12, 4, 1))


def _points(n: int, big_endian: bool = False) -> np.ndarray:
    dtype = cloud_dtype(FIELDS, point_step=16, big_endian=big_endian)
    pts = np.zeros(n, dtype=dtype)
    pts["x"], pts["y"], pts["z"] = np.arange(n), -np.arange(n), 0.5
    pts["ring"] = np.arange(n) % 16
    return pts


@pytest.mark.parametrize("big_endian", [False, True])
def test_values_survive_either_byte_order(big_endian: bool) -> None:
    pts = _points(10, big_endian)
    data = pts.view(np.uint8).reshape(-1)
    out = cloud_to_array(
        data, fields=FIELDS, width=10, height=1, point_step=16, row_step=160, big_endian=big_endian
    )
    np.testing.assert_array_equal(out["x"], np.arange(10))
    np.testing.assert_array_equal(out["ring"], np.arange(10) % 16)
    assert np.shares_memory(out, data)


def test_padded_rows_are_unpadded() -> None:
    pts = _points(6)
    rows = np.zeros((2, 64), np.uint8)  # 3 points (48 bytes) + 16 bytes padding per row
    rows[0, :48] = pts[:3].view(np.uint8)
    rows[1, :48] = pts[3:].view(np.uint8)
    out = cloud_to_array(
        rows.reshape(-1),
        fields=FIELDS,
        width=3,
        height=2,
        point_step=16,
        row_step=64,
        big_endian=False,
    )
    np.testing.assert_array_equal(out["x"], np.arange(6))


def test_multi_count_fields_become_subarrays() -> None:
    dtype = cloud_dtype((("xyz", 0, 7, 3), ("rgb", 12, 2, 4)), point_step=16, big_endian=False)
    assert dtype["xyz"].shape == (3,) and dtype["rgb"].shape == (4,)


def test_row_step_shorter_than_a_row_is_refused() -> None:
    with pytest.raises(FrameDecodeError, match="row_step 0 is shorter"):
        cloud_to_array(
            np.zeros(64, np.uint8),
            fields=FIELDS,
            width=2,
            height=2,
            point_step=16,
            row_step=0,
            big_endian=False,
        )


def test_unknown_datatype_is_refused() -> None:
    with pytest.raises(FrameDecodeError, match="unknown datatype 9"):
        cloud_dtype((("x", 0, 9, 1),), point_step=4, big_endian=False)


def test_velodyne_layout() -> None:
    assert VELODYNE_POINT_DTYPE.itemsize == 32
    assert VELODYNE_POINT_DTYPE.names == ("x", "y", "z", "intensity", "ring", "time")


_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


@st.composite
def _clouds(draw: st.DrawFn) -> tuple[tuple[tuple[str, int, int, int], ...], int, int, int, bool]:
    """A random PointCloud2 layout: fields at increasing offsets, padding, rows, byte order."""
    n_fields = draw(st.integers(1, 6))
    fields, offset = [], 0
    for i in range(n_fields):
        datatype = draw(st.sampled_from(sorted(_TYPES)))
        count = draw(st.integers(1, 3))
        fields.append((f"f{i}", offset, datatype, count))
        offset += np.dtype(_TYPES[datatype]).itemsize * count + draw(st.integers(0, 3))
    point_step = offset + draw(st.integers(0, 8))
    return (
        tuple(fields),
        point_step,
        draw(st.integers(0, 40)),
        draw(st.integers(1, 3)),
        draw(st.booleans()),
    )


@settings(max_examples=150, deadline=None)
@given(_clouds(), st.integers(0, 2**31 - 1), st.integers(0, 12))
def test_any_layout_reads_back_its_values(
    cloud: tuple[tuple[tuple[str, int, int, int], ...], int, int, int, bool],
    seed: int,
    row_pad: int,
) -> None:
    fields, point_step, width, height, big_endian = cloud
    dtype = cloud_dtype(fields, point_step=point_step, big_endian=big_endian)
    rng = np.random.default_rng(seed)
    n = width * height
    raw = rng.integers(0, 256, n * point_step, dtype=np.uint8)
    want = raw.view(dtype) if n else np.empty(0, dtype)
    row_step = width * point_step + (row_pad if height > 1 else 0)
    rows = np.zeros((height, row_step), np.uint8)
    rows[:, : width * point_step] = raw.reshape(height, width * point_step)
    got = cloud_to_array(
        rows.reshape(-1),
        fields=fields,
        width=width,
        height=height,
        point_step=point_step,
        row_step=row_step,
        big_endian=big_endian,
    )
    assert got.shape == (n,)
    for name, *_ in fields:
        as_bytes = [np.ascontiguousarray(a[name]).view(np.uint8) for a in (got, want)]
        np.testing.assert_array_equal(*as_bytes)

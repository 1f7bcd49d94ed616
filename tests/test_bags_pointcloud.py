"""PointCloud2 bytes → structured arrays: layouts, endianness, padded rows."""

from __future__ import annotations

import numpy as np
import pytest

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

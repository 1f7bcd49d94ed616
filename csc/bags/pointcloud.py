"""sensor_msgs/PointCloud2 → a structured numpy array, zero-copy where the layout allows."""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

from csc.errors import FrameDecodeError

# velodyne_pointcloud's PointXYZIRT, as the USyd VLP-16 records it: 32-byte points with
# padding after z and after time.
VELODYNE_POINT_DTYPE: np.dtype[np.void] = np.dtype(
    {
        "names": ["x", "y", "z", "intensity", "ring", "time"],
        "formats": ["<f4", "<f4", "<f4", "<f4", "<u2", "<f4"],
        "offsets": [0, 4, 8, 16, 20, 24],
        "itemsize": 32,
    }
)

# sensor_msgs/PointField datatypes.
_DATATYPES: dict[int, str] = {
    1: "i1",
    2: "u1",
    3: "i2",
    4: "u2",
    5: "i4",
    6: "u4",
    7: "f4",
    8: "f8",
}


@functools.lru_cache(maxsize=64)
def cloud_dtype(
    fields: tuple[tuple[str, int, int, int], ...], *, point_step: int, big_endian: bool
) -> np.dtype[np.void]:
    """The structured dtype of one point: fields are (name, offset, datatype, count)."""
    order = ">" if big_endian else "<"
    names, formats, offsets = [], [], []
    for name, offset, datatype, count in fields:
        if datatype not in _DATATYPES:
            raise FrameDecodeError(f"PointField {name!r} has unknown datatype {datatype}")
        base = np.dtype(order + _DATATYPES[datatype])
        names.append(name)
        formats.append(base if count <= 1 else np.dtype((base, (count,))))
        offsets.append(offset)
    return np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
    )


def cloud_to_array(
    data: npt.NDArray[np.uint8],
    *,
    fields: tuple[tuple[str, int, int, int], ...],
    width: int,
    height: int,
    point_step: int,
    row_step: int,
    big_endian: bool,
) -> npt.NDArray[np.void]:
    """View the cloud's bytes as `width*height` points; rows with padding are copied."""
    dtype = cloud_dtype(fields, point_step=point_step, big_endian=big_endian)
    n_points = width * height
    if n_points == 0:
        return np.empty(0, dtype=dtype)
    if height > 1 and row_step < width * point_step:
        raise FrameDecodeError(
            f"PointCloud2 row_step {row_step} is shorter than width {width} x point_step "
            f"{point_step}"
        )
    if height > 1 and row_step != width * point_step:
        if data.size < row_step * height:
            raise FrameDecodeError(
                f"PointCloud2 holds {data.size} bytes, its header says {row_step * height}"
            )
        rows = data[: row_step * height].reshape(height, row_step)[:, : width * point_step]
        return np.ascontiguousarray(rows).view(dtype).reshape(-1)
    if data.size < n_points * point_step:
        raise FrameDecodeError(
            f"PointCloud2 holds {data.size} bytes, its header says {n_points * point_step}"
        )
    return np.frombuffer(data, dtype=dtype, count=n_points)

"""The per-drive tables: their schemas, column builders and atomic parquet writes.

Column names and units are the contract of DESIGN.md; `t` is the measurement time
(header stamp, for USyd frames the corrected camera clock) and `t_receive` the bag's
receive time, both float64 seconds.
"""

from __future__ import annotations

import functools
import os
from array import array
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.parquet as pq

from csc.extract.errors import ExtractError

ODOMETRY = "odometry.parquet"
FRAMES = "frames.parquet"
DETECTIONS = "detections.parquet"
SCANS = "scans.parquet"
MANIFEST = "manifest.json"
TABLES = (ODOMETRY, FRAMES, DETECTIONS, SCANS)

F64, F32, I32, I64, STR = pa.float64(), pa.float32(), pa.int32(), pa.int64(), pa.string()

SCHEMAS: dict[str, pa.Schema] = {
    ODOMETRY: pa.schema(
        [
            ("t", F64),
            ("t_receive", F64),
            ("speed_mps", F64),
            ("speed_kph", F64),
            ("yaw_rate", F64),
            ("curvature", F64),
            ("x", F64),
            ("y", F64),
            ("yaw", F64),
            ("lat", F64),
            ("lon", F64),
        ]
    ),
    FRAMES: pa.schema(
        [
            ("t", F64),
            ("t_receive", F64),
            ("camera", STR),
            ("frame_index", I64),
            ("width", I32),
            ("height", I32),
            ("n_persons", I32),
        ]
    ),
    DETECTIONS: pa.schema(
        [
            ("t", F64),
            ("camera", STR),
            ("frame_index", I64),
            ("x1", F32),
            ("y1", F32),
            ("x2", F32),
            ("y2", F32),
            ("score", F32),
        ]
    ),
    SCANS: pa.schema([("t", F64), ("t_receive", F64), ("n_points", I64)]),
}

_TYPECODES = {F64: "d", F32: "f", I32: "i", I64: "q"}
_NUMPY = {"d": np.float64, "f": np.float32, "i": np.int32, "q": np.int64}


class Columns:
    """Rows of one table gathered column by column in compact arrays (8 bytes a float)."""

    def __init__(self, schema: pa.Schema) -> None:
        self.schema = schema
        self._cols: dict[str, Any] = {
            f.name: array(_TYPECODES[f.type]) if f.type in _TYPECODES else [] for f in schema
        }
        self.rows = 0

    def append(self, **values: Any) -> None:
        for name, col in self._cols.items():
            col.append(values[name])
        self.rows += 1

    def extend(self, **values: npt.ArrayLike) -> None:
        """Several rows at once (arrays of equal length; scalars are repeated)."""
        n = max(np.size(v) for v in values.values())
        for name, col in self._cols.items():
            value = np.broadcast_to(np.asarray(values[name]), (n,))
            if isinstance(col, array):
                col.frombytes(np.ascontiguousarray(value, dtype=_NUMPY[col.typecode]).tobytes())
            else:
                col.extend(value.tolist())
        self.rows += n

    def numpy(self, name: str) -> npt.NDArray[Any]:
        col = self._cols[name]
        if isinstance(col, array):
            return (
                np.frombuffer(col, dtype=_NUMPY[col.typecode])
                if len(col)
                else np.empty(0, _NUMPY[col.typecode])
            )
        return np.asarray(col, dtype=object)

    def table(self, *, nulls: Mapping[str, npt.NDArray[np.bool_]] | None = None) -> pa.Table:
        """The rows as a pyarrow table of the schema; `nulls` masks values as missing."""
        arrays = []
        for f in self.schema:
            col = self._cols[f.name]
            mask = (nulls or {}).get(f.name)
            values = self.numpy(f.name) if isinstance(col, array) else col
            arrays.append(pa.array(values, type=f.type, mask=mask))
        return pa.Table.from_arrays(arrays, schema=self.schema)


INCOMPLETE = ".csc-incomplete"
"""Marker of a drive folder whose tables are being replaced: present from the first table
written until the manifest is, so a crash in between leaves the folder marked (csc profile
and csc replay refuse it, csc extract redoes it)."""


def _cannot_write(path: Path, err: OSError) -> ExtractError:
    return ExtractError(
        f"{path}: cannot write ({err.strerror or err}); check that the output folder is "
        "writable and has space"
    )


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def _write_synced(tmp: Path, write: Callable[[Path], object]) -> None:
    write(tmp)
    with tmp.open("rb+") as handle:
        os.fsync(handle.fileno())


def write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    """Write `path` through a temporary file beside it, flushed and renamed into place.

    A reader (or a rerun after a crash) sees the old file or the new one, never half of one.
    """
    tmp = _tmp(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_synced(tmp, write)
        tmp.replace(path)
    except OSError as err:
        raise _cannot_write(path, err) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_table(path: Path, table: pa.Table) -> None:
    """One parquet table, atomically."""
    write_atomic(path, lambda tmp: pq.write_table(table, tmp))


def _write_parquet(table: pa.Table, path: Path) -> None:
    pq.write_table(table, path)


def write_tables(folder: Path, tables: Mapping[str, pa.Table]) -> None:
    """Several tables of one drive: every one written and flushed first, then all renamed.

    A full disk or an unwritable folder fails before any table is replaced, so the folder
    keeps its previous tables and manifest; from the first rename on the manifest is gone
    and the folder is marked `INCOMPLETE` until the runner writes the new manifest.
    """
    tmps = {name: _tmp(folder / name) for name in tables}
    current = folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
        for name, table in tables.items():
            current = folder / name
            _write_synced(tmps[name], functools.partial(_write_parquet, table))
        current = folder
        (folder / MANIFEST).unlink(missing_ok=True)  # the old manifest no longer describes them
        mark_incomplete(folder)
        for name, tmp in tmps.items():
            tmp.replace(folder / name)
    except OSError as err:
        raise _cannot_write(current, err) from None
    finally:
        for tmp in tmps.values():
            tmp.unlink(missing_ok=True)


def mark_incomplete(folder: Path) -> None:
    (folder / INCOMPLETE).write_bytes(b"")


def mark_complete(folder: Path) -> None:
    (folder / INCOMPLETE).unlink(missing_ok=True)


def remove_leftovers(folder: Path) -> None:
    """Temporary files of an interrupted run (the drive's lock is held by the caller)."""
    if folder.is_dir():
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)

"""The contract between extraction and every later stage: the per-drive tables.

`csc extract` writes one folder per drive holding these files; `csc profile`, `csc replay`
and `csc figures` read them, only through this module:

| file | one row per | written by |
|---|---|---|
| `odometry.parquet` | odometry message | `write_tables` |
| `frames.parquet` | kept camera frame (every camera) | `write_tables` |
| `detections.parquet` | person box of a kept frame | `write_tables` |
| `scans.parquet` | lidar scan | `write_tables` |
| `pedestrians.parquet` | fused 3D match (a lidar cluster a person box validates) | fusion |
| `manifest.json` | (the drive's inputs, settings and counts; seals the tables) | the runner |

Each table has a pyarrow schema here (`SCHEMAS`) and a one-line doc of every column with
its unit (`COLUMN_DOCS`). `t` is the measurement time (header stamp; for USyd frames the
corrected camera clock) and `t_receive` the bag's receive time, both float64 seconds.
`read_table` checks the columns it reads against the schema, so a table written by
another version or tool is one line naming the file and the column, not a wrong result.
"""

from __future__ import annotations

import functools
import os
from array import array
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from csc.atomic import WriteError, atomic_path
from csc.errors import CscError

ODOMETRY = "odometry.parquet"
FRAMES = "frames.parquet"
DETECTIONS = "detections.parquet"
SCANS = "scans.parquet"
PEDESTRIANS = "pedestrians.parquet"
MANIFEST = "manifest.json"
OVERLAY = "overlay.jpg"
TABLES = (ODOMETRY, FRAMES, DETECTIONS, SCANS)
"""The tables `write_tables` writes together; `PEDESTRIANS` follows when fusion runs."""
EXTRACTED = (*TABLES, PEDESTRIANS)

F64, F32, I32, I64 = pa.float64(), pa.float32(), pa.int32(), pa.int64()
STR, BOOL = pa.string(), pa.bool_()


class DataError(CscError):
    """An extracted drive or table is missing, unreadable or not of its schema."""


_COLUMNS: dict[str, tuple[tuple[str, pa.DataType, str], ...]] = {
    ODOMETRY: (
        ("t", F64, "header stamp (s)"),
        ("t_receive", F64, "bag receive time (s)"),
        ("speed_mps", F64, "forward speed (m/s)"),
        ("speed_kph", F64, "forward speed (km/h)"),
        ("yaw_rate", F64, "yaw rate about z (rad/s, positive to the left)"),
        ("x", F64, "position in the odometry frame (m)"),
        ("y", F64, "position in the odometry frame (m)"),
        ("yaw", F64, "heading in the odometry frame (rad); NaN for TwistStamped odometry"),
        ("lat", F64, "GPS latitude at t (deg), between fixes <= [extract] gps_max_gap_s apart"),
        ("lon", F64, "GPS longitude at t (deg); NaN where lat is"),
    ),
    FRAMES: (
        ("t", F64, "frame time (s): header stamp, or the corrected camera clock (USyd)"),
        ("t_receive", F64, "bag receive time (s)"),
        ("camera", STR, "camera name (the namespace's last part, e.g. A0)"),
        ("frame_index", I64, "index of the frame in its camera's stream (0-based)"),
        ("width", I32, "original image width (px); null with --no-detect"),
        ("height", I32, "original image height (px); null with --no-detect"),
        ("n_persons", I32, "person boxes the detector found: the density; null with --no-detect"),
    ),
    DETECTIONS: (
        ("t", F64, "frame time (s)"),
        ("camera", STR, "camera name"),
        ("frame_index", I64, "index of the frame in its camera's stream"),
        ("x1", F32, "box left (px, full-size image)"),
        ("y1", F32, "box top (px)"),
        ("x2", F32, "box right (px)"),
        ("y2", F32, "box bottom (px)"),
        ("score", F32, "detector confidence (0-1)"),
    ),
    SCANS: (
        ("t", F64, "scan time (s)"),
        ("t_receive", F64, "bag receive time (s)"),
        ("n_points", I64, "points in the scan"),
    ),
    PEDESTRIANS: (
        ("t", F64, "scan time (s)"),
        ("camera", STR, "camera whose box validated the cluster"),
        ("x", F64, "the person's body axis in base_link (m, forward)"),
        ("y", F64, "the person's body axis in base_link (m, left)"),
        ("z", F64, "the centroid's height in base_link (m, up)"),
        ("range", F64, "horizontal distance from base_link (m)"),
        ("box_height_px", F64, "height of the matched person box (px, full-size image)"),
        ("overlap", F64, "share of the cluster's in-image points inside the box (0-1)"),
        ("mode", STR, "cluster (the box took the whole cluster) or points (its points in it)"),
        ("cluster_id", I64, "the cluster's id within the scan"),
        ("box_id", I64, "the box's index within its frame's detections"),
        ("n_points", I64, "lidar points taken"),
        ("camera_range_m", F64, "distance from the camera (m): the sanity check's range"),
        ("box_cut", BOOL, "the box touches the image's top or bottom edge"),
        ("frame_t", F64, "time of the frame whose boxes were used (s)"),
        ("frame_index", I64, "index of that frame"),
    ),
}

SCHEMAS: dict[str, pa.Schema] = {
    name: pa.schema([(col, kind) for col, kind, _doc in columns])
    for name, columns in _COLUMNS.items()
}
COLUMN_DOCS: dict[str, dict[str, str]] = {
    name: {col: doc for col, _kind, doc in columns} for name, columns in _COLUMNS.items()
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
        """Add one row: a value for each schema column, by name (KeyError if one is missing)."""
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
        """Column NAME as a numpy array (object dtype for a non-numeric column).

        A numeric column's array is a view of the gathered values, not a copy: while it is alive no
        row can be appended (BufferError).
        """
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


def _cannot_write(path: Path, err: OSError) -> WriteError:
    return WriteError(
        f"{path}: cannot write ({err.strerror or err}); check that the output folder is "
        "writable and has space"
    )


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp")


def _write_synced(tmp: Path, write: Callable[[Path], object]) -> None:
    write(tmp)
    with tmp.open("rb+") as handle:
        os.fsync(handle.fileno())


def write_table(path: Path, table: pa.Table) -> None:
    """One parquet table, atomically and flushed to disk (csc.atomic)."""
    with atomic_path(path, sync=True) as tmp:
        pq.write_table(table, tmp)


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
    """Mark FOLDER `INCOMPLETE`: its tables are being replaced and have no manifest yet."""
    (folder / INCOMPLETE).write_bytes(b"")


def mark_complete(folder: Path) -> None:
    """Remove FOLDER's `INCOMPLETE` marker once every table is in place; fine if there is none."""
    (folder / INCOMPLETE).unlink(missing_ok=True)


def remove_leftovers(folder: Path) -> None:
    """Temporary files of an interrupted run (the drive's lock is held by the caller)."""
    if folder.is_dir():
        for tmp in folder.glob(".*.tmp"):
            tmp.unlink(missing_ok=True)


# -- reading ---------------------------------------------------------------------------------


def extracted_drives(data_dir: Path) -> list[Path]:
    """The drive folders under DATA_DIR that hold frames and odometry tables, sorted.

    A folder whose extraction was interrupted while its tables were replaced, an empty or
    missing DATA_DIR, are one-line errors saying what to run.
    """
    if not data_dir.is_dir():
        raise DataError(f"{data_dir}: no such data folder; run `csc extract BAGS --out {data_dir}`")
    drives = sorted(
        p.parent for p in data_dir.glob(f"*/{FRAMES}") if (p.parent / ODOMETRY).is_file()
    )
    for folder in drives:
        if (folder / INCOMPLETE).exists():
            raise DataError(
                f"{folder}: its extraction was interrupted while writing the tables; re-run "
                "`csc extract` (it redoes only the unfinished drives)"
            )
    if not drives:
        raise DataError(
            f"{data_dir}: no extracted drives (no <drive>/{FRAMES} and {ODOMETRY}); "
            f"run `csc extract BAGS --out {data_dir}` first"
        )
    return drives


def _what(name: str) -> str:
    return name.removesuffix(".parquet")


def _kind(kind: pa.DataType) -> str:
    """The family of a column type: what a reader can use in place of the schema's type."""
    if pa.types.is_dictionary(kind):
        return _kind(kind.value_type)
    if pa.types.is_integer(kind):
        return "integer"
    if pa.types.is_floating(kind):
        return "float"
    if pa.types.is_string(kind) or pa.types.is_large_string(kind):
        return "string"
    if pa.types.is_boolean(kind):
        return "bool"
    if pa.types.is_null(kind):
        return "null"
    return str(kind)


def _usable(got: pa.DataType, want: pa.DataType, *, exact: bool) -> bool:
    if exact:
        return bool(got == want)
    g, w = _kind(got), _kind(want)
    return g in (w, "null") or (w == "float" and g == "integer")


def _check_schema(
    path: Path, have: pa.Schema, columns: Sequence[str], *, exact: bool = False
) -> None:
    """Each of COLUMNS that the table's schema defines has the schema's type (EXACT), or one
    a reader can use in its place (another width, an integer for a float, a categorical)."""
    schema = SCHEMAS.get(path.name)
    if schema is None:
        return
    for name in columns:
        i = schema.get_field_index(name)
        if i < 0:
            continue
        want, got = schema.field(i).type, have.field(name).type
        if not _usable(got, want, exact=exact):
            raise DataError(
                f"{path}: column {name} is {got}, the {_what(path.name)} table's schema says "
                f"{want}; re-run `csc extract --force` on this drive"
            )


def read_table(
    path: Path,
    columns: Sequence[str],
    optional: Sequence[str] | None = (),
    *,
    copy: bool = True,
) -> pd.DataFrame:
    """An extracted table with its required COLUMNS and those of OPTIONAL it has (None: all).

    The columns read are checked against the table's schema. A missing, unreadable or
    incomplete table, or one whose column types differ from the schema, is one line
    naming it and saying to re-run csc extract. Text columns come as categoricals; with
    COPY false a numeric column without nulls is a read-only view of the decoded data
    (for a reader that only reads it: no copy of every value).
    """
    kind = f"{_what(path.name)} table"
    try:
        with pq.ParquetFile(path, memory_map=True) as parquet:  # the footer, read once
            have = parquet.schema_arrow
            extra = have.names if optional is None else optional
            wanted = [c for c in dict.fromkeys((*columns, *extra)) if c in have.names]
            missing = [c for c in columns if c not in have.names]
            if missing:
                raise DataError(f"{path}: {kind} lacks {', '.join(missing)}; re-run csc extract")
            _check_schema(path, have, wanted)
            text = [c for c in wanted if _kind(have.field(c).type) == "string"]
            arrow = _read_columns(path, parquet, wanted, text)
        # numpy columns straight from arrow (a third of the time of to_pandas on 50 Hz
        # tables); text columns (camera, mode) as categoricals, from parquet's dictionary
        return pd.DataFrame(
            {c: arrow.column(c).to_pandas() if c in text else _numpy(arrow.column(c), copy=copy)
             for c in wanted},
            copy=False,
        )  # fmt: skip
    except FileNotFoundError:
        raise DataError(f"{path}: no {kind}; re-run `csc extract` on this drive") from None
    except (OSError, ValueError) as err:
        msg = f"{path}: unreadable {kind} ({err}); re-run `csc extract --force`"
        raise DataError(msg) from None


def _read_columns(
    path: Path, parquet: pq.ParquetFile, columns: list[str], text: list[str]
) -> pa.Table:
    """COLUMNS of the parquet file PATH, open as PARQUET; TEXT columns as dictionaries,
    straight from parquet's (a ParquetFile: without the dataset layer of pq.read_table, a
    millisecond a file less)."""
    if not text:
        return parquet.read(columns=columns)
    meta = parquet.metadata  # the footer, not parsed again
    with pq.ParquetFile(path, metadata=meta, read_dictionary=text, memory_map=True) as f:
        return f.read(columns=columns)


def _numpy(column: pa.ChunkedArray, *, copy: bool) -> npt.NDArray[Any]:
    """COLUMN as numpy: a read-only view of its one chunk where it can be (not COPY, no
    nulls, a fixed-width type), else a copy (nulls NaN)."""
    if not copy and column.num_chunks == 1 and column.null_count == 0:
        return np.asarray(column.chunk(0).to_numpy(zero_copy_only=False))
    return np.asarray(column.to_numpy())


def has_table(folder: Path, name: str) -> bool:
    """Whether the drive FOLDER holds the table NAME (pedestrians.parquet is optional)."""
    return (folder / name).is_file()


def count_rows(path: Path) -> int:
    """The rows of a parquet table, from its footer (no data read)."""
    try:
        return int(pq.read_metadata(path).num_rows)
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: unreadable table ({err}); re-run `csc extract --force`") from None


def read_output_table(path: Path, what: str) -> pd.DataFrame:
    """A whole parquet file that is not an extracted table (a profile, a timeline).

    WHAT names it in the one-line error of a missing or unreadable file.
    """
    try:
        return pd.read_parquet(path)
    except FileNotFoundError:
        raise DataError(f"{path}: no {what}") from None
    except (OSError, ValueError) as err:
        raise DataError(f"{path}: unreadable {what} ({err})") from None


def validate(folder: Path) -> dict[str, int]:
    """Check every extracted table in the drive FOLDER against its schema: rows per table.

    Every column of the schema must be present with exactly its type, and no other column;
    a mismatch is a DataError naming the file and the column.
    """
    rows = {}
    for name in EXTRACTED:
        path = folder / name
        if not path.is_file():
            if name == PEDESTRIANS:
                continue
            raise DataError(f"{path}: no {_what(name)} table; re-run `csc extract` on this drive")
        try:
            have = pq.read_schema(path)
        except (OSError, ValueError) as err:
            raise DataError(f"{path}: unreadable table ({err})") from None
        schema = SCHEMAS[name]
        for field in schema:
            if field.name not in have.names:
                raise DataError(f"{path}: column {field.name} is missing")
        extra = [n for n in have.names if n not in schema.names]
        if extra:
            raise DataError(f"{path}: column {extra[0]} is not in the schema")
        _check_schema(path, have, schema.names, exact=True)
        rows[name] = count_rows(path)
    return rows


DOC_HEADER = """# Tables

`csc extract` writes one folder per drive, `data/<drive>/`. Times are float64 seconds on
the bag's clock; rows are in bag order (odometry sorted by `t`). Open any table with
`pd.read_parquet`. The schemas below are `csc.tables.SCHEMAS`, the one definition every
stage reads through (`csc.tables.read_table` checks the columns it reads against them;
`csc.tables.validate(folder)` checks a whole drive). This page is generated from it
(`python -m csc.tables > docs/tables.md`; a test keeps the two equal).

Besides the tables, each drive folder holds `overlay.jpg` (the frame with the most 3D
matches, the projected points of each matched cluster over its box) and `manifest.json`
(`version`: its layout, 1; csc version, inputs with size, mtime and hashes, config,
detector, layout, time span, counts incl. skipped records and why, rows per table,
timings, the thread budget, and `slurm_job`: the SLURM job it was extracted in, or null;
csc.workspace reads and writes it). `manifest.json` is written last: a folder without it
(or with `.csc-incomplete`) is redone by `csc extract`. A manifest without `version`
(written by an older csc) is read as version 0; a newer version, or a field that does not
parse, is refused with one line naming the file and saying to re-extract the drive
(`csc extract --force`).

`profiles/` (`csc profile`), `replay/` (`csc replay`) and `figures/` (`csc figures`) are
described with their commands.

"""


def tables_markdown() -> str:
    """The reference of every extracted table (docs/tables.md): columns, types and units."""
    lines = [DOC_HEADER.rstrip("\n"), ""]
    for name, columns in _COLUMNS.items():
        lines += [f"### `{name}`", "", "| column | type | meaning (unit) |", "|---|---|---|"]
        lines += [f"| `{col}` | {kind} | {doc} |" for col, kind, doc in columns]
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(tables_markdown(), end="")

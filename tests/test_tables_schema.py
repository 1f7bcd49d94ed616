"""The schema checks of csc.tables: what a reader accepts in place of a column's type, and
what `validate` holds a drive to (exact types, every column, no other)."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from csc.tables import (
    DETECTIONS,
    EXTRACTED,
    FRAMES,
    ODOMETRY,
    PEDESTRIANS,
    SCANS,
    SCHEMAS,
    DataError,
    read_table,
    validate,
)

SAMPLE = {
    pa.float64(): [1.5, 2.5],
    pa.float32(): [1.5, 2.5],
    pa.int32(): [1, 2],
    pa.int64(): [1, 2],
    pa.string(): ["A0", "A1"],
    pa.bool_(): [True, False],
}


def table_of(name: str, **columns: pa.Array) -> pa.Table:
    """Two rows of the NAME table in its schema's types, with COLUMNS in place of some."""
    schema = SCHEMAS[name]
    arrays = {f.name: pa.array(SAMPLE[f.type], type=f.type) for f in schema}
    return pa.table(arrays | columns)


def write(folder: Path, name: str, table: pa.Table) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, folder / name)
    return folder / name


USABLE = [
    ("speed_kph", pa.array([1.5, 2.5], pa.float32())),  # another width of float
    ("speed_kph", pa.array([1, 2], pa.int64())),  # an integer for a float
    ("speed_kph", pa.array([None, None], pa.null())),  # all null
    ("n_persons", pa.array([1, 2], pa.int64())),  # another width of integer
    ("n_persons", pa.array([1, 2], pa.int16())),
    ("camera", pa.array(["A0", "A1"], pa.large_string())),
    ("camera", pa.array(["A0", "A1"]).dictionary_encode()),  # a categorical
]
UNUSABLE = [
    ("t", pa.array(["0.0", "0.1"]), "string", "double"),  # the schema's first column
    ("speed_kph", pa.array(["1.5", "2.5"]), "string", "double"),  # a string for a float
    ("speed_kph", pa.array([True, False]), "bool", "double"),
    ("n_persons", pa.array([1.5, 2.5]), "double", "int32"),  # a float for an integer
    ("n_persons", pa.array(["1", "2"]), "string", "int32"),
    ("camera", pa.array([1, 2], pa.int32()), "int32", "string"),
    ("camera", pa.array([1.5, 2.5]).dictionary_encode(), "double", "string"),
    ("speed_kph", pa.array([0, 1], pa.timestamp("ms")), "timestamp[ms]", "double"),
]


def _table_for(column: str) -> str:
    return FRAMES if column in ("n_persons", "camera") else ODOMETRY


def test_text_columns_come_as_categoricals(tmp_path: Path) -> None:
    path = write(tmp_path, FRAMES, table_of(FRAMES))
    frame = read_table(path, ("t", "camera"))
    assert frame["camera"].dtype == "category" and frame["camera"].tolist() == ["A0", "A1"]


@pytest.mark.parametrize(("column", "array"), USABLE)
def test_a_reader_takes_a_type_of_the_same_family(
    tmp_path: Path, column: str, array: pa.Array
) -> None:
    name = _table_for(column)
    path = write(tmp_path, name, table_of(name, **{column: array}))
    frame = read_table(path, ("t", column))
    assert list(frame.columns) == ["t", column] and len(frame) == 2


@pytest.mark.parametrize(("column", "array", "got", "want"), UNUSABLE)
def test_a_column_of_another_family_is_one_line_naming_it(
    tmp_path: Path, column: str, array: pa.Array, got: str, want: str
) -> None:
    name = _table_for(column)
    path = write(tmp_path, name, table_of(name, **{column: array}))
    with pytest.raises(DataError, match=rf"column {column} is {re.escape(got)}.*says {want}"):
        read_table(path, ("t", column))
    read_table(path, ("speed_kph",) if column == "t" else ("t",))  # a column not read: unchecked


def test_columns_outside_the_schema_and_tables_without_one_are_not_checked(
    tmp_path: Path,
) -> None:
    path = write(tmp_path, ODOMETRY, table_of(ODOMETRY, note=pa.array(["a", "b"])))
    assert list(read_table(path, ("t", "note")).columns) == ["t", "note"]
    bad = write(
        tmp_path / "bad",
        ODOMETRY,
        table_of(ODOMETRY, note=pa.array(["a", "b"]), speed_kph=pa.array(["1", "2"])),
    )
    with pytest.raises(DataError, match="column speed_kph is string"):  # checked after note
        read_table(bad, ("note", "speed_kph"))
    other = write(tmp_path, "other.parquet", pa.table({"t": ["not", "a float"]}))
    assert read_table(other, ("t",))["t"].tolist() == ["not", "a float"]


def drive(folder: Path, **tables: pa.Table) -> Path:
    for name in EXTRACTED:
        write(folder, name, tables.get(name, table_of(name)))
    return folder


def test_validate_counts_the_rows_of_a_drive_of_its_schema(tmp_path: Path) -> None:
    folder = drive(tmp_path / "d")
    assert validate(folder) == dict.fromkeys(EXTRACTED, 2)
    (folder / PEDESTRIANS).unlink()  # no 3D pedestrians: a drive without lidar fusion
    assert validate(folder) == dict.fromkeys((ODOMETRY, FRAMES, DETECTIONS, SCANS), 2)
    (folder / SCANS).unlink()
    with pytest.raises(DataError, match="no scans table"):
        validate(folder)


@pytest.mark.parametrize(
    ("name", "column", "array"),
    [
        (ODOMETRY, "speed_kph", pa.array([1.5, 2.5], pa.float32())),  # another width
        (FRAMES, "n_persons", pa.array([1, 2], pa.int64())),
        (DETECTIONS, "score", pa.array([0.5, 0.6], pa.float64())),
        (FRAMES, "camera", pa.array(["A0", "A1"]).dictionary_encode()),
        (PEDESTRIANS, "box_cut", pa.array([1, 0], pa.int32())),
    ],
)
def test_validate_wants_exactly_the_schemas_type(
    tmp_path: Path, name: str, column: str, array: pa.Array
) -> None:
    folder = drive(tmp_path / "d", **{name: table_of(name, **{column: array})})
    with pytest.raises(DataError, match=rf"{re.escape(str(folder / name))}: column {column} is"):
        validate(folder)


def test_validate_wants_every_column_and_no_other(tmp_path: Path) -> None:
    folder = drive(tmp_path / "a", **{SCANS: table_of(SCANS).drop_columns(["n_points"])})
    with pytest.raises(DataError, match="column n_points is missing"):
        validate(folder)
    folder = drive(tmp_path / "b", **{SCANS: table_of(SCANS, extra=pa.array([1, 2]))})
    with pytest.raises(DataError, match="column extra is not in the schema"):
        validate(folder)

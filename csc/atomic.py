"""Atomic output: write to a temporary file beside the target, then rename over it.

A reader never sees a half-written table or figure: either the old file, the new one, or
none. An interrupted write leaves at most a `.<name>.<pid>.tmp` file, removed on error; one
left by a process that was killed is removed by the next write of the same file.
"""

from __future__ import annotations

import contextlib
import glob
import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from csc.errors import CscError

if TYPE_CHECKING:
    import pandas as pd


class WriteError(CscError):
    """An output file cannot be written."""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale(path: Path) -> None:
    """Temporary files of PATH left by processes that died (killed mid-write)."""
    prefix = f".{path.name}."
    for tmp in path.parent.glob(f"{glob.escape(prefix)}*.tmp"):
        pid = tmp.name[len(prefix) : -len(".tmp")]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def atomic_path(path: Path, *, sync: bool = False) -> Iterator[Path]:
    """A temporary path to write; renamed to PATH when the block ends without error.

    SYNC flushes the file to disk before the rename (for the tables and manifests a rerun
    trusts after a crash).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale(path)
        yield tmp
        if sync:
            with tmp.open("rb+") as handle:
                os.fsync(handle.fileno())
        tmp.replace(path)
    except OSError as err:  # unwritable folder, full disk, file size limit
        raise WriteError(
            f"{path}: cannot write ({err.strerror or err}); check that the folder is writable "
            "and has space"
        ) from None
    finally:
        with contextlib.suppress(OSError):  # e.g. the "folder" is a file: nothing was made
            tmp.unlink(missing_ok=True)


def write_text(path: Path, text: str, *, sync: bool = False) -> Path:
    """Write TEXT (UTF-8) to PATH atomically and return PATH; WriteError if it cannot be written.

    SYNC: flushed to disk before the rename (see atomic_path)."""
    with atomic_path(path, sync=sync) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def write_bytes(path: Path, data: bytes) -> Path:
    """Write DATA to PATH atomically and return PATH; WriteError as above."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path


def write_parquet(path: Path, frame: pd.DataFrame) -> Path:
    """Write FRAME to PATH as parquet (no index) atomically and return PATH; WriteError as above."""
    with atomic_path(path) as tmp:
        frame.to_parquet(tmp, index=False)
    return path


def write_csv(path: Path, frame: pd.DataFrame) -> Path:
    """Write FRAME to PATH as CSV (no index) atomically and return PATH; WriteError as above."""
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False)
    return path

"""Find drives under the paths a user gives, and open each with the adapter its layout needs.

The layout is detected, not configured: a bag (`.bag`, `.mcap` of either profile, ROS2
folder) with camera videos beside it is the USyd layout; otherwise the file tells (`.bag`
ROS1, a `.mcap` whose header names the `ros1` profile ROS1-profile MCAP, other `.mcap` /
`.db3` or a folder with `metadata.yaml` ROS2).
"""

from __future__ import annotations

import glob
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass
from pathlib import Path

from csc.bags import usyd
from csc.bags.drive import Drive, RosbagDrive, is_ros1_bag, is_ros1_mcap
from csc.bags.records import Role
from csc.config import Config
from csc.errors import BagError

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def _is_ros2_folder(path: Path) -> bool:
    """A ROS2 bag folder: its `metadata.yaml`, or (that lost) files named `<folder>_<n>`."""
    if not path.is_dir():
        return False
    if (path / "metadata.yaml").is_file():
        return True
    files = [p for p in path.glob(f"{glob.escape(path.name)}*") if p.suffix in (".mcap", ".db3")]
    return bool(files) and all(
        p.stem == path.name or p.stem.removeprefix(path.name + "_").isdigit() for p in files
    )


def _ros2_storage_is(storage: str) -> Callable[[Path, Config], bool]:
    suffix = ".mcap" if storage == "mcap" else ".db3"

    def detect(path: Path, config: Config) -> bool:
        if _is_ros2_folder(path):
            return any(path.glob(f"*{suffix}"))
        return path.suffix == suffix and not is_ros1_mcap(path)

    return detect


@dataclass(frozen=True)
class Adapter:
    """One bag layout: how to recognise it and how to open it."""

    layout: str
    detect: Callable[[Path, Config], bool]
    open: Callable[..., Drive]


ADAPTERS: tuple[Adapter, ...] = (
    Adapter("usyd", usyd.detect, usyd.UsydDrive),
    Adapter("ros1", lambda p, c: is_ros1_bag(p) and p.is_file(), RosbagDrive),
    Adapter("ros1-mcap", lambda p, c: is_ros1_mcap(p), RosbagDrive),
    Adapter("ros2-mcap", _ros2_storage_is("mcap"), RosbagDrive),
    Adapter("ros2-sqlite3", _ros2_storage_is("sqlite3"), RosbagDrive),
)


def detect_layout(path: Path, config: Config) -> Adapter:
    """The adapter of the first layout in `ADAPTERS` that `path` matches; BagError if none does."""
    for adapter in ADAPTERS:
        if adapter.detect(path, config):
            return adapter
    raise BagError(
        f"{path}: not a bag csc can read (expected .bag, .bag.active, .mcap, .db3 or a ROS2 folder)"
    )


def open_drive(
    path: Path, config: Config, *, required: Collection[Role] = (Role.ODOMETRY,)
) -> Drive:
    """Open one drive with the adapter of its layout."""
    if not path.exists():
        raise BagError(f"{path}: no such file or folder")
    return detect_layout(path, config).open(path, config, required=required)


def _walk(folder: Path, seen: set[Path]) -> Iterable[Path]:
    """Bags under `folder`; symlinked folders are followed once (`seen` breaks loops)."""
    real = folder.resolve()
    if real in seen:
        return
    seen.add(real)
    if _is_ros2_folder(folder):
        yield folder
        return
    try:
        children = sorted(folder.iterdir())
    except OSError as err:
        raise BagError(f"{folder}: cannot list folder ({err.strerror})") from None
    for child in children:
        if child.name.startswith("."):
            continue
        if child.is_dir():
            yield from _walk(child, seen)
        elif (child.suffix in BAG_SUFFIXES or is_ros1_bag(child)) and child.is_file():
            yield child


def find_drives(paths: Iterable[Path]) -> list[Path]:
    """Every bag under the given files and folders (searched recursively), each once."""
    found: list[Path] = []
    for path in paths:
        if not path.exists():
            raise BagError(f"{path}: no such file or folder")
        if path.is_dir():
            bags = list(_walk(path, set()))
            if not bags:
                raise BagError(
                    f"{path}: no bags found (looked for *.bag, *.bag.active, *.mcap, *.db3 "
                    "and ROS2 bag folders, recursively)"
                )
            found += bags
        else:
            found.append(path)
    unique = dict.fromkeys(p.resolve() for p in found)
    return list(unique)

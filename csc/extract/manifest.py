"""A drive's `manifest.json`: what it was extracted from, with what, and what came out.

A rerun skips a drive whose manifest has the same key: the inputs (name, size, mtime and
a SHA-256 of their first and last MiB), the config sections extraction reads
(`csc.config.EXTRACTION_SECTIONS`: no profile, replay, tracking or tuning key), the csc
version and the detector. The manifest is written last, so its presence means the
tables beside it are complete.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from csc import __version__
from csc.atomic import write_text
from csc.bags.usyd import find_videos
from csc.config import EXTRACTION_SECTIONS, Config, camera_name
from csc.tables import INCOMPLETE, MANIFEST, TABLES

MIB = 1 << 20
KEY_FIELDS = ("csc_version", "inputs", "config", "detector")
CONFIG_SECTIONS = EXTRACTION_SECTIONS  # the config a drive's key holds and its manifest records


def content_hash(path: Path) -> str:
    """SHA-256 of the first and the last MiB (the whole file when it is smaller)."""
    digest = hashlib.sha256()
    size = path.stat().st_size
    with path.open("rb") as handle:
        digest.update(handle.read(MIB))
        if size > MIB:
            handle.seek(max(MIB, size - MIB))
            digest.update(handle.read(MIB))
    return digest.hexdigest()


def fingerprint(path: Path) -> dict[str, Any]:
    """What identifies input PATH for the drive key: name, size, mtime (ns), `content_hash`."""
    stat = path.stat()
    return {
        "file": path.name,
        "size": stat.st_size,
        "mtime_ns": stat.st_mtime_ns,
        "sha256_first_last_mib": content_hash(path),
    }


def input_files(bag: Path, config: Config) -> list[Path]:
    """The files a drive is read from: the bag (or a ROS2 folder's files), and its videos."""
    if bag.is_dir():
        files = sorted(p for p in bag.iterdir() if p.is_file() and not p.name.startswith("."))
    else:
        files = [bag]
    cameras = {camera_name(ns) for ns in config.topics.cameras}
    videos = find_videos(bag, config.reader.video_suffix)
    files += [videos[c] for c in sorted(videos) if c in cameras and videos[c] not in files]
    return files


def drive_key(
    bag: Path, config: Config, *, detector: str, detector_files: Sequence[Path] = ()
) -> dict[str, Any]:
    """What decides whether a drive's tables are current (JSON-normalised): of CONFIG,
    only the extraction's sections."""
    sections = asdict(config)
    key = {
        "csc_version": __version__,
        "inputs": [fingerprint(p) for p in input_files(bag, config)],
        "config": {name: sections[name] for name in CONFIG_SECTIONS},
        "detector": {
            "name": detector,
            "files": [fingerprint(p) for p in detector_files],
        },
    }
    normalised: dict[str, Any] = json.loads(json.dumps(key))
    return normalised


def read(folder: Path) -> dict[str, Any] | None:
    """The drive's manifest, or None when there is none (or it is unreadable)."""
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def is_current(folder: Path, key: Mapping[str, Any]) -> dict[str, Any] | None:
    """The manifest if it matches `key` and every table it names is there, else None."""
    manifest = read(folder)
    if manifest is None or any(manifest.get(k) != key[k] for k in KEY_FIELDS):
        return None
    if (folder / INCOMPLETE).exists():
        return None
    names = [*TABLES, *manifest.get("tables", {})]
    return manifest if all((folder / name).is_file() for name in names) else None


def write(folder: Path, manifest: Mapping[str, Any]) -> None:
    """Write MANIFEST as FOLDER's `manifest.json`, atomically; DataError if it cannot be written."""
    text = json.dumps(manifest, indent=2, sort_keys=False) + "\n"
    write_text(folder / MANIFEST, text, sync=True)

"""A drive's key: what it was extracted from and with what (its manifest records it).

A rerun skips a drive whose manifest has the same key: the inputs (name, size, mtime and
a SHA-256 of their first and last MiB), the config sections extraction reads
(`csc.config.EXTRACTION_SECTIONS`: no profile, replay, tracking or tuning key), the csc
version and the detector. The manifest itself is csc.workspace's.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from csc import __version__
from csc.bags.usyd import find_videos
from csc.config import EXTRACTION_SECTIONS, Config, camera_name

MIB = 1 << 20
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

"""Darknet itself (Debian's `darknet`, pjreddie 2018: the engine the paper used through
darknet_ros) as a reference for csc's detector: its person counts and its own timing.

`run_darknet` runs the binary once over many images (their paths on its standard input,
`-out` so it saves instead of opening a window) and reads, per image, its
`<path>: Predicted in S seconds.` line (the network alone, by Darknet's own clock) and its
`person: NN%` lines. Feed it images already at the network's size, so its letterbox is the
identity and csc sees the same pixels. tests/test_detect_vs_darknet.py compares counts,
`python -m bench detect` times it beside OpenCV.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

DARKNET = shutil.which("darknet")
COCO_DATA = Path("/usr/share/darknet/cfg/coco.data")
INSTALL = "Debian's darknet is not installed: apt-get install darknet"


def available() -> bool:
    """Whether Debian's darknet and its coco.data are installed."""
    return DARKNET is not None and COCO_DATA.is_file()


@dataclass(frozen=True)
class DarknetImage:
    """What Darknet said of one image."""

    path: str
    predict_s: float  # its network pass, by its own clock
    persons: int  # `person:` lines at the threshold


def sized_cfg(cfg: Path, size_px: int, folder: Path) -> Path:
    """CFG with the network's width and height set to SIZE_PX, written into FOLDER."""
    text = cfg.read_text(encoding="utf-8")
    for key in ("width", "height"):
        text = re.sub(rf"^{key}\s*=\s*\d+", f"{key}={size_px}", text, flags=re.M)
    path = folder / f"{cfg.stem}-{size_px}.cfg"
    path.write_text(text, encoding="utf-8")
    return path


def square_frames(frames: Sequence[NDArray[np.uint8]], size_px: int) -> list[NDArray[np.uint8]]:
    """FRAMES (BGR) resized to SIZE_PX square: what both engines are given."""
    return [np.asarray(cv2.resize(f, (size_px, size_px)), dtype=np.uint8) for f in frames]


def write_frames(frames: Sequence[NDArray[np.uint8]], folder: Path) -> list[Path]:
    """FRAMES (BGR, already at the network's size) as lossless PNGs in FOLDER."""
    paths = [folder / f"frame{k:03d}.png" for k in range(len(frames))]
    for path, frame in zip(paths, frames, strict=True):
        cv2.imwrite(str(path), frame)
    return paths


def parse_output(stdout: str) -> list[DarknetImage]:
    """The images of `darknet detector test` output STDOUT, in order."""
    found: list[DarknetImage] = []
    for line in stdout.splitlines():
        if match := re.search(r"(\S+): Predicted in ([0-9.]+) seconds", line):
            found.append(DarknetImage(match.group(1), float(match.group(2)), 0))
        elif found and line.startswith("person:"):
            last = found[-1]
            found[-1] = DarknetImage(last.path, last.predict_s, last.persons + 1)
    return found


def run_darknet(
    paths: Sequence[Path],
    cfg: Path,
    weights: Path,
    cwd: Path,
    *,
    threshold: float = 0.25,
    threads: int | None = None,
) -> list[DarknetImage]:
    """Darknet over PATHS (repeats allowed) in one process; what it said of each, in order.
    THREADS sets OMP_NUM_THREADS (None: the environment's)."""
    assert DARKNET is not None, INSTALL
    command = [DARKNET, "detector", "test", str(COCO_DATA), str(cfg), str(weights)]
    command += ["-thresh", f"{threshold:g}", "-out", str(cwd / "predictions")]
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    done = subprocess.run(
        command,
        input="".join(f"{p}\n" for p in paths),
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=600,
        check=False,
    )
    said = parse_output(done.stdout)
    if [image.path for image in said] != [str(p) for p in paths]:
        raise RuntimeError(
            f"darknet said of {len(said)} of {len(paths)} images (exit {done.returncode}): "
            f"{done.stdout[-1000:]} {done.stderr[-1000:]}"
        )
    return said

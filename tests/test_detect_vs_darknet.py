"""The detector against Darknet itself (Debian's `darknet`, pjreddie 2018: the engine the
paper used through darknet_ros), on real footage.

Frames of OpenCV's `vtest.avi` (real pedestrians, a static camera) are resized to the
network's 608 x 608 first, so Darknet's letterbox is the identity and both engines see the
same pixels. Darknet runs once over all of them (image paths on its standard input, `-out`
so it saves instead of opening a window) with the same weights and cfg at 608 and the same
0.25 threshold; its `person: NN%` lines are its count. csc must give the same count on
every frame. Skips where the `darknet` binary is not installed (`.ci/run` installs it).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import load_detector

DARKNET = shutil.which("darknet")
COCO_DATA = Path("/usr/share/darknet/cfg/coco.data")
SIZE_PX = 608
N_FRAMES, EVERY = 24, 33  # spread over the video's 795 frames

pytestmark = [
    pytest.mark.skipif(
        DARKNET is None or not COCO_DATA.is_file(),
        reason="Debian's darknet is not installed: apt-get install darknet",
    ),
    pytest.mark.skipif(not is_fetched("vtest.avi"), reason="vtest.avi not fetched"),
]


def vtest_frames(n: int, every: int, size_px: int) -> list[NDArray[np.uint8]]:
    """Every EVERY-th frame of vtest.avi, N of them, resized to SIZE_PX square (BGR)."""
    capture = cv2.VideoCapture(str(asset_path("vtest.avi")))
    frames, index = [], 0
    while len(frames) < n:
        ok, frame = capture.read()
        if not ok:
            break
        if index % every == 0:
            frames.append(np.asarray(cv2.resize(frame, (size_px, size_px)), dtype=np.uint8))
        index += 1
    capture.release()
    return frames


def darknet_person_counts(paths: list[Path], cfg: Path, weights: Path, cwd: Path) -> list[int]:
    """Darknet's person count on each image, one process for all of them."""
    assert DARKNET is not None
    command = [DARKNET, "detector", "test", str(COCO_DATA), str(cfg), str(weights)]
    command += ["-thresh", "0.25", "-out", str(cwd / "predictions")]
    done = subprocess.run(
        command,
        input="".join(f"{p}\n" for p in paths),
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, "QT_QPA_PLATFORM": "offscreen"},
        timeout=600,
        check=False,
    )
    counts: dict[str, int] = {}
    current = None
    for line in done.stdout.splitlines():
        if match := re.search(r"(\S+): Predicted in", line):
            current = match.group(1)
            counts[current] = 0
        elif current is not None and line.startswith("person:"):
            counts[current] += 1
    missing = [p for p in paths if str(p) not in counts]
    assert not missing, (missing[:3], done.stdout[-2000:], done.stderr[-2000:])
    return [counts[str(p)] for p in paths]


def test_person_counts_equal_darknets_on_real_footage(tmp_path: Path) -> None:
    frames = vtest_frames(N_FRAMES, EVERY, SIZE_PX)
    assert len(frames) == N_FRAMES
    paths = []
    for k, frame in enumerate(frames):
        paths.append(tmp_path / f"frame{k:02d}.png")  # lossless: the same pixels
        cv2.imwrite(str(paths[-1]), frame)
    cfg_text = asset_path("yolov3-tiny.cfg").read_text(encoding="utf-8")
    for key in ("width", "height"):
        cfg_text = re.sub(rf"^{key}\s*=\s*\d+", f"{key}={SIZE_PX}", cfg_text, flags=re.M)
    cfg = tmp_path / "yolov3-tiny-608.cfg"
    cfg.write_text(cfg_text, encoding="utf-8")
    theirs = darknet_person_counts(paths, cfg, asset_path("yolov3-tiny.weights"), tmp_path)
    ours = [len(d) for d in load_detector(DetectorConfig(input_size=SIZE_PX)).detect(frames)]
    assert sum(theirs) > 5 * N_FRAMES  # a crowd: the comparison means something
    assert ours == theirs

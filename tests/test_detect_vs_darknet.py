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

from pathlib import Path

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from bench.darknet import INSTALL, available, run_darknet, sized_cfg, write_frames
from csc.assets import asset_path, is_fetched
from csc.config import DetectorConfig
from csc.detect import load_detector

SIZE_PX = 608
N_FRAMES, EVERY = 24, 33  # spread over the video's 795 frames

pytestmark = [
    pytest.mark.skipif(not available(), reason=INSTALL),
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


def test_person_counts_equal_darknets_on_real_footage(tmp_path: Path) -> None:
    frames = vtest_frames(N_FRAMES, EVERY, SIZE_PX)
    assert len(frames) == N_FRAMES
    paths = write_frames(frames, tmp_path)  # lossless: the same pixels
    cfg = sized_cfg(asset_path("yolov3-tiny.cfg"), SIZE_PX, tmp_path)
    said = run_darknet(paths, cfg, asset_path("yolov3-tiny.weights"), tmp_path)
    theirs = [image.persons for image in said]
    ours = [len(d) for d in load_detector(DetectorConfig(input_size=SIZE_PX)).detect(frames)]
    assert sum(theirs) > 5 * N_FRAMES  # a crowd: the comparison means something
    assert ours == theirs

"""`csc extract`: each drive read once into the tables every later stage works on.

`extract_drives` finds the drives under the paths given and runs `run_drive` for each on
an executor (this process, local processes or a Dask cluster); `extract_drive` is one
drive's pass, which runs csc.extract.core's `ExtractionCore` (the serial routing of its
records) in threads. Detection is optional and its model is loaded only when it is on, so
this package imports no torch.
"""

from csc.extract.core import Detections, ExtractionCore, FrameDetector
from csc.extract.pipeline import DriveOutput, extract_drive
from csc.extract.report import DriveResult, ProgressEvent
from csc.extract.runner import (
    DetectorFactory,
    DriveTask,
    ExtractOptions,
    YoloDetector,
    run_drive,
)
from csc.extract.runner import extract as extract_drives
from csc.extract.scans import FrameBoxes, ScanStage

__all__ = [
    "Detections",
    "DetectorFactory",
    "DriveOutput",
    "DriveResult",
    "DriveTask",
    "ExtractOptions",
    "ExtractionCore",
    "FrameBoxes",
    "FrameDetector",
    "ProgressEvent",
    "ScanStage",
    "YoloDetector",
    "extract_drive",
    "extract_drives",
    "run_drive",
]

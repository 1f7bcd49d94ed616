"""`dask worker --preload csc.dask_preload`: a worker imports what a drive task needs
(torch, OpenCV, PyAV, rosbags and csc's extraction) when it starts, not in its first task.

Without it a worker's first drive spends about 3 s on one core importing them (on this
project's 2-core machine), which its later drives don't; the detector itself is loaded in
the first task, as its configuration comes with the task. `dask_setup` is the hook Dask
calls for a `--preload` module (Worker(preload=[...]) from Python, e.g. SSHCluster's
`worker_options`).
"""

from __future__ import annotations

import importlib
import logging
import sys
import time

log = logging.getLogger(__name__)

MODULES = (
    "torch",
    "cv2",
    "av",
    "csc.extract.runner",
    "csc.extract.pipeline",
    "csc.extract.pedestrians",
    "csc.detect",
)


def import_extraction() -> float:
    """Import the modules of MODULES; the seconds it took."""
    start = time.perf_counter()
    for name in MODULES:
        importlib.import_module(name)
    return time.perf_counter() - start


def imported() -> list[str]:
    """Which of MODULES this process has imported (`client.run(imported)` asks each worker)."""
    return [name for name in MODULES if name in sys.modules]


def dask_setup(worker: object) -> None:
    """Dask's preload hook: import the extraction's modules in WORKER's process."""
    seconds = import_extraction()
    log.info("csc: extraction modules imported in %.1f s (worker %s)", seconds, worker)

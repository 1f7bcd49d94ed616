"""Python's cyclic garbage collector, paused while `csc extract` starts.

The start of a run makes objects that live as long as the process: the modules of torch,
pandas, pyarrow, PyAV, rosbags and scipy, the bag's index and the detector. Each of the
collector's full collections walks every one of them, holding the interpreter lock: on the
1.5-minute drive of `python -m bench realistic` it ran five in the first 4 seconds, 0.66 s
of CPU in all, while the reader, the video decode and the detector load waited for the
lock; the one at the interpreter's exit took 0.19 s more.

`csc extract` runs with `during_start_up`: the collector is stopped (`pause`) when the
command starts and restarted by `settle`, called once a drive's start-up is over (its
detector loaded, or the drive opened without one) and, at the latest, when the command
returns. `settle` first moves every object alive then into the collector's permanent
generation (`gc.freeze`), which it no longer walks; objects made later are collected as
usual; the few cycles of garbage the start-up made stay until the process ends (the
collections above found 0-175 objects to free). Where `pause` was not called (a program
calling `csc.extract.extract`), `settle` leaves the collector alone.
"""

from __future__ import annotations

import functools
import gc
import threading
from collections.abc import Callable
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
R = TypeVar("R")

_lock = threading.Lock()
_paused: list[bool] = []  # one entry while `pause` holds the collector stopped


def pause() -> None:
    """Stop the cyclic collector until `settle` (where it runs)."""
    with _lock:
        if not _paused and gc.isenabled():
            gc.disable()
            _paused.append(True)


def settle() -> None:
    """The start-up is over: freeze what lives now out of the collector's walks and restart
    it (only where `pause` stopped it)."""
    with _lock:
        if _paused:
            _paused.clear()
            gc.freeze()
            gc.enable()


def paused() -> bool:
    """Whether `pause` has stopped the collector and `settle` has not restarted it."""
    with _lock:
        return bool(_paused)


def during_start_up(fn: Callable[P, R]) -> Callable[P, R]:
    """FN with the collector paused from its call until `settle` (at the latest, its end)."""

    @functools.wraps(fn)
    def wrapper(*args: P.args, **kwargs: P.kwargs) -> R:
        pause()
        try:
            return fn(*args, **kwargs)
        finally:
            settle()

    return wrapper

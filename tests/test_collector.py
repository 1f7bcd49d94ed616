"""The cyclic collector paused during `csc extract`'s start-up (csc.collector)."""

from __future__ import annotations

import gc
from collections.abc import Iterator

import pytest

from csc import collector


@pytest.fixture(autouse=True)
def restored() -> Iterator[None]:
    """Each test leaves the collector running and nothing frozen."""
    yield
    collector.settle()
    gc.unfreeze()
    gc.enable()


def test_pause_stops_the_collector_and_settle_freezes_what_lives_then_and_restarts_it() -> None:
    gc.unfreeze()
    collector.pause()
    assert not gc.isenabled() and collector.paused()
    kept = [[i] for i in range(1000)]  # made during start-up: frozen by settle
    collector.settle()
    assert gc.isenabled() and not collector.paused()
    assert gc.get_freeze_count() >= len(kept)


def test_garbage_made_after_settle_is_collected() -> None:
    collector.pause()
    collector.settle()

    class Cycle:
        pass

    cycle = Cycle()
    cycle.me = cycle  # type: ignore[attr-defined]
    del cycle
    assert gc.collect() >= 1


def test_settle_without_pause_leaves_the_collector_alone() -> None:
    gc.unfreeze()
    collector.settle()
    assert gc.isenabled() and gc.get_freeze_count() == 0
    gc.disable()  # a program that stopped the collector itself
    collector.pause()  # nothing to pause: not ours to restart
    collector.settle()
    assert not gc.isenabled()


def test_a_command_run_during_start_up_settles_at_the_latest_when_it_returns() -> None:
    seen: list[bool] = []

    @collector.during_start_up
    def command() -> None:
        seen.append(gc.isenabled())
        raise RuntimeError("the command failed before any drive started")

    with pytest.raises(RuntimeError):
        command()
    assert seen == [False]
    assert gc.isenabled() and not collector.paused()


def test_the_detector_loader_settles_the_collector_before_the_detector_is_handed_out() -> None:
    from csc.extract.runner import LoadingDetector

    gc.unfreeze()
    collector.pause()
    loading = LoadingDetector(object)
    loading.wait()  # the load has ended
    assert gc.isenabled() and not collector.paused()
    assert gc.get_freeze_count() > 0


def test_a_failed_detector_load_settles_the_collector_too() -> None:
    from csc.extract.runner import LoadingDetector

    def load() -> object:
        raise OSError("no weights")

    collector.pause()
    loading = LoadingDetector(load)
    with pytest.raises(OSError):
        loading.ready()
    assert gc.isenabled() and not collector.paused()

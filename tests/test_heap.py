"""The heap frozen while a loop runs (heap.py): full collections walk only what the loop makes."""

import gc
import weakref

from drake_mpccbf import Navigator, load_scenario
from drake_mpccbf.heap import frozen_heap
from drake_mpccbf.simulation import simulate


class _Node:
    pass


def _cycle() -> weakref.ref:
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_objects_in_the_heap_at_the_freeze_are_not_walked_until_the_block_ends():
    gc.disable()  # no automatic collection between the steps below
    try:
        before = _cycle()  # a cycle dropped before the freeze: garbage only a collection finds
        with frozen_heap():
            assert gc.get_freeze_count() > 1000  # the process's objects, the imports' included
            made = _cycle()
            gc.collect()
            assert before() is not None  # frozen: not walked, so not collected
            assert made() is None  # made inside the block: collected as usual
        gc.collect()
        assert gc.get_freeze_count() == 0 and before() is None  # given back, and reclaimed
    finally:
        gc.enable()


def test_a_simulated_run_gives_the_heap_back_and_a_navigator_keeps_it_frozen():
    simulate(load_scenario("paper-static", overrides=["time_limit_s=0.5"]))
    assert gc.get_freeze_count() == 0
    Navigator(load_scenario("paper-static"))
    assert gc.get_freeze_count() > 1000
    gc.unfreeze()

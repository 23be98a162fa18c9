"""Python's full garbage collections kept off the control loop.

A full collection of the cyclic garbage collector walks every container object the process holds. Once pydrake,
scipy and numba are imported and a controller is built that is about 150,000 objects, and one such collection took
85 ms here (AMD EPYC, Python 3.11): it came mid-run in ``crowded`` and was the estimator's one 93-96 ms period in
docs/results/step-time.md. Freezing (``gc.freeze``) what is alive when the loop starts leaves the collector only
what the loop itself makes.
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator


def freeze_heap() -> None:
    """Collect once, then freeze every object alive (for a loop that runs until the process ends: ``Navigator``)."""
    gc.collect()
    gc.freeze()


@contextlib.contextmanager
def frozen_heap() -> Iterator[None]:
    """Freeze every object alive for the block, and give them back to the collector after it (a run of many in
    one process, such as a campaign's: the runs it is done with are reclaimed)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()

"""Immutable values for Drake's abstract state and abstract ports.

pydrake clones a Python object held in a ``Value`` with ``copy.deepcopy``,
and Drake clones state often: every discrete or unrestricted update copies
the state it writes. For the frozen dataclasses passed between systems
(obstacle lists, scans, references, diagnostics) that deep copy is pure
overhead, a third of a closed-loop step's Python time. ``SharedValue``
makes copies share the object instead, and makes its array fields
read-only (copying any that someone else could still write), so that
sharing is safe: writing into one raises at once.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np


class SharedValue:
    """Mixin for a frozen dataclass whose fields are never changed after construction."""

    def __post_init__(self) -> None:
        for field in dc.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, np.ndarray) and value.flags.writeable:
                value = value.copy()
                value.flags.writeable = False
                object.__setattr__(self, field.name, value)

    def __copy__(self) -> SharedValue:
        return self

    def __deepcopy__(self, memo: dict) -> SharedValue:
        return self

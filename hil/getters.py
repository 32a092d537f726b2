"""tuple_getter: several entries of a sequence or mapping as one tuple, in one call (the 125 Hz ticks')."""

from __future__ import annotations

import operator
from collections.abc import Callable, Hashable, Sequence
from typing import Any


def tuple_getter(keys: Sequence[Hashable]) -> Callable[[Any], tuple[Any, ...]]:
    """``getter(container) == tuple(container[k] for k in keys)``, as ``operator.itemgetter`` computes it in
    one call where it can: itemgetter's result for one key is the bare entry, so one key (and none) is
    wrapped into a tuple."""
    if len(keys) > 1:
        return operator.itemgetter(*keys)
    if keys:
        (key,) = keys
        return lambda container: (container[key],)
    return lambda container: ()

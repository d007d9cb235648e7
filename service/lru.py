"""The one least-recently-used map of the service: cachetools' LRU with an eviction hook.

Every bounded in-process cache (terrains held by a process, a worker's attached
terrains, a region's tiles, recent plans, the embedded store) is an :class:`LRU`
bounded by a count or, with ``getsizeof``, by bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import cachetools

K = TypeVar("K")
V = TypeVar("V")


class LRU(cachetools.LRUCache[K, V]):
    """A map of at most ``maxsize`` (items, or the sum of ``getsizeof`` over the values), dropping
    the least recently used first and calling ``on_evict(key, value)`` for each one it drops.

    An item larger than ``maxsize`` on its own is not kept (``on_evict`` is called for it at once),
    so that one large value never empties the cache and then fails.  ``del`` and :meth:`pop` remove
    an item without calling ``on_evict``: the caller then knows it is gone.
    """

    def __init__(
        self,
        maxsize: float,
        getsizeof: Callable[[V], float] | None = None,
        on_evict: Callable[[K, V], None] | None = None,
    ) -> None:
        super().__init__(maxsize, getsizeof)
        self._on_evict = on_evict

    def __setitem__(self, key: K, value: V) -> None:
        if self.getsizeof(value) > self.maxsize:
            old = self.pop(key, None)
            if self._on_evict is not None:
                if old is not None and old is not value:
                    self._on_evict(key, old)
                self._on_evict(key, value)
            return
        super().__setitem__(key, value)

    def popitem(self) -> tuple[K, V]:
        key, value = super().popitem()
        if self._on_evict is not None:
            self._on_evict(key, value)
        return key, value

"""A library that counts its lookups: the planner's cache misses, observed from outside (passed in, not patched)."""

from __future__ import annotations

from typing import Any

from lodwlib import Library


class CountingLibrary(Library):
    """The library, counting its :meth:`~lodwlib.Library.lookup` calls (the planner's only access to the chains)."""

    def __init__(self, data: Any) -> None:
        super().__init__(data)
        self.lookups = 0

    def lookup(self, *args: Any, **kwargs: Any) -> Any:
        self.lookups += 1
        return super().lookup(*args, **kwargs)

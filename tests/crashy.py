"""Cell functions that fail on purpose (importable by loky workers, for tests/test_build.py)."""

from __future__ import annotations

import os

from lodwlib.build import compute_cell

FAIL_AT = (1, 1)


def raise_on_cell(spec, index):
    if tuple(index) == FAIL_AT:
        raise RuntimeError("boom in this cell")
    return compute_cell(spec, index)


def die_on_cell(spec, index):
    if tuple(index) == FAIL_AT:
        os._exit(3)
    return compute_cell(spec, index)

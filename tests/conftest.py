"""Shared pytest configuration.

``LODW_FULL=1`` runs the statistical studies at full size (the issue's
figures); by default (and in CI) they run a smoke size with tolerances
widened by the smaller Monte Carlo sample.
"""

from __future__ import annotations

import os
import sys

import pytest

sys.path.insert(0, os.path.dirname(__file__))

FULL = os.environ.get("LODW_FULL", "") == "1"


@pytest.fixture(scope="session")
def full() -> bool:
    return FULL


@pytest.fixture(scope="session")
def tiny_library(tmp_path_factory: pytest.TempPathFactory) -> str:
    """Path of a clean (uninterrupted, ``jobs=1``) build of the ``tiny`` preset, shared by the session."""
    import lodwlib

    path = str(tmp_path_factory.mktemp("tiny") / "tiny.h5")
    lodwlib.build_library(lodwlib.LibrarySpec.preset("tiny"), path, jobs=1, progress=False)
    return path


def library_datasets(path: str) -> dict:
    """Every dataset of a library file, by name (tests compare builds bitwise with it)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_datasets(a: str, b: str) -> None:
    """Bitwise equality (NaN equal to NaN, dtype and shape included) of all datasets of two files."""

    da, db = library_datasets(a), library_datasets(b)
    assert sorted(da) == sorted(db)
    for key in da:
        x, y = da[key], db[key]
        assert x.dtype == y.dtype and x.shape == y.shape, key
        assert x.tobytes() == y.tobytes(), key

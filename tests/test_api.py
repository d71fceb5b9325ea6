"""Public API surface: explicit, sorted, typed, one error base."""

from __future__ import annotations

import importlib.resources

import lodwlib


def test_all_sorted_and_importable() -> None:
    assert list(lodwlib.__all__) == sorted(lodwlib.__all__)
    for name in lodwlib.__all__:
        assert hasattr(lodwlib, name), name


def test_version_and_py_typed() -> None:
    assert isinstance(lodwlib.__version__, str) and lodwlib.__version__.count(".") == 2
    assert importlib.resources.files("lodwlib").joinpath("py.typed").is_file()


def test_errors_share_one_base() -> None:
    assert issubclass(lodwlib.InvalidInputError, lodwlib.LodwError)
    assert issubclass(lodwlib.InvalidInputError, ValueError)
    assert issubclass(lodwlib.LibraryError, lodwlib.LodwError)
    assert issubclass(lodwlib.NoFeasibleWaypointError, lodwlib.LodwError)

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


def test_every_subpackage_is_packaged() -> None:
    """pyproject lists packages explicitly: every lodwlib subpackage must be in it (a non-editable
    install would miss it, while tests run from the checkout would not notice)."""
    import pathlib
    import tomllib

    root = pathlib.Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.relative_to(root).parent.parts) for p in (root / "lodwlib").rglob("__init__.py")}
    assert found <= listed, sorted(found - listed)

"""The repository's scripts (``scripts/NAME.py``) as modules, for tests that call their functions."""

from __future__ import annotations

import functools
import importlib.util
import os
from types import ModuleType

#: The repository's root (the folder holding ``scripts/``).
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def script_path(name: str) -> str:
    """``scripts/NAME.py`` under the repository's root."""
    return os.path.join(ROOT, "scripts", f"{name}.py")


@functools.cache
def load_script(name: str) -> ModuleType:
    """``scripts/NAME.py`` imported as the module ``NAME`` (once per session)."""
    spec = importlib.util.spec_from_file_location(name, script_path(name))
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod

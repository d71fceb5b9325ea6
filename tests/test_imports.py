"""What importing lodwlib loads, and names that cross module boundaries.

* The runtime (``import lodwlib; lodwlib.Planner()``) must not import the build and simulation
  side (process pools, progress bars, the CLI, plotting, RotorPy) nor ``scipy.stats`` (slow to
  import): checked in a fresh interpreter.  The time it takes is measured by
  ``scripts/bench_import.py``, not asserted here.
* Every exported name, the lazily imported ones included, resolves to its module's object.
* No file imports a leading-underscore name from another lodwlib module (the style rule "a name
  with a leading underscore stays inside its module"); private *modules* (``_ruckig``,
  ``_validation``, ...) may be imported inside the package, by the tests and by the scripts, but
  not by the CLI.
"""

from __future__ import annotations

import ast
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: Modules the runtime must not load (the import-time budget of scripts/bench_import.py).
FORBIDDEN = ("joblib", "tqdm", "dask", "distributed", "click", "matplotlib", "rotorpy", "scipy.stats")

#: Known violations (none left).
KNOWN_PRIVATE_IMPORTS: set[str] = set()


def _loaded_after(statement: str) -> list[str]:
    """The modules of :data:`FORBIDDEN` in ``sys.modules`` after running ``statement`` in a fresh interpreter."""
    code = f"import json, sys\n{statement}\nprint(json.dumps([m for m in {FORBIDDEN!r} if m in sys.modules]))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_runtime_does_not_import_the_build_side() -> None:
    assert _loaded_after("import lodwlib; lodwlib.Planner()") == []
    assert _loaded_after("import lodwlib; c = lodwlib.PerchingController(1.0); "
                         "c.update(0.0, [0, -3, 2], [0, 0, 0], [0, 0, 0, 1], "
                         "lodwlib.Detection(0.0, [0, 0, 1.2], [0, -0.94, 0.34]))") == []
    # the build module itself is cheap to import (joblib and tqdm only when a build runs)
    assert _loaded_after("from lodwlib import BuildReport, build_library; import lodwlib.build") == []
    # the check can fail: running a parallel map does load joblib
    assert _loaded_after("from lodwlib import _parallel; list(_parallel.parallel_map(abs, [(-1,)]))") == ["joblib"]


def test_the_mavlink_side_loads_pymavlink_only_to_connect() -> None:
    """``import lodwlib`` (and the MAVLink modules themselves) never load pymavlink: it is an extra
    (``lodwlib[mavlink]``), imported when ``lodw fly`` opens a link."""
    code = ("import json, sys\nimport lodwlib, lodwlib.mavlink, lodwlib.mavlink.bridge, lodwlib.mavlink.clock\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'pymavlink')))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=ROOT)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_every_export_resolves_and_is_listed() -> None:
    """Every name of ``__all__`` (the lazy ones included) is its defining module's object, and in ``dir``."""
    import lodwlib
    import lodwlib.build

    for name in lodwlib.__all__:
        obj = getattr(lodwlib, name)
        home = getattr(obj, "__module__", None)
        if home is not None and home.startswith("lodwlib.") and hasattr(obj, "__qualname__"):
            assert getattr(sys.modules[home], obj.__qualname__) is obj, name
    assert lodwlib.build_library is lodwlib.build.build_library and lodwlib.BuildReport is lodwlib.build.BuildReport
    assert set(lodwlib.__all__) <= set(dir(lodwlib))
    try:
        lodwlib.no_such_name  # noqa: B018
    except AttributeError as exc:
        assert "no_such_name" in str(exc)
    else:
        raise AssertionError("an unknown attribute must raise AttributeError")


def _is_module(dotted: str, name: str) -> bool:
    base = ROOT.joinpath(*dotted.split("."), name)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def private_imports(source: str, rel: str) -> list[str]:
    """``"rel: from M import _x"`` for each underscore name the file imports from a lodwlib module ``M``.

    ``rel`` is the file's path from the repository root (it places relative imports).  Importing a
    private *module* is allowed, except in ``cli/`` (outside the package).
    """
    parts = rel.split("/")
    package = parts[:-1] if parts[0] == "lodwlib" else []
    in_cli = parts[0] == "cli"
    out = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            mod = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        if mod.split(".")[0] != "lodwlib":
            continue
        private_module = any(p.startswith("_") and not p.startswith("__") for p in mod.split("."))
        for alias in node.names:
            private = alias.name.startswith("_") and not alias.name.startswith("__")
            if (private and not _is_module(mod, alias.name)) or (in_cli and (private_module or private)):
                out.append(f"{rel}: from {mod} import {alias.name}")
    return out


def test_private_imports_checker() -> None:
    """It flags underscore names from lodwlib modules, relative or not; not private modules or dunders."""
    src = ("from lodwlib import _ruckig, __version__\nfrom lodwlib.thrust import _q, GAP_RTOL\n"
           "from lodwlib._validation import as_state\nfrom numpy import _core\n")
    assert private_imports(src, "tests/t.py") == ["tests/t.py: from lodwlib.thrust import _q"]
    assert private_imports("from ..config import _tuple\nfrom .. import _ruckig\n", "lodwlib/sim/x.py") == [
        "lodwlib/sim/x.py: from lodwlib.config import _tuple"]
    assert private_imports(src, "cli/x.py") == ["cli/x.py: from lodwlib import _ruckig",
                                                "cli/x.py: from lodwlib.thrust import _q",
                                                "cli/x.py: from lodwlib._validation import as_state"]


def test_no_underscore_names_cross_modules() -> None:
    files = [p for d in ("lodwlib", "tests", "scripts", "cli") for p in (ROOT / d).rglob("*.py")
             if "scratch" not in p.parts]
    found = {v for p in files for v in private_imports(p.read_text(encoding="utf-8"), p.relative_to(ROOT).as_posix())}
    assert found - KNOWN_PRIVATE_IMPORTS == set()

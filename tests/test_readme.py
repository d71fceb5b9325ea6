"""README.md's Python examples run as written.

Every fenced ```` ```python ```` block of the README is executed, unchanged, in a fresh namespace
(each block is self-contained: a reader can paste any one of them) and in a temporary working
directory (the build example writes ``my.h5``).  Nothing is substituted: a block that needs a
placeholder value must define it.  The build example uses the ``tiny`` preset (seconds).
"""

from __future__ import annotations

import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"

#: A fenced Python block: the opening fence on its own line, the code, the closing fence.
_BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.DOTALL | re.MULTILINE)


def python_blocks(text: str) -> list[tuple[int, str]]:
    """``(first line number of the code, code)`` of every ```` ```python ```` block of ``text``, in order."""
    return [(text.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in _BLOCK.finditer(text)]


BLOCKS = python_blocks(README.read_text(encoding="utf-8"))


def test_block_extraction() -> None:
    """The extractor finds exactly the fenced Python blocks (not bash or plain ones), with their lines."""
    text = ("intro\n```bash\nls\n```\n```python\nx = 1\ny = 2\n```\ntext\n"
            "```\nnot = python\n```\n```python\nz = 3\n```\n")
    assert python_blocks(text) == [(6, "x = 1\ny = 2\n"), (14, "z = 3\n")]
    assert len(BLOCKS) >= 3  # the README's numerical-core, library and planner examples


@pytest.mark.parametrize("line, code", BLOCKS, ids=[f"README.md:{line}" for line, _ in BLOCKS])
def test_readme_block_runs(line: int, code: str, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    # padded so that a traceback names the README's own line numbers
    compiled = compile("\n" * (line - 1) + code, str(README), "exec")
    exec(compiled, {"__name__": "__readme__"})

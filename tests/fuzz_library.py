"""Flip random bits of a library file; every open must either raise LibraryError or load the original data.

Run as a script (``python tests/fuzz_library.py SRC TRIALS SEED``) so that a crash inside the HDF5
library cannot take the test runner down; prints one JSON line of outcome counts.
"""

from __future__ import annotations

import collections
import faulthandler
import json
import os
import random
import shutil
import sys
import tempfile

import numpy as np

import lodwlib
from lodwlib.storage import read_library


def main(src: str, trials: int, seed: int) -> None:
    faulthandler.dump_traceback_later(300, exit=True)  # a hang inside HDF5 fails the test instead of blocking it
    rng = random.Random(seed)
    ref = read_library(src).arrays()
    size = os.path.getsize(src)
    out: collections.Counter = collections.Counter()
    with tempfile.TemporaryDirectory() as tmp:
        dst = os.path.join(tmp, "fuzz.h5")
        for _ in range(trials):
            shutil.copy(src, dst)
            with open(dst, "r+b") as fh:
                for _ in range(rng.randint(1, 4)):
                    off = rng.randrange(size)
                    fh.seek(off)
                    b = fh.read(1)
                    fh.seek(off)
                    fh.write(bytes([b[0] ^ (1 << rng.randrange(8))]))
            try:
                got = lodwlib.Library.open(dst).data.arrays()
            except lodwlib.LibraryError:
                out["LibraryError"] += 1
                continue
            except Exception as exc:  # noqa: BLE001 - what the test must never see
                out[f"{type(exc).__name__}: {exc}"] += 1
                continue
            same = sorted(got) == sorted(ref) and all(
                got[k].dtype == ref[k].dtype and np.array_equal(got[k], ref[k], equal_nan=True) for k in ref
            )
            out["opened, same data" if same else "opened, DIFFERENT data"] += 1
    print(json.dumps(dict(out)))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]))

"""Library files: round trip, and every kind of bad file gives a LibraryError naming it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

import lodwlib
from lodwlib import Library, LibraryError
from lodwlib.storage import (
    SCHEMA_VERSION,
    array_sha256,
    read_checkpoint,
    read_library,
    write_checkpoint,
    write_library,
)


def test_round_trip_and_schema(tiny_library, tmp_path) -> None:
    data = read_library(tiny_library)
    out = tmp_path / "copy.h5"
    write_library(out, data)
    back = read_library(out)
    for key, arr in data.arrays().items():
        np.testing.assert_array_equal(back.arrays()[key], arr)
    assert back.spec == data.spec
    with h5py.File(out, "r") as f:
        assert f.attrs["schema_version"] == SCHEMA_VERSION and f.attrs["format"] == "lodwlib-library"
        assert f["lodw"].fletcher32 and f["lodw"].compression == "gzip"
        assert f["lodw"].chunks == (1, 1, data.spec.scan.n_waypoints + 1, 9)
        assert f["grid/inclination"].attrs["units"] == "rad"
        assert f["config/limits"].attrs["max_jerk"].tolist() == list(data.spec.limits.max_jerk)
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p]  # no temp file left behind


def _copy(src: str, dst) -> str:
    shutil.copy(src, dst)
    return str(dst)


def _edit(path: str, fn) -> str:
    """Edit the HDF5 content, then re-seal it, so that the content checks (not the seal) must catch it."""
    from lodwlib.storage import seal_file

    with h5py.File(path, "r+") as f:
        fn(f)
    seal_file(path)
    return path


def _plain_hdf5(path) -> str:
    with h5py.File(path, "w") as f:
        f["x"] = np.zeros(3)
    return str(path)


def _set_nan(f: h5py.File) -> None:
    lodw = f["lodw"][()]
    lodw[0, 0, 1, 2] = np.nan
    del f["lodw"]
    f.create_dataset("lodw", data=lodw).attrs["sha256"] = array_sha256(lodw)  # consistent, so the NaN check must act


def _reseal(path: str) -> str:
    from lodwlib.storage import seal_file

    seal_file(path)
    return path


def _truncate(path: str) -> str:
    size = os.path.getsize(path)
    with open(path, "r+b") as fh:
        fh.truncate(size // 2)
    return path


def _flip_payload(path: str) -> str:
    """Flip bytes inside the lodw dataset's stored chunks (found through h5py's chunk index)."""
    with h5py.File(path, "r") as f:
        ds = f["lodw"]
        info = ds.id.get_chunk_info(0)
        offset, size = info.byte_offset, info.size
    with open(path, "r+b") as fh:
        fh.seek(offset + size // 2)
        b = fh.read(8)
        fh.seek(offset + size // 2)
        fh.write(bytes(x ^ 0xFF for x in b))
    return path


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda src, d: str(d / "missing.h5"), "no such file"),
        (lambda src, d: (d / "text.h5").write_text("not hdf5") and str(d / "text.h5"), "not a lodwlib library"),
        (lambda src, d: _truncate(_copy(src, d / "t.h5")), "truncated"),
        (lambda src, d: _plain_hdf5(d / "plain.h5"), "without a lodwlib seal"),
        (lambda src, d: _edit(_copy(src, d / "v.h5"), lambda f: f.attrs.__setitem__("schema_version", 99)),
         "schema_version 99"),
        (lambda src, d: _edit(_copy(src, d / "m.h5"), lambda f: f.__delitem__("cover")), "missing dataset 'cover'"),
        (lambda src, d: _edit(_copy(src, d / "n.h5"), _set_nan), "non-finite"),
        (lambda src, d: _edit(_copy(src, d / "s.h5"), lambda f: f.attrs.__setitem__("spec_json", "{")),
         "spec_json"),
        (lambda src, d: _flip_payload(_copy(src, d / "c.h5")), "checksum mismatch"),
        (lambda src, d: _reseal(_flip_payload(_copy(src, d / "c2.h5"))), "damaged"),
    ],
    ids=["missing", "not-hdf5", "truncated", "plain-hdf5", "schema", "missing-dataset", "nan", "bad-spec", "seal",
         "fletcher32"],
)
def test_bad_files_raise_library_error(tiny_library, tmp_path, make, match) -> None:
    path = make(tiny_library, tmp_path)
    with pytest.raises(LibraryError, match=match) as info:
        Library.open(path)
    assert os.path.basename(path) in str(info.value)
    r = subprocess.run([sys.executable, "-m", "lodw_cli", "info", path], capture_output=True, text=True, timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("lodw: error:"), r.stderr


def test_checkpoint_crc_detects_corruption(tmp_path) -> None:
    p = tmp_path / "c.npz"
    arrays = {"a": np.arange(50.0), "b": np.array("x")}
    write_checkpoint(p, arrays)
    back = read_checkpoint(p)
    np.testing.assert_array_equal(back["a"], arrays["a"])
    raw = bytearray(p.read_bytes())
    i = raw.index(np.arange(50.0).tobytes()[80:96])
    raw[i] ^= 0x01
    p.write_bytes(bytes(raw))
    with pytest.raises(LibraryError, match="unreadable"):
        read_checkpoint(p)
    p.write_bytes(b"")
    with pytest.raises(LibraryError):
        read_checkpoint(p)


def test_open_loads_everything(tiny_library, tmp_path) -> None:
    """After open, the file is not needed any more (h5py is never touched again)."""
    path = _copy(tiny_library, tmp_path / "gone.h5")
    lib = Library.open(path)
    os.unlink(path)
    seq = lib.query([0.0, 1.0, 1.2], [0.0, 3.0, 0.0], np.radians(70))
    assert np.all(np.isfinite(seq.states))
    assert lib.data.lodw.flags.writeable is False
    assert isinstance(lib.spec, lodwlib.LibrarySpec) and lib.segment_time == lib.spec.scan.segment_time


def test_random_bit_flips_never_pass_as_valid(tiny_library, full) -> None:
    """Every damaged copy either raises LibraryError or (damage in unused bytes) loads the original data."""
    trials = 400 if full else 120
    script = os.path.join(os.path.dirname(__file__), "fuzz_library.py")
    r = subprocess.run([sys.executable, script, tiny_library, str(trials), "5"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    import json

    counts = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(counts) <= {"LibraryError", "opened, same data"}, counts
    assert counts.get("LibraryError", 0) > 0 and sum(counts.values()) == trials

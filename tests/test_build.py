"""Library build: determinism across jobs and backends, refusals, failures, kill-and-resume."""

from __future__ import annotations

import glob
import os
import random
import signal
import subprocess
import sys
import time

import crashy
import pytest
from conftest import FULL, assert_same_datasets

import lodwlib
from lodwlib import BuildError, Library, LibrarySpec, build_library

TINY = LibrarySpec.preset("tiny")


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "lodw_cli", *args]


def test_jobs_1_and_2_bitwise_equal(tiny_library, tmp_path) -> None:
    out = tmp_path / "j2.h5"
    rep = build_library(TINY, out, jobs=2, progress=False)
    assert rep.computed == TINY.n_cells and rep.reused == 0 and rep.invalid == 0
    assert_same_datasets(tiny_library, str(out))
    assert not os.path.exists(str(out) + ".partial")


def test_dask_local_cluster_same_file(tiny_library, tmp_path) -> None:
    pytest.importorskip("dask.distributed")
    out = tmp_path / "dask.h5"
    rep = build_library(TINY, out, jobs=2, backend="dask", progress=False)
    assert rep.computed == TINY.n_cells
    assert_same_datasets(tiny_library, str(out))


def test_dask_worker_death_is_reported_and_resumable(tiny_library, tmp_path) -> None:
    """joblib's dask backend would wait forever for a task dask gave up on; lodwlib reports it."""
    pytest.importorskip("dask.distributed")
    out = tmp_path / "dask-die.h5"
    with pytest.raises(BuildError, match="workers died.*--resume"):
        build_library(TINY, out, jobs=2, backend="dask", cell_function=crashy.die_on_cell, progress=False)
    rep = build_library(TINY, out, resume=True, progress=False)
    assert rep.reused >= 1 and rep.corrupt == 0
    assert_same_datasets(tiny_library, str(out))


def test_bad_scheduler_leaves_nothing_behind(tmp_path) -> None:
    pytest.importorskip("dask.distributed")
    out = tmp_path / "sched.h5"
    with pytest.raises(lodwlib.LodwError, match="dask scheduler"):
        build_library(TINY, out, backend="dask", scheduler="nonsense", progress=False)
    assert not os.path.exists(str(out) + ".partial") and not out.exists()


def test_refuses_to_overwrite_and_resume_of_complete(tiny_library, tmp_path) -> None:
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    with pytest.raises(BuildError, match="exists; pass --resume .* or --force"):
        build_library(TINY, out, progress=False)
    assert out.read_bytes() == b"precious"
    os.makedirs(str(out) + ".partial")
    out.unlink()
    with pytest.raises(BuildError, match="partial build"):
        build_library(TINY, out, progress=False)
    os.rmdir(str(out) + ".partial")
    # resume of a finished build of the same spec does nothing; of another spec refuses
    import shutil

    shutil.copy(tiny_library, out)
    rep = build_library(TINY, out, resume=True, progress=False)
    assert rep.computed == 0 and rep.reused == TINY.n_cells
    other = LibrarySpec(height=(1.0,), inclination=(1.2,))
    with pytest.raises(BuildError, match="another spec"):
        build_library(other, out, resume=True, progress=False)


def test_partial_of_other_spec_refused(tmp_path) -> None:
    out = tmp_path / "y.h5"
    with pytest.raises(BuildError, match="failed"):
        build_library(TINY, out, cell_function=crashy.raise_on_cell, progress=False)
    other = LibrarySpec(height=(1.0, 1.4), inclination=TINY.inclination, scan=TINY.scan.replace(n_waypoints=3))
    with pytest.raises(BuildError, match="another spec"):
        build_library(other, out, resume=True, progress=False)


def test_failing_cell_keeps_finished_cells_and_corrupt_checkpoint_recomputed(tiny_library, tmp_path) -> None:
    out = tmp_path / "fail.h5"
    with pytest.raises(BuildError, match=r"cell \[1, 1\] .*failed: RuntimeError: boom .*5 finished .*--resume"):
        build_library(TINY, out, cell_function=crashy.raise_on_cell, progress=False)
    assert not out.exists()
    ckpts = sorted(glob.glob(str(out) + ".partial/cell-*.npz"))
    assert len(ckpts) == TINY.n_cells - 1  # the other cells were still computed and kept
    assert not os.path.exists(str(out) + ".partial/cell-1-1.npz")
    with open(ckpts[0], "r+b") as fh:  # corrupt one: flip bytes in the middle
        fh.seek(os.path.getsize(ckpts[0]) // 2)
        fh.write(b"\x00\xff\x00\xff")
    with open(ckpts[1], "r+b") as fh:  # truncate another
        fh.truncate(100)
    rep = build_library(TINY, out, resume=True, progress=False)
    assert rep.corrupt == 2 and rep.reused == TINY.n_cells - 3 and rep.computed == 3
    assert_same_datasets(tiny_library, str(out))


def test_worker_death_is_reported_and_resumable(tiny_library, tmp_path) -> None:
    out = tmp_path / "die.h5"
    with pytest.raises(BuildError, match="worker process died.*--resume"):
        build_library(TINY, out, jobs=2, cell_function=crashy.die_on_cell, progress=False)
    assert not out.exists()
    rep = build_library(TINY, out, jobs=2, resume=True, progress=False)
    assert rep.computed + rep.reused == TINY.n_cells and rep.corrupt == 0
    assert_same_datasets(tiny_library, str(out))


def _count_checkpoints(out: str) -> int:
    return len(glob.glob(out + ".partial/cell-*.npz"))


def test_sigkill_at_random_points_then_resume(tiny_library, tmp_path) -> None:
    """Kill a CLI build with SIGKILL at random moments; --resume keeps every finished cell."""
    rng = random.Random(20261214)
    kills = 12 if FULL else 3
    lost = 0
    stages = []
    for trial in range(kills):
        out = str(tmp_path / f"k{trial}.h5")
        jobs = "2" if trial % 3 == 2 else "1"
        proc = subprocess.Popen(_cli("build", "--preset", "tiny", "--out", out, "--jobs", jobs),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # kill a random delay after a random number of checkpoints have appeared (trial 0: right after the
        # last one, i.e. during assembly or the final write)
        wait_for = TINY.n_cells if trial == 0 else rng.randint(1, TINY.n_cells - 1)
        delay = 0.0 if trial == 0 else rng.uniform(0.0, 0.8)
        while _count_checkpoints(out) < wait_for and proc.poll() is None:
            time.sleep(0.002)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        present = _count_checkpoints(out)
        stages.append("published" if os.path.exists(out) and not os.path.exists(out + ".partial") else present)
        if os.path.exists(out):
            Library.open(out)  # whatever was published is complete
        rep = build_library(TINY, out, resume=True, progress=False)
        if not (os.path.exists(out) and rep.computed == 0 and rep.reused == TINY.n_cells):
            assert rep.corrupt == 0
            lost += present - rep.reused
        assert_same_datasets(tiny_library, out)
        assert not glob.glob(os.path.join(str(tmp_path), f".k{trial}.h5.tmp-*"))
    print(f"\nSIGKILL trials: {kills}, checkpoints present at the kills: {stages}, finished cells lost: {lost}")
    assert lost == 0


def test_reader_never_sees_a_partial_file(tiny_library, tmp_path) -> None:
    """While `build --force` replaces a library, every open of the path sees a complete file."""
    import shutil

    out = str(tmp_path / "live.h5")
    shutil.copy(tiny_library, out)
    proc = subprocess.Popen(_cli("build", "--preset", "tiny", "--out", out, "--force", "--jobs", "2"),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    opens = 0
    while proc.poll() is None:
        lib = Library.open(out)
        assert lib.data.status.shape == TINY.shape
        opens += 1
    assert proc.returncode == 0, proc.stderr.read()
    assert opens > 10
    assert_same_datasets(tiny_library, out)


def test_cli_build_one_line_errors(tmp_path) -> None:
    cases = [
        ["build", "--out", str(tmp_path / "a.h5")],
        ["build", "--preset", "tiny", "--config", "x.toml", "--out", str(tmp_path / "a.h5")],
        ["build", "--preset", "huge", "--out", str(tmp_path / "a.h5")],
        ["build", "--config", str(tmp_path / "none.toml"), "--out", str(tmp_path / "a.h5")],
        ["build", "--preset", "tiny", "--out", str(tmp_path / "nodir" / "a.h5")],
        ["build", "--preset", "tiny", "--out", str(tmp_path / "a.h5"), "--jobs", "0"],
        ["build", "--preset", "tiny", "--out", str(tmp_path / "a.h5"), "--scheduler", "tcp://x:1"],
        ["build", "--preset", "tiny", "--out", str(tmp_path / "a.h5"), "--resume", "--force"],
    ]
    for args in cases:
        r = subprocess.run(_cli(*args), capture_output=True, text=True, timeout=120)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("lodw: error:"), (args, r.stderr)


def test_api_type_errors(tmp_path) -> None:
    with pytest.raises(lodwlib.InvalidInputError, match="LibrarySpec"):
        build_library({"height": [1.0]}, tmp_path / "a.h5")
    with pytest.raises(lodwlib.InvalidInputError, match="backend"):
        build_library(TINY, tmp_path / "a.h5", backend="threads")


def test_second_build_on_same_output_is_refused(tiny_library, tmp_path) -> None:
    """--force while a build runs must not delete its checkpoints: the lock beside the output refuses it."""
    out = str(tmp_path / "race.h5")
    proc = subprocess.Popen(_cli("build", "--preset", "tiny", "--out", out), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    while _count_checkpoints(out) < 1 and proc.poll() is None:
        time.sleep(0.005)
    with pytest.raises(BuildError, match="another process is writing"):
        build_library(TINY, out, force=True, progress=False)
    assert proc.wait(timeout=300) == 0, proc.stderr.read()
    assert_same_datasets(tiny_library, out)
    assert not os.path.exists(out + ".lock") and not os.path.exists(out + ".partial")

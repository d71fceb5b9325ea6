"""The parallel map's dask path (lodwlib._parallel): same results as loky, worker tuning, no silent waits, no port 8787.

Clusters are a ``LocalCluster`` (what ``--backend dask`` without a scheduler starts) or a ``dask
scheduler`` and ``dask worker`` started as subprocesses on the loopback (what a user runs).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import pickle
import queue
import socket
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("dask.distributed")

import dask_cluster  # noqa: E402
from script_module import load_script  # noqa: E402

from lodwlib import InvalidInputError, _parallel  # noqa: E402
from lodwlib.sim import Scenario, run_trials  # noqa: E402
from lodwlib.sim.study import StudyConfig, run_study  # noqa: E402
from lodwlib.sim.study.runner import rotorpy_available  # noqa: E402

#: Allocations of 1 MiB in :func:`dask_cluster.worker_state`, and the page faults that separate a tuned worker
#: (heap reused: about one array's 256 pages in all) from an untuned one (about 256 per allocation).
ALLOCATIONS = 50
TUNED_MAX_FAULTS = 10 * ALLOCATIONS
UNTUNED_MIN_FAULTS = 100 * ALLOCATIONS
DASHBOARD_PORT = 8787


def _port_free(port: int) -> bool:
    """Whether nothing listens on ``port`` (any address): binding it succeeds."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("0.0.0.0", port))
        except OSError:
            return False
    return True


def test_local_cluster_runs_on_workers_leaves_8787_free_and_restores_environ() -> None:
    if not _port_free(DASHBOARD_PORT):
        pytest.skip(f"port {DASHBOARD_PORT} is in use by something else")
    env_before = {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "MALLOC_TRIM_THRESHOLD_", "PYTHONHASHSEED")}
    it = _parallel.parallel_map(dask_cluster.worker_state, [(ALLOCATIONS,)] * 2, jobs=1, backend="dask")
    first = next(it)
    free_while_running = _port_free(DASHBOARD_PORT)
    rows = [first, *it]
    assert free_while_running, "the LocalCluster bound the dashboard port"
    # one worker thread: still on the worker, not in this process (joblib's dask backend ran it here)
    assert all(r["pid"] != os.getpid() for r in rows)
    for r in rows:
        assert r["profiler"] == [] and r["trim_env"] is None and r["minflt"] < TUNED_MAX_FAULTS, r
    assert {k: os.environ.get(k) for k in env_before} == env_before


def test_user_started_worker_is_tuned_by_the_plugin(tmp_path) -> None:
    """A `dask worker` with dask's defaults: slow malloc and the profiler on, until lodwlib's client tunes it."""
    from distributed import Client

    with dask_cluster.SubprocessCluster(str(tmp_path)) as cl:
        cl.start_worker(nanny=True)
        with Client(cl.address, set_as_default=False) as c:
            plain = c.submit(dask_cluster.worker_state, ALLOCATIONS, pure=False).result()
        assert plain["trim_env"] == "65536" and plain["profiler"] == ["profile", "profile-cycle"]
        assert plain["minflt"] > UNTUNED_MIN_FAULTS, plain
        (tuned,) = _parallel.parallel_map(dask_cluster.worker_state, [(ALLOCATIONS,)], backend="dask",
                                          scheduler=cl.address)
        assert tuned["pid"] == plain["pid"] and tuned["profiler"] == []
        assert tuned["minflt"] < TUNED_MAX_FAULTS, tuned


def test_no_workers_is_reported_and_the_map_keeps_waiting(tmp_path, caplog) -> None:
    """The only worker is killed mid-map: a warning after ``no_workers_warn`` s; the map finishes on a new worker."""
    caplog.set_level(logging.WARNING, logger="lodwlib.parallel")
    n = 4
    with dask_cluster.SubprocessCluster(str(tmp_path)) as cl:
        worker = cl.start_worker(nanny=False)
        results: queue.Queue[int] = queue.Queue()
        errors: list[BaseException] = []

        def consume() -> None:  # the whole map in one thread, as a build or a study runs it
            try:
                for r in _parallel.parallel_map(dask_cluster.slow_identity, [(i, 0.5) for i in range(n)],
                                                backend="dask", scheduler=cl.address, no_workers_warn=1.0):
                    results.put(r)
            except BaseException as exc:  # noqa: BLE001 - checked below
                errors.append(exc)

        th = threading.Thread(target=consume, daemon=True)
        th.start()
        got = [results.get(timeout=120)]
        cl.kill(worker)
        deadline = time.monotonic() + 60.0
        while "no dask workers connected" not in caplog.text and time.monotonic() < deadline and th.is_alive():
            time.sleep(0.1)
        assert "no dask workers connected" in caplog.text and "waiting" in caplog.text
        assert th.is_alive() and not errors, errors  # still waiting, not failed
        cl.start_worker(nanny=False)
        th.join(timeout=120)
        assert not th.is_alive() and not errors, errors
    rest = [results.get_nowait() for _ in range(results.qsize())]
    assert sorted(got + rest) == list(range(n))
    assert "connected again" in caplog.text
    assert sum("no dask workers connected" in r.getMessage() for r in caplog.records) == 1


def test_run_trials_dask_bitwise_equals_loky() -> None:
    sc = Scenario(inclination_deg=60.0, speed=2.0)
    loky = run_trials("ow+tr", sc, trials=4, seed=7, jobs=2)
    dask = run_trials("ow+tr", sc, trials=4, seed=7, jobs=2, backend="dask")
    assert [r.seed for r in dask] == [0, 1, 2, 3]
    assert [pickle.dumps(r) for r in dask] == [pickle.dumps(r) for r in loky]


def test_study_on_one_local_cluster_equals_loky() -> None:
    # every part's size is given: the dataclass defaults are the full study's (an hour on 2 cores)
    sizes = dict(label="tiny", trials=2, jobs=2, methods=("te+at", "ow+tr"), map_trials=0, heading_trials=0,
                 rotorpy_trials=0, sensitivity_trials=0, diag_trials=0, plant_diag_trials=0, rotorpy_diag_trials=0,
                 ablations=False, px4_trials=1, px4_methods=("ow+tr",), px4_hold_methods=(), px4_ruckig_methods=(),
                 px4_open_methods=(),
                 px4_wind_trials=0, px4_fast_trials=0, envelope_trials=0)
    a = run_study(StudyConfig(**sizes))
    b = run_study(StudyConfig(**sizes, backend="dask"))
    assert b["config"]["backend"] == "dask" and b["config"]["scheduler"] is None
    assert a["sagittal_outcomes"] == b["sagittal_outcomes"] and a["sagittal"] == b["sagittal"]
    if rotorpy_available():
        assert list(a["px4"]["blocks"]) == ["headline"] and "envelope" not in a["px4"]
        assert a["px4"]["blocks"]["headline"]["outcomes"] == b["px4"]["blocks"]["headline"]["outcomes"]
        assert a["px4"]["blocks"]["headline"]["summaries"] == b["px4"]["blocks"]["headline"]["summaries"]


def test_bad_parallel_options() -> None:
    with pytest.raises(InvalidInputError, match="backend"):
        run_trials("ow", trials=1, backend="threads")
    with pytest.raises(InvalidInputError, match="needs backend 'dask'"):
        run_trials("ow", trials=1, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(InvalidInputError, match="needs backend 'dask'"):
        StudyConfig(scheduler="tcp://127.0.0.1:1")
    with pytest.raises(InvalidInputError, match="backend"):
        StudyConfig(backend="mpi")
    with pytest.raises(InvalidInputError, match="no_workers_warn"):
        list(_parallel.parallel_map(abs, [(-1,)], backend="dask", no_workers_warn=0.0))


def test_cli_sim_backend_options() -> None:
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "lodw_cli", "sim", "--trials", "1", "--json", *args],
                              capture_output=True, text=True, timeout=600)

    r = run("--scheduler", "tcp://127.0.0.1:1")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "needs backend 'dask'" in lines[0], r.stderr
    r = run("--backend", "dask", "--scheduler", "tcp://127.0.0.1:1")
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "cannot connect to the dask scheduler" in lines[0], r.stderr


def test_reproduce_script_backend_options() -> None:
    mod = load_script("reproduce_paper")
    cfg = mod.config_from_args(mod.parse_args(["--smoke", "--backend", "dask", "--scheduler", "tcp://10.0.0.5:8786"]))
    assert (cfg.backend, cfg.scheduler, cfg.trials) == ("dask", "tcp://10.0.0.5:8786", 3)
    assert mod.config_from_args(mod.parse_args(["--quick"])).backend == "loky"
    with pytest.raises(SystemExit, match="needs backend 'dask'"):
        mod.config_from_args(mod.parse_args(["--scheduler", "tcp://10.0.0.5:8786"]))


def test_cli_sim_says_when_no_worker_is_connected_and_finishes_when_one_joins(tmp_path) -> None:
    """`lodw sim --backend dask` against a scheduler without workers: one warning line, then the result."""
    with dask_cluster.SubprocessCluster(str(tmp_path)) as cl:
        proc = subprocess.Popen([sys.executable, "-m", "lodw_cli", "sim", "--trials", "2", "--method", "te", "--json",
                                 "--backend", "dask", "--scheduler", cl.address],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue[str] = queue.Queue()
        assert proc.stderr is not None
        threading.Thread(target=lambda: [lines.put(ln) for ln in proc.stderr], daemon=True).start()
        try:
            deadline = time.monotonic() + _parallel.NO_WORKERS_WARN_SECONDS + 120.0
            seen: list[str] = []
            while not any("no dask workers connected" in ln for ln in seen) and time.monotonic() < deadline:
                with contextlib.suppress(queue.Empty):
                    seen.append(lines.get(timeout=1.0))
            warn = [ln for ln in seen if "no dask workers connected" in ln]
            assert len(warn) == 1 and warn[0].startswith("lodw: warning: ") and "waiting" in warn[0], seen
            assert proc.poll() is None  # still waiting
            cl.start_worker(nanny=False)
            proc.wait(timeout=300)  # stderr is drained by the thread; the JSON line fits the stdout pipe
            assert proc.stdout is not None
            out = proc.stdout.read()
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0
        assert json.loads(out)["trials"] == 2

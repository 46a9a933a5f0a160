"""Schedulers of rins_cal.parallel: the same numbers on every one (real linear engine), a
thread pool that runs tasks at the same time, and an existing multi-process Dask cluster
reached by its address (the `--scheduler tcp://...` path of a multi-node deployment)."""
import threading
import time

import numpy as np
import pytest

from rins_cal import units
from rins_cal.budget import run_budget
from rins_cal.parallel import TaskRunner
from rins_cal.scenario import load_scenario

KW = dict(sources=["gyro_random_walk", "thermal_gradient", "all"], runs=8, runs_per_task=3)


@pytest.fixture(scope="module")
def short():
    return load_scenario("jo2023").with_(duration=6 * units.HOUR)


@pytest.fixture(scope="module")
def ref(short):
    return run_budget(short, **KW)


def _same(ref, b, label):
    for r0, r1 in zip(ref.rows, b.rows):
        assert np.array_equal(r0.run_trms, r1.run_trms), (label, r0.name)
        assert r0.trms_mc == r1.trms_mc and r0.trms_cov == r1.trms_cov, (label, r0.name)
        assert np.array_equal(r0.curves.std_n, r1.curves.std_n), (label, r0.name)


@pytest.mark.parametrize("sched,workers", [("sync", 1), ("local", 2), ("fork", 2), ("dask", 2)])
def test_bit_identical_across_schedulers(short, ref, sched, workers):
    with TaskRunner(sched, workers) as tr:
        _same(ref, run_budget(short, runner=tr, **KW), sched)


def test_local_cluster_of_processes_by_address(short, ref, tmp_path):
    """A LocalCluster of 2 worker processes, reached as an existing cluster by its tcp address."""
    distributed = pytest.importorskip("distributed")
    import dask
    # the cluster's scratch space in the test's folder (Dask's default, TMPDIR/dask-scratch-space, stays behind)
    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                     dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://")
        with TaskRunner(cluster.scheduler_address) as tr:
            assert tr.is_remote and "2 workers" in tr.description
            b = run_budget(short, runner=tr, **KW)
    _same(ref, b, "tcp")


def _sleepy(i):
    time.sleep(0.3)
    return i, threading.get_ident()


def test_thread_pool_runs_tasks_at_the_same_time():
    with TaskRunner("local", 2) as tr:
        t0 = time.perf_counter()
        out = dict(tr.run(_sleepy, [(i,) for i in range(4)]))
        wall = time.perf_counter() - t0
    assert sorted(out) == [0, 1, 2, 3] and all(out[i][0] == i for i in out)
    assert len({v[1] for v in out.values()}) == 2
    assert wall < 0.3 * 4 * 0.8          # serial would take 1.2 s


def test_nogil_kernel_runs_in_parallel():
    """The linear engine's recursions are compiled with nogil=True, so thread-pool tasks run
    them at the same time."""
    from rins_cal.linear import _kernels as K
    assert all(getattr(f, "targetoptions", {}).get("nogil") for f in
               (K.thermal_deltas, K.propagate, K.noise_paths, K.noise_covariance))


def _pid(i):
    import os
    time.sleep(0.01)
    return i, os.getpid()


def test_forked_workers_leave_the_first_tasks_here_and_share_the_rest():
    """--scheduler fork: the first `here` tasks (the budget's tasks that call the compiled
    kernels, whose first call sets numba up) run in this process, the others are shared
    with the forked worker; every task runs exactly once."""
    import os
    with TaskRunner("fork", 2) as tr:
        out = dict(tr.run(_pid, [(i,) for i in range(40)], here=6))
    assert sorted(out) == list(range(40)) and all(out[i][0] == i for i in out)
    assert all(out[i][1] == os.getpid() for i in range(6))
    assert any(out[i][1] != os.getpid() for i in range(6, 40))


def _pid_and(x):
    import os
    return os.getpid(), x * 2


def _refuse(x):
    from rins_cal.config import InputError
    raise InputError(f"no {x}", key="--x")


def test_forked_runs_in_a_child_and_reraises_its_error_here():
    """parallel.Forked: the value comes from a forked process; a failing call raises the
    same error here (the call is repeated in this process); fork=False runs here."""
    import os
    from rins_cal.config import InputError
    from rins_cal.parallel import Forked
    pid, v = Forked(_pid_and, 21).result()
    assert v == 42 and pid != os.getpid()
    assert Forked(_pid_and, 1, fork=False).result() == (os.getpid(), 2)
    f = Forked(_refuse, "way")
    with pytest.raises(InputError, match="no way"):
        f.result()


def test_fork_without_a_number_of_workers_uses_the_idle_cores(monkeypatch):
    """--scheduler fork without --workers: as many processes as idle cores (a busy machine
    gives a command's processes one share of the CPU together); an explicit number stands."""
    from rins_cal import parallel
    monkeypatch.setattr(parallel, "idle_cores", lambda: 0)
    assert TaskRunner("fork").workers == 1 and TaskRunner("fork").description == "in-process, sequential"
    assert TaskRunner("fork", 2).workers == 2
    monkeypatch.setattr(parallel, "idle_cores", lambda: 2)
    assert TaskRunner("fork").workers == 2
    monkeypatch.undo()
    assert 0 <= parallel.idle_cores() <= parallel.default_workers()


def test_idle_cores_read_over_the_start_up_window(monkeypatch):
    """After mark_start, the idle cores come from the cores' busy ticks over the window less
    this process's own: a quiet second core counts (also while this process's own threads
    keep both cores busy), a second core busy with another task does not, and a window
    shorter than IDLE_WINDOW falls back to the run queue of the instant."""
    from rins_cal import parallel
    monkeypatch.setattr(parallel, "default_workers", lambda: 2)
    clock = [100.0]
    monkeypatch.setattr("time.monotonic", lambda: clock[0])
    ticks = {0: (1000, 5000), 1: (2000, 5000)}
    own = [700]
    monkeypatch.setattr(parallel, "_cpu_times", lambda: dict(ticks))
    monkeypatch.setattr(parallel, "_own_ticks", lambda: own[0])
    parallel.mark_start()
    clock[0] += 0.4                              # 40 ticks a core later
    ticks, own[0] = {0: (1002, 5040), 1: (2039, 5040)}, 739   # this process on cpu 0, cpu 1 idle
    assert parallel.idle_cores() == 2
    ticks, own[0] = {0: (1002, 5040), 1: (2020, 5040)}, 758   # its BLAS threads on cpu 1 too
    assert parallel.idle_cores() == 2
    ticks, own[0] = {0: (1001, 5040), 1: (2008, 5040)}, 739   # cpu 1 busy with another task
    assert parallel.idle_cores() == 1
    ticks, own[0] = {0: (1020, 5040), 1: (2020, 5040)}, 720   # another task on a half of the cores
    assert parallel.idle_cores() == 1
    clock[0] = 100.05                            # too short a window: the instant's run queue
    monkeypatch.setattr("builtins.open", lambda *a, **k: (_ for _ in ()).throw(OSError("no /proc")))
    assert parallel.idle_cores() == 2
    monkeypatch.setattr(parallel, "_START", None)


def test_a_local_dask_cluster_leaves_no_scratch_space(tmp_path, monkeypatch):
    """A Dask local cluster's scratch space (Dask's default: TMPDIR/dask-scratch-space, left
    behind) is a folder of the run, removed on exit; Dask's own setting is restored."""
    import tempfile

    import dask
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    monkeypatch.setattr(tempfile, "tempdir", None)
    before = dask.config.get("temporary-directory", None)
    with TaskRunner("dask", 2) as tr:
        assert sorted(tr.run(pow, [(2, 3), (3, 2)])) == [(0, 8), (1, 9)]
    assert list(tmp_path.iterdir()) == [] and dask.config.get("temporary-directory", None) == before

"""Independent tasks: forked processes, a thread pool, Dask for clusters.

:class:`TaskRunner` runs a list of independent, pure tasks, yielding each result as it
finishes (so a caller can show progress and save finished work). Scheduling never changes
the numbers: a task's result depends only on its arguments (its random streams come from
:func:`rins_cal.sensors.run_rng` with the run index), and callers reduce the results in
task order, not in order of completion.

Schedulers (``scheduler=``):

* ``"local"`` (the default of :class:`TaskRunner`): a
  :class:`concurrent.futures.ThreadPoolExecutor` of ``workers`` threads in this process, no
  Dask (the numba kernels run with ``nogil=True``; nothing is pickled, the engine is built
  once and shared; ``distributed`` is not even imported). The tasks' many small numpy calls
  and error draws hold the GIL, so the threads overlap only partly.
* ``"fork"`` (the default of the ``budget`` and ``sweep`` commands): this process and
  ``workers - 1`` processes forked from it when the tasks start (Linux; elsewhere the
  thread pool); ``workers`` not given: the idle cores (:func:`idle_cores`, read over the
  command's start-up), so on a busy machine the tasks run in this process. A budget builds its engines and their sensitivities first
  (:attr:`TaskRunner.forks`), so every worker inherits them (built once in all) together
  with the imported modules; no GIL is shared. This process runs the front of the task
  list, the workers the back (see :meth:`TaskRunner._run_forked`): the budget puts first the
  tasks that call the compiled kernels and, when they are few, keeps them here, so numba's
  set-up (about 0.5 s at the first call) is paid once while the workers run the others.
  The workers find the tasks in the memory they inherit (only a batch's number is sent);
  results are pickled (about 0.3 MB a task), in batches. ``workers = 1`` runs the tasks in
  this process.
* ``"dask"``: a ``distributed.LocalCluster`` of ``workers`` single-threaded workers in this
  process (threads; the Dask machinery without the network, for comparison and debugging
  of Dask itself).
* ``"processes"``: a ``distributed.LocalCluster`` of worker processes (each worker builds
  its own engine once and keeps it for the following tasks).
* ``"sync"``: tasks run one after another in this thread (debugging, profiling).
* anything else is taken as the address of a running Dask scheduler (``tcp://host:8786``),
  whose workers must be able to import ``rins_cal`` (see ``docs/budget.md``, "Beyond one
  machine").

No Dask dashboard is started by a local cluster (``dashboard_address=None``), so nothing
asks for port 8787.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
from typing import Any, Callable, Iterator, Sequence

__all__ = ["TaskRunner", "Forked", "default_workers", "idle_cores", "mark_start", "LOCAL_SCHEDULERS"]


def default_workers() -> int:
    """Number of usable cores."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _cpu_times() -> dict[int, tuple[int, int]] | None:
    """Per CPU of this process's affinity, (idle, total) clock ticks since boot from
    ``/proc/stat`` (Linux); None where unknown."""
    try:
        usable = os.sched_getaffinity(0)
        with open("/proc/stat") as fh:
            lines = fh.read().splitlines()
    except (OSError, AttributeError):
        return None
    times = {}
    for line in lines:
        if line.startswith("cpu") and line[3:4].isdigit():
            name, *fields = line.split()
            cpu = int(name[3:])
            if cpu in usable and len(fields) >= 5:
                ticks = [int(x) for x in fields[:8]]
                times[cpu] = (ticks[3] + ticks[4], sum(ticks))        # idle + iowait, all
    return times or None


def _own_ticks() -> int | None:
    """This process's CPU time (all its threads, user + system) in the clock ticks of
    ``/proc/stat``; None where unknown."""
    try:
        with open("/proc/self/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])          # utime, stime (fields 14, 15)
    except (OSError, ValueError, IndexError):
        return None


#: (time.monotonic(), :func:`_cpu_times`, :func:`_own_ticks`) when this process's command
#: started (:func:`mark_start`)
_START: tuple | None = None

#: shortest window over which the cores' idle time is read (below it: the instant's run queue)
IDLE_WINDOW = 0.15


def mark_start() -> None:
    """Note the cores' idle time now (the CLI calls this first), so :func:`idle_cores` can
    read how busy other tasks kept them over the command's own start-up rather than at one
    instant."""
    global _START
    import time
    _START = (time.monotonic(), _cpu_times(), _own_ticks())


def _others_since_start() -> float | None:
    """Core-equivalents the usable cores spent on other tasks since :func:`mark_start`: their
    busy time less this process's own (its threads: BLAS uses both cores in a budget's set-up),
    or None (not marked, too short a window, no ``/proc``)."""
    import time
    if _START is None or _START[1] is None or _START[2] is None or time.monotonic() - _START[0] < IDLE_WINDOW:
        return None
    now, own = _cpu_times(), _own_ticks()
    if now is None or own is None:
        return None
    busy = span = 0.0
    for cpu, (i0, t0) in _START[1].items():
        if cpu in now and now[cpu][1] > t0:
            busy += (now[cpu][1] - t0) - (now[cpu][0] - i0)
            span = max(span, now[cpu][1] - t0)
    if span <= 0:
        return None
    return max(0.0, busy - (own - _START[2])) / span


def idle_cores() -> int:
    """Usable cores that no other task is running on, this process's own core included.
    After :func:`mark_start` (every CLI command) and at least :data:`IDLE_WINDOW` s later,
    from the cores' busy time over that window (``/proc/stat``) less this process's own
    (``/proc/self/stat``): a core counts as taken when other tasks kept it busy for more
    than 0.3 of the window. A short burst of another task (a process exiting, a kernel
    thread) then does not count as a busy core, as it did when read at one instant, and
    this process's own BLAS threads do not either. Otherwise, from the runnable tasks of
    ``/proc/loadavg`` at this instant, this one taken off; all usable cores where unknown."""
    cores = default_workers()
    others = _others_since_start()
    if others is not None:
        return max(1, min(cores, int(cores - others + 0.3)))
    try:
        with open("/proc/loadavg") as fh:
            running = int(fh.read().split()[3].split("/")[0])
    except (OSError, ValueError, IndexError):
        return cores
    return max(0, min(cores, cores - (running - 1)))


#: scheduler names that are not addresses
LOCAL_SCHEDULERS = ("local", "fork", "dask", "processes", "sync")


def _can_fork() -> bool:
    """Forked workers on Linux only (macOS's system libraries are not fork-safe)."""
    import multiprocessing
    return sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()


def _run_batch(fn: Callable, args_list: list) -> list:
    return [fn(*args) for args in args_list]


#: token -> (fn, args_list, batches) of a running :meth:`TaskRunner._run_forked`: set before
#: its workers are forked, so they find the tasks in the memory they inherit and only a
#: batch's number is sent to them (not its pickled arguments: scenarios, error tables)
_INHERITED: dict = {}


def _run_inherited(token: int, b: int) -> list:
    fn, args_list, batches = _INHERITED[token]
    return _run_batch(fn, [args_list[i] for i in batches[b]])


def _worker_init() -> None:
    """A forked worker leaves Ctrl-C to its parent, which cancels the tasks."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class Forked:
    """``fn(*args)`` in a process forked from this one (Linux), started at once; :meth:`result`
    waits for it and returns its value. The child inherits the arguments (nothing is sent
    to it) and sends back its pickled value through a pipe; if it fails, :meth:`result`
    calls ``fn(*args)`` here, which raises the same error (``fn`` must be a pure function of
    its arguments). No GIL is shared, so it costs a busy machine only the fork (a few ms)
    where a thread could wait for the GIL at every numpy call. Without fork, or with
    ``fork=False``, ``fn`` runs in :meth:`result`. Fork from a process without other
    threads: only the forking thread exists in the child."""

    def __init__(self, fn: Callable, *args, fork: bool = True):
        self._fn, self._args, self._pid = fn, args, None
        if not (fork and sys.platform.startswith("linux") and hasattr(os, "fork")):
            return
        import pickle
        r, w = os.pipe()
        pid = os.fork()
        if pid == 0:                                   # the child: compute, send, leave
            try:
                os.close(r)
                signal.signal(signal.SIGINT, signal.SIG_IGN)     # Ctrl-C is the parent's
                try:
                    payload = pickle.dumps((True, fn(*args)), protocol=pickle.HIGHEST_PROTOCOL)
                except BaseException:
                    payload = pickle.dumps((False, None))
                with os.fdopen(w, "wb") as fh:
                    fh.write(payload)
            finally:
                os._exit(0)                            # no atexit handlers, no inherited buffers
        os.close(w)
        self._pid, self._r = pid, r

    def result(self):
        if self._pid is None:
            return self._fn(*self._args)
        import pickle
        try:
            with os.fdopen(self._r, "rb") as fh:
                data = fh.read()
        finally:
            os.waitpid(self._pid, 0)
            self._pid = None
        ok, value = pickle.loads(data) if data else (False, None)
        return value if ok else self._fn(*self._args)

    def __del__(self):                                 # never collected: the child is not left behind
        if getattr(self, "_pid", None):
            try:
                os.kill(self._pid, signal.SIGKILL)
                os.waitpid(self._pid, 0)
                os.close(self._r)
            except OSError:
                pass


class TaskRunner:
    """Run independent tasks; use as a context manager.

    >>> with TaskRunner("sync") as tr:
    ...     sorted(tr.run(pow, [(2, 3), (3, 2)]))
    [(0, 8), (1, 9)]
    """

    def __init__(self, scheduler: str = "local", workers: int | None = None):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.scheduler = scheduler or "local"
        # forked workers, their number not given: only as many processes as there are idle
        # cores (a busy machine gives a command's processes together one share of the CPU:
        # Linux's per-session autogroups; a second process then only adds its cost)
        self.workers = workers or (max(1, idle_cores()) if self.scheduler == "fork" else default_workers())
        self.client = None
        self._cluster = None
        self._pool = None
        self._scratch = None
        self._fork = False

    @property
    def is_remote(self) -> bool:
        return self.scheduler not in LOCAL_SCHEDULERS

    @property
    def forks(self) -> bool:
        """Tasks run in processes forked when :meth:`run` starts: what the caller has built
        by then (engines, sensitivities) the workers inherit."""
        return self._fork

    @property
    def description(self) -> str:
        s = "s" if self.workers > 1 else ""
        if self.scheduler == "sync" or (self.scheduler == "fork" and self.workers == 1):
            return "in-process, sequential"
        if self.scheduler == "fork" and self._fork:
            return f"this process and {self.workers - 1} forked worker process{'es' if self.workers > 2 else ''}"
        if self.scheduler in ("local", "fork"):
            return f"thread pool, {self.workers} thread{s}"
        if self.scheduler == "dask":
            return f"Dask local cluster, {self.workers} thread worker{s}"
        if self.scheduler == "processes":
            return f"Dask local cluster, {self.workers} worker process{'es' if self.workers > 1 else ''}"
        n = self.n_remote_workers()
        return f"Dask scheduler {self.scheduler}" + (f", {n} worker{'s' if n != 1 else ''}" if n else "")

    def n_remote_workers(self) -> int:
        if self.client is None:
            return 0
        try:
            return len(self.client.scheduler_info().get("workers", {}))
        except Exception:  # pragma: no cover - a scheduler going away
            return 0

    def __enter__(self) -> "TaskRunner":
        if self.scheduler == "sync" or (self.scheduler == "fork" and self.workers == 1):
            return self
        if self.scheduler == "fork" and _can_fork():
            self._fork = True             # the pool is forked in run(), after the caller's set-up
            return self
        if self.scheduler in ("local", "fork"):
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="rins-cal")
            return self
        import logging

        from distributed import Client, LocalCluster

        log = logging.getLogger("distributed")
        log.setLevel(max(log.level, logging.ERROR))  # never louder than the caller set it (the CLI: CRITICAL)
        if self.scheduler in ("dask", "processes"):
            import tempfile
            from contextlib import ExitStack

            import dask
            # the scheduler's and the workers' scratch space in a folder of this run, removed
            # on exit with Dask's setting restored (Dask's own default,
            # TMPDIR/dask-scratch-space, stays behind after every run)
            self._scratch = ExitStack()
            folder = self._scratch.enter_context(tempfile.TemporaryDirectory(prefix="rins-cal-dask-"))
            self._scratch.enter_context(dask.config.set({"temporary-directory": folder}))
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1,
                                         processes=self.scheduler == "processes", dashboard_address=None)
            self.client = Client(self._cluster)
        else:
            try:
                self.client = Client(self.scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                from .config import InputError
                raise InputError(f"cannot reach the Dask scheduler {self.scheduler!r} ({exc})", key="--scheduler",
                                 fix="start one with `dask scheduler` and `dask worker ADDRESS`, or use "
                                     "--scheduler local") from None
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
        if self.client is not None:
            self.client.close()
        if self._cluster is not None:
            self._cluster.close()
        if self._scratch is not None:
            self._scratch.close()
            self._scratch = None
        self.client = self._cluster = self._pool = None

    def run(self, fn: Callable, args_list: Sequence[tuple], *, here: int = 0) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(*args_list[index]))`` as tasks finish. On an exception (or
        Ctrl-C in the caller) the remaining tasks are cancelled. ``here``: with forked
        workers, the first ``here`` tasks run in this process (see :meth:`_run_forked`);
        the other schedulers ignore it."""
        if self.scheduler == "sync" or (self.scheduler == "fork" and self.workers == 1):
            for i, args in enumerate(args_list):
                yield i, fn(*args)
            return
        if self._fork:
            yield from self._run_forked(fn, args_list, here)
            return
        if self._pool is not None:
            yield from self._run_batches(fn, args_list, self._pool)
            return
        if self.client is None:
            raise RuntimeError("TaskRunner.run outside of its `with` block")
        from distributed import wait

        def first(pending):
            try:
                return wait(pending, timeout=0.2, return_when="FIRST_COMPLETED")
            except TimeoutError:
                return set(), pending

        def cancel(left):
            if left:
                self.client.cancel(left)

        # pure=False: every task gets its own key (no hashing of the arguments, no merging)
        yield from _as_done([self.client.submit(fn, *args, pure=False) for args in args_list], first, cancel)

    def _run_forked(self, fn: Callable, args_list: Sequence[tuple], here: int = 0) -> Iterator[tuple[int, Any]]:
        """``workers - 1`` forked processes and this one share the tasks, in contiguous
        batches. The first ``here`` tasks are this process's; every other batch is queued
        for the forked workers, the last first. This process runs its own, then takes back,
        one at a time, the queued batch nearest the front that no worker has started (a
        cancelled future) until none is left: the front of the list runs here, the back in
        the workers, balanced whatever the tasks cost. ``here`` is for the tasks that need
        what is costly to set up and not set up when the workers are forked (the first call
        of the compiled kernels loads numba's machinery, about half a second): set up once,
        here, while the workers run the other tasks."""
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        size = max(1, len(args_list) // (10 * self.workers))
        here = min(max(0, int(here)), len(args_list))

        def cut(a, b):
            return [list(range(i, min(b, i + size))) for i in range(a, b, size)]

        batches = cut(0, here) + cut(here, len(args_list))
        n_here = max(1, len(cut(0, here)))        # this process runs at least the first batch
        pool = ProcessPoolExecutor(max_workers=min(self.workers - 1, max(1, len(batches) - n_here)),
                                   mp_context=multiprocessing.get_context("fork"), initializer=_worker_init)
        token = id(pool)
        _INHERITED[token] = (fn, args_list, batches)
        # the workers are forked at the first submit, after the caller's set-up (and _INHERITED)
        queued = [(pool.submit(_run_inherited, token, b), b) for b in range(len(batches) - 1, n_here - 1, -1)]
        mine = list(range(n_here - 1, -1, -1))    # popped from the end: front first
        try:
            with _DeferredInterrupt() as interrupt:
                while mine or queued:
                    if interrupt.hit:
                        raise KeyboardInterrupt
                    done = [(f, b) for f, b in queued if f.done()]
                    queued = [q for q in queued if q not in done]
                    for f, b in done:
                        yield from zip(batches[b], f.result())
                    if mine:
                        b = mine.pop()
                        yield from zip(batches[b], _run_batch(fn, [args_list[i] for i in batches[b]]))
                        if not mine and queued and queued[-1][0].cancel():   # not started by a worker
                            mine.append(queued.pop()[1])
                    elif queued and not done:
                        wait([f for f, _ in queued], timeout=0.2, return_when=FIRST_COMPLETED)
        finally:
            for f, _ in queued:
                f.cancel()
            pool.shutdown(wait=True, cancel_futures=True)
            _INHERITED.pop(token, None)

    def _run_batches(self, fn: Callable, args_list: Sequence[tuple], pool) -> Iterator[tuple[int, Any]]:
        """Tasks in contiguous batches of about a tenth of a worker's share: fewer hand-overs
        of a result to this thread (each a wake-up of the other process, or a wait for the
        GIL of up to its 5 ms switch interval), still a fine progress display."""
        size = max(1, len(args_list) // (10 * self.workers))
        batches = [list(range(a, min(len(args_list), a + size))) for a in range(0, len(args_list), size)]
        for b, results in self._run_pool(_run_batch, [(fn, [args_list[i] for i in idx]) for idx in batches], pool):
            for i, r in zip(batches[b], results):
                yield i, r

    def _run_pool(self, fn: Callable, args_list: Sequence[tuple], pool=None) -> Iterator[tuple[int, Any]]:
        from concurrent.futures import FIRST_COMPLETED, wait

        def cancel(left):
            for f in left:       # a running task finishes (a thread cannot be stopped), queued ones never start
                f.cancel()

        pool = pool or self._pool
        yield from _as_done([pool.submit(fn, *args) for args in args_list],
                            lambda pending: wait(pending, timeout=0.2, return_when=FIRST_COMPLETED), cancel)


def _as_done(futures: list, first: Callable, cancel: Callable) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, result)`` as futures finish (``first(pending) -> (done, pending)``
    waits at most 0.2 s), in index order within a batch; Ctrl-C is taken between waits;
    whatever is left is cancelled on the way out."""
    index = {f: i for i, f in enumerate(futures)}
    pending = set(futures)
    try:
        with _DeferredInterrupt() as interrupt:
            while pending:
                if interrupt.hit:
                    raise KeyboardInterrupt
                done, pending = first(pending)
                for fut in sorted(done, key=index.__getitem__):
                    yield index[fut], fut.result()
    finally:
        cancel([f for f in futures if not f.done()])


class _DeferredInterrupt:
    """Ctrl-C while tasks run only sets a flag, which :meth:`TaskRunner.run` turns into a
    KeyboardInterrupt at a safe point between waits; a KeyboardInterrupt raised inside
    Dask's own client machinery would leave it half torn down (tracebacks at shutdown).
    A second Ctrl-C interrupts at once."""

    def __enter__(self):
        self.hit = False
        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.hit:
            raise KeyboardInterrupt
        self.hit = True

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return None

"""Strong scaling of the Monte Carlo budget: 1 and 2 workers measured, a model for N.

    PYTHONPATH=. python benchmarks/bench_scaling.py [--runs 200] [--figure docs/figures/budget-scaling.png]
    PYTHONPATH=. python benchmarks/bench_scaling.py --runs 10000 --runs-per-task 100 --only-default
    PYTHONPATH=. python benchmarks/bench_scaling.py --per-row 200 --runs-per-task 100

The default budget's eleven rows with ``--runs`` Monte Carlo runs each, in this process on
a warm engine (built once, and its kernels loaded, before the clock starts), on:

* the default scheduler, this process and worker processes forked from it (``--scheduler
  fork``): 1 worker (this process alone) and 2 (this process and one forked worker);
* the thread pool (``--scheduler local``) with 1 and 2 threads;
* a Dask cluster of worker processes (``distributed.LocalCluster(processes=True)``) with 1
  and 2 workers, reached by its ``tcp://`` address exactly as a multi-node cluster is
  (``--scheduler tcp://...``); each worker builds its engine once, in its first task.

Model (Amdahl): T(N) = T_serial + T_parallel / N, for the forked workers (the default) from
the CPU seconds of this process and of the forked worker in the 2-worker run (the other jobs
of a shared machine disturb CPU times far less than wall times; see the comment in main),
for the thread pool from its two wall points (printed only: the GIL, not the cores, bounds
it). On a cluster of N worker processes add the per-worker engine build (once per worker,
in parallel: a constant) and Dask's per-task cost c_task * tasks / N. Printed, and drawn
with the measured points (speed-up T(1) / T(N) up to 64 workers). The load average is
printed beside the times.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu():
    import resource
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime, c.ru_utime + c.ru_stime


CPU: dict = {}


def timed(sc, scheduler, workers, runs, rpt, cluster=None, sources=None):
    """Wall time of the budget; the CPU seconds of this process and of the forked workers
    (reaped when the runner closes) go into CPU[(scheduler, workers)]."""
    from rins_cal.budget import run_budget
    from rins_cal.parallel import TaskRunner

    c0 = _cpu()
    with TaskRunner(cluster.scheduler_address if cluster else scheduler, workers) as tr:
        t0 = time.perf_counter()   # the clock includes the fork (or the cluster's first tasks)
        b = run_budget(sc, runs=runs, runner=tr, runs_per_task=rpt, sources=sources)
        wall = time.perf_counter() - t0
    c1 = _cpu()
    CPU[(scheduler, workers)] = (c1[0] - c0[0], c1[1] - c0[1])
    return wall, b


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=200)
    p.add_argument("--runs-per-task", type=int, default=10)
    p.add_argument("--figure", help="write the scaling figure (PNG)")
    p.add_argument("--only-default", action="store_true", help="only the default scheduler with 2 threads")
    p.add_argument("--source", nargs="+", help="only these rows (default: all eleven)")
    p.add_argument("--per-row", type=int, metavar="RUNS",
                   help="only the cost of one Monte Carlo run of each row type, measured on RUNS runs a row "
                        "(one after another, warm engine), and the 10 000-run time it implies")
    args = p.parse_args()
    import logging

    from rins_cal.budget import engine_for
    from rins_cal.scenario import load_scenario

    logging.getLogger("distributed").setLevel(logging.ERROR)
    sc = load_scenario("jo2023")
    from rins_cal.budget import run_budget
    run_budget(sc, runs=2)          # the engine, its sensitivity and the kernels, as a budget builds them
    engine_for(sc)
    rpt = args.runs_per_task
    rows = len(args.source) if args.source else 11
    n_tasks = rows * (-(-args.runs // rpt) + 1)
    if args.per_row:
        return per_row(sc, args.per_row, rpt)
    if args.only_default:
        import os
        l0 = os.getloadavg()[0]
        t, b = timed(sc, "fork", 2, args.runs, rpt, sources=args.source)
        print(f"budget, {rows} rows x {args.runs} runs (100 h), {args.runs_per_task} runs a task, this process and "
              f"one forked worker (the default scheduler), warm engine: {t:.1f} s ({rows * args.runs / t:.0f} "
              f"row-runs/s); load average {l0:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")
        for r in b.rows:
            print(f"  {r.name:20s} MC {r.trms_mc / 1852:.4f} +- {r.trms_mc_stderr / 1852:.4f} NM, "
                  f"covariance {r.trms_cov / 1852:.4f} NM")
        return 0
    import logging

    from distributed import LocalCluster

    import os
    l0 = os.getloadavg()[0]
    res = {}
    for w in (1, 2):
        res[("forked", w)] = timed(sc, "fork", w, args.runs, rpt)[0]
    for w in (1, 2):
        res[("threads", w)] = timed(sc, "local", w, args.runs, rpt)[0]
    for w in (1, 2):
        # silence_logs: a worker's last heartbeat to a scheduler that is closing logs an ERROR with
        # two tracebacks at shutdown (after the timing); a task's own failure still raises here
        with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None,
                          silence_logs=logging.CRITICAL) as cl:
            res[("dask-processes", w)] = timed(sc, None, w, args.runs, rpt, cluster=cl)[0]

    def amdahl(kind):
        t1, t2 = res[(kind, 1)], res[(kind, 2)]
        t_par = 2.0 * (t1 - t2)
        return t1 - t_par, t_par

    h_ser, h_par = amdahl("threads")
    # forked workers: a model from CPU times, which the other jobs on a shared machine
    # disturb far less than wall times. One worker: all the work W in this process. Two: the
    # forked worker does P/2 (its share of the tasks with their pickling), this process
    # S + P/2 (S: what only it does: forking, unpickling the results, reducing them), so
    # P = 2 C(worker), S = C(this) - C(worker), and on N free cores T(N) = S + P / N
    # (T(2) = C(this) exactly; T(1) of the model, S + P, includes the pickling a single
    # process does not do, so the speed-up W / T(N) is not flattered).
    w_cpu = sum(CPU[("fork", 1)])
    c_here, c_worker = CPU[("fork", 2)]
    t_ser = max(0.0, c_here - c_worker)
    t_par = 2.0 * c_worker
    c_task = (res[("dask-processes", 2)] - res[("forked", 2)]) * 2.0 / n_tasks
    l1 = os.getloadavg()[0]
    print(f"budget, 11 rows x {args.runs} runs, {n_tasks} tasks, warm engine in this process "
          f"(load average {l0:.2f} at the start, {l1:.2f} at the end, 2 cores)")
    for (kind, w), t in res.items():
        print(f"  {kind:15s} {w} worker{'s' if w > 1 else ' '}: {t:6.2f} s wall")
    print(f"  forked, CPU: 1 worker {w_cpu:.2f} s; 2 workers: this process {c_here:.2f} s, the forked worker "
          f"{c_worker:.2f} s")
    print(f"  model (forked workers, the default, from the CPU times) T(N) = {t_ser:.2f} s + {t_par:.2f} s / N; "
          f"parallel fraction {t_par / (t_ser + t_par):.3f}")
    print(f"  model (thread points) T(N) = {h_ser:.2f} s + {h_par:.2f} s / N; parallel fraction "
          f"{h_par / (h_ser + h_par):.3f}")
    print(f"  Dask process cluster minus forked workers, per task at 2 workers: {c_task * 1e3:.1f} ms")
    model = lambda n: t_ser + t_par / n  # noqa: E731
    for n in (2, 4, 8, 16, 64):
        print(f"  forked workers predicted on {n:2d} free cores: {model(n):6.2f} s, speed-up {w_cpu / model(n):4.1f}")
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        from matplotlib.figure import Figure
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        import numpy as np

        fig = Figure(figsize=(6.4, 4.4))
        FigureCanvasAgg(fig)
        ax = fig.add_subplot(1, 1, 1)
        n = np.arange(1, 65)
        ax.plot(n, n, ":", color="0.5", label="ideal")
        ax.plot(n, [w_cpu / model(k) for k in n], "-", color="tab:red",
                label=f"model, forked workers on free cores (CPU times): {t_ser:.2f} s + {t_par:.2f} s / N")
        f1 = res[("forked", 1)]
        # the three schedulers' points side by side (x 0.95, 1, 1.05) and open, so none hides another
        ax.plot([0.95, 1.9], [f1 / f1, f1 / res[("forked", 2)]], "^", color="tab:red", ms=8,
                label="forked workers (default), measured wall")
        h1 = res[("threads", 1)]
        ax.plot([1, 2], [h1 / h1, h1 / res[("threads", 2)]], "o", color="tab:orange", ms=8, mfc="none", mew=1.8,
                label="thread pool, measured wall")
        d1 = res[("dask-processes", 1)]
        ax.plot([1.05, 2.1], [d1 / d1, d1 / res[("dask-processes", 2)]], "s", color="tab:green", ms=8, mfc="none",
                mew=1.8,
                label="Dask process cluster (tcp), measured wall")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log", base=2)
        ax.set_xlabel("workers N")
        ax.set_ylabel("speed-up T(1) / T(N)")
        ax.set_title(f"Budget strong scaling: 11 rows x {args.runs} runs, {n_tasks} tasks\n"
                     f"measured at load average {l0:.1f}-{l1:.1f} on 2 cores", fontsize=10)
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8, loc="upper left")
        fig.tight_layout()
        fig.savefig(args.figure, dpi=110, metadata={"Software": None})
        print(f"wrote {args.figure}")
    return 0


def per_row(sc, runs: int, rpt: int) -> int:
    """Seconds per Monte Carlo run of each default row (wall and CPU, one task after
    another on a warm engine) and the covariance task, and what a 10 000-run row costs."""
    import os

    from rins_cal.budget import budget_cases, evaluate

    print(f"cost of one 100 h Monte Carlo run per row type: {runs} runs a row, {rpt} a task, one task after "
          f"another, warm engine (load average {os.getloadavg()[0]:.1f} at the start)")
    print("| row | a run (wall) | a run (CPU) | 10 000 runs on one worker: N x wall | N x CPU |")
    print("|---|---|---|---|---|")
    total = total_cpu = 0.0
    for case in budget_cases(sc):
        w0, c0 = time.perf_counter(), time.process_time()
        evaluate([case], runs=runs, seed=sc.seed, runs_per_task=rpt)
        w, c = (time.perf_counter() - w0) / runs, (time.process_time() - c0) / runs
        total += 1e4 * w
        total_cpu += 1e4 * c
        print(f"| {case.name} | {w * 1e3:.2f} ms | {c * 1e3:.2f} ms | {1e4 * w:.0f} s | {1e4 * c:.0f} s |")
    print(f"| the eleven rows | | | {total:.0f} s ({total / 60:.1f} min) | {total_cpu:.0f} s "
          f"({total_cpu / 60:.1f} min) |")
    print("on N workers about that / N (each worker builds its engine once, about 1 s, plus a few ms of "
          "Dask per task); the covariance, one task a row, is exact and does not grow with the runs")
    return 0


def _in_scratch() -> int:
    """:func:`main` with Dask's scratch space (dask-scratch-space, which its clusters leave in
    the temporary folder) in a folder of this run's, removed at the end."""
    import tempfile

    import dask

    with tempfile.TemporaryDirectory(prefix="bench_scaling_") as scratch, \
            dask.config.set({"temporary-directory": scratch}):
        return main()


if __name__ == "__main__":
    sys.exit(_in_scratch())

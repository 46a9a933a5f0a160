"""Strong scaling of the Monte Carlo budget: 1 and 2 workers measured, a model for N.

    PYTHONPATH=. python benchmarks/bench_scaling.py [--runs 200] [--figure docs/figures/budget-scaling.png]
    PYTHONPATH=. python benchmarks/bench_scaling.py --runs 10000 --runs-per-task 100 --only-default
    PYTHONPATH=. python benchmarks/bench_scaling.py --per-row 200 --runs-per-task 100

The default budget's eleven rows with ``--runs`` Monte Carlo runs each, in this process on
a warm engine (the engine is built once before the clock starts), on:

* the default thread pool (``--scheduler local``) with 1 and 2 threads;
* worker processes forked after the engine is built (``--scheduler fork``), 1 and 2;
* a Dask cluster of worker processes (``distributed.LocalCluster(processes=True)``) with 1
  and 2 workers, reached by its ``tcp://`` address exactly as a multi-node cluster is
  (``--scheduler tcp://...``); each worker builds its engine once, in its first task.

Model (Amdahl): T(N) = T_serial + T_parallel / N, from the two thread-pool points; on a
cluster of N worker processes add the per-worker engine build (once per worker, in
parallel: a constant) and Dask's per-task cost c_task * tasks / N, with c_task of a few ms
(measured as the difference between the Dask process cluster and the thread pool when the
machine is quiet). Printed, and drawn with the measured points (speed-up T(1) / T(N) up
to 64 workers).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def timed(sc, scheduler, workers, runs, rpt, cluster=None, sources=None):
    from rins_cal.budget import run_budget
    from rins_cal.parallel import TaskRunner

    with TaskRunner(cluster.scheduler_address if cluster else scheduler, workers) as tr:
        t0 = time.perf_counter()
        b = run_budget(sc, runs=runs, runner=tr, runs_per_task=rpt, sources=sources)
        return time.perf_counter() - t0, b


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
    engine_for(sc).sensitivity()
    rpt = args.runs_per_task
    rows = len(args.source) if args.source else 11
    n_tasks = rows * (-(-args.runs // rpt) + 1)
    if args.per_row:
        return per_row(sc, args.per_row, rpt)
    if args.only_default:
        t, b = timed(sc, "local", 2, args.runs, rpt, sources=args.source)
        print(f"budget, {rows} rows x {args.runs} runs (100 h), thread pool of 2, warm engine: {t:.1f} s "
              f"({rows * args.runs / t:.0f} row-runs/s)")
        for r in b.rows:
            print(f"  {r.name:20s} MC {r.trms_mc / 1852:.4f} +- {r.trms_mc_stderr / 1852:.4f} NM, "
                  f"covariance {r.trms_cov / 1852:.4f} NM")
        return 0
    from distributed import LocalCluster

    res = {}
    for w in (1, 2):
        res[("threads", w)] = timed(sc, "local", w, args.runs, rpt)[0]
    for w in (1, 2):
        res[("forked", w)] = timed(sc, "fork", w, args.runs, rpt)[0]
    for w in (1, 2):
        with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
            res[("dask-processes", w)] = timed(sc, None, w, args.runs, rpt, cluster=cl)[0]
    t1, t2 = res[("threads", 1)], res[("threads", 2)]
    t_par = 2.0 * (t1 - t2)
    t_ser = t1 - t_par
    c_task = (res[("dask-processes", 2)] - t2) * 2.0 / n_tasks
    print(f"budget, 11 rows x {args.runs} runs, {n_tasks} tasks, warm engine in this process")
    for (kind, w), t in res.items():
        print(f"  {kind:15s} {w} worker{'s' if w > 1 else ' '}: {t:6.2f} s")
    print(f"  model (thread points) T(N) = {t_ser:.2f} s + {t_par:.2f} s / N; parallel fraction "
          f"{t_par / (t_ser + t_par):.3f}")
    print(f"  Dask process cluster minus thread pool, per task at 2 workers: {c_task * 1e3:.1f} ms")
    model = lambda n: t_ser + t_par / n  # noqa: E731
    for n in (4, 8, 16, 64):
        print(f"  predicted on {n:2d} workers: {model(n):6.2f} s, speed-up {model(1) / model(n):4.1f}")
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
        ax.plot(n, [model(1) / model(k) for k in n], "-", color="tab:blue",
                label=f"Amdahl model: {t_ser:.2f} s + {t_par:.2f} s / N")
        ax.plot([1, 2], [t1 / t1, t1 / t2], "o", color="tab:orange", label="thread pool (default), measured")
        f1 = res[("forked", 1)]
        ax.plot([1, 2], [f1 / f1, f1 / res[("forked", 2)]], "^", color="tab:red", label="forked workers, measured")
        d1 = res[("dask-processes", 1)]
        ax.plot([1, 2], [d1 / d1, d1 / res[("dask-processes", 2)]], "s", color="tab:green",
                label="Dask process cluster (tcp), measured")
        ax.set_xscale("log", base=2)
        ax.set_yscale("log", base=2)
        ax.set_xlabel("workers N")
        ax.set_ylabel("speed-up T(1) / T(N)")
        ax.set_title(f"Budget strong scaling: 11 rows x {args.runs} runs, {n_tasks} tasks", fontsize=10)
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


if __name__ == "__main__":
    sys.exit(main())

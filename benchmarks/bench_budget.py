"""Benchmark: the full default error budget, end to end, as a user runs it.

    PYTHONPATH=. python benchmarks/bench_budget.py [--repeat 3] [--no-realistic] [--no-dask]

Measures, in one run, alternating the cases round by round (so a change in the machine's
load hits all of them), best and median of ``--repeat`` rounds:

1. ``rins-cal budget --json F --csv F`` as a fresh process: the full default budget of the
   paper (10 sources and all together, 50 Monte Carlo runs, 100 h, Monte Carlo plus exact
   covariance), including Python start-up, imports, reading the scenario, the engine and
   writing JSON and CSV, on the default scheduler and on ``--scheduler sync`` (the
   reference), ``fork`` and ``local`` (the thread pool), with the budget cache (in a
   temporary ``XDG_CACHE_HOME``) holding the engine's scenario data from a first run: the
   state of every run after the first on a scenario. Target (issue 13): the default under
   2.5 s on the project's 2-core machine, and faster than sync in every round (the default
   forks a worker only for an idle core: on a busy machine it runs as sync does).
2. The same with ``--no-cache`` (the first run on a scenario: the engine's sensitivities,
   noise steps and covariances computed), default and sync.
3. ``--scheduler dask`` (a Dask local cluster of 2 threads), for comparison.
4. ``rins-cal budget --scenario realistic-rlg`` (19 rows: every source of the realistic
   instrument), default and sync, cache warm, and default with ``--no-cache``. Target
   (issue 8): under 10 s on 2 cores.
5. Reference in this process on a warm engine: the budget's Monte Carlo and covariance
   against the same 550 Monte Carlo runs one at a time through ``LinearEngine.run``.

The project's bytecode is compiled first (``compileall``, as ``pip install`` does): the
sandbox sets ``PYTHONDONTWRITEBYTECODE``, under which every fresh process would compile the
package's sources again (about 0.3 s) where a user's installation does not.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import fresh  # noqa: E402


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def reference_per_run() -> tuple[float, float, float]:
    """On one warm engine in this process: (s for the budget's Monte Carlo and covariance of
    the 11 rows, s for the same 550 Monte Carlo runs one at a time through
    LinearEngine.run, s to build and warm the engine)."""
    sys.path.insert(0, str(ROOT))
    from rins_cal.budget import engine_for, run_budget
    from rins_cal.linear.engine import NOISE_STREAM
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import SOURCES, run_rng

    sc = load_scenario("jo2023")
    t0 = time.perf_counter()
    eng = engine_for(sc)
    eng.sensitivity()
    warm = time.perf_counter() - t0
    run_budget(sc, runs=2)
    t0 = time.perf_counter()
    run_budget(sc)
    batched = time.perf_counter() - t0
    t0 = time.perf_counter()
    for tab in [sc.errors.only(s) for s in SOURCES] + [sc.errors]:
        for r in range(sc.runs):
            e = tab.draw(sc.seed, r, turn_on="mission")
            eng.run(e, rng=run_rng(sc.seed, r, NOISE_STREAM) if e.gyro_arw > 0 else None).trms
    return batched, time.perf_counter() - t0, warm


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--no-realistic", action="store_true", help="leave out the realistic-rlg preset")
    p.add_argument("--no-dask", action="store_true", help="leave out --scheduler dask")
    args = p.parse_args()
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(ROOT / "rins_cal")], check=True)
    print(f"load average at the start: {load()} (2 cores shared; compare the ratios within a round)")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp / "cache"))
        out = ["--json", str(tmp / "b.json"), "--csv", str(tmp / "b.csv"), "--force", "--quiet"]

        def budget(*extra):
            return fresh(["budget", *out, *extra], env=env)

        budget()                      # warms the file system, numba's on-disk cache and the budget cache
        cases = {"default": (), "sync": ("--scheduler", "sync"), "fork": ("--scheduler", "fork"),
                 "local (threads)": ("--scheduler", "local"),
                 "default, --no-cache": ("--no-cache",), "sync, --no-cache": ("--no-cache", "--scheduler", "sync")}
        if not args.no_dask:
            cases["dask (2 threads)"] = ("--scheduler", "dask")
        real = {}
        if not args.no_realistic:
            budget("--scenario", "realistic-rlg")
            real = {"realistic, default": ("--scenario", "realistic-rlg"),
                    "realistic, sync": ("--scenario", "realistic-rlg", "--scheduler", "sync"),
                    "realistic, default, --no-cache": ("--scenario", "realistic-rlg", "--no-cache")}
        times: dict = {k: [] for k in (*cases, *real)}
        rounds = []
        for _ in range(max(1, args.repeat)):
            for k, extra in {**cases, **real}.items():
                times[k].append(budget(*extra))
            rounds.append(times["default"][-1] / times["sync"][-1])
    batched, ref, warm = reference_per_run()
    best = {k: min(v) for k, v in times.items()}
    med = {k: statistics.median(v) for k, v in times.items()}
    print("full default budget (jo2023: 10 sources + all, 50 runs, 100 h, MC + covariance, JSON + CSV written), "
          f"fresh processes, best / median of {args.repeat}")
    for k in cases:
        ref_k = "sync, --no-cache" if "no-cache" in k else "sync"
        note = "" if k == ref_k else f"   {best[k] / best[ref_k]:.2f} x {ref_k}"
        print(f"  {k:32s}: {best[k]:6.2f} s  {med[k]:6.2f} s{note}")
    ratio = best["default"] / best["sync"]
    print(f"  default / sync: best {ratio:.2f}, per round {' '.join(f'{r:.2f}' for r in rounds)} (target < 1)")
    if real:
        print("realistic-rlg preset (19 rows, every source of the realistic instrument, 50 runs, 100 h)")
        for k in real:
            print(f"  {k:32s}: {best[k]:6.2f} s  {med[k]:6.2f} s")
    print(f"on a warm engine in this process (built in {warm:.2f} s): budget MC + covariance {batched:.2f} s; "
          f"reference, the 550 runs one at a time (MC only) {ref:.2f} s; ratio {ref / batched:.2f}")
    print(f"load average at the end: {load()}")
    ok_default = best["default"] < 2.5 and all(r < 1 for r in rounds)
    print(f"target default budget < 2.5 s and faster than sync in every round: {'met' if ok_default else 'NOT met'} "
          f"({best['default']:.2f} s, sync {best['sync']:.2f} s; default / sync per round "
          f"{' '.join(f'{r:.2f}' for r in rounds)})")
    ok_real = True
    if real:
        ok_real = best["realistic, default"] < 10.0
        print(f"target realistic-rlg budget < 10 s: {'met' if ok_real else 'NOT met'} "
              f"({best['realistic, default']:.2f} s with the cache warm, "
              f"{best['realistic, default, --no-cache']:.2f} s with --no-cache)")
    return 0 if ok_default and ok_real else 1


if __name__ == "__main__":
    sys.exit(main())

"""Benchmark: the full default error budget, end to end.

    PYTHONPATH=. python benchmarks/bench_budget.py [--repeat 3]

Measures, in one run:

1. ``rins-cal budget --json F --csv F`` as a fresh process: the full default budget of the
   paper (10 sources and all together, 50 Monte Carlo runs, 100 h, Monte Carlo plus exact
   covariance), including Python start-up, imports, reading the scenario, the default
   default thread pool, and writing JSON and CSV. Target (issue 13): under 2.5 s on the
   project's 2-core machine, and faster than ``--scheduler sync``.
2. The same with ``--scheduler sync`` (one task after another), ``--scheduler fork`` (worker
   processes forked once the engine is built: no shared GIL) and ``--scheduler dask`` (a
   Dask local cluster of 2 threads), in the same run, alternating.
3. Reference, in this process on a warm engine: the budget's Monte Carlo and covariance
   (``run_budget``, no Dask) against the same 550 Monte Carlo runs one at a time through
   ``LinearEngine.run`` (draw, propagate, TRMS per run, no covariance); and a fixed numpy
   workload (a machine-load probe) so figures from a loaded machine can be compared.
4. What Dask costs: importing ``distributed``, starting a local cluster of threads and of
   processes, and a first task on each (the figures quoted in ``docs/budget.md``).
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


def cli_budget(extra: list[str], tmp: Path) -> float:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "rins_cal.cli", "budget", "--json", str(tmp / "b.json"), "--csv", str(tmp / "b.csv"),
           "--no-cache", "--force", "--quiet", *extra]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"budget failed: {r.stderr}")
    return dt


def reference_per_run() -> tuple[float, float, float]:
    """On one warm engine in this process: (s for the budget's batched Monte Carlo and
    covariance of the 11 rows, s for the same 550 Monte Carlo runs one at a time through
    LinearEngine.run, s to build and warm the engine)."""
    sys.path.insert(0, str(ROOT))
    from rins_cal.budget import engine_for, run_budget
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import SOURCES, run_rng
    from rins_cal.simulate import NOISE_STREAM

    sc = load_scenario("jo2023")
    t0 = time.perf_counter()
    eng = engine_for(sc)
    eng.sensitivity()
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_budget(sc)
    batched = time.perf_counter() - t0
    t0 = time.perf_counter()
    for tab in [sc.errors.only(s) for s in SOURCES] + [sc.errors]:
        for r in range(sc.runs):
            e = tab.draw(sc.seed, r)
            eng.run(e, rng=run_rng(sc.seed, r, NOISE_STREAM) if e.gyro_arw > 0 else None).trms
    return batched, time.perf_counter() - t0, warm


_DASK_PROBE = """
import time
t0 = time.perf_counter()
import distributed
from distributed import Client, LocalCluster
t1 = time.perf_counter()
def start(processes):
    t = time.perf_counter()
    cl = LocalCluster(n_workers=2, threads_per_worker=1, processes=processes, dashboard_address=None)
    c = Client(cl)
    t2 = time.perf_counter()
    c.submit(abs, -1, pure=False).result()
    t3 = time.perf_counter()
    c.close(); cl.close()
    return t2 - t, t3 - t2
if __name__ == "__main__":
    import logging; logging.getLogger("distributed").setLevel(logging.ERROR)
    th = start(False); pr = start(True)
    print(f"{t1 - t0:.3f} {th[0]:.3f} {th[1]:.3f} {pr[0]:.3f} {pr[1]:.3f}")
"""


def dask_costs(tmp: Path) -> list[float]:
    """[import distributed, thread cluster start, first task, process cluster start, first task] s."""
    f = tmp / "dask_probe.py"
    f.write_text(_DASK_PROBE)
    r = subprocess.run([sys.executable, str(f)], capture_output=True, text=True)
    return [float(x) for x in r.stdout.split()]


def probe() -> float:
    import numpy as np

    a = np.random.default_rng(0).standard_normal((400, 400))
    t0 = time.perf_counter()
    for _ in range(40):
        a = np.tanh(a @ a.T / 400.0)
    s = 0.0
    for i in range(2_000_000):
        s += i * 1e-9
    return time.perf_counter() - t0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        cli_budget([], tmp)  # warm the file system cache and numba's on-disk cache
        pr0 = probe()
        local, sync, fork, dask = [], [], [], []
        for _ in range(args.repeat):      # alternating, so a change in the machine's load hits all four
            local.append(cli_budget([], tmp))
            sync.append(cli_budget(["--scheduler", "sync"], tmp))
            fork.append(cli_budget(["--scheduler", "fork"], tmp))
            dask.append(cli_budget(["--scheduler", "dask"], tmp))
        pr1 = probe()
        dk = dask_costs(tmp)
    batched, ref, warm = reference_per_run()
    pr = 0.5 * (pr0 + pr1)
    med = statistics.median(local)
    print("full default budget (10 sources + all, 50 runs, 100 h, MC + covariance, JSON + CSV written)")
    print(f"  rins-cal budget (thread pool)       : min {min(local):6.2f} s  median {med:6.2f} s   (target < 2.5 s)")
    print(f"  rins-cal budget --scheduler sync    : min {min(sync):6.2f} s  median {statistics.median(sync):6.2f} s"
          f"   (default / sync = {med / statistics.median(sync):.2f}, target < 1)")
    print(f"  rins-cal budget --scheduler fork    : min {min(fork):6.2f} s  median {statistics.median(fork):6.2f} s"
          f"   (fork / sync = {statistics.median(fork) / statistics.median(sync):.2f})")
    print(f"  rins-cal budget --scheduler dask    : min {min(dask):6.2f} s  median {statistics.median(dask):6.2f} s")
    print(f"  on a warm engine (built in {warm:.2f} s): budget MC + covariance {batched:.2f} s; reference, the "
          f"550 runs one at a time (MC only) {ref:.2f} s; ratio {ref / batched:.2f}")
    print(f"  machine-load probe                  : {pr:6.2f} s  (budget median = {med / pr:5.2f} probes)")
    print(f"Dask: import distributed {dk[0]:.2f} s; local cluster of 2 threads: start {dk[1]:.2f} s, first task "
          f"{dk[2]:.3f} s; of 2 processes: start {dk[3]:.2f} s, first task {dk[4]:.3f} s")
    print(f"  load average at the end: {os.getloadavg()[0]:.2f} (figures from a loaded machine: compare the ratios)")
    return 0 if med < statistics.median(sync) and med < 2.5 else 1


if __name__ == "__main__":
    sys.exit(main())

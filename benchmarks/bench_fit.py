"""Benchmark: ``rins-cal fit`` on a 12 h calibration dataset at 100 Hz (4.3 million samples).

    PYTHONPATH=. python benchmarks/bench_fit.py [--procedure classic-18] [--keep DIR]

Simulates the dataset (not timed), then times, in one run on this machine:

* ``rins-cal fit DATASET -o FILE`` as a fresh process (start-up, imports, reading with CRC
  checks, block reduction, GTSAM fit, writing): the figure the issues ask for (< 3 s,
  issue 13; < 15 s with the time-varying bias states, issue 9);
* the same command in-process, split into reading and the rest;
* references measured the same way: reading the file alone (``numpy.load`` of the members,
  the I/O floor), and the naive graph — one GTSAM ``CustomFactor`` per IMU sample — timed
  on 2 minutes of the data and scaled to the whole dataset.
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _naive_graph_seconds(data, n_samples: int) -> float:
    """Seconds to linearise once a graph with one CustomFactor per sample (bias only)."""
    import gtsam
    from gtsam.symbol_shorthand import B

    dth = data.dtheta[:n_samples]
    dt = data.dt
    sig = 1e-7
    g = gtsam.NonlinearFactorGraph()
    noise = gtsam.noiseModel.Isotropic.Sigma(3, sig)

    def make(y):
        def err(this, values, H):
            b = values.atVector(B(0))
            if H is not None:
                H[0] = np.eye(3) * dt
            return b * dt - y

        return err

    for k in range(n_samples):
        g.add(gtsam.CustomFactor(noise, [B(0)], make(dth[k])))
    v = gtsam.Values()
    v.insert(B(0), np.zeros(3))
    t = time.perf_counter()
    g.linearize(v)
    g.error(v)
    return time.perf_counter() - t


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--procedure", default="classic-18")
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--keep", help="folder to keep the dataset in (default: a temporary folder)")
    args = p.parse_args(argv)
    from rins_cal.cli import main as cli
    from rins_cal.dataset import read_dataset, write_dataset
    from rins_cal.procedure import load_procedure, simulate_procedure
    from rins_cal.scenario import load_scenario

    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_fit_"))
    try:
        tmp.mkdir(parents=True, exist_ok=True)
        ds = tmp / f"cal-{args.procedure}-{args.rate:g}hz.npz"
        proc = load_procedure(args.procedure)
        if not ds.exists():
            t = time.perf_counter()
            sc = load_scenario("jo2023").with_(rate_hz=args.rate)
            data = simulate_procedure(sc, proc)
            write_dataset(ds, data)
            print(f"simulated {data.n} samples ({proc.duration / 3600:.2f} h at {args.rate:g} Hz) in "
                  f"{time.perf_counter() - t:.1f} s -> {ds} ({ds.stat().st_size / 1e6:.0f} MB)")
            del data
        out = tmp / "cal.json"
        # 1. the command as a user runs it
        if out.exists():
            out.unlink()
        env = dict(os.environ)
        env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent) + os.pathsep + env.get("PYTHONPATH", "")
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "rins_cal.cli", "fit", str(ds), "-o", str(out)], env=env,
                           capture_output=True, text=True)
        t_proc = time.perf_counter() - t
        if r.returncode != 0:
            print(r.stdout, r.stderr)
            return 1
        # 1b. the same with the time-varying bias states (Gauss-Markov per block) in the graph
        out_gm = tmp / "cal-gm.json"
        if out_gm.exists():
            out_gm.unlink()
        t = time.perf_counter()
        r_gm = subprocess.run([sys.executable, "-m", "rins_cal.cli", "fit", str(ds), "-o", str(out_gm),
                               "--bias-model", "gm", "--gyro-instability", "0.002 deg/h", "--accel-instability",
                               "3 ug"], env=env, capture_output=True, text=True)
        t_proc_gm = time.perf_counter() - t
        if r_gm.returncode not in (0, 3):
            print(r_gm.stdout, r_gm.stderr)
            return 1
        # 2. in-process: reading vs the rest
        t = time.perf_counter()
        np.load(ds)["dtheta"]
        with np.load(ds) as z:
            for k in z.files:
                z[k]
        t_read_floor = time.perf_counter() - t
        t = time.perf_counter()
        data = read_dataset(ds)
        t_read = time.perf_counter() - t
        out.unlink()
        import contextlib
        import io
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            cli(["fit", str(ds), "-o", str(out)])
        t_cli = time.perf_counter() - t
        # 3. the naive graph, one factor per sample, on 2 minutes of data
        n_small = int(120 * data.rate_hz)
        t_small = _naive_graph_seconds(data, n_small)
        t_naive = t_small * data.n / n_small
        print(f"\nrins-cal fit on {data.n} samples ({data.n / data.rate_hz / 3600:.2f} h at {data.rate_hz:g} Hz), "
              f"procedure {proc.name}")
        print(f"  as a command (fresh process, everything):   {t_proc:7.2f} s   (targets: < 3 s, issue 13; "
              f"< 15 s, issue 9)")
        print(f"  with Gauss-Markov bias states (--bias-model gm): {t_proc_gm:7.2f} s   (target < 15 s, issue 9)")
        print(f"  in-process command:                         {t_cli:7.2f} s")
        print(f"    of which reading + checks (read_dataset): {t_read:7.2f} s")
        print(f"  reference: numpy.load of the members:       {t_read_floor:7.2f} s   "
              f"-> command / read floor = {t_proc / t_read_floor:.1f}")
        print(f"  reference: one CustomFactor per sample, one linearisation only, scaled from "
              f"{n_small} samples: {t_naive:7.1f} s   -> {t_naive / t_cli:.0f}x the whole in-process fit")
        last = [ln for ln in r.stdout.splitlines() if ln.startswith("wrote")]
        if last:
            print("  " + last[-1])
        return 0 if t_proc < 3.0 and t_proc_gm < 15.0 else 1

    finally:
        if not args.keep:            # the dataset is hundreds of MB: never left behind
            shutil.rmtree(tmp, ignore_errors=True)

if __name__ == "__main__":
    sys.exit(main())

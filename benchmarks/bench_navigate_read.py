"""Benchmark: reading in ``rins-cal navigate`` (issue 13 item 6) on 30 h at 100 Hz.

    PYTHONPATH=. python benchmarks/bench_navigate_read.py [--hours 30]

Simulates the dataset (not timed) and writes it, then measures in one run:

* the kernel alone: :func:`rins_cal.navigate.navigate` on the arrays in memory;
* the read floor of the bytes navigate needs: ``dtheta`` and ``dv`` (48 bytes a sample)
  read into memory with ``readinto`` (warm page cache, as for the command);
* navigate as the library call does it, in-process: ``read_dataset(mmap=True)``
  (memory-mapped members, only ``dtheta``/``dv`` streamed in full, their CRC-32 and
  finiteness checked block by block on a second thread ahead of the kernel, the truth
  attitude read at the output times only) + ``navigate``; the command starts that check
  right after the read, before it imports the kernel's module (``check_ahead``);
  target: within 1.5x of kernel + floor;
* the former reading, for comparison: ``read_dataset`` of every member in full;
* the fresh command ``rins-cal navigate DATASET`` and the bare start-up of a Python that
  imports the command's module; the fresh command twice: on a file read before (its meta
  document remembered as passed by the schema, ``rins_cal.dataset``: no jsonschema) and as
  the file's first read (a cache without that memo); beside it, the same start-up importing scipy.linalg's package
  too, which numba's first compile imported before :mod:`rins_cal.jit` (its BLAS check).

The temporary folder is removed at the end.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=30.0)
    a = ap.parse_args(argv)
    from rins_cal.dataset import _scan, read_dataset, write_dataset
    from rins_cal.earth import _field_cache_path
    from rins_cal.navigate import navigate
    from rins_cal.scenario import load_scenario
    from rins_cal.simulate import simulate

    sc = load_scenario("jo2023")
    with tempfile.TemporaryDirectory(prefix="bench-navread-") as tmp:
        tmp = Path(tmp)
        navigate(simulate(sc, duration=600.0))                     # compile (in-memory arrays)
        data = simulate(sc, duration=a.hours * 3600.0)
        p = write_dataset(tmp / "d.npz", data)
        small = write_dataset(tmp / "s.npz", replace(data, dtheta=data.dtheta[:60000], dv=data.dv[:60000],
                                                      q_ns=data.q_ns[:60000], label=data.label[:60000],
                                                      turn=data.turn[:60000]))
        navigate(read_dataset(small, members=("q_ns",), mmap=True))  # compile (read-only memory-mapped arrays)
        n = data.n
        t = time.perf_counter()
        ref = navigate(data)
        t_kernel = time.perf_counter() - t
        del data
        with open(p, "rb") as fh:
            m = _scan(p, fh)
        bufs = {k: bytearray(m[k].size) for k in ("dtheta", "dv")}
        t = time.perf_counter()
        with open(p, "rb", buffering=0) as fh:
            for k, b in bufs.items():
                fh.seek(m[k].data_start)
                fh.readinto(b)
        t_floor = time.perf_counter() - t
        nbytes = sum(len(b) for b in bufs.values())
        del bufs
        t = time.perf_counter()
        res = navigate(read_dataset(p, members=("q_ns",), mmap=True))
        t_cmd = time.perf_counter() - t
        same = res.trms == ref.trms and np.array_equal(res.pos_err, ref.pos_err)
        t = time.perf_counter()
        full = read_dataset(p)
        t_full = time.perf_counter() - t
        del full
        fresh, start, start_sl, first = [], [], [], []
        igrf = _field_cache_path()         # the user's IGRF values, copied into each cold cache
        for i in range(3):                 # best of 3, alternating
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "rins_cal.cli", "navigate", str(p)], capture_output=True,
                               text=True)
            fresh.append(time.perf_counter() - t)
            # the first read of the file: its meta not yet passed by the schema (a cache without the
            # memo of rins_cal.dataset; the IGRF values kept, as a user's cache has them)
            cold = tmp / f"cache-{i}" / "rins-cal"
            cold.mkdir(parents=True)
            if igrf.exists():
                shutil.copy(igrf, cold / "igrf.json")
            env = dict(os.environ, XDG_CACHE_HOME=str(cold.parent))
            t = time.perf_counter()
            r1 = subprocess.run([sys.executable, "-m", "rins_cal.cli", "navigate", str(p)], capture_output=True,
                                text=True, env=env)
            first.append(time.perf_counter() - t)
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import rins_cal.cli.navigate, rins_cal.navigate"], check=True)
            start.append(time.perf_counter() - t)
            # what numba's first compile imported before rins_cal.jit: scipy.linalg's package
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import rins_cal.cli.navigate, rins_cal.navigate, scipy.linalg"],
                           check=True)
            start_sl.append(time.perf_counter() - t)
        t_fresh, t_start, t_sl, t_first = min(fresh), min(start), min(start_sl), min(first)
        size = p.stat().st_size
    floor = t_kernel + t_floor
    print(f"dataset: {a.hours:g} h at 100 Hz, {n} samples, {size / 1e6:.0f} MB ({size / n:.0f} bytes a sample); "
          f"navigate needs {nbytes / n:.0f} bytes a sample")
    print(f"  kernel (arrays in memory)                       : {t_kernel:6.2f} s")
    print(f"  read floor of dtheta + dv (readinto, warm cache): {t_floor:6.2f} s")
    print(f"  read_dataset(mmap) + navigate, in-process        : {t_cmd:6.2f} s  = {t_cmd / floor:.2f}x "
          f"(kernel + floor), target <= 1.5x; result identical: {same}")
    print(f"  former reading, every member in full             : {t_full:6.2f} s (read alone)")
    ratio = t_fresh / (floor + t_start)
    print(f"  fresh 'rins-cal navigate' command (best of 3)    : {t_fresh:6.2f} s (exit {r.returncode}); "
          f"Python start-up + imports {t_start:.2f} s; "
          f"{ratio:.2f}x (kernel + floor + start-up), target <= 1.5x")
    ratio1 = t_first / (floor + t_start)
    print(f"  the same, the file's first read (best of 3)      : {t_first:6.2f} s (exit {r1.returncode}); "
          f"{ratio1:.2f}x (kernel + floor + start-up), target <= 1.5x; the meta checked by jsonschema "
          f"({t_first - t_fresh:+.2f} s), not yet remembered as passed (rins_cal.dataset)")
    print(f"  reference: the same imports and scipy.linalg's package (what numba's first compile imported "
          f"before rins_cal.jit): {t_sl:.2f} s, {t_sl - t_start:+.2f} s")
    ok = same and r.returncode == 0 and r1.returncode == 0 and max(ratio, ratio1) <= 1.5 and t_cmd / floor <= 1.5
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

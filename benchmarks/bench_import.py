"""Benchmark: ``rins-cal import`` of a 12 h, 100 Hz CSV log (4.32 million rows), against
the read floors measured in the same run.

    PYTHONPATH=. python benchmarks/bench_import.py [--hours 12] [--rate 100]

Makes a static-IMU log (Earth rate + gravity + white noise) with ``rins-cal export``
(timed, beside ``DataFrame.to_csv`` and ``np.savetxt`` of the same columns, timed on a tenth
of the rows and scaled), then times

* ``rins-cal import LOG --mapping MAP -o DATASET`` as a fresh process (start-up, parse,
  checks, writing the dataset): the figure of issue 9 (target < 30 s);
* references in the same run: reading the file's bytes (the I/O floor), numpy's C text
  parser on them (``np.fromstring(..., sep=" ")``, the numpy parse floor) and
  ``pandas.read_csv`` of the same columns (the pandas parse floor).

Temporary files live in one temporary folder, removed at the end.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _timing import fresh


def _static_log(hours: float, rate: float):
    from rins_cal import earth
    from rins_cal.simulate import ImuData

    n = int(round(hours * 3600 * rate))
    lat, lon, alt = np.radians(36.35), np.radians(127.38), 100.0
    dt = 1.0 / rate
    rng = np.random.default_rng(12)
    w = earth.earth_rate_n(lat) * dt
    f = -earth.gravity_n(lat, alt) * dt
    dth = w + 1e-7 * rng.standard_normal((n, 3))
    dv = f + 1e-5 * rng.standard_normal((n, 3))
    meta = {"site": {"lat": lat, "lon": lon, "alt": alt}, "date": "2023-01-01"}
    return ImuData(dth, dv, None, None, None, rate, meta)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=12.0)
    ap.add_argument("--rate", type=float, default=100.0)
    a = ap.parse_args(argv)
    from rins_cal.dataset import write_dataset
    from rins_cal.logio import export_log

    with tempfile.TemporaryDirectory(prefix="bench-import-") as tmp:
        tmp = Path(tmp)
        data = _static_log(a.hours, a.rate)
        src = write_dataset(tmp / "src.npz", data)
        t = time.perf_counter()
        log, mapping = export_log(data, tmp / "log.csv")
        t_export = time.perf_counter() - t
        size = log.stat().st_size
        print(f"log: {a.hours:g} h at {a.rate:g} Hz, {data.n} rows, {size / 1e6:.0f} MB "
              f"({size / data.n:.0f} bytes a row)")
        # export references on the first tenth of the rows, scaled: the former writer
        # (DataFrame.to_csv, the same shortest round-trip text) and np.savetxt('%.17g')
        k = max(1, data.n // 10)
        cols = np.column_stack([data.time[:k], data.dtheta[:k], data.dv[:k]])
        t_pandas_w = t_savetxt = None
        try:
            import pandas as pd
            t = time.perf_counter()
            pd.DataFrame(cols).to_csv(tmp / "ref.csv", index=False, lineterminator="\n")
            t_pandas_w = (time.perf_counter() - t) * data.n / k
        except ImportError:
            pass
        t = time.perf_counter()
        np.savetxt(tmp / "ref.txt", cols, fmt="%.17g", delimiter=",")
        t_savetxt = (time.perf_counter() - t) * data.n / k
        del data, cols
        t_import = fresh(["import", str(log), "--mapping", str(mapping), "-o", str(tmp / "imp.npz")])
        t = time.perf_counter()
        raw = log.read_bytes()
        t_bytes = time.perf_counter() - t
        t = time.perf_counter()
        body = raw[raw.index(b"\n") + 1:]
        arr = np.fromstring(body.replace(b",", b" "), sep=" ")
        t_numpy = time.perf_counter() - t
        assert arr.size == 7 * (len(arr) // 7)
        del raw, body, arr
        t_pandas = None
        try:
            import pandas as pd
            t = time.perf_counter()
            pd.read_csv(log, engine="c", dtype=np.float64)
            t_pandas = time.perf_counter() - t
        except ImportError:
            pass
        from rins_cal.dataset import read_dataset
        a_, b_ = read_dataset(src), read_dataset(tmp / "imp.npz")
        same = np.array_equal(a_.dtheta, b_.dtheta) and np.array_equal(a_.dv, b_.dv)
    print(f"  rins-cal export (in process, log + mapping)            : {t_export:7.2f} s")
    if t_pandas_w is not None:
        print(f"  reference: DataFrame.to_csv, scaled from a tenth      : {t_pandas_w:7.2f} s   "
              f"(export / to_csv = {t_export / t_pandas_w:.2f})")
    print(f"  reference: np.savetxt('%.17g'), scaled from a tenth    : {t_savetxt:7.2f} s")
    print(f"  rins-cal import (fresh process, parse + checks + write): {t_import:7.2f} s   target < 30 s")
    print(f"  reference: read the file's bytes                        : {t_bytes:7.2f} s")
    print(f"  reference: numpy C text parse (np.fromstring, sep=' ')  : {t_numpy:7.2f} s")
    if t_pandas is not None:
        print(f"  reference: pandas.read_csv (C engine)                   : {t_pandas:7.2f} s")
        print(f"  import / pandas floor: {t_import / t_pandas:.2f}x")
    print(f"  round trip export -> import bit-identical: {same}")
    import os
    print(f"  load average at the end: {os.getloadavg()[0]:.2f}")
    return 0 if same and t_import < 30.0 else 1


if __name__ == "__main__":
    sys.exit(main())

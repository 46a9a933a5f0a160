"""Benchmark: ``rins-cal fit`` on a 12 h calibration dataset at 100 Hz (4.3 million samples).

    PYTHONPATH=. python benchmarks/bench_fit.py [--procedure classic-18] [--repeat 3] [--keep DIR]

Simulates the dataset (not timed), then times, in one run on this machine:

* ``rins-cal fit DATASET -o FILE`` as a fresh process (start-up, imports, reading with CRC
  checks, block reduction, GTSAM fit, writing), best of ``--repeat``: the figure issue 13
  asks for (< 3 s); the same with ``--bias-model gm`` (< 15 s, issue 9);
* beside it, measured the same way in the same run, what no fit can go below: a bare
  ``python -c pass``, a fresh process that only imports what the fit command imports, and
  the read floor of the bytes the fit reads (a fresh process memory-maps the members and
  runs the CRC-32 over them: the integrity check that is the read);
* in-process, the stages of the fit (reading, checks, segmentation, block reduction, the
  GTSAM fit) and a reference from the past: the naive graph, one GTSAM ``CustomFactor``
  per IMU sample, timed on 2 minutes of the data and scaled to the whole dataset.

The fresh processes run with bytecode caching on (as an installed package has it): with
``PYTHONDONTWRITEBYTECODE`` set, every fresh process would compile rins_cal's modules again.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _timing import fresh

TARGET = 3.0        # s, issue 13
TARGET_GM = 15.0    # s, issue 9

#: a fresh process that runs the fit command and lists the modules it has loaded
_LIST_MODULES = """
import runpy, sys
out = sys.argv[-1]
sys.argv = ["rins_cal.cli", *sys.argv[1:-1]]
try:
    runpy.run_module("rins_cal.cli", run_name="__main__")
except SystemExit:
    pass
open(out, "w").write("\\n".join(sorted(m for m in sys.modules if not m.endswith("__main__"))))
"""
#: the import floor: a fresh process importing those modules and nothing else
_IMPORT_ALL = """
import importlib, sys
for m in open(sys.argv[1]).read().split():
    try:
        importlib.import_module(m)
    except Exception:
        pass
"""
#: the read floor: memory-map the members the fit reads and CRC them (a fresh process)
_READ_FLOOR = """
import mmap, sys, zlib, zipfile
path = sys.argv[1]
with zipfile.ZipFile(path) as zf:
    infos = {i.filename[:-4]: i for i in zf.infolist()}
with open(path, "rb") as fh:
    mm = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    for name in ("dtheta", "dv", "t_stamp", "encoder", "temperature"):
        if name not in infos:
            continue
        i = infos[name]
        n_name, n_extra = int.from_bytes(mm[i.header_offset + 26:i.header_offset + 28], "little"), \\
            int.from_bytes(mm[i.header_offset + 28:i.header_offset + 30], "little")
        a = i.header_offset + 30 + n_name + n_extra
        crc = 0
        for c in range(a, a + i.file_size, 1 << 22):
            crc = zlib.crc32(mm[c:min(a + i.file_size, c + (1 << 22))], crc)
        assert crc == i.CRC, name
"""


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


def _python(code: list[str], env) -> tuple[float, float]:
    """Wall and CPU time (user + system of the child) of ``python *code`` as a fresh process:
    on a shared machine the wall time waits for the other users, the CPU time much less."""
    c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    r = subprocess.run([sys.executable, *code], env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t
    c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode not in (0, 3):
        raise SystemExit(f"{' '.join(code)[:80]} failed (exit {r.returncode}):\n{r.stderr}")
    return wall, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def _cli(args: list[str], env) -> tuple[float, float]:
    return _python(["-m", "rins_cal.cli", *args], env)


def _stages(path: Path) -> list[tuple[str, float]]:
    """In-process seconds of each stage of the fit command (warm: after one whole fit)."""
    from threadpoolctl import threadpool_limits

    from rins_cal.dataset import read_dataset
    from rins_cal.fit.estimate import FitOptions, fit_stats, segmentation
    from rins_cal.fit.sanity import check_data, check_scale
    from rins_cal.fit.stats import reduce_dataset

    out = []

    def stage(name, fn):
        t = time.perf_counter()
        r = fn()
        out.append((name, time.perf_counter() - t))
        return r

    data = stage("read_dataset (memory-mapped, CRC and NaN checked)",
                 lambda: read_dataset(path, members=("t_stamp", "encoder", "temperature"), mmap=True, verify=True))
    with threadpool_limits(limits=1, user_api="blas"):          # as rins_cal.fit.fit does
        stage("check_data (NaN, constant; the read verified)", lambda: check_data(data, scale=False))
        st = stage("reduce_dataset (block sums, noise, turn paths)", lambda: reduce_dataset(data))
        stage("check_scale (units, from the block sums)", lambda: check_scale(st))
        stage("segmentation (turns found and matched)", lambda: segmentation(data))
        stage("fit_stats (bias-model choice, GTSAM, consistency)", lambda: fit_stats(st, options=FitOptions()))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--procedure", default="classic-18")
    p.add_argument("--rate", type=float, default=100.0)
    p.add_argument("--repeat", type=int, default=3, help="rounds of each fresh-process timing (best kept; default 3)")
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
        env = dict(os.environ)
        env["PYTHONPATH"] = str(Path(__file__).resolve().parent.parent) + os.pathsep + env.get("PYTHONPATH", "")
        env.pop("PYTHONDONTWRITEBYTECODE", None)      # as installed: bytecode cached after the first round
        load0 = os.getloadavg()
        out = tmp / "cal.json"
        out_gm = tmp / "cal-gm.json"
        gm_opts = ["--bias-model", "gm", "--gyro-instability", "0.002 deg/h", "--accel-instability", "3 ug"]
        fresh(["--help"], env)                        # writes the bytecode of what follows
        mods = tmp / "modules.txt"
        subprocess.run([sys.executable, "-c", _LIST_MODULES, "fit", str(ds), "-o", str(out), "--force", str(mods)],
                       env=env, capture_output=True, check=True)
        loaded = mods.read_text().split()
        heavy = sorted({m.split(".")[0] for m in loaded} & {"numpy", "gtsam", "scipy", "numba", "jsonschema",
                                                           "pandas", "dask", "distributed", "threadpoolctl"})
        # the command as a user runs it, and its references, interleaved round by round
        t_cmd, t_gm, t_py, t_imp, t_floor = [], [], [], [], []
        for _ in range(max(1, args.repeat)):
            t_py.append(_python(["-c", "pass"], env))
            t_imp.append(_python(["-c", _IMPORT_ALL, str(mods)], env))
            t_floor.append(_python(["-c", _READ_FLOOR, str(ds)], env))
            t_cmd.append(_cli(["fit", str(ds), "-o", str(out), "--force"], env))
            t_gm.append(_cli(["fit", str(ds), "-o", str(out_gm), "--force", *gm_opts], env))
        load1 = os.getloadavg()
        wall = [w for w, _ in t_cmd]
        best, med, cpu = min(wall), float(np.median(wall)), min(c for _, c in t_cmd)

        def low(ts, i):
            return min(t[i] for t in ts)
        floor = low(t_imp, 0) + low(t_floor, 0) - low(t_py, 0)
        floor_cpu = low(t_imp, 1) + low(t_floor, 1) - low(t_py, 1)
        doc = json.loads(out.read_text())
        data = read_dataset(ds, members=("t_stamp", "encoder", "temperature"), mmap=True, verify=True)
        with contextlib.redirect_stdout(io.StringIO()):
            cli(["fit", str(ds), "-o", str(out), "--force"])      # warm: numba-free, but imports and caches
        t = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            cli(["fit", str(ds), "-o", str(out), "--force"])
        t_cli = time.perf_counter() - t
        stages = _stages(ds)
        t = time.perf_counter()
        with np.load(ds) as z:
            for k in ("dtheta", "dv"):
                z[k]
        t_npload = time.perf_counter() - t
        n_small = int(120 * data.rate_hz)
        t_naive = _naive_graph_seconds(data, n_small) * data.n / n_small
        ok, ok_gm = best < TARGET, low(t_gm, 0) < TARGET_GM
        print(f"\nrins-cal fit on {data.n} samples ({data.n / data.rate_hz / 3600:.2f} h at {data.rate_hz:g} Hz), "
              f"procedure {proc.name}; {len(t_cmd)} rounds, load average {load0[0]:.2f} before, {load1[0]:.2f} after")
        print(f"  fresh command, best of {len(t_cmd)} (median):       {best:6.2f} s ({med:.2f}), CPU {cpu:.2f} s   "
              f"target < {TARGET:g} s: {'met' if ok else 'NOT met'}"
              + ("" if ok or cpu >= TARGET else " (the CPU time is below it: the wall time waited for other users)"))
        print(f"  fresh command, --bias-model gm, best of {len(t_gm)}:     {low(t_gm, 0):6.2f} s, CPU {low(t_gm, 1):.2f} s   "
              f"target < {TARGET_GM:g} s: {'met' if ok_gm else 'NOT met'}")
        print("  references in the same run (fresh processes, best of the rounds; wall, CPU):")
        print(f"    bare python start (python -c pass):          {low(t_py, 0):6.2f} s, {low(t_py, 1):.2f} s")
        print(f"    python importing what fit imports:           {low(t_imp, 0):6.2f} s, {low(t_imp, 1):.2f} s   "
              f"({len(loaded)} modules: {', '.join(heavy)}, rins_cal and the standard library)")
        print(f"    read floor: mmap + CRC-32 of the members:    {low(t_floor, 0):6.2f} s, {low(t_floor, 1):.2f} s   "
              f"(python start included)")
        print(f"    floor of the command (imports + read floor): {floor:6.2f} s, {floor_cpu:.2f} s   -> the fit's own "
              f"work: {best - floor:.2f} s of {best:.2f} (CPU {cpu - floor_cpu:.2f} of {cpu:.2f})")
        print(f"  in-process command (warm imports):             {t_cli:6.2f} s; its stages:")
        for name, s in stages:
            print(f"    {name:<52} {s:6.3f} s")
        print(f"  reference: numpy.load of dtheta, dv (zipfile, in-process): {t_npload:5.2f} s")
        print(f"  reference: one CustomFactor per sample, one linearisation only, scaled from {n_small} samples: "
              f"{t_naive:7.1f} s -> {t_naive / t_cli:.0f}x the whole in-process fit")
        bm = doc.get("bias_model", {})
        print(f"  bias model chosen (auto): gyro {bm.get('gyro')}, accel {bm.get('accel')}")
        return 0 if ok and ok_gm else 1
    finally:
        if not args.keep:            # the dataset is hundreds of MB: never left behind
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())

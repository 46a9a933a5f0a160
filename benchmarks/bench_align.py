"""Benchmark: a 1 h alignment on 100 Hz data (360 000 samples), the issue asks < 5 s.

Reports, measured in the same run (the machine is shared, so ratios are what to compare):

* ``align``: :func:`alignment.align` with the CLI defaults (coarse 60 s, 1 s filter step),
  the 16-position scheme turning throughout, reading from memory;
* ``filterpy floor``: the bare ``filterpy.kalman.KalmanFilter`` predict + update of the
  same 12 states, as many times as the alignment has updates — the floor for any
  filterpy-based filter at this step;
* ``expm per block``: the same alignment discretising each block by a direct van Loan
  exponential (the textbook way) instead of one exponential per block length;
* ``30 states``: the same alignment with the scale factors and misalignments as states
  (``--model systematic``);
* ``simulate``: producing the data, for scale;
* ``command``: ``rins-cal align FILE`` as a fresh process (imports, reading, the CLI's
  default model: ``auto``, here the 30-state systematic model), on the same data written
  to a temporary dataset (removed afterwards), wall and CPU time, beside the library call
  with the same model;
* ``moored``: the same 1 h at 100 Hz on a swaying base (5 deg roll at 8 s, lever arm,
  ``moored-5deg-8s``) from the moving-base truth generator: the library call with the
  inertial coarse step and the wave states, and ``rins-cal align`` on it as a fresh
  process (default model and measurement) beside that library call.

Usage: ``PYTHONPATH=. python benchmarks/bench_align.py [--repeat 3] [--json]``
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from _timing import best_of


def _command(data, sc, repeat):
    """``rins-cal align`` as a fresh process on ``data`` written to a temporary file, and
    the library call with the CLI's model, in the same run; ``bare``: a fresh process
    that only starts Python (the floor of any command)."""
    import os
    import resource
    import subprocess
    import tempfile
    from pathlib import Path

    from alignment import FilterModel, align
    from rins_cal.dataset import read_dataset, write_dataset

    root = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    with tempfile.TemporaryDirectory() as tmp:
        path = write_dataset(Path(tmp) / "align-1h.npz", data)
        cmd = [sys.executable, "-m", "rins_cal.cli", "align", str(path), "--json"]
        subprocess.run(cmd, env=env, check=True, capture_output=True)      # numba caches warm
        walls, cpus = [], []
        for _ in range(repeat):
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, capture_output=True)
            walls.append(time.perf_counter() - t)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
        d2 = read_dataset(path)
        t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], env=env, check=True)
        t_bare = time.perf_counter() - t
    from rins_cal.scenario import load_scenario
    seg = data.meta.get("segments") or {}
    model = FilterModel.from_table(load_scenario("jo2023").errors, systematic=1 in seg.get("kind", []), fold=True)
    t_lib = best_of(lambda: align(d2, model), repeat).wall
    return {"wall": min(walls), "cpu": min(cpus), "library": t_lib, "bare": t_bare}


def measure(repeat: int = 3) -> dict:
    """Run the measurements; returns the figures (seconds and ratios)."""
    from filterpy.kalman import KalmanFilter  # the floor, measured here only

    import alignment.fine as fine
    from alignment import FilterModel, align
    from alignment.model import discretise
    from alignment.study import study_scenario
    from rins_cal.simulate import simulate

    sc = study_scenario("jo2023-16", rate_hz=100.0)
    field_n = sc.field_n()
    model = FilterModel.from_table(sc.errors)
    simulate(sc, duration=10.0, field_n=field_n)                      # compile
    t_sim = best_of(lambda: simulate(sc, duration=3600.0, field_n=field_n), 1).wall
    data = simulate(sc, duration=3600.0, field_n=field_n)
    align(data, model, duration=20.0)                                  # compile the kernels
    res = align(data, model)
    _t = best_of(lambda: align(data, model), repeat)
    t_align, t_align_med = _t.wall, _t.median

    kf = KalmanFilter(dim_x=12, dim_z=3)
    f = np.eye(12)
    q = np.eye(12) * 1e-6
    h = np.zeros((3, 12))
    h[:, 3:6] = np.eye(3)
    kf.H, kf.R = h, np.eye(3)
    n_upd = len(res.time)

    def floor():
        for _ in range(n_upd):
            kf.predict(F=f, Q=q)
            kf.update(np.zeros(3))

    t_floor = best_of(floor, repeat).wall
    model30 = FilterModel.from_table(study_scenario("jo2023-16", sources=(
        "gyro_bias", "accel_bias", "gyro_random_walk", "gyro_scale_factor", "gyro_misalignment",
        "accel_scale_factor", "accel_misalignment")).errors, systematic=True)
    t_sys = best_of(lambda: align(data, model30), 1).wall

    class DirectExpm:
        def __init__(self, a_nav, qc):
            self.a_nav, self.qc = a_nav, qc

        def __call__(self, s0, s1, T):
            return discretise(self.a_nav, s0, s1, T, self.qc)

        def block(self, model, T, s0, s1, gg0, gg1, ga0, ga1):
            from alignment.model import coupling
            return self(*coupling(model, s0, s1, gg0, gg1, ga0, ga1), T)

    orig = fine.Discretiser
    fine.Discretiser = DirectExpm
    try:
        t_direct = best_of(lambda: align(data, model), 1).wall
    finally:
        fine.Discretiser = orig

    cmd = _command(data, sc, repeat)
    from rins_cal.moored import load_motion
    from rins_cal.moving_truth import simulate_moving
    moored = simulate_moving(sc, load_motion("moored-5deg-8s"), duration=3600.0)
    align(moored, model, duration=400.0)                               # compile the coarse kernel
    t_moored = best_of(lambda: align(moored, model), max(1, repeat - 1)).wall
    cmd_m = _command(moored, sc, max(1, repeat - 1))

    out = {"samples": data.n, "rate_hz": data.rate_hz, "updates": n_upd, "align_s": t_align,
           "align_median_s": t_align_med, "filterpy_floor_s": t_floor, "expm_per_block_s": t_direct,
           "simulate_s": t_sim, "align_30_states_s": t_sys, "ratio_align_to_floor": t_align / t_floor,
           "ratio_direct_to_align": t_direct / t_align, "samples_per_s": data.n / t_align,
           "target_s": 5.0, "meets_target": t_align < 5.0, "repeat": repeat,
           "command_wall_s": cmd["wall"], "command_cpu_s": cmd["cpu"], "library_same_model_s": cmd["library"],
           "moored_align_s": t_moored, "moored_command_wall_s": cmd_m["wall"], "moored_command_cpu_s": cmd_m["cpu"],
           "moored_library_same_model_s": cmd_m["library"], "python_start_s": cmd["bare"]}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    out = measure(a.repeat)
    t_align, t_align_med, t_floor = out["align_s"], out["align_median_s"], out["filterpy_floor_s"]
    t_direct, t_sys, t_sim = out["expm_per_block_s"], out["align_30_states_s"], out["simulate_s"]
    n_upd, n, rate = out["updates"], out["samples"], out["rate_hz"]
    if a.json:
        json.dump(out, sys.stdout, indent=1)
        print()
    else:
        print(f"1 h alignment, {n} samples at {rate:g} Hz, {n_upd} filter updates (1 s step), "
              f"16-position scheme")
        print(f"  align (best of {a.repeat}):      {t_align:7.3f} s   (median {t_align_med:.3f} s; "
              f"{n / t_align / 1e6:.2f} M samples/s)  target < 5 s: {'met' if t_align < 5 else 'NOT met'}")
        print(f"  filterpy floor (same updates): {t_floor:7.3f} s   align / floor = {t_align / t_floor:.2f}")
        print(f"  expm per block (textbook):     {t_direct:7.3f} s   = {t_direct / t_align:.2f} x align")
        print(f"  30 states (systematic model):  {t_sys:7.3f} s   = {t_sys / t_align:.2f} x align")
        print(f"  simulate the data:             {t_sim:7.3f} s")
        print(f"  rins-cal align (fresh process, default model): {out['command_wall_s']:7.3f} s wall, "
              f"{out['command_cpu_s']:.3f} s CPU; the library call with that model {out['library_same_model_s']:.3f} s"
              f"  target < 5 s: {'met' if out['command_wall_s'] < 5 else 'NOT met'}")
        print(f"  moored base (5 deg, 8 s, lever arm, wave states): {out['moored_align_s']:7.3f} s  "
              f"target < 5 s: {'met' if out['moored_align_s'] < 5 else 'NOT met'}")
        print(f"  rins-cal align, moored (fresh process, default model): {out['moored_command_wall_s']:7.3f} s wall, "
              f"{out['moored_command_cpu_s']:.3f} s CPU; the library call with that model "
              f"{out['moored_library_same_model_s']:.3f} s  target < 5 s: "
              f"{'met' if out['moored_command_wall_s'] < 5 else 'NOT met'}")
        print(f"  a bare Python start (the floor of any command): {out['python_start_s']:.3f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

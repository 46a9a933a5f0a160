"""Throughput of the strapdown mechanization: numba kernel beside the numpy reference.

    PYTHONPATH=. python benchmarks/bench_strapdown.py [--hours 2] [--ref-samples 20000] [--repeat 5]

Both run the same two-subsample step (rins_cal.navigate.navigate and
navigate_reference) on the same dataset, and, where a C compiler exists, the same step
translated to C (``benchmarks/strapdown_c.py``, ``cc -O3 -march=native``), compiled twice and
timed in this run on the same increments, its end state checked against the kernel's: with
the kernel's own arithmetic (``-ffp-contract=off``: the end state equal to the last bit,
the like-for-like comparison) and with the compiler's default contraction into FMA
instructions (different rounding, fewer instructions: the speed plain C code gets). Data:
the paper's scenario (jo2023, 16-position scheme, 100 Hz, every error source of Table 4).
Target: at least 10 million IMU samples a second on one core (100 h at 100 Hz in under 4 s). Times are wall clock, best of
``--repeat``; the machine may be shared, so the ratio measured in the same run is the
robust figure.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from rins_cal import units
from rins_cal.navigate import navigate, navigate_reference
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
from _timing import best_of


def c_reference(data, repeat):
    """The C step beside the bare numba kernel on the same increments, or None without a C
    compiler: ``{"c": (best wall s, end-state differences), "c_fma": (the same),
    "kernel": best wall s}``, ``c`` compiled with the kernel's arithmetic
    (``-ffp-contract=off``), ``c_fma`` with the compiler's default contraction into FMA;
    the differences (quaternion, velocity m/s, latitude/longitude rad, TRMS integral
    relative) are maxima of |C - numba|. The C programs and their input live in a temporary
    folder."""
    import sys
    import subprocess
    import tempfile
    from pathlib import Path

    from rins_cal import earth
    from rins_cal import navigate as nv

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import strapdown_c

    init, k0, n, every, q0, site, _ = nv._prepare(data, None, 1.0)
    h = 1.0 / float(data.rate_hz)
    sc_n, sc_e = nv._error_scales(site)
    irm0 = 1.0 / float(earth.principal_radii(init.lat, init.alt)[0])
    lat_off, lon_off = init.lat - site[0], init.lon - site[1]
    v0 = np.asarray(init.vel_n, dtype=float)
    r20 = (lat_off * sc_n) ** 2 + (lon_off * sc_e) ** 2
    st0 = np.array([q0[0], q0[1], q0[2], q0[3], v0[0], v0[1], v0[0], v0[1], 0.0, 0.0, r20, 0.0, 1.0])
    dth = np.ascontiguousarray(data.dtheta[k0:k0 + n])
    dv = np.ascontiguousarray(data.dv[k0:k0 + n])
    big = n + 10          # no output rows: the bare recursion, as in C
    outs = (np.empty(2), np.empty(2), np.empty(2), np.empty((2, 3)), np.empty((2, 4)), np.empty((2, 2)))

    def kernel():
        st = st0.copy()
        nv._nav_kernel(dth, dv, n, h, st, init.lat, init.alt, irm0, lat_off, lon_off, sc_n, sc_e, big, 0, 0,
                       *outs, 0.0, 0, np.zeros((1, 4)), 1)
        return st

    kernel()
    out = {}
    with tempfile.TemporaryDirectory(prefix="bench_strapdown_") as tmp:
        f = Path(tmp) / "input.bin"
        with open(f, "wb") as fh:
            np.array([n, h, init.lat, init.alt, irm0, lat_off, lon_off, sc_n, sc_e, *st0]).tofile(fh)
            dth.tofile(fh)
            dv.tofile(fh)
        exes = {}
        for key, contract in (("c", False), ("c_fma", True)):
            exes[key] = strapdown_c.build(Path(tmp), contract=contract)
            if exes[key] is None:
                return None
        _t = best_of(kernel, repeat)
        out["kernel"] = _t.wall
        st_k = _t.out
        for key, exe in exes.items():
            r = subprocess.run([str(exe), str(f), str(repeat)], capture_output=True, text=True, check=True)
            vals = [float(x) for x in r.stdout.split()]
            d = np.abs(np.array(vals[1:]) - st_k[:12])
            out[key] = (vals[0], (float(d[:4].max()), float(d[4:8].max()), float(d[8:10].max()),
                                  float(d[11] / abs(st_k[11]))))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=2.0, help="dataset length for the kernel (default 2 h)")
    ap.add_argument("--ref-samples", type=int, default=20000, help="samples for the reference (default 20000)")
    ap.add_argument("--repeat", type=int, default=5, help="repetitions, best kept (default 5)")
    args = ap.parse_args(argv)
    sc = load_scenario("jo2023")
    data = simulate(sc, duration=args.hours * units.HOUR)
    navigate(data, output_step=1.0)                                    # compile / load the cache
    _t = best_of(lambda: navigate(data, output_step=1.0), args.repeat)
    t_k, c_k, res = _t.wall, _t.cpu, _t.out
    n_ref = min(args.ref_samples, data.n)
    _t = best_of(lambda: navigate_reference(data, n_samples=n_ref, output_step=1.0), max(1, args.repeat // 2))
    t_r, c_r, ref = _t.wall, _t.cpu, _t.out
    m = len(ref.time)
    agree = np.abs(ref.pos_err - res.pos_err[:m]).max()
    rate_k = data.n / t_k
    rate_r = n_ref / t_r
    print(f"strapdown mechanization (two-subsample coning/sculling, ENU, WGS-84), {sc.name}: "
          f"{data.n} samples at {data.rate_hz:g} Hz, best of {args.repeat}")
    print("| implementation | samples/s (wall) | samples/s (CPU) | wall time |")
    print("|---|---|---|---|")
    print(f"| numba kernel (`navigate`) | {rate_k / 1e6:.2f} M | {data.n / c_k / 1e6:.2f} M | "
          f"{t_k:.3f} s for {data.n} |")
    print(f"| numpy/Python loop (`navigate_reference`) | {rate_r / 1e3:.2f} k | {n_ref / c_r / 1e3:.2f} k | "
          f"{t_r:.3f} s for {n_ref} |")
    print(f"ratio kernel / reference: {rate_k / rate_r:.0f}x (wall), {c_r / n_ref * data.n / c_k:.0f}x (CPU); "
          f"100 h at 100 Hz (36e6 samples) would take {36e6 / rate_k:.2f} s wall, {36e6 * c_k / data.n:.2f} s CPU; "
          f"kernel and reference agree to {agree:.2e} m over the first {n_ref} samples")
    cref = c_reference(data, args.repeat)
    if cref is None:
        print("C reference: no C compiler (cc, gcc, clang) found; not measured")
    else:
        t_kb = cref["kernel"]
        for key, label in (("c", "C, the same step translated, the kernel's arithmetic (-O3 -march=native "
                                 "-ffp-contract=off)"),
                           ("c_fma", "C, the same, the compiler's default FMA contraction (-O3 -march=native)")):
            print(f"| {label} | {data.n / cref[key][0] / 1e6:.2f} M | - | {cref[key][0]:.3f} s for {data.n} |")
        print(f"| numba kernel alone, no output rows (as the C) | {data.n / t_kb / 1e6:.2f} M | - | "
              f"{t_kb:.3f} s for {data.n} |")
        for key, what in (("c", "the same arithmetic"), ("c_fma", "FMA contraction")):
            t_c, diff = cref[key]
            print(f"numba kernel / C ({what}): {t_c / t_kb:.2f}x the C's samples a second (same inputs, same run); "
                  f"end states differ by: quaternion {diff[0]:.1e}, velocity {diff[1]:.1e} m/s, latitude/longitude "
                  f"{diff[2]:.1e} rad, TRMS integral {diff[3]:.1e} relative")


if __name__ == "__main__":
    main()

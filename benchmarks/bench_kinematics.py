"""Throughput of the simulator's quadrature path (rins_cal.kinematics) against its closed form.

    PYTHONPATH=. python benchmarks/bench_kinematics.py [--hours 1] [--repeat 3] [--threads 2]

The quadrature path integrates the angular rate and specific force along each sample. On a
static base by 3-point Gauss-Legendre (rins_cal.kinematics.quadrature_kernel); on a moored
ship or a turntable base from a block Chebyshev interpolant of the exact physics
(rins_cal.kinematics.cheb_kernel: the physics at the Chebyshev points of blocks of 1-4 s,
the sample integrals and end attitudes from the interpolant, in stops, constant-rate turns
and each phase of a ramped turn), the direct kernel (the physics
at every Gauss-Legendre node and sample end) its reference in the same run. It is timed on:

* (r) the paper's static base with ramped jerk-limited turns and a non-orthogonal inner
  axis (3 deg/s^2, 6 deg/s^3, 5 arcsec);
* (b) the same plus a wobbling, drifting turntable base (bench_simulate's case (b));
* (m) the moored ship ``moored-5deg-8s`` (5 deg roll at 8 s, pitch, yaw, heave, surge,
  sway, 4.5 m lever arm) on the constant-rate table;
* (s) the random sea ``sea-state-4`` (32 sinusoids a channel, 192 in all).

each with the jo2023 errors plus accelerometer white noise (the errors kernel and its 6
normal draws a sample are part of the figure) and, to isolate the kinematics, without
errors. The reference in the same run is the closed-form path (static base, constant-rate
turns) with the same errors. ``--against REV`` also times case (m) with the errors at a git
revision (its own rins_cal from ``git archive``) and at this checkout, each in fresh
processes taking turns (the machine's load alike for both), and compares the outputs. The column "kernel" is the path's kernel alone on one thread
(``QuadraturePath.ideal``), in ns a sample; "direct kernel" the same with
``method="direct"`` (the physics at every node). The data do not depend on ``--threads``.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np
from _timing import best_of
from bench_simulate import RAMPS, wobbling_base, with_vrw

from rins_cal import units
from rins_cal.kinematics import QuadraturePath
from rins_cal.moored import load_motion
from rins_cal.scenario import load_scenario
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import _phase_tables, simulate
from rins_cal.turntable import Turntable


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0, help="simulated duration (default 1 h)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions, best is kept (default 3)")
    ap.add_argument("--threads", type=int, default=2, help="simulator threads (default 2)")
    ap.add_argument("--against", metavar="REV", help="also time case (m) at this git revision and at this checkout "
                                                      "in fresh processes, taking turns")
    args = ap.parse_args(argv)
    sc = load_scenario("jo2023")
    field = sc.field_n()
    duration = args.hours * units.HOUR
    n = int(round(duration * sc.rate_hz))
    table = with_vrw(sc)
    errs = table.draw(sc.seed, 0)
    ramps = Turntable(**RAMPS)
    wobble = wobbling_base(sc)
    cases = [("(r) ramped turns, non-orthogonal axis, static base", ramps, None),
             ("(b) ... and a wobbling, drifting base", ramps, wobble),
             ("(m) moored-5deg-8s", None, load_motion("moored-5deg-8s")),
             ("(s) sea-state-4 (192 sinusoids)", None, load_motion("sea-state-4"))]
    th = args.threads

    def run(errors, tt=None, base=None, d=duration):
        return simulate(sc, errors, duration=d, field_n=field, turntable=tt, base=base, threads=th)

    print(f"quadrature path: {args.hours:g} h at {sc.rate_hz:g} Hz = {n} samples, jo2023 16-position scheme, "
          f"best of {args.repeat}, {th} thread(s); load average at the start "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")
    print("| case | errors | samples/s (wall) | samples/s (CPU) | wall | x closed form | kernel, 1 thread | "
          "direct kernel |")
    print("|---|---|---|---|---|---|---|---|")
    run(errs, d=60.0)
    ref = best_of(lambda: run(errs), args.repeat)
    print(f"| reference: closed form (static base, constant-rate turns) | jo2023 + VRW | {n / ref.wall / 1e6:.2f} M | "
          f"{n / ref.cpu / 1e6:.2f} M | {ref.wall:.3f} s | 1 | | |")
    moored = {}
    for label, tt, base in cases:
        tl = sc.scheme.timeline(duration, turntable=tt)
        for name, e in (("jo2023 + VRW", errs), ("none", SensorErrors())):
            run(e, tt, base, 60.0)
            t = best_of(lambda: run(e, tt, base), args.repeat)
            ker = direct = ""
            if name == "none":
                ker = f"{_kernel_ns(sc, tl, base, field, args.repeat):.0f} ns"
                if base is not None:
                    direct = f"{_kernel_ns(sc, tl, base, field, args.repeat, 'direct', chunks=1):.0f} ns"
            if label.startswith("(m)"):
                moored[name] = n / t.wall
            print(f"| {label} | {name} | {n / t.wall / 1e6:.2f} M | {n / t.cpu / 1e6:.2f} M | {t.wall:.3f} s | "
                  f"{t.wall / ref.wall:.2f} | {ker} | {direct} |")
    if args.against:
        _against(args.against, args.hours, args.repeat, th)
    w = moored["jo2023 + VRW"]
    print(f"target (issue 11): the moored ship (m) with the jo2023 errors at 5 M samples/s wall: "
          f"{'met' if w >= 5e6 else 'NOT met'} ({w / 1e6:.2f} M); load average at the end "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")


_MOORED_AT = """
import sys, time
import numpy as np
from rins_cal import units
from rins_cal.moored import load_motion
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
sc = load_scenario("jo2023")
field = sc.field_n()
errors = sc.errors.__class__(**{**sc.errors.__dict__, "accel_vrw": 0.001 * units.M_PER_S_PER_SQRT_H}).draw(sc.seed, 0)
motion = load_motion("moored-5deg-8s")
duration, repeat, threads, out = float(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
run = lambda d: simulate(sc, errors, duration=d, field_n=field, base=motion, threads=threads)
run(60.0)
wall = float("inf")
for _ in range(repeat):
    t0 = time.perf_counter()
    d = run(duration)
    wall = min(wall, time.perf_counter() - t0)
np.savez(out, dtheta=d.dtheta, dv=d.dv, q_ns=d.q_ns, label=d.label)
print(wall, __import__("rins_cal").__file__)
"""


def _against(rev, hours, repeat, threads, rounds=3):
    """Case (m) with the errors at git revision ``rev`` and at this checkout, each in fresh
    processes (``rounds`` each, taking turns, best of ``repeat`` inside each): the best walls,
    their ratio and the largest differences of the outputs."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    duration = hours * units.HOUR
    n = int(round(duration * load_scenario("jo2023").rate_hz))
    with tempfile.TemporaryDirectory(prefix="bench_kinematics_") as tmp:
        src = Path(tmp) / "rev"
        src.mkdir()
        arch = subprocess.run(["git", "-C", str(root), "archive", rev, "rins_cal"], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(src)], input=arch, check=True)
        best = {"rev": float("inf"), "here": float("inf")}
        for _ in range(rounds):
            for name, path in (("rev", src), ("here", root)):
                out = Path(tmp) / f"{name}.npz"
                r = subprocess.run([sys.executable, "-c", _MOORED_AT, str(duration), str(repeat), str(threads),
                                    str(out)], env=dict(os.environ, PYTHONPATH=str(path)), cwd=tmp, capture_output=True, text=True)
                if r.returncode != 0:
                    raise SystemExit(f"case (m) at {name} failed: {r.stderr[-2000:]}")
                wall, used = r.stdout.split()
                if not Path(used).resolve().is_relative_to(Path(path).resolve()):
                    raise SystemExit(f"the package of {name} was not the one imported ({used})")
                best[name] = min(best[name], float(wall))
        with np.load(Path(tmp) / "rev.npz") as a, np.load(Path(tmp) / "here.npz") as b:
            diff = {k: float(np.abs(a[k] - b[k]).max()) for k in ("dtheta", "dv", "q_ns")}
            same_labels = bool(np.array_equal(a["label"], b["label"]))
    print(f"(m) with the errors, fresh processes taking turns ({rounds} each, best of {repeat} in each): at {rev} "
          f"{n / best['rev'] / 1e6:.2f} M samples/s, here {n / best['here'] / 1e6:.2f} M: "
          f"{best['rev'] / best['here']:.2f}x; outputs differ by at most {diff['dtheta']:.2g} rad, "
          f"{diff['dv']:.2g} m/s, {diff['q_ns']:.2g} in the attitude, labels {'equal' if same_labels else 'DIFFER'}; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _kernel_ns(sc, tl, base, field, repeat, method="auto", m=1 << 16, chunks=4):
    """CPU time of the quadrature kernel alone on one thread, ns a sample, over ``chunks``
    chunks (the first chunk, which makes the path's tables, included)."""
    site = sc.site
    if base is not None and hasattr(base, "with_mean"):
        base = base.with_mean(sc.mat_nb)
    mat_nb = sc.mat_nb
    g = site.g_n
    vecs = np.stack([mat_nb.T @ site.w_ie_n, -mat_nb.T @ g, mat_nb.T @ field, mat_nb.T @ (g / np.linalg.norm(g))])
    lever = np.zeros(3) if base is None else base.lever_b
    integ, q = np.empty((m, 4, 3)), np.empty((m, 4))
    lab, turn = np.empty(m, np.int8), np.empty(m, np.int16)
    best = float("inf")
    for _ in range(max(1, repeat)):
        t0 = time.thread_time()
        qp = QuadraturePath(tl, _phase_tables(tl), base, vecs, mat_nb, lever, site, field, sc.dt, m, 1,
                            method=method)
        for k0 in range(0, chunks * m, m):
            qp.ideal(k0, m, integ, q, lab, turn)
        best = min(best, time.thread_time() - t0)
    return best / (chunks * m) * 1e9


if __name__ == "__main__":
    main()

"""Throughput of the IMU simulator (rins_cal.simulate) with every error source.

    PYTHONPATH=. python benchmarks/bench_simulate.py [--hours 2] [--repeat 3]

The scenario is the paper's (jo2023: 16-position scheme, 100 Hz, every error of Table 4)
with an accelerometer white noise added (0.001 m/s/sqrt(h); the preset has none), so all
error terms, both white noises included, are generated. The reference measured in the
same run is the bare cost of drawing the same white noise with numpy (6 normal numbers
a sample), the floor under any simulator that uses numpy's generator.

The realistic instrument (SPEC "Realistic instrument") is timed beside it: (a) every new
sensor error on the paper's constant-rate table (Gauss-Markov bias instability and rate
random walk on both triads, quantisation of both, accelerometer white noise) plus the
encoder channel, time-stamp jitter and dropped samples: the closed-form path; the processes
are realised in the innovations form (rins_cal.processes: the outputs' exact law, one normal
a sample and axis, the white noise's own), so the sensors take 6 normal draws a sample, not
18, plus 2 for the encoder and a uniform for the jitter; (a') the same with the dithered gyro
quantiser (3 uniforms a sample more); (b) the same on a real table: trapezoidal
jerk-limited turns, a non-orthogonal inner axis and a wobbling, drifting base, which take the
quadrature path (rins_cal.kinematics).

The moving base (SPEC "moored base"): the moored preset ``moored-5deg-8s`` (5 deg roll at
8 s, pitch, yaw, heave, surge, sway, a 4.5 m lever arm) under the same 16-position scheme,
through the one moving-base path (``simulate_moving`` = ``simulate(base=motion)``, the
compiled quadrature path in the local level at the IMU centre), with the preset's errors and
with every new sensor error; the reference in the same run is the plain-numpy dense
kinematics of ``rins_cal.moving_truth.ideal_increments`` (what ``simulate --motion`` ran
before), timed on the first tenth of the run and scaled.

Floors measured in the same run: the normal draws alone, with the simulator's own draws
(rins_cal.pcg: numpy's PCG64 and ziggurat inlined, bit-identical to numpy's): 6 a sample
(both white noises) and case (a)'s own draws (6 normals for the sensors, 2 for the encoder,
1 uniform for the jitter a sample); and, as references, numba calling the Generator a number
at a time (the simulator's draws before rins_cal.pcg), 6 and 18 a sample (18: what white
noise, Gauss-Markov and random walk on both triads took when each process state was drawn,
the floor of the former "every new error" path). The
closed form runs as three chains of steps on two threads (``threads=2``, rins_cal.simulate):
the gyro lane (ideal angle increments, attitude, gyro noise, processes and quantiser, time
stamps), the accelerometer lane (ideal velocity increments, labels, accelerometer noise,
processes and quantiser) and the encoder channel, each step taken by whichever thread is
free; case (a) is also timed on one thread (``threads=1``, the chains' steps one after the
other) in the same run. The data do not depend on it.

Memory: each timing is the best of ``--repeat`` runs that drop their results, so the runs
after the first write into the memory the one before held (rins_cal.buffers, what a Monte
Carlo loop does); case (a) and the moored ship with the preset's errors are also timed with
the pool off (fresh pages every run, which the kernel zeroes at the first touch: a process's
first run) in the same run.

``--against REV`` times the simulator of a git revision and compares the outputs of the plain
case and of case (a) over the first 2 h, saying whether they are bit-identical.
"""
from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np
from _timing import best_of

from rins_cal import units
from rins_cal.buffers import POOL
from rins_cal.scenario import load_scenario
from rins_cal.sensors import run_rng
from rins_cal.simulate import NOISE_STREAM, simulate
from rins_cal.timing import Timing
from rins_cal.turntable import Turntable, TurntableBase


def with_vrw(preset):
    """The preset's error table with an accelerometer white noise of 0.001 m/s/sqrt(h) (the
    paper's table has none), so both white noises are generated."""
    return preset.errors.__class__(**{**preset.errors.__dict__, "accel_vrw": 0.001 * units.M_PER_S_PER_SQRT_H})


#: the real table's turns: trapezoidal, jerk-limited, the inner axis 5 arcsec off orthogonal
RAMPS = dict(accel=3 * units.DEG, jerk=6 * units.DEG, nonorthogonality=5 * units.ARCSEC)


def wobbling_base(preset):
    """A turntable base that drifts (arcsec/h) and wobbles (arcsec, 0.2-0.5 Hz), SPEC's typical figures."""
    return TurntableBase(mat_nb0=preset.mat_nb, drift=[0.5 * units.ARCSEC_PER_H, -0.3 * units.ARCSEC_PER_H, 0.0],
                         amp=[1 * units.ARCSEC, 0.7 * units.ARCSEC, 0.2 * units.ARCSEC], freq=[0.2, 0.35, 0.5])


def case_a(preset, errors):
    """Case (a): the realistic errors on top of ``errors`` and the simulate keywords (encoder,
    jitter, dropped samples) on the paper's constant-rate table."""
    tt = Turntable(encoder=True, encoder_resolution=0.36 * units.ARCSEC, encoder_noise=0.2 * units.ARCSEC)
    return realistic(errors), dict(turntable=tt, timing=Timing(jitter=0.2e-3, drop_rate=1e-5))


def realistic(errors):
    """``errors`` with every new process at navigation-grade values (SPEC's typical figures)."""
    e = errors.__class__(**{**errors.__dict__})
    e.gyro_bi_sigma, e.gyro_bi_tau, e.gyro_rrw = 0.002 * units.DEG_PER_H, 1800.0, 3e-5 * units.DEG_PER_H / 60.0
    e.accel_bi_sigma, e.accel_bi_tau, e.accel_rrw = 10 * units.UG, 1800.0, 0.5 * units.UG / 60.0
    e.gyro_quantum, e.accel_quantum = 1.5 * units.ARCSEC, 1e-5
    e.accel_vrw = 10 * units.UG
    return e


_AT_REVISION = """
import sys, time
import numpy as np
from rins_cal import units
from rins_cal.scenario import load_scenario
preset = load_scenario("jo2023")
from rins_cal.simulate import simulate
field = preset.field_n()
table = preset.errors.__class__(**{**preset.errors.__dict__, "accel_vrw": 0.001 * units.M_PER_S_PER_SQRT_H})
errors = table.draw(preset.seed, 0)
duration, repeat, out = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
simulate(preset, errors, duration=60.0, field_n=field)
wall = cpu = float("inf")
for _ in range(repeat):
    t0, c0 = time.perf_counter(), time.process_time()
    d = simulate(preset, errors, duration=duration, field_n=field)
    wall, cpu = min(wall, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
d = simulate(preset, errors, duration=min(duration, 7200.0), field_n=field)
arrays = dict(dtheta=d.dtheta, dv=d.dv, q_ns=d.q_ns, label=d.label, turn=d.turn)
try:                                   # case (a), where the revision has the realistic instrument
    sys.path.insert(0, sys.argv[4])
    from bench_simulate import case_a
    e_real, kw = case_a(preset, errors)
    d = simulate(preset, e_real, duration=min(duration, 7200.0), field_n=field, **kw)
    arrays.update({"a_" + k: getattr(d, k) for k in ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder")})
    wall_a = cpu_a = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        simulate(preset, e_real, duration=duration, field_n=field, **kw)
        wall_a, cpu_a = min(wall_a, time.perf_counter() - t0), min(cpu_a, time.process_time() - c0)
except Exception as exc:               # an older simulator without these options
    print("case (a) not compared:", exc, file=sys.stderr)
    wall_a = cpu_a = float("nan")
np.savez(out, **arrays)
print(wall, cpu, wall_a, cpu_a)
"""


def at_revision(rev: str, duration: float, repeat: int, tmp):
    """Time the simulator of git revision ``rev`` as a whole: its own rins_cal package
    (``git archive``) in a fresh process, same scenario and errors; returns (wall, cpu, and
    the same for case (a), NaN where the revision cannot simulate it, path of its first 2 h
    of output)."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    src = Path(tmp) / "rev"
    src.mkdir()
    arch = subprocess.run(["git", "-C", str(root), "archive", rev, "rins_cal"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=arch, check=True)
    out = Path(tmp) / "rev.npz"
    env = dict(os.environ, PYTHONPATH=str(src))
    # cwd=tmp: with -c the current folder comes first on sys.path, and it must not be this checkout
    r = subprocess.run([sys.executable, "-c", _AT_REVISION + "\nprint(__import__('rins_cal').__file__)",
                        str(duration), str(repeat), str(out), str(Path(__file__).resolve().parent)],
                       env=env, cwd=str(tmp), capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"the simulator at {rev} failed: {r.stderr[-2000:]}")
    *_, wall, cpu, wall_a, cpu_a, used = r.stdout.split()
    if not Path(used).resolve().is_relative_to(src.resolve()):
        raise SystemExit(f"the revision's package was not the one imported ({used})")
    return float(wall), float(cpu), float(wall_a), float(cpu_a), out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=2.0, help="simulated duration (default 2 h)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions, best is kept (default 3)")
    ap.add_argument("--against", metavar="REV", help="also time the simulator of this git revision (its whole "
                                                      "rins_cal, in a fresh process) and compare the outputs")
    args = ap.parse_args(argv)
    preset = load_scenario("jo2023")
    field = preset.field_n()
    duration = args.hours * units.HOUR
    n = int(round(duration * preset.rate_hz))
    table = with_vrw(preset)
    cases = [("jo2023 preset: every error of Table 4, gyro white noise", preset.errors.draw(preset.seed, 0)),
             ("... plus accelerometer white noise 0.001 m/s/sqrt(h)", table.draw(preset.seed, 0))]
    simulate(preset, cases[1][1], duration=60.0, field_n=field)            # compile / load the cache
    print(f"IMU simulation: {args.hours:g} h at {preset.rate_hz:g} Hz = {n} samples, 16-position scheme, "
          f"best of {args.repeat}")
    print("| case | samples/s (wall) | samples/s (CPU) | wall time |")
    print("|---|---|---|---|")
    rows = {}
    for label, errors in cases:
        _t = best_of(lambda: simulate(preset, errors, duration=duration, field_n=field), args.repeat)
        wall, cpu = _t.wall, _t.cpu
        rows[label] = (wall, cpu)
        print(f"| simulate, {label} | {n / wall / 1e6:.2f} M | {n / cpu / 1e6:.2f} M | {wall:.3f} s |")

    def noise_only():
        rng = run_rng(preset.seed, 0, NOISE_STREAM)
        chunk = 1 << 20
        for k0 in range(0, n, chunk):
            m = min(chunk, n - k0)
            rng.standard_normal((m, 3))
            rng.standard_normal((m, 3))

    def fresh_memory(name, run):
        # the runs after the first reuse the memory of the results they dropped (rins_cal.buffers); a
        # process's first run, or one that keeps every result, has fresh pages, which the kernel zeroes
        was = POOL.enabled
        POOL.enabled = False
        try:
            _t = best_of(run, args.repeat)
        finally:
            POOL.enabled = was
        rows[name + " fresh memory"] = (_t.wall, _t.cpu)
        print(f"| reference: {name} with fresh memory every run (the output pool off: a process's first run) | "
              f"{n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")
        d = run()
        nbytes = sum(a.nbytes for a in (d.dtheta, d.dv, d.q_ns, d.label, d.turn, d.t_stamp, d.encoder)
                     if a is not None)
        del d

        def touch():                    # the same bytes, fresh: the kernel's zeroing at the first touch
            a = np.empty(nbytes, np.uint8)
            a[::4096] = 1

        _t = best_of(touch, args.repeat)
        rows[name + " zeroing"] = (_t.wall, _t.cpu)
        print(f"| floor: {name}'s output pages zeroed, {nbytes / 1e6:.0f} MB fresh (np.empty, a byte a page written) | "
              f"{n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")

    e_real, kw_a = case_a(preset, cases[1][1])
    e_dith = e_real.__class__(**{**e_real.__dict__, "gyro_quantiser": "dithered"})
    encoder = dict(encoder=True, encoder_resolution=0.36 * units.ARCSEC, encoder_noise=0.2 * units.ARCSEC)
    timing = kw_a["timing"]
    base = wobbling_base(preset)
    real_cases = [
        ("(a) every new sensor error, encoder, jitter, drops; constant-rate table", kw_a["turntable"], None, e_real),
        ("(a') ... with the dithered gyro quantiser", kw_a["turntable"], None, e_dith),
        ("(b) ... (a) plus ramped jerk-limited turns, non-orthogonality, base wobble and drift",
         Turntable(**RAMPS, **encoder), base,
         e_real),
    ]
    for label, tt, bs, e_case in real_cases:
        kw = dict(duration=duration, field_n=field, turntable=tt, base=bs, timing=timing)
        simulate(preset, e_case, **{**kw, "duration": 60.0})
        _t = best_of(lambda: simulate(preset, e_case, **kw), args.repeat)
        wall, cpu = _t.wall, _t.cpu
        rows[label] = (wall, cpu)
        rows[label + " load"] = os.getloadavg()[0]
        print(f"| simulate, {label} | {n / wall / 1e6:.2f} M | {n / cpu / 1e6:.2f} M | {wall:.3f} s |")
        if label.startswith("(a)"):
            _t = best_of(lambda: simulate(preset, e_case, threads=1, **kw), args.repeat)
            rows["(a) one thread"] = (_t.wall, _t.cpu)
            print(f"| reference: (a) on one thread (threads=1: the two lanes one after the other) | "
                  f"{n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")
            fresh_memory("(a)", lambda: simulate(preset, e_case, **kw))

    # ---- the moving base
    from rins_cal.moored import load_motion
    from rins_cal.moving_truth import ideal_increments, simulate_moving

    motion = load_motion("moored-5deg-8s")
    moving_cases = [("(m) moored-5deg-8s, jo2023 errors + accelerometer noise", cases[1][1]),
                    ("(m) moored-5deg-8s, every new sensor error", e_real)]
    for label, errors in moving_cases:
        simulate_moving(preset, motion, errors, duration=60.0)
        _t = best_of(lambda: simulate_moving(preset, motion, errors, duration=duration), args.repeat)
        wall, cpu = _t.wall, _t.cpu
        rows[label] = (wall, cpu)
        print(f"| simulate, {label} | {n / wall / 1e6:.2f} M | {n / cpu / 1e6:.2f} M | {wall:.3f} s |")
        if errors is cases[1][1]:
            fresh_memory("(m)", lambda: simulate_moving(preset, motion, errors, duration=duration))
    n_ref = n // 10
    tl = preset.scheme.timeline(duration)
    m_ref = motion.with_mean(preset.mat_nb)
    _t = best_of(lambda: ideal_increments(m_ref, preset.site, n_ref, preset.rate_hz, tl), 1)
    wall_np, cpu_np = _t.wall, _t.cpu
    rows["numpy moving"] = (wall_np * n / n_ref, cpu_np * n / n_ref)
    print(f"| reference: moving_truth.ideal_increments (plain numpy dense kinematics, the former "
          f"simulate --motion), first tenth scaled | {n_ref / wall_np / 1e6:.2f} M | {n_ref / cpu_np / 1e6:.2f} M | "
          f"{wall_np * n / n_ref:.3f} s |")

    import numba

    from rins_cal import pcg

    floors = {}

    @numba.njit(nogil=True)
    def _draws(src, k, u, out):
        # k normals and u uniforms a sample, in blocks of pcg.DRAW_BLOCK samples (as the simulator's kernels
        # draw), summed; ``src`` a stream's state (rins_cal.pcg, the simulator's draws) or the
        # Generator itself (numba calling it a number at a time, the draws before rins_cal.pcg):
        # the same code but for the draw
        z = np.empty(pcg.DRAW_BLOCK * k)
        v = np.empty(pcg.DRAW_BLOCK * max(u, 1))
        for i0 in range(0, out.shape[0], pcg.DRAW_BLOCK):
            nb = min(pcg.DRAW_BLOCK, out.shape[0] - i0)
            pcg.fill(src, True, z, k * nb)
            if u:
                pcg.fill(src, False, v, u * nb)
            for i in range(nb):
                acc = 0.0
                for c in range(k):
                    acc += z[k * i + c]
                out[i0 + i] = acc + (v[i] if u else 0.0)

    sink = np.empty(n)
    gen = lambda: run_rng(preset.seed, 0, NOISE_STREAM)  # noqa: E731
    for src in (pcg.stream(gen()), gen()):
        _draws(src, 8, 1, sink[:10])
        _draws(src, 6, 0, sink[:10])
        _draws(src, 18, 0, sink[:10])
    _t = best_of(lambda: _draws(pcg.stream(gen()), 8, 1, sink), args.repeat)
    floors["a"] = _t.wall
    print(f"| floor: case (a)'s draws alone (8 normals and 1 uniform a sample, rins_cal.pcg as the simulator), one "
          f"thread | {n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")
    for k in (6, 18):
        _t = best_of(lambda: _draws(pcg.stream(gen()), k, 0, sink), args.repeat)
        floors[k] = _t.wall
        print(f"| floor: the simulator's normal draws alone (rins_cal.pcg), {k} a sample, one thread | "
              f"{n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")
        _t = best_of(lambda: _draws(gen(), k, 0, sink), args.repeat)
        floors[f"gen{k}"] = _t.wall
        print(f"| reference: the same calling the Generator (the draws before rins_cal.pcg), {k} a sample, one thread | "
              f"{n / _t.wall / 1e6:.2f} M | {n / _t.cpu / 1e6:.2f} M | {_t.wall:.3f} s |")

    _t = best_of(noise_only, args.repeat)
    wall_ref, cpu_ref = _t.wall, _t.cpu
    print(f"| reference: numpy white noise alone, 6 normals a sample | {n / wall_ref / 1e6:.2f} M | "
          f"{n / cpu_ref / 1e6:.2f} M | {wall_ref:.3f} s |")
    if args.against:
        with tempfile.TemporaryDirectory(prefix="bench_simulate_") as tmp:
            wall_old, cpu_old, wall_old_a, cpu_old_a, out = at_revision(args.against, duration, args.repeat, tmp)
            errors = cases[1][1]
            a = simulate(preset, errors, duration=min(duration, 7200.0), field_n=field)
            a_real = simulate(preset, e_real, duration=min(duration, 7200.0), field_n=field, **kw_a)

            def compare(x, b, prefix, keys):
                same = {k: (getattr(x, k).shape == b[prefix + k].shape and getattr(x, k).tobytes()
                            == b[prefix + k].tobytes()) for k in keys}
                dmax = (max(float(np.abs(x.dtheta - b[prefix + "dtheta"]).max()),
                            float(np.abs(x.dv - b[prefix + "dv"]).max())),
                        float(np.abs(x.q_ns - b[prefix + "q_ns"]).max())) \
                    if x.dtheta.shape == b[prefix + "dtheta"].shape else (float("nan"), float("nan"))
                return same, dmax

            with np.load(out) as b:
                diff, dmax = compare(a, b, "", ("dtheta", "dv", "q_ns", "label", "turn"))
                diff_a = compare(a_real, b, "a_", ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder")) \
                    if "a_dtheta" in b.files else None
        print(f"| simulate at {args.against} (its own package, fresh process), {cases[1][0]} | "
              f"{n / wall_old / 1e6:.2f} M | {n / cpu_old / 1e6:.2f} M | {wall_old:.3f} s |")
        print(f"| simulate at {args.against} (its own package, fresh process), {real_cases[0][0]} | "
              f"{n / wall_old_a / 1e6:.2f} M | {n / cpu_old_a / 1e6:.2f} M | {wall_old_a:.3f} s |")
        def verdict(d, m):
            return ("bit-identical" if all(d.values()) else
                    f"DIFFER (members {', '.join(k for k, v in d.items() if not v)}; max |difference| of the "
                    f"increments {m[0]:.3g}, of the attitude quaternions {m[1]:.3g})")

        print(f"speed-up against {args.against}: {wall_old / rows[cases[1][0]][0]:.2f}x (wall), "
              f"{cpu_old / rows[cases[1][0]][1]:.2f}x (CPU); outputs over the first 2 h: plain case "
              + verdict(diff, dmax) + "; case (a) "
              + (verdict(*diff_a) if diff_a is not None else "not compared (the revision cannot simulate it)"))
        wa, ca = rows[real_cases[0][0]]
        print(f"case (a) against {args.against}: {wall_old_a / wa:.2f}x (wall), {cpu_old_a / ca:.2f}x (CPU)")
    t_tl = best_of(lambda: preset.scheme.timeline(100 * units.HOUR), 3).wall
    line = f"scheme timeline for 100 h ({len(preset.scheme.timeline(100 * units.HOUR))} segments): {t_tl:.3f} s"
    print(line)
    last = rows[cases[1][0]][0]
    print(f"with both white noises simulate costs {last / wall_ref:.2f}x drawing its noise; 100 h at 100 Hz "
          f"would take {36e6 * last / n:.1f} s")
    for label, *_ in real_cases:
        w = rows[label][0]
        print(f"{label.split(')')[0]}): {w / last:.2f}x the plain path's time, {w / wall_ref:.2f}x drawing the plain "
              f"path's noise; target 5 M samples/s: {'met' if n / w >= 5e6 else 'NOT met'} ({n / w / 1e6:.2f} M, "
              f"load {rows[label + ' load']:.2f})")
    wa, ca = rows[real_cases[0][0]]
    w1, c1 = rows["(a) one thread"]
    print(f"(a) against its references in this run: {w1 / wa:.2f}x faster than on one thread (CPU {ca / c1:.2f}x "
          f"the one thread's), {wa / floors['a']:.2f}x the time of its draws alone on one thread; the target 5 M "
          f"samples/s is {n / 5e6:.3f} s for these {n} samples: {'met' if n / wa >= 5e6 else 'NOT met'} "
          f"({wa:.3f} s, {n / wa / 1e6:.2f} M samples/s wall, {n / ca / 1e6:.2f} M CPU)")
    for name in ("(a)", "(m)"):
        wf, wz = rows[name + " fresh memory"][0], rows[name + " zeroing"][0]
        print(f"{name} with fresh memory every run (a process's first run): {n / wf / 1e6:.2f} M samples/s "
              f"({wf:.3f} s), of which its pages' zeroing alone {wz:.3f} s: {n / (wf - wz) / 1e6:.2f} M samples/s "
              f"without that floor")
    w_np = rows["numpy moving"][0]
    for label, _ in moving_cases:
        w = rows[label][0]
        print(f"{label}: {w_np / w:.1f}x faster than the numpy dense kinematics; target 5 M samples/s: "
              f"{'met' if n / w >= 5e6 else 'NOT met'} ({n / w / 1e6:.2f} M)")
    print(f"floors, one thread: 6 normal draws a sample {n / floors[6] / 1e6:.2f} M samples/s inlined (rins_cal.pcg), "
          f"{n / floors['gen6'] / 1e6:.2f} M calling the Generator ({floors['gen6'] / floors[6]:.2f}x the time); 18: "
          f"{n / floors[18] / 1e6:.2f} M and {n / floors['gen18'] / 1e6:.2f} M ({floors['gen18'] / floors[18]:.2f}x); "
          f"case (a) against the 18-normal floor calling the Generator (the former every-new-error path's draws): "
          f"{floors['gen18'] / rows[real_cases[0][0]][0]:.2f}x")
    print(f"load average during the run: {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores")

if __name__ == "__main__":
    main()

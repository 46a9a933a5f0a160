"""Benchmark: the strapdown kernel on a moving base beside the static base, same run.

    PYTHONPATH=. python benchmarks/bench_moving.py [--hours 1] [--repeat 3]

Data: the paper's scenario at 100 Hz on the ``moored-5deg-8s`` motion from the
independent truth generator (``rins_cal.moving_truth``), and the same scenario static
from the simulator. Timed: ``navigate`` on the moored data without its truth (the kernel alone:
what a user's moored record costs), with the true track and the vertical channel held,
with the true track (position
error against the moving truth and the vertical reference: the kernel plus the track's
exact kinematics, compiled, chunk by chunk; held: the track at the update ends only),
and on the static data (the same kernel: the reference of the run). Target: at least
5 M samples/s for the moving-base kernel. The truth generator's own rate is reported
for scale (it is a validation reference, not the production simulator).
"""
from __future__ import annotations

import argparse
import time

from rins_cal import units
from rins_cal.moored import load_motion
from rins_cal.moving_truth import simulate_moving
from rins_cal.navigate import navigate
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
from _timing import best_of


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    sc = load_scenario("jo2023")
    dur = a.hours * units.HOUR
    t = time.perf_counter()
    moored = simulate_moving(sc, load_motion("moored-5deg-8s"), duration=dur)
    t_gen = time.perf_counter() - t
    static = simulate(sc, duration=dur)
    from dataclasses import replace
    record = replace(moored, meta={k: v for k, v in moored.meta.items() if k != "motion"})   # a user's record
    navigate(record, output_step=1.0)
    t_rec = best_of(lambda: navigate(record, output_step=1.0), a.repeat).wall
    t_held = best_of(lambda: navigate(moored, output_step=1.0), max(1, a.repeat - 1)).wall
    t_static = best_of(lambda: navigate(static, output_step=1.0), a.repeat).wall
    t_ref = best_of(lambda: navigate(moored, output_step=1.0, vertical="reference"), max(1, a.repeat - 1)).wall
    n = moored.n
    print(f"strapdown on a moving base, {n} samples at {sc.rate_hz:g} Hz ({a.hours:g} h), best of {a.repeat}")
    print("| run | time [s] | samples/s |")
    print("|---|---|---|")
    print(f"| moored record, no truth (the kernel) | {t_rec:.3f} | {n / t_rec / 1e6:.2f} M |")
    print(f"| moored, true track, vertical held | {t_held:.3f} | {n / t_held / 1e6:.2f} M |")
    print(f"| static (same kernel, same run) | {t_static:.3f} | {n / t_static / 1e6:.2f} M |")
    print(f"| moored, true track + vertical reference | {t_ref:.3f} | {n / t_ref / 1e6:.2f} M |")
    print(f"| truth generator (reference data) | {t_gen:.3f} | {n / t_gen / 1e3:.1f} k |")
    print(f"moving-base kernel: {'meets' if n / t_rec >= 5e6 else 'does NOT meet'} 5 M samples/s here; "
          f"moored record / static time = {t_rec / t_static:.2f} (same kernel; the machine may be shared)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: the strapdown on a moving base, measured directly beside the static kernel in the same run.

    PYTHONPATH=. python benchmarks/bench_moving.py [--hours 1] [--repeat 3]

Data: the paper's scenario at 100 Hz on the ``moored-5deg-8s`` motion from the
independent truth generator (``rins_cal.moving_truth``), and the same scenario static
from the simulator. Timed, each as ``navigate(..., output_step=1.0)`` on the whole record
(best of ``--repeat``, wall and CPU time of this process):

* moored record, no truth track: a user's moored record (its motion removed): the
  strapdown kernel alone on moving-base increments;
* moored, true track, vertical held (``navigate``'s default on moving-base data with its
  motion): the kernel plus the IMU's exact track (compiled, chunk by chunk, at the update
  ends) for the position error against the truth;
* moored, true track + vertical reference (``vertical="reference"``, the validation
  mode of the horizontal mechanisation): the track at every sample, height and v_U from it;
* static: the same kernel on static data, the reference of the run.

Target (issue 11): the moving-base strapdown at least 5 M samples/s; each moving-base row
says met or NOT met from its own measured rate (wall clock; the CPU rate is printed
beside it: on a shared machine the wall rate drops with the load). The truth generator's
own rate is reported for scale (it is a validation reference, not the production
simulator). Exit status 0 whatever the verdicts (a report, not a test).
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

from rins_cal import units
from rins_cal.moored import load_motion
from rins_cal.moving_truth import simulate_moving
from rins_cal.navigate import navigate
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
from _timing import best_of

#: the issue's target for the moving-base strapdown, samples a second
TARGET = 5e6


def measure(hours: float = 1.0, repeat: int = 3) -> dict:
    """Times (s, wall and CPU) of the four runs and of the truth generator, samples."""
    sc = load_scenario("jo2023")
    dur = hours * units.HOUR
    t = time.perf_counter()
    moored = simulate_moving(sc, load_motion("moored-5deg-8s"), duration=dur)
    t_gen = time.perf_counter() - t
    static = simulate(sc, duration=dur)
    record = replace(moored, meta={k: v for k, v in moored.meta.items() if k != "motion"})     # a user's record
    runs = {"record": lambda: navigate(record, output_step=1.0),
            "held": lambda: navigate(moored, output_step=1.0),
            "reference": lambda: navigate(moored, output_step=1.0, vertical="reference"),
            "static": lambda: navigate(static, output_step=1.0)}
    for fn in runs.values():            # compile / load the caches
        fn()
    out = {"samples": moored.n, "rate_hz": sc.rate_hz, "hours": hours, "repeat": repeat, "generator_s": t_gen}
    for name, fn in runs.items():
        out[name] = best_of(fn, repeat)
    out["load"] = os.getloadavg()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    out = measure(a.hours, a.repeat)
    n = out["samples"]
    st = out["static"]
    print(f"strapdown on a moving base, {n} samples at {out['rate_hz']:g} Hz ({a.hours:g} h), best of {a.repeat}, "
          f"load average {out['load'][0]:.2f} {out['load'][1]:.2f} {out['load'][2]:.2f} (at the end)")
    print("| run | wall [s] | samples/s (wall) | samples/s (CPU) | / static | >= 5 M samples/s |")
    print("|---|---|---|---|---|---|")
    rows = (("record", "moored record, no truth track (the kernel)"), ("held", "moored, true track, vertical held"),
            ("reference", "moored, true track + vertical reference"), ("static", "static (same kernel, same run)"))
    for key, label in rows:
        tm = out[key]
        verdict = "(reference)" if key == "static" else ("met" if n / tm.wall >= TARGET else "NOT met")
        print(f"| {label} | {tm.wall:.3f} | {n / tm.wall / 1e6:.2f} M | {n / tm.cpu / 1e6:.2f} M | "
              f"{tm.wall / st.wall:.2f} | {verdict} |")
    print(f"| truth generator (reference data) | {out['generator_s']:.3f} | {n / out['generator_s'] / 1e3:.1f} k | - | - | "
          f"- |")
    met = [label for key, label in rows[:3] if n / out[key].wall >= TARGET]
    print(f"moving-base strapdown, measured in this run: {len(met)} of 3 moving-base runs at >= 5 M samples/s "
          f"(wall); the static kernel beside them {n / st.wall / 1e6:.2f} M samples/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

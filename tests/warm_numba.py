"""Compile (and so write to numba's on-disk cache) the kernels the default suite needs late,
in a second process while the suite's first tests run: on a clean clone the suite otherwise
compiles every kernel cold in its one process (about half its time on CI's 2 cores).

Started by ``conftest.py`` when a large session starts with a cold cache (see
:func:`conftest.pytest_collection_finish`); ``RINS_CAL_TEST_WARMUP=0`` turns it off. The
calls are small versions of what the tests do (same dtypes, layouts and flags, hence the
same specialisations); a kernel this process has not finished when a test needs it is
compiled by the test as before, so nothing here changes a result, only when a compile
happens. Run alone: ``python tests/warm_numba.py`` (prints each step and its time).

The first tests (``test_alignment.py``) compile the static simulator's chain themselves;
the steps here leave it alone until the end, so the two processes do not compile the same
kernels at the same time.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _alignment():
    """The strapdown, the fine filter (with and without the systematic states) and the
    navigator, on the shipped calibration dataset (test_alignment)."""
    from alignment import FilterModel, align
    from rins_cal.dataset import read_dataset
    from rins_cal.navigate import navigate
    from rins_cal.scenario import load_scenario

    errors = load_scenario("jo2023").errors
    d = read_dataset(ROOT / "datasets" / "cal-dwell-zyy-coil-1hz.npz")
    align(d, FilterModel.from_table(errors), block=10.0, duration=1800.0)
    align(d, FilterModel.from_table(errors, systematic=True, fold=True), block=10.0, duration=1800.0)
    navigate(d)


def _wait_for_static_simulator(timeout: float = 240.0) -> None:
    """Until the suite's first tests have written the noise kernels the simulators share
    (rins_cal.processes) to the cache, so both processes do not compile them at once."""
    t0 = time.monotonic()
    while not list((ROOT / "rins_cal" / "__pycache__").glob("processes.triad_kernel-*.nbi")):
        if time.monotonic() - t0 > timeout:
            return
        time.sleep(2.0)


def _moving_base():
    """The moving-base simulator (rins_cal.kinematics: one-pass and Chebyshev kernels, the
    error kernels) and the navigator on its data (test_alignment_moored, test_moored)."""
    import numpy as np

    from alignment.moored_study import sway_motion
    from alignment.study import study_scenario
    from rins_cal import units
    from rins_cal.moored import load_motion
    from rins_cal.moving_truth import simulate_moving
    from rins_cal.navigate import navigate
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import SensorErrors
    from rins_cal.simulate import simulate
    from rins_cal.turntable import Turntable

    sc = study_scenario("jo2023-16", rate_hz=10.0)
    d = simulate_moving(sc, sway_motion(1.0, 5.0), run=1, duration=60.0)
    navigate(d, vertical="reference")
    d.dtheta.setflags(write=False)       # as read from a file by the CLI
    d.dv.setflags(write=False)
    navigate(d, vertical="reference")
    sc = load_scenario("jo2023").with_(rate_hz=10.0)
    mot = load_motion("sea-state-4")
    tt = Turntable(accel=3 * units.DEG, jerk=6 * units.DEG, nonorthogonality=5 * units.ARCSEC)
    simulate(sc, SensorErrors(), base=mot.with_mean(sc.mat_nb), duration=60.0,
             timeline=sc.scheme.timeline(60.0, turntable=tt), field_n=np.array([2e-5, 3e-5, -4e-5]))
    e = sc.errors.draw(sc.seed, 1)
    e.accel_vrw, e.gyro_bi_sigma, e.gyro_bi_tau = 1e-4, 1e-8, 100.0
    simulate(sc, e, duration=20.0, base=mot, threads=2)


def _moving_linear():
    """The moving-base linear model (rins_cal.linear.moving, test_moored_linear)."""
    from rins_cal.linear.moving import MovingLinearEngine
    from rins_cal.moored import MooredMotion, load_motion
    from rins_cal.scenario import load_scenario

    sc = load_scenario("jo2023")
    MovingLinearEngine(sc, MooredMotion({}), duration=600.0, output_step=60.0, step=0.25).sensitivity()
    MovingLinearEngine(sc, load_motion("moored-5deg-8s"), duration=600.0, output_step=60.0, step=0.25).sensitivity()


def _budget():
    """The static linear engine's kernels with processes and noise (test_budget_*)."""
    from rins_cal import units
    from rins_cal.budget import run_budget
    from rins_cal.scenario import load_scenario

    sc = load_scenario("realistic-rlg").with_(duration=2 * units.HOUR)
    run_budget(sc, sources=["gyro_random_walk", "gyro_bias_instability", "gyro_quantisation", "geomagnetic",
                            "all"], runs=2, runs_per_task=2)


def _realistic():
    """The realistic instrument (turntable ramps, encoder, timing) through the simulator."""
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import SensorErrors
    from rins_cal.simulate import simulate

    sc = load_scenario("realistic-rlg").with_(rate_hz=10.0)
    simulate(sc, SensorErrors(), duration=120.0)
    simulate(sc, sc.errors.draw(sc.seed, 1), duration=120.0)


#: in the order the suite needs them (test files run alphabetically)
STEPS = (_alignment, _budget, _moving_linear, _wait_for_static_simulator, _moving_base, _realistic)


def main() -> int:
    for step in STEPS:
        t0 = time.perf_counter()
        try:
            step()
        except Exception as exc:          # an API that changed: the suite compiles that kernel itself
            print(f"{step.__name__}: {type(exc).__name__}: {exc}", flush=True)
            continue
        print(f"{step.__name__}: {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

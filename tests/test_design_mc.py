"""Monte Carlo confirmation of a design (slow): simulate the designed and the shipped
procedure for the same IMUs (error draw and noise stream k for IMU k), fit each dataset with
``rins_cal.fit``, compensate, and compare the after-calibration mission error.

The assertion that matters is one-sided and paired: on the same IMUs the designed
procedure's mean square is lower by more than two standard errors of the per-IMU difference
(a gain that is not there passes with about 2 % probability); pairing removes the part of
the IMU-to-IMU spread the two procedures share (the same large errors hurt both), which a
plain comparison of the two means would count as noise. The second check is against the
design's bound, two-sided (the fit must achieve what the design predicts, no worse, no better).

    RINS_DESIGN_MC_RUNS=50 RINS_DESIGN_MC_OUT=docs/figures/procedure-design-mc.json \
        nice -n 10 pytest -m slow tests/test_design_mc.py::test_designed_procedure_beats_the_shipped_one_in_monte_carlo -s
"""
import json
import math
import os

import numpy as np
import pytest

from rins_cal import units
from rins_cal.fit import design as D
from rins_cal.fit.estimate import fit
from rins_cal.procedure import load_procedure, simulate_procedure
from rins_cal.scenario import load_scenario
from rins_cal.sensors import PARAM_BLOCKS, to_vector

RUNS = int(os.environ.get("RINS_DESIGN_MC_RUNS", "50"))
HOURS = 10.0          # mission length of the check (the moment matrix of a shorter mission is quick)
#: where the per-IMU results go (JSON), for docs/procedure-design.md (python -m rins_cal.fit.design_doc reads it)
OUT = os.environ.get("RINS_DESIGN_MC_OUT")


def _imu_ms(procedure, k, seed, M, M_ell):
    """Mean square of IMU k after the fit's compensation: theta_res^T M theta_res plus the
    first-order effect of the fitted T_th (as rins_cal.fit.after); the initial attitude is
    the mission alignment's, not the calibration's, and is left out. IMU k has the error
    draw k and the noise stream k (the same IMUs for every procedure: a paired comparison)."""
    sc = load_scenario("jo2023").with_(rate_hz=1.0)
    tb = PARAM_BLOCKS["thermal"]
    truth = sc.errors.draw(seed, k)
    data = simulate_procedure(sc, procedure, truth, run=k)
    res = fit(data)
    r = to_vector(truth) - res.theta
    r[PARAM_BLOCKS["init_att"]] = 0.0
    g = to_vector(truth)[tb]
    dl = math.log(res.tau / truth.thermal_tau)
    return float(r @ M @ r) + dl * dl * float(g @ M_ell @ g), bool(res.tau_estimated)


def _mission_ms(procedures, mm, runs, seed=7):
    """Per-IMU mean squares of every procedure (lists in procedure order), the IMUs in
    worker processes (two on a 2-core machine; the numbers do not depend on the scheduling)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    jobs = [(i, k) for k in range(runs) for i in range(len(procedures))]
    out = [[None] * runs for _ in procedures]
    workers = max(1, min(int(os.environ.get("RINS_DESIGN_MC_WORKERS", "2")), os.cpu_count() or 1))
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_imu_ms, procedures[i], k, seed, mm.M, mm.M_ell): (i, k) for i, k in jobs}
        for f, (i, k) in futs.items():
            out[i][k] = f.result()
    return [(np.array([v[0] for v in o]), [v[1] for v in o]) for o in out]


@pytest.mark.slow
def test_designed_procedure_beats_the_shipped_one_in_monte_carlo():
    sc = load_scenario("jo2023").with_(rate_hz=1.0)
    shipped = load_procedure("dwell-zyy-coil")
    scaled = D.with_durations(shipped, D.structure_of(shipped).durations * 0.5)   # about 9 h
    hours = scaled.duration / units.HOUR
    res = D.optimise_durations(scaled, scaled.estimate, kind="mission", group="stop", coil_max=2 * units.GAUSS)
    designed = res.procedure
    assert designed.duration == pytest.approx(scaled.duration, abs=1.0)
    mm = D.mission_moments(sc, None, HOURS)
    pred = {}
    for name, p in (("designed", designed), ("shipped", scaled)):
        dz = D.Design(p.estimate)
        cr = D.make_criterion(dz, "mission", hours=HOURS)
        pred[name] = cr.value(D._inv(dz.info(D.structure_of(p)))) - mm.white
    (ms_d, tau_d), (ms_s, tau_s) = _mission_ms([designed, scaled], mm, RUNS)
    diff = ms_s - ms_d                                   # paired: the same IMUs
    se_diff = diff.std(ddof=1) / math.sqrt(RUNS)
    se = {n: ms.std(ddof=1) / math.sqrt(RUNS) for n, ms in (("designed", ms_d), ("shipped", ms_s))}
    nm = units.NM
    summary = {"runs": RUNS, "procedure_hours": hours, "mission_hours": HOURS, "seed": 7,
               "trms_nm": {"designed": math.sqrt(ms_d.mean()) / nm, "shipped": math.sqrt(ms_s.mean()) / nm},
               "bound_nm": {k: math.sqrt(v) / nm for k, v in pred.items()},
               "mean_square_nm2": {"designed": ms_d.mean() / nm ** 2, "shipped": ms_s.mean() / nm ** 2},
               "se_nm2": {k: v / nm ** 2 for k, v in se.items()},
               "paired_gain_nm2": diff.mean() / nm ** 2, "paired_gain_se_nm2": se_diff / nm ** 2,
               "paired_z": diff.mean() / se_diff if se_diff > 0 else float("inf"),
               "designed_better_fraction": float(np.mean(diff > 0)),
               "per_imu_ms_nm2": {"designed": (ms_d / nm ** 2).tolist(), "shipped": (ms_s / nm ** 2).tolist()},
               "tau_estimated": {"designed": tau_d, "shipped": tau_s}}
    if OUT:
        with open(OUT, "w") as f:
            json.dump(summary, f, indent=1)
    print(f"\n{RUNS} IMUs, {hours:.2f} h procedures, {HOURS:g} h mission TRMS after calibration [nm]: "
          f"designed {summary['trms_nm']['designed']:.4f} (bound {summary['bound_nm']['designed']:.4f}), "
          f"shipped {summary['trms_nm']['shipped']:.4f} (bound {summary['bound_nm']['shipped']:.4f}); "
          f"paired gain in mean square {summary['paired_gain_nm2']:.4g} +- {summary['paired_gain_se_nm2']:.2g} nm^2 "
          f"(z = {summary['paired_z']:.2f})")
    # the gain is real: on the same IMUs the designed procedure's after-calibration mean
    # square is smaller, by more than twice the standard error of the paired difference
    # (one-sided, ~2.3 % false-pass probability if there were no gain)
    assert diff.mean() > 2.0 * se_diff, summary["paired_gain_nm2"]
    # and the fit achieves its bound, neither worse (the design would promise what the fit does
    # not deliver) nor better (the bound would be pessimistic and the design would chase the wrong
    # terms): within 15 % plus three standard errors of RUNS IMUs. (Measured with 50 IMUs: -0.06
    # and +0.38 standard errors from the bound; the T_th term of the bound is under 2 % of it, so
    # the fit holding T_th at its prior in some IMUs does not separate the two.)
    for name, ms in (("designed", ms_d), ("shipped", ms_s)):
        assert abs(ms.mean() - pred[name]) < pred[name] * 0.15 + 3 * se[name], (name, ms.mean(), pred[name],
                                                                                  se[name], hours)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["jo2023-16-long", "dwell-zyy", "dwell-zyy-coil", "multi-64", "classic-18"])
def test_a_designed_sequence_beats_every_shipped_procedure_at_equal_time(name):
    shipped = load_procedure(name)
    hours = shipped.duration / units.HOUR
    dz = D.Design(shipped.estimate)
    cr = D.make_criterion(dz, "mission")
    theirs = cr.value(D._inv(dz.info(D.structure_of(shipped))))
    res = D.design_sequence("gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, magnetic:full, accel_bias, "
                            "accel_scale:yz, accel_misalign:yz", fixture=shipped.fixture, total_hours=hours,
                            coil_max=2 * units.GAUSS, max_seconds=30, passes=1)
    assert res.procedure.duration == pytest.approx(shipped.duration, rel=1e-6)
    assert res.after < theirs

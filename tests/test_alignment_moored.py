"""Alignment on a moored, swaying base: inertial-frame coarse alignment against its
analytic bound, the fine filter with lever-arm and wave states, the CLI."""
import math

import numpy as np
import pytest

from alignment import FilterModel, align
from alignment.coarse import coarse_align, inertial_accuracy
from alignment.gimbal import site_from_meta, timeline_from_meta
from alignment.model import Discretiser, coupling, nav_matrix
from alignment.moored_study import sway_motion
from alignment.study import study_scenario
from rins_cal import units
from rins_cal.cli import main as cli_main
from rins_cal.moving_truth import simulate_moving
from rins_cal.rotation import quat_to_mat
from alignment.attitude import phi_between


@pytest.mark.parametrize("amp, period", [(1.0, 5.0), (5.0, 8.0), (10.0, 15.0)])
def test_inertial_coarse_within_its_analytic_bound(amp, period):
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    mot = sway_motion(amp, period)
    d = simulate_moving(sc, mot, run=1, duration=300.0)
    tl, site = timeline_from_meta(d.meta), site_from_meta(d.meta)
    truth = quat_to_mat(np.array(d.meta["truth"]["q_ns0"]))
    c = coarse_align(d, tl, site, 300.0, method="auto")
    assert c.method == "inertial"
    err = phi_between(c.mat_ns0, truth)
    # the bound: the motion's worst phase plus the sensor terms at the run's own (3-sigma) biases
    acc = inertial_accuracy(site, 300.0, 10.0, mot, 3 * sc.errors.gyro_bias, 3 * sc.errors.accel_bias)
    assert np.abs(err[:2]).max() < acc["tilt"]
    assert abs(err[2]) < acc["heading"]
    # levelling and gyrocompassing fail under the same sway (the mean rate is the rolling's)
    if amp >= 5:
        cs = coarse_align(d, tl, site, 300.0, method="static")
        assert abs(phi_between(cs.mat_ns0, truth)[2]) > 10 * abs(err[2])


def test_fused_block_transition_equals_the_python_steps():
    sc = study_scenario("jo2023-16", sources=("gyro_bias", "accel_bias", "gyro_random_walk", "gyro_scale_factor",
                                              "gyro_misalignment", "accel_scale_factor", "accel_misalignment",
                                              "thermal_gradient"))
    model = FilterModel.from_table(sc.errors, systematic=True, fold=True)
    rng = np.random.default_rng(3)
    s0, s1 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    gg, ga = rng.normal(size=(2, 3, 3, 3)), rng.normal(size=(2, 3, 3, 3))
    disc = Discretiser(nav_matrix(sc.site), model.process_density())
    p1, q1 = disc(*coupling(model, s0, s1, gg[0], gg[1], ga[0], ga[1]), 1.0)
    p2, q2 = disc.block(model, 1.0, s0, s1, gg[0], gg[1], ga[0], ga[1])
    assert np.allclose(p1, p2, rtol=1e-13, atol=1e-16) and np.allclose(q1, q2, rtol=1e-13, atol=1e-30)


def test_moored_fine_alignment_consistent_and_near_the_static_sigma():
    """5 deg roll at 8 s with a 4.5 m lever arm, the IMU turning: the error within 3 sigma,
    the innovations white, and the heading sigma within 25 % of the static one."""
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    t = sc.errors
    model = FilterModel(gyro_bias=t.gyro_bias, accel_bias=t.accel_bias, gyro_arw=t.gyro_arw, accel_vrw=t.accel_vrw)
    d = simulate_moving(sc, sway_motion(5.0, 8.0), run=2, duration=1200.0)
    r = align(d, model)
    assert r.coarse.method == "inertial" and r.wave is not None
    e = r.phi_errors(d)[-1]
    assert np.all(np.abs(e) < 3 * r.sigma[-1, :3])
    assert np.all(np.sqrt((r.innovation[60:] ** 2).mean(0)) < 1.5)
    from rins_cal.simulate import simulate
    rs = align(simulate(sc, run=2, duration=1200.0), model)
    assert r.sigma[-1, 2] < 1.25 * rs.sigma[-1, 2]
    assert r.sigma[-1, 0] < 4 * rs.sigma[-1, 0]          # tilt: the wave states take some of the information


def test_cli_moored_simulate_align_navigate(tmp_path, capsys):
    ds = tmp_path / "m.npz"
    assert cli_main(["simulate", "--hours", "0.2", "--rate", "10", "--motion", "moored-5deg-8s", "-o", str(ds)]) == 0
    st = tmp_path / "state.json"
    assert cli_main(["align", str(ds), "--duration", "600 s", "-o", str(st)]) == 0
    out = capsys.readouterr().out
    assert "coarse (inertial, 300 s)" in out
    assert cli_main(["navigate", str(ds), "--init", str(st), "--vertical", "reference"]) == 0
    assert cli_main(["align", str(ds), "--duration", "400 s", "--measurement", "position", "--json"]) == 0
    capsys.readouterr()
    assert cli_main(["align", str(ds), "--measurement", "position", "--mooring-sigma", "0 m"]) == 2
    assert "mooring-sigma" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("lever_arm = ['0 m', '2', '4 m']\n")
    assert cli_main(["simulate", "--hours", "0.1", "--motion", str(bad), "-o", str(tmp_path / "x.npz")]) == 2
    assert "lever_arm" in capsys.readouterr().err
    assert cli_main(["align", str(ds), "--motion", str(bad)]) == 2


@pytest.mark.slow
def test_moored_monte_carlo_sigma_matches_spread():
    """12 runs, 30 min, 5 deg at 8 s, rotating: the heading's RMS error within 35 % of the
    filter's sigma (12 runs: the RMS itself is uncertain by 20 %), the tilt never
    optimistic (the wave states make it conservative, docs/alignment-moored.md), the
    heading's normalised squared error in the 95 % range of a chi2 with 12 degrees of
    freedom / 12, the mean NEES not above that range."""
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    t = sc.errors
    model = FilterModel(gyro_bias=t.gyro_bias, accel_bias=t.accel_bias, gyro_arw=t.gyro_arw, accel_vrw=t.accel_vrw)
    errs, sig, nees = [], [], []
    for run in range(12):
        d = simulate_moving(sc, sway_motion(5.0, 8.0), run=run, duration=1800.0)
        r = align(d, model)
        e = r.phi_errors(d)[-1]
        errs.append(e)
        sig.append(r.sigma[-1, :3])
        nees.append(e @ np.linalg.solve(r.P[0:3, 0:3], e))
    ratio = np.sqrt((np.array(errs) ** 2).mean(0)) / np.sqrt((np.array(sig) ** 2).mean(0))
    assert abs(ratio[2] - 1) < 0.35 and np.all(ratio[:2] < 1.35)
    assert np.mean(nees) < 4.3                      # not optimistic overall (the tilt is conservative)
    z2 = (np.array(errs)[:, 2] / np.array(sig)[:, 2]) ** 2
    assert 0.37 < z2.mean() < 1.94                  # heading: chi2 with 12 degrees of freedom / 12, 95 %


def test_swaying_data_without_motion_is_refused():
    from dataclasses import replace

    from rins_cal.config import InputError
    sc = study_scenario("none", rate_hz=10.0)
    d = simulate_moving(sc, sway_motion(5.0, 8.0), run=0, duration=400.0)
    d = replace(d, meta={k: v for k, v in d.meta.items() if k != "motion"})
    with pytest.raises(InputError, match="sways") as exc:
        align(d, FilterModel(gyro_bias=1e-8, accel_bias=1e-4, gyro_arw=1e-7, accel_vrw=1e-4))
    assert exc.value.key == "motion"


def test_mooring_position_measurement_consistent():
    """The mooring point's position as the measurement (lever-arm position from the
    computed attitude, the wave displacement and the position error as states): over 6
    runs of 10 min (5 deg at 8 s, rotating) the mean NEES of the attitude error is below
    the 95 % bound of chi2 with 18 degrees of freedom / 6 (5.25; the lower bound, 1.37,
    is not asked: the tilt sigma is conservative, docs/alignment-moored.md) and every
    run's error within 3.5 sigma; the innovations stay below 1.5. Refused on a static
    base."""
    from rins_cal.config import InputError
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    t = sc.errors
    model = FilterModel(gyro_bias=t.gyro_bias, accel_bias=t.accel_bias, gyro_arw=t.gyro_arw, accel_vrw=t.accel_vrw)
    nees = []
    for run in range(6):
        d = simulate_moving(sc, sway_motion(5.0, 8.0), run=10 + run, duration=600.0)
        r = align(d, model, measurement="position")
        e = r.phi_errors(d)[-1]
        assert np.all(np.abs(e) < 3.5 * r.sigma[-1, :3])
        assert np.all(np.sqrt((r.innovation[60:] ** 2).mean(0)) < 1.5)
        nees.append(e @ np.linalg.solve(r.P[0:3, 0:3], e))
    assert 0.3 < np.mean(nees) < 5.25
    from rins_cal.simulate import simulate
    with pytest.raises(InputError, match="moored"):
        align(simulate(sc, run=0, duration=200.0), model, measurement="position")


@pytest.mark.slow
def test_mooring_position_monte_carlo_sigma_matches_spread():
    """40 runs of 30 min, 5 deg at 8 s, rotating, the mooring-position measurement: the
    heading's and the east tilt's RMS error within 20 % of the filter's sigma (40 runs:
    the RMS itself is uncertain by 11 %), the north tilt not optimistic (measured 0.78
    over 24 runs: conservative, the mooring point's 1 cm sigma exceeds the exact
    simulated point), the mean NEES within the 95 % range of chi2 with 120 degrees of
    freedom / 40 (2.3 - 3.8) or below it."""
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    t = sc.errors
    model = FilterModel(gyro_bias=t.gyro_bias, accel_bias=t.accel_bias, gyro_arw=t.gyro_arw, accel_vrw=t.accel_vrw)
    errs, sig, nees = [], [], []
    for run in range(40):
        d = simulate_moving(sc, sway_motion(5.0, 8.0), run=100 + run, duration=1800.0)
        r = align(d, model, measurement="position")
        e = r.phi_errors(d)[-1]
        errs.append(e)
        sig.append(r.sigma[-1, :3])
        nees.append(e @ np.linalg.solve(r.P[0:3, 0:3], e))
    ratio = np.sqrt((np.array(errs) ** 2).mean(0)) / np.sqrt((np.array(sig) ** 2).mean(0))
    assert abs(ratio[2] - 1) < 0.2 and abs(ratio[0] - 1) < 0.2 and 0.6 < ratio[1] < 1.2
    assert np.mean(nees) < 3.8

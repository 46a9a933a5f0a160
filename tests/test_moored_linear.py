"""The linear error model on a moving base (rins_cal.linear.moving): against the exact
static engine with zero motion, and against the nonlinear strapdown on a swaying base."""
import numpy as np
import pytest

from alignment.moored_study import linear_agreement
from rins_cal import units
from rins_cal.linear import LinearEngine
from rins_cal.linear.moving import MovingLinearEngine
from rins_cal.moored import MooredMotion, load_motion
from rins_cal.moving_truth import simulate_moving
from rins_cal.navigate import navigate
from rins_cal.scenario import load_scenario


def test_zero_motion_matches_the_exact_static_engine():
    """With zero motion the Runge-Kutta model is the static engine's: every column of the
    position sensitivity (the 45 parameters, 16-position scheme turning) within 1e-7 of
    its own peak over 1 h (RK4 step 0.25 s: 3e-9 measured)."""
    sc = load_scenario("jo2023")
    dur = 3600.0
    mov = MovingLinearEngine(sc, MooredMotion({}), duration=dur, output_step=60.0, step=0.25).sensitivity()
    sta = LinearEngine(sc, duration=dur, output_step=60.0).sensitivity()
    assert np.allclose(mov.t, sta.t)
    peak = np.abs(sta.H).max(axis=(0, 1))
    live = peak > 0
    rel = np.abs(mov.H - sta.H).max(axis=(0, 1))[live] / peak[live]
    assert rel.max() < 1e-7
    assert np.allclose(mov.M, sta.M, rtol=1e-3, atol=1e-6 * np.abs(sta.M).max())   # trapezoid vs exact


def test_moving_linear_model_agrees_with_the_strapdown():
    """5 deg roll at 8 s, heave, surge, sway, a 4.5 m lever arm, the 16-position gimbal
    turning; small errors of every constant kind: over 1 h at 10 Hz the linear model
    follows the nonlinear strapdown to 1e-3 of the peak position error (250 m) and
    5e-3 of each attitude component's peak (the strapdown's own 10 Hz truncation of
    the rolling is most of it: 4e-4 at 20 Hz, see the slow test)."""
    a = linear_agreement(10.0, 3600.0, 0.1)
    pos, att, peak = a["pos"], np.array(a["att"]), a["peak"]
    assert peak > 100.0
    assert pos < 1e-3
    assert np.all(att < 5e-3)


@pytest.mark.slow
def test_moving_linear_model_agrees_with_the_strapdown_2h_100hz():
    """The same over 2 h at 100 Hz, RK step 0.05 s: 2e-4 of the peak position error,
    1e-3 of each attitude component's peak."""
    a = linear_agreement(100.0, 7200.0, 0.05)
    pos, att = a["pos"], np.array(a["att"])
    assert pos < 2e-4
    assert np.all(att < 1e-3)


def test_moving_noise_covariance_matches_the_static_engine_without_motion():
    sc = load_scenario("jo2023")
    arw, vrw = 0.001 * units.DEG / 60.0, 10 * units.UG
    mov = MovingLinearEngine(sc, MooredMotion({}), duration=1800.0, output_step=60.0, step=0.5).noise(arw, vrw)
    sta = LinearEngine(sc, duration=1800.0, output_step=60.0).noise(arw, vrw)
    assert np.allclose(mov.var_north[1:], sta.var_north[1:], rtol=1e-4)
    assert np.allclose(mov.var_east[1:], sta.var_east[1:], rtol=1e-4)

"""The strapdown on a moving base over 10 h at 100 Hz, error-free (slow; the run is the
session's ``moored_nav_10h`` of ``conftest.py``, shared with ``test_moored.py``)."""
import numpy as np
import pytest

from rins_cal import earth


@pytest.mark.slow
def test_strapdown_moving_base_10h_100hz_at_round_off(moored_nav_10h):
    """The moored preset (5 deg roll at 8 s, pitch, yaw, heave, surge, sway, a 4.5 m lever
    arm) with the 16-position gimbal turning, error-free increments from the moving-base
    simulation: over 10 h at 100 Hz (3.6 M samples, vertical reference) the attitude
    error stays at round-off, below 1e-10 rad (2.8e-11 measured), and the position error
    below the trapezoidal position rule's bounded T^2/12 (a(t) - a(0)) term (T = 0.02 s:
    3.7e-5 m here) plus the Schuler response of that round-off attitude, R x 1e-10 rad
    (6.4e-4 m; 1.1e-4 m measured in all), and the last hour's largest error is within
    twice the first hour's (9.1e-5 against 6.0e-5 m measured: no growth beyond the
    round-off's random walk)."""
    sc, mot, r = moored_nav_10h
    T = 2.0 / sc.rate_hz
    a_max = np.abs(mot.with_mean(sc.mat_nb).imu_track(np.linspace(0, 600, 60001))["acc_n"][:, :2]).max()
    floor = T ** 2 / 12 * 2 * a_max
    att_bound = 1e-10
    assert np.abs(r.att_err).max() < att_bound
    assert np.abs(r.pos_err).max() < floor + earth.mean_radius(sc.site.lat) * att_bound
    first = np.abs(r.pos_err[r.time <= 3600]).max()
    last = np.abs(r.pos_err[r.time >= 32400]).max()
    assert last < 2 * first

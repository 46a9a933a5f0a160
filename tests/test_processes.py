"""Sensor processes of the simulator: Gauss-Markov bias instability, rate random walk,
quantisation (rins_cal.processes, applied by rins_cal.simulate).

Statistical tests state their confidence: each bound is 4 standard errors of the estimate
(a false alarm about once in 15 000 for a normal estimate), the standard error computed from
the number of independent samples the estimate rests on.
"""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rins_cal import units
from rins_cal.processes import (TriadProcess, _count, _gm_residual_factor, gauss_markov_coefficients, quantise,
                                quantise_dithered, rrw_coefficients)
from rins_cal.scenario import load_scenario
from rins_cal.scheme import NO_ROTATION
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import simulate


FIELD = np.array([0.0, 3e-5, -4e-5])     # a fixed field: IGRF is not what these tests are about


@pytest.fixture(scope="module")
def static():
    sc = load_scenario("jo2023")
    return sc.with_(scheme=NO_ROTATION, name="static")


def _ideal(scenario, duration):
    return simulate(scenario, SensorErrors(), duration=duration, field_n=FIELD)


# ------------------------------------------------------------------ exact discretisation

def _count_by_division(acc, q):
    """The counter's answer as the division gives it (the former _count), in plain Python."""
    if 0.0 < acc < q:
        return 0.0, acc
    count = math.floor(acc / q)
    r = acc - count * q
    if r < 0.0:
        count -= 1
        r = acc - count * q
    elif r >= q:
        count += 1
        r = acc - count * q
    return float(count), r


@pytest.mark.parametrize("q", [1e-5, 1.5 * units.ARCSEC, 0.1, 3.0])
def test_count_by_the_inverse_is_the_divisions_count_bit_for_bit(q):
    """_count takes the whole quanta from acc * (1/q) and falls back on the division within a
    few ulps of a multiple of q: the same (count, remainder) as the division, bit for bit, also
    for accumulators placed on, and a few ulps either side of, a multiple of q (where the two
    products differ)."""
    rng = np.random.default_rng(8)
    mult = np.concatenate([rng.integers(1, 20000, 3000) * rng.choice([-1, 1], 3000),
                           [0, 1, -1, 2, 9999, 2 ** 20]]).astype(float)
    acc = [float(a) for a in mult * q]
    for a in acc[:-6] + [q, -q, 9999 * q]:             # not about 0: the denormals' remainders are no one's
        up = dn = a
        for _ in range(4):
            up, dn = np.nextafter(up, np.inf), np.nextafter(dn, -np.inf)
            acc += [float(up), float(dn)]
    acc += list(rng.uniform(-2e4 * q, 2e4 * q, 3000)) + [0.0, -0.0, 0.5 * q, q, -q]
    # inside (0, q), which _count takes on its general path (no branch of its own): anywhere,
    # tiny, and the last ulps below q (where acc * (1/q) can round up to 1)
    below = [q]
    for _ in range(8):
        below.append(float(np.nextafter(below[-1], 0.0)))
    acc += list(rng.uniform(0.0, q, 3000)) + list(q * rng.uniform(0.0, 1e-12, 200)) + below[1:] + [5e-324, 1e-300]
    iq = 1.0 / q
    got = [_count(a, q, iq) for a in acc]
    want = [_count_by_division(a, q) for a in acc]
    bad = [(a, g, w) for a, g, w in zip(acc, got, want)
           if (g[0], g[1]) != w or math.copysign(1, g[1]) != math.copysign(1, w[1])]
    assert not bad, bad[:5]
    assert all(0.0 <= g[1] < q for g in got)


@pytest.mark.parametrize("x", [1e-7, 1e-5, 1e-3, 0.05, 0.5, 3.0, 40.0])
def test_gauss_markov_step_reproduces_the_exact_integral_variance(x):
    """Var(Int b dt over h) of the stationary process is 2 sigma^2 tau^2 (x - 1 + e^-x); the
    discretisation's w^2 Var(b_k + b_k+1) + Var(e) must give it, and its state recursion the
    stationary variance, for every h / tau."""
    sigma, tau = 2.0, 5.0
    h = x * tau
    phi, s, w, var_e = gauss_markov_coefficients(sigma, tau, h)
    assert phi ** 2 * sigma ** 2 + s ** 2 == pytest.approx(sigma ** 2, rel=1e-14)
    exact = 2 * sigma ** 2 * tau ** 2 * (x + math.expm1(-x)) if x > 1e-3 else \
        2 * sigma ** 2 * tau ** 2 * (x ** 2 / 2 - x ** 3 / 6 + x ** 4 / 24 - x ** 5 / 120)
    got = w ** 2 * 2 * sigma ** 2 * (1 + phi) + var_e
    assert got == pytest.approx(exact, rel=1e-12)
    assert var_e >= 0
    # the residual is the Brownian-bridge term q h^3 / 12 for a short step
    if x < 1e-3:
        assert var_e == pytest.approx(2 * sigma ** 2 / tau * h ** 3 / 12, rel=1e-2)


def test_residual_factor_series():
    for x in (1e-8, 1e-4, 1e-2):
        assert _gm_residual_factor(x) == pytest.approx(x ** 3 / 6 - x ** 5 / 120 * 1.0, rel=1e-5)


def test_rrw_coefficients():
    one, s, w, var_e = rrw_coefficients(3.0, 0.01)
    assert (one, w) == (1.0, 0.005) and s == pytest.approx(0.3) and var_e == pytest.approx(9 * 1e-6 / 12)


def test_bad_process_parameters_refused():
    for bad in ((-1.0, 10.0), (1.0, 0.0), (1.0, -3.0), (math.nan, 10.0), (1.0, math.inf)):
        with pytest.raises(ValueError):
            gauss_markov_coefficients(*bad, 0.01)
    with pytest.raises(ValueError):
        TriadProcess.of(0.0, 1.0, 0.0, -1e-6, 0.01)


# ------------------------------------------------------------------ quantisation

def _window_errors(out, true):
    """max over every window [i, j) of |sum out - sum true|, per axis (via the running sums)."""
    d = np.vstack([np.zeros((1, out.shape[1])), np.cumsum(out - true, axis=0)])
    return d.max(axis=0) - d.min(axis=0)


@settings(max_examples=200, deadline=None)
@given(scale=st.floats(1e-4, 1e3), mean=st.floats(-5.0, 5.0), n=st.integers(1, 400),
       seed=st.integers(0, 2 ** 32 - 1), phase=st.floats(0.0, 0.999999))
def test_quantisation_is_sum_preserving_over_any_window(scale, mean, n, seed, phase):
    """Quantum q = 1; increments from 1e-4 q (far below a quantum, as Earth rate in a 100 Hz
    sample against a 1.5 arcsec quantum) to 1000 q, any sign, any start phase."""
    rng = np.random.default_rng(seed)
    true = (mean + rng.standard_normal((n, 3))) * scale
    out = true.copy()
    rem = np.full(3, phase)
    quantise(out, 1.0, rem)
    assert np.all(out == np.round(out))                       # whole quanta
    assert np.all((rem >= 0) & (rem < 1.0))
    assert np.all(_window_errors(out, true) < 1.0 + 1e-9 * max(1.0, scale * n))
    # the total is exact up to the change of remainder
    assert np.allclose(out.sum(axis=0) + rem, true.sum(axis=0) + phase, rtol=0, atol=1e-9 * max(1.0, scale * n))


@settings(max_examples=200, deadline=None)
@given(scale=st.floats(1e-4, 1e3), mean=st.floats(-5.0, 5.0), n=st.integers(1, 400),
       seed=st.integers(0, 2 ** 32 - 1), phase=st.floats(0.0, 0.999999))
def test_dithered_quantisation_is_sum_preserving_over_any_window(scale, mean, n, seed, phase):
    """The dithered counter (dither added before counting, subtracted after): the same bound,
    every window's sum within one quantum of the true sum, for any increments and dither."""
    rng = np.random.default_rng(seed)
    true = (mean + rng.standard_normal((n, 3))) * scale
    dither = rng.random((n, 3))
    out = true.copy()
    rem, last = np.full(3, phase), np.zeros(3)
    quantise_dithered(out, 1.0, rem, last, dither)
    assert np.all((rem >= 0) & (rem < 1.0))
    assert np.array_equal(last, dither[-1])
    tol = 1e-9 * max(1.0, scale * n)
    assert np.all(_window_errors(out, true) < 1.0 + tol)
    assert np.allclose(out.sum(axis=0) + rem, true.sum(axis=0) + phase, rtol=0, atol=tol)
    # counts of the dithered angle: each output plus its dither change is whole quanta
    dd = np.diff(np.vstack([np.zeros((1, 3)), dither]), axis=0)
    assert np.allclose(out + dd, np.round(out + dd), rtol=0, atol=tol)


def test_dithered_accumulated_error_is_white_and_uniform(static):
    """``gyro_quantiser = "dithered"``, 1.5 arcsec at rest (0.15 arcsec a sample at most): the
    accumulated error e_k = sum(out - true) is r_0 - r_k with r_k uniform on [0, q) and
    independent sample to sample, the linear engine's model: its variance about the turn-on
    offset is q^2/12 and its lag-1 and lag-100 autocorrelations vanish (4 standard errors);
    the counter's accumulated error at rest is frozen for many samples (lag-1 correlation near 1)."""
    q = 1.5 * units.ARCSEC
    dur = 500.0
    ideal = _ideal(static, dur)
    for quantiser in ("dithered", "counter"):
        d = simulate(static, SensorErrors(gyro_quantum=q, gyro_quantiser=quantiser), duration=dur, field_n=FIELD)
        e = np.cumsum(d.dtheta - ideal.dtheta, axis=0)
        r0 = np.array(d.meta["truth"]["process_state0"]["gyro"]["quantiser_remainder"])
        r = r0 - e                                              # the remainders r_k
        assert np.all((r > -1e-9 * q) & (r < q * (1 + 1e-9)))
        assert np.all(_window_errors(d.dtheta, ideal.dtheta) < q * (1 + 1e-9))
        n = len(e)
        x = r / q - 0.5
        rho1 = np.mean(x[1:] * x[:-1], axis=0) / np.mean(x * x, axis=0)
        if quantiser == "counter":
            assert np.all(rho1 > 0.5), rho1
            continue
        assert np.all(np.abs(np.mean(x * x, axis=0) * 12 - 1) < 4 * math.sqrt(0.8 / n)), np.mean(x * x, axis=0) * 12
        assert np.all(np.abs(np.mean(x, axis=0)) < 4 * math.sqrt(1 / 12 / n))
        rho100 = np.mean(x[100:] * x[:-100], axis=0) / np.mean(x * x, axis=0)
        assert np.all(np.abs(rho1) < 4 / math.sqrt(n)) and np.all(np.abs(rho100) < 4 / math.sqrt(n)), (rho1, rho100)
        assert not np.allclose(d.dtheta / q, np.round(d.dtheta / q))      # dither subtracted: not whole quanta


def test_dithered_quantiser_draws_its_own_stream(static):
    """The dither has its own stream: switching it on changes nothing else (the accelerometer,
    the attitude truth), and the gyro outputs differ from the counter's."""
    q = 1.5 * units.ARCSEC
    e = dict(gyro_arw=1e-7, accel_vrw=1e-5, gyro_quantum=q, accel_quantum=1e-4)
    a = simulate(static, SensorErrors(**e), duration=60.0, field_n=FIELD)
    b = simulate(static, SensorErrors(**e, gyro_quantiser="dithered"), duration=60.0, field_n=FIELD)
    assert np.array_equal(a.dv, b.dv) and np.array_equal(a.q_ns, b.q_ns)
    assert not np.array_equal(a.dtheta, b.dtheta)
    assert b.meta["truth"]["errors"]["gyro_quantiser"] == "dithered"
    c = simulate(static, SensorErrors(**e, gyro_quantiser="dithered", accel_quantiser="dithered"),
                 duration=60.0, field_n=FIELD)
    assert np.array_equal(b.dtheta, c.dtheta) and not np.array_equal(b.dv, c.dv)


def test_quantiser_option_in_scenario_files(tmp_path):
    from rins_cal.config import InputError

    assert load_scenario("realistic-rlg").errors.gyro_quantiser == "dithered"     # what its comment says
    assert load_scenario("jo2023").errors.gyro_quantiser == "counter"
    base = ('[scenario]\nduration = "1 h"\nscheme = "single-axis-4"\n[site]\nlatitude = "45 deg"\n'
            'longitude = "10 deg"\n[errors]\ngyro_quantum = "1.5 arcsec"\n')
    p = tmp_path / "s.toml"
    p.write_text(base + 'gyro_quantiser = "dithered"\naccel_quantiser = "counter"\n')
    assert load_scenario(p).errors.gyro_quantiser == "dithered"
    assert load_scenario(p).errors.draw(1, 0).gyro_quantiser == "dithered"
    p.write_text(base + 'gyro_quantiser = "dither"\n')
    with pytest.raises(InputError) as exc:
        load_scenario(p)
    assert exc.value.key == "errors.gyro_quantiser" and "counter, dithered" in str(exc.value)
    assert str(p) in str(exc.value)
    with pytest.raises(ValueError):
        SensorErrors(accel_quantiser="dithered ")


def test_realistic_quantum_at_rest(static):
    """1.5 arcsec gyro quantum, 100 Hz, Earth rate only (0.15 arcsec a sample on the vertical
    axis at most): pulses are rare, every window's sum still within one quantum, and the
    long-run mean rate is the Earth rate."""
    q = 1.5 * units.ARCSEC
    ideal = _ideal(static, 2000.0)
    d = simulate(static, SensorErrors(gyro_quantum=q, accel_quantum=1e-4), duration=2000.0, field_n=FIELD)
    per_sample = np.abs(ideal.dtheta).max() / units.ARCSEC
    assert per_sample < 0.16
    err = _window_errors(d.dtheta, ideal.dtheta)
    assert np.all(err < q * (1 + 1e-9))
    assert np.all(_window_errors(d.dv, ideal.dv) < 1e-4 * (1 + 1e-9))
    assert np.allclose(d.dtheta / q, np.round(d.dtheta / q), atol=1e-6)
    assert np.count_nonzero(d.dtheta[:, 2]) < 0.2 * d.n                   # few pulses on the vertical axis
    assert np.allclose(d.dtheta.sum(axis=0), ideal.dtheta.sum(axis=0), atol=q)


# ------------------------------------------------------------------ statistics of the processes

def test_gauss_markov_variance_and_autocorrelation(static):
    """Gyro and accelerometer Gauss-Markov only (tau = 1 s, 5000 s at 100 Hz): variance of the
    sums over windows of X = 0.5 tau and their correlation at lags 1-3 windows against the
    closed forms  Var = 2 s^2 tau^2 (X - 1 + e^-X),  Cov(L) = s^2 tau^2 (1 - e^-X)^2 e^-(L-1)X."""
    sigma_g, sigma_a, tau = 0.01 * units.DEG_PER_H, 50 * units.UG, 1.0
    e = SensorErrors(gyro_bi_sigma=sigma_g, gyro_bi_tau=tau, accel_bi_sigma=sigma_a, accel_bi_tau=tau)
    dur = 5000.0
    d = simulate(static, e, duration=dur, field_n=FIELD)
    ideal = _ideal(static, dur)
    for inc, sigma in ((d.dtheta - ideal.dtheta, sigma_g), (d.dv - ideal.dv, sigma_a)):
        win = 50                                   # 0.5 s
        x = win * d.dt / tau
        s = inc[: len(inc) // win * win].reshape(-1, win, 3).sum(axis=1)
        n_win = len(s)
        var_th = 2 * sigma ** 2 * tau ** 2 * (x + math.expm1(-x))
        var = np.mean(s ** 2, axis=0)
        # the window sums are correlated; effective count n / (1 + 2 sum rho^2)
        rho = (1 - math.exp(-x)) ** 2 * np.exp(-np.arange(60) * x) * sigma ** 2 * tau ** 2 / var_th
        n_eff = n_win / (1 + 2 * np.sum(rho ** 2))
        assert np.all(np.abs(var / var_th - 1) < 4 * math.sqrt(2 / n_eff)), var / var_th
        for lag in (1, 2, 3):
            r = np.mean(s[lag:] * s[:-lag], axis=0) / var_th
            r_th = rho[lag - 1]
            assert np.all(np.abs(r - r_th) < 4 * math.sqrt((1 + 2 * np.sum(rho ** 2)) / n_win)), (lag, r, r_th)


@pytest.mark.slow
def test_innovations_form_gives_the_law_of_white_noise_gauss_markov_and_random_walk_together(static):
    """White noise, Gauss-Markov bias and rate random walk on one triad at comparable size over
    the record (where the innovations form's gains matter): over 200 runs of 60 s, the
    variance of the whole record's sum and the covariance of its two halves' sums against
    the closed forms, arw^2 T + 2 s^2 tau^2 (x - 1 + e^-x) + K^2 T^3 / 3 and
    s^2 tau^2 (1 - e^-X)^2 + K^2 a^3 / 2 (a = T/2, X = a/tau), 4 standard errors over 600 axes."""
    arw, sigma, tau, k = 1e-6, 1.9e-7, 20.0, 2.9e-8
    e = SensorErrors(gyro_arw=arw, gyro_bi_sigma=sigma, gyro_bi_tau=tau, gyro_rrw=k)
    dur = 60.0
    ideal = _ideal(static, dur)
    a_sum, b_sum = [], []
    for run in range(200):
        d = simulate(static, e, duration=dur, run=run, field_n=FIELD)
        inc = d.dtheta - ideal.dtheta
        half = len(inc) // 2
        a_sum.append(inc[:half].sum(axis=0))
        b_sum.append(inc[half:].sum(axis=0))
    a_sum, b_sum = np.concatenate(a_sum), np.concatenate(b_sum)
    tot = a_sum + b_sum
    x, a = dur / tau, dur / 2
    var_th = arw ** 2 * dur + 2 * sigma ** 2 * tau ** 2 * (x + math.expm1(-x)) + k ** 2 * dur ** 3 / 3
    n = len(tot)
    assert abs(np.mean(tot ** 2) / var_th - 1) < 4 * math.sqrt(2 / n), np.mean(tot ** 2) / var_th
    var_half = arw ** 2 * a + 2 * sigma ** 2 * tau ** 2 * (a / tau + math.expm1(-a / tau)) + k ** 2 * a ** 3 / 3
    cov_th = sigma ** 2 * tau ** 2 * (-math.expm1(-a / tau)) ** 2 + k ** 2 * a ** 3 / 2
    assert cov_th > 0.2 * var_half                              # the processes matter at this scale
    se = math.sqrt((var_half * var_half + cov_th ** 2) / n)    # roughly: the second half's variance is larger
    assert abs(np.mean(a_sum * b_sum) - cov_th) < 4 * 1.5 * se, (np.mean(a_sum * b_sum), cov_th)


def test_rate_random_walk_variance_over_runs(static):
    """Rate random walk only, 240 runs of 30 s: the bias after T has variance K^2 T and the angle
    (the integral of the bias) K^2 T^3 / 3, each against the chi-square spread of 720 axes."""
    k_g, k_a = 1e-6, 1e-5
    e = SensorErrors(gyro_rrw=k_g, accel_rrw=k_a)
    dur = 30.0
    ideal = _ideal(static, dur)
    ang, rate = [], []
    runs = 240
    for run in range(runs):
        d = simulate(static, e, duration=dur, run=run, field_n=FIELD)
        dth = d.dtheta - ideal.dtheta
        dvv = d.dv - ideal.dv
        ang.append(np.concatenate([dth.sum(axis=0) / k_g, dvv.sum(axis=0) / k_a]))
        rate.append(np.concatenate([dth[-100:].mean(axis=0) / d.dt / k_g, dvv[-100:].mean(axis=0) / d.dt / k_a]))
    ang, rate = np.array(ang), np.array(rate)
    n = runs * 3
    bound = 4 * math.sqrt(2 / n)
    for block in (slice(0, 3), slice(3, 6)):
        assert abs(np.mean(ang[:, block] ** 2) / (dur ** 3 / 3) - 1) < bound
        # mean rate over the last second ~ the bias at T - 0.5 s
        assert abs(np.mean(rate[:, block] ** 2) / (dur - 0.5) - 1) < bound


# ------------------------------------------------------------------ simulator plumbing

def test_processes_do_not_depend_on_chunk_and_leave_other_streams_alone(static):
    e = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5, gyro_bi_sigma=1e-7, gyro_bi_tau=50.0, gyro_rrw=1e-9,
                     accel_bi_sigma=1e-5, accel_bi_tau=30.0, accel_rrw=1e-7, gyro_quantum=1e-6, accel_quantum=1e-5)
    a = simulate(static, e, duration=300.0, chunk=1 << 20, field_n=FIELD)
    b = simulate(static, e, duration=300.0, chunk=777, field_n=FIELD)
    assert np.array_equal(a.dtheta, b.dtheta) and np.array_equal(a.dv, b.dv)
    assert a.meta["truth"]["process_state0"]["gyro"]["quantiser_remainder"][0] > 0
    # the gyro processes do not touch the accelerometer (white noise unchanged, no process)
    only_g = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5, gyro_bi_sigma=1e-7, gyro_bi_tau=50.0, gyro_rrw=1e-9)
    plain = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5)
    c = simulate(static, only_g, duration=60.0, field_n=FIELD)
    p = simulate(static, plain, duration=60.0, field_n=FIELD)
    assert np.array_equal(c.dv, p.dv) and not np.array_equal(c.dtheta, p.dtheta)
    assert "process_state0" not in p.meta["truth"]          # datasets without processes keep their meta


def test_data_do_not_depend_on_the_thread_count():
    """Processes, encoder and time stamps are drawn on a second thread beside the main kernel:
    one thread or two, the data are bit-identical (each stream is drawn in order by one thread)."""
    from rins_cal.timing import Timing
    from rins_cal.turntable import Turntable

    sc = load_scenario("jo2023")
    e = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5, gyro_bi_sigma=1e-7, gyro_bi_tau=50.0, gyro_rrw=1e-9,
                     accel_bi_sigma=1e-5, accel_bi_tau=30.0, accel_rrw=1e-7, gyro_quantum=1e-6, accel_quantum=1e-5)
    kw = dict(duration=300.0, field_n=FIELD, chunk=7000, timing=Timing(jitter=1e-3, drop_rate=1e-3),
              turntable=Turntable(encoder=True, encoder_resolution=1e-5, encoder_noise=1e-6))
    a = simulate(sc, e, threads=1, **kw)
    b = simulate(sc, e, threads=2, **kw)
    c = simulate(sc, e, threads=2, **{**kw, "chunk": 1 << 20})        # pipeline steps of 32768 samples
    for k in ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
        assert np.array_equal(getattr(a, k), getattr(c, k)), k
    assert a.meta["timing"]["n_dropped"] > 0
    # the dithered quantiser's stream too
    e.gyro_quantiser = e.accel_quantiser = "dithered"
    a = simulate(sc, e, threads=1, **kw)
    b = simulate(sc, e, threads=2, **{**kw, "chunk": 1 << 20})
    assert np.array_equal(a.dtheta, b.dtheta) and np.array_equal(a.dv, b.dv)


def test_white_noise_is_numpys_stream(static):
    """The kernels draw the white noise themselves (numba's generator): the numbers are those
    of ``run_rng(seed, run, stream).standard_normal((n, 3))``, three a sample in axis order."""
    from rins_cal.sensors import run_rng
    from rins_cal.simulate import NOISE_STREAM

    arw, vrw = 1e-3, 1e-2
    d = simulate(static, SensorErrors(gyro_arw=arw, accel_vrw=vrw), duration=50.0, field_n=FIELD, run=2)
    z = _ideal(static, 50.0)
    sq = math.sqrt(d.dt)
    zg = run_rng(static.seed, 2, NOISE_STREAM).standard_normal((d.n, 3))
    za = run_rng(static.seed, 2, NOISE_STREAM + 1).standard_normal((d.n, 3))
    assert np.abs((d.dtheta - z.dtheta) / (arw * sq) - zg).max() < 1e-9
    assert np.abs((d.dv - z.dv) / (vrw * sq) - za).max() < 1e-9


def test_processes_on_top_of_every_old_error():
    """On the paper's scenario the processes add to the old errors: the difference to the
    same draw without them is the process alone (quantisation off)."""
    sc = load_scenario("jo2023")
    base = sc.errors.draw(sc.seed, 0)
    with_gm = sc.errors.draw(sc.seed, 0)
    with_gm.gyro_bi_sigma, with_gm.gyro_bi_tau = 0.003 * units.DEG_PER_H, 100.0
    a = simulate(sc, base, duration=200.0)
    b = simulate(sc, with_gm, duration=200.0)
    diff = (b.dtheta - a.dtheta) / b.dt
    assert np.array_equal(a.q_ns, b.q_ns) and np.array_equal(a.dv, b.dv)
    # a Gauss-Markov rate of sigma 0.003 deg/h, plus the ARW rescaled by 1 + O(1e-10)
    assert np.abs(diff).max() < 6 * 0.003 * units.DEG_PER_H
    assert np.std(diff) > 0.1 * 0.003 * units.DEG_PER_H


# ------------------------------------------------------------------ quantisers against the linear engine

def _quantiser_agreement(quantiser, runs, hours, rate_hz):
    from rins_cal.reports.realistic import quantisation_against_engine

    return quantisation_against_engine(load_scenario("realistic-rlg"), quantiser, runs=runs, hours=hours,
                                       rate_hz=rate_hz)


def test_dithered_quantiser_agrees_with_the_linear_engine_fast():
    """The preset's dithered gyro quantiser alone (1.5 arcsec) through the nonlinear strapdown,
    24 runs of 2 h of the 16-position scheme at 10 Hz (the row grows as sqrt(dt): 27 m), the
    turn-on phase's path taken off run by run: mean square within 3 standard errors of the
    linear engine's quantisation row; as simulated, within 3 of the row plus the phase's
    exact mean square."""
    r = _quantiser_agreement("dithered", 24, 2.0, 10.0)
    assert r["linear"] > 20.0
    assert abs(r["z"]) < 3.0, r
    assert abs(r["z_raw"]) < 3.0, r


@pytest.mark.slow
def test_dithered_quantiser_agrees_with_the_linear_engine_at_100_hz():
    """The same at the preset's 100 Hz (row 8.7 m), 64 runs; and at 10 Hz with 200 runs."""
    r = _quantiser_agreement("dithered", 64, 2.0, 100.0)
    assert abs(r["z"]) < 3.0 and abs(r["z_raw"]) < 3.0, r
    r = _quantiser_agreement("dithered", 200, 2.0, 10.0)
    assert abs(r["z"]) < 3.0 and abs(r["z_raw"]) < 3.0, r


@pytest.mark.parametrize("quantum, dithered", [(0.0, False), (1e-5, False), (1e-5, True)])
def test_triad_kernel_with_given_gains_is_the_triad_kernel(quantum, dithered):
    """The lanes run the innovations recursion themselves and hand its gains to
    triad_kernel_gains: with the gains of innovation_step the same numbers as triad_kernel,
    the carried state (covariance included) the same after."""
    from rins_cal import pcg
    from rins_cal.processes import ProcessState, innovation_step, triad_kernel, triad_kernel_gains

    h = 0.01
    proc = TriadProcess.of(1e-5, 30.0, 1e-7, quantum, h)
    coef = proc.innovations(1e-4)
    x = np.random.default_rng(3).normal(0.098, 1e-3, (5000, 3))

    def state():
        st = ProcessState()
        st.xhat[:, 0] = [1e-5, -2e-5, 3e-6]
        st.remainder = np.array([0.2, 0.5, 0.9]) * quantum
        return st

    a, b = x.copy(), x.copy()
    sa, sb = state(), state()
    # the streams as the simulator hands them to its kernels (rins_cal.pcg.stream: numpy's numbers;
    # tests/test_pcg.py checks the kernels' Generator path on its own)
    ra = (pcg.stream(np.random.default_rng(11)), pcg.stream(np.random.default_rng(12)))
    rb = (pcg.stream(np.random.default_rng(11)), pcg.stream(np.random.default_rng(12)))
    triad_kernel(a, ra[0], coef, sa.cov, sa.xhat, quantum, dithered, sa.remainder, sa.dither, ra[1])
    gains = np.empty((len(x), 3))
    p = (0.0, 0.0, 0.0)
    for j in range(len(x)):
        *p, k0, k1, ss = innovation_step(*p, *coef[2:])
        gains[j] = k0, k1, ss
    sb.cov[:] = p
    triad_kernel_gains(b, gains, rb[0], coef, sb.cov, sb.xhat, quantum, dithered, sb.remainder, sb.dither, rb[1])
    assert np.array_equal(a, b)
    for k in ("cov", "xhat", "remainder", "dither"):
        assert np.array_equal(getattr(sa, k), getattr(sb, k)), k
    assert all(np.array_equal(u, v) for u, v in zip(ra, rb))          # the streams left at the same place

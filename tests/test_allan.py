"""Allan analysis: the deviation against allantools and against SPEC's signatures, the IEEE
952 fit against the terms of independently generated noise (tests/allan_noise.py), honest
intervals, stops pooled, and the command's outputs and refusals."""
import json
import math

import numpy as np
import pytest
from scipy import stats

from rins_cal import allan as A
from rins_cal import units as u
from rins_cal.cli import main
from rins_cal.dataset import write_dataset

from allan_noise import flicker_sample_psd, imu_data, increments

CONF = 0.999          # every signature check: inside the 99.9 % chi-square interval of its tau


def _inside(curve, theory_adev, conf=CONF):
    """Each tau's deviation inside its two-sided chi-square interval (Bonferroni over taus)."""
    level = 1.0 - (1.0 - conf) / len(curve.taus)
    lo, hi = curve.interval(level)
    return (lo <= theory_adev) & (theory_adev <= hi)


def test_deviation_is_allantools_oadev():
    allantools = pytest.importorskip("allantools")
    inc = increments(50_000, 50.0, N=1e-6, K=1e-8, seed=1, rate=3e-5)
    full = A.allan_curve(inc, 50.0, stride_div=None)
    x = np.concatenate([[0.0], np.cumsum(inc)])
    taus, dev, _, ns = allantools.oadev(x, rate=50.0, data_type="phase", taus=full.taus)
    np.testing.assert_allclose(full.adev, dev, rtol=1e-10)
    np.testing.assert_array_equal(full.n_terms, ns)
    # start points s = m/8 apart change the estimate by far less than its interval
    fast = A.allan_curve(inc, 50.0)
    lo, hi = full.interval()
    assert np.all(np.abs(fast.adev - full.adev) < 0.35 * (hi - lo))


def test_white_noise_signature_slope_minus_half_n_at_1s():
    N = 0.002 * u.DEG_PER_SQRT_H
    c = A.allan_curve(increments(400_000, 100.0, N=N, seed=2), 100.0, ms=[1, 4, 16, 64, 100, 256, 1024, 4096])
    c.set_alpha(np.zeros(len(c.taus), int))
    assert np.all(_inside(c, N / np.sqrt(c.taus)))
    i1 = int(np.flatnonzero(np.isclose(c.taus, 1.0))[0])
    assert c.adev[i1] == pytest.approx(N, rel=0.01)           # N read at tau = 1 s (edf ~ 2000: 1.6 % at 3 sigma)
    slope = np.polyfit(np.log(c.taus), np.log(c.adev), 1)[0]
    assert slope == pytest.approx(-0.5, abs=0.02)


def test_rate_random_walk_signature_slope_plus_half_k_at_3s():
    K = 0.01 * u.DEG_PER_H_PER_SQRT_H
    c = A.allan_curve(increments(200_000, 10.0, K=K, seed=3), 10.0, ms=[30, 120, 480, 1920, 7680])
    c.set_alpha(np.full(len(c.taus), -2))
    assert np.all(_inside(c, K * np.sqrt(c.taus / 3.0)))
    assert c.adev[0] == pytest.approx(K, rel=0.05)            # K read at tau = 3 s (edf ~ 5000)
    slope = np.polyfit(np.log(c.taus), np.log(c.adev), 1)[0]
    assert slope == pytest.approx(0.5, abs=0.05)


def test_quantisation_signature_slope_minus_one():
    # a quantum below the per-sample noise: the rounding error is uniform and independent,
    # so sigma = sqrt(3) Q / tau with Q = q / sqrt(12), on top of the white noise
    rate, N = 100.0, 1e-6
    q = 1.5 * N * math.sqrt(1.0 / rate)
    inc = increments(300_000, rate, N=N, q=q, rate=2e-4, seed=4)
    c = A.allan_curve(inc, rate, ms=[1, 2, 4, 8, 32, 128])
    c.set_alpha(np.zeros(len(c.taus), int))
    quant = c.avar - N ** 2 / c.taus                          # the white part is known exactly
    Q = q / math.sqrt(12.0)
    np.testing.assert_allclose(np.sqrt(quant[:3]), math.sqrt(3.0) * Q / c.taus[:3], rtol=0.05)
    assert np.all(_inside(c, np.sqrt(3 * Q ** 2 / c.taus ** 2 + N ** 2 / c.taus)))
    # the sum of quantised increments stays within one quantum of the true sum
    true = increments(300_000, rate, N=N, rate=2e-4, seed=4)
    assert np.max(np.abs(np.cumsum(inc) - np.cumsum(true))) <= 0.5 * q + 1e-15


def test_flicker_signature_flat_from_one_sample():
    """The generator's bias instability: flat at sqrt(2 ln2 / pi) B from one sample up, as
    the fit's B term assumes (point samples of h/f would be 19 % above it at m = 1)."""
    rate, B = 10.0, 0.01 * u.DEG_PER_H
    h = B ** 2 / math.pi
    f = np.linspace(1e-6, rate / 2, 400_001)
    for m in (1, 2, 4, 8):   # the discrete Allan transfer function on the generator's PSD
        H = 2.0 * np.sin(np.pi * f * m / rate) ** 4 / (m * np.sin(np.pi * f / rate)) ** 2
        assert np.trapezoid(flicker_sample_psd(f, h, rate) * H, f) == pytest.approx(2 * math.log(2) * h, rel=1e-4)
    c = A.allan_curve(increments(200_000, rate, B=B, seed=6), rate)
    c.set_alpha(np.full(len(c.taus), -1))
    assert np.all(_inside(c, np.full(len(c.taus), math.sqrt(2 * math.log(2) / math.pi) * B)))
    assert c.adev[0] == pytest.approx(0.664 * B, rel=0.02)


def test_gauss_markov_signature_peak():
    # the closed form: a peak of 0.618 sigma at tau = 1.89 tau_c
    t = np.geomspace(0.1, 10.0, 4001)
    g = np.sqrt(A.gm_avar(t, 1.0, 1.0))
    assert t[np.argmax(g)] == pytest.approx(1.89, abs=0.01) and g.max() == pytest.approx(0.618, abs=0.002)
    sigma, tau_c, rate = 0.003 * u.DEG_PER_H, 20.0, 10.0
    c = A.allan_curve(increments(400_000, rate, gm_sigma=sigma, gm_tau=tau_c, seed=5), rate)
    c.set_alpha(np.full(len(c.taus), -1))
    # from 8 samples up (below, the rate held constant over each sample of the discrete
    # process adds to the continuous process's variance, as for the random walk)
    big = c.taus >= 8 / rate
    assert np.all(_inside(c, np.sqrt(A.gm_avar(c.taus, sigma, tau_c)))[big])
    k = int(np.argmax(c.adev))
    assert c.taus[k] in (16.0, 25.6, 32.0, 51.2)               # the octave next to 1.89 tau_c = 38 s
    assert c.adev[k] == pytest.approx(0.618 * sigma, rel=0.05)
    f = A.fit_ieee952(c)
    # the Gauss-Markov reading (Q, N, K free beside it, 11 h record)
    assert f.gm_sigma.value == pytest.approx(sigma, rel=0.15) and f.gm_tau.value == pytest.approx(tau_c, rel=0.3)


# IEEE 952 recovery: values chosen so that each term dominates several octaves at 10 Hz
N0 = 0.0001 * u.DEG_PER_SQRT_H
GYRO = dict(N=N0, B=0.01 * u.DEG_PER_H, K=0.1 * u.DEG_PER_H_PER_SQRT_H, q=N0 * math.sqrt(0.1) / 1.5)
ACCEL = dict(N=10 * u.UG, B=15 * u.UG, K=150 * u.UG_PER_SQRT_H, q=10 * u.UG * math.sqrt(0.1) / 1.5)


def _truth(t):
    return {"Q": t["q"] / math.sqrt(12.0), "N": t["N"], "B": t["B"], "K": t["K"]}


def _check_cli_recovers(tmp_path, hours, tol, seed):
    n = int(hours * 3600 * 10)
    path = write_dataset(tmp_path / "static.npz", imu_data(n, 10.0, GYRO, ACCEL, seed=seed))
    assert main(["allan", str(path), "--json", str(tmp_path / "a.json"), "--quiet"]) == 0
    res = json.loads((tmp_path / "a.json").read_text())
    assert res["mode"] == "whole" and len(res["axes"]) == 6
    for ax in res["axes"]:
        truth = _truth(GYRO if ax["sensor"] == "gyro" else ACCEL)
        for name, t in truth.items():
            term = ax["ieee952"][name]
            f = {"gyro": A.DISPLAY["gyro"], "accel": A.DISPLAY["accel"]}[ax["sensor"]][name][1]
            assert term["value"] * f == pytest.approx(t, rel=tol), (ax["sensor"], ax["axis"], name)
            assert not term["upper_limit"]


def test_cli_recovers_q_n_b_k_fast(tmp_path):
    _check_cli_recovers(tmp_path, hours=4, tol=0.2, seed=10)


@pytest.mark.slow
def test_cli_recovers_q_n_b_k_within_10_percent(tmp_path):
    _check_cli_recovers(tmp_path, hours=48, tol=0.1, seed=11)


def _z_scores(reps, hours):
    n = int(hours * 3600 * 10)
    truth = _truth(GYRO)
    z = []
    for r in range(reps):
        f = A.fit_ieee952(A.allan_curve(increments(n, 10.0, seed=100 + r, **GYRO), 10.0), gauss_markov=False)
        z.append([(f.terms[k].value ** 2 - truth[k] ** 2) / ((f.terms[k].hi68 ** 2 - f.terms[k].lo68 ** 2) / 2)
                  for k in ("Q", "N", "B", "K")])
    return np.array(z)


def test_fit_intervals_are_honest_quick():
    z = _z_scores(10, 4)
    assert np.all(np.abs(z.mean(axis=0)) < 1.5)
    assert np.all(np.sqrt((z ** 2).mean(axis=0)) < 2.0)


@pytest.mark.slow
def test_fit_intervals_are_honest():
    """RMS of (estimate - truth) / (its 68 % half-width) over 60 records: 1 for honest
    intervals; accepted 0.7 to 1.4 (the chi-square 99.9 % range of 60 draws is 0.77-1.25).
    No factor on the intervals: the covariance of the variance estimates is the exact one
    (rins_cal.allan.basis_covariance); over 150 other records the standard deviation of the
    z-scores is 1.01, 1.01, 0.95, 0.97 for Q, N, B, K."""
    z = _z_scores(60, 6)
    rms = np.sqrt((z ** 2).mean(axis=0))
    assert np.all((rms > 0.7) & (rms < 1.4)), rms


def test_stops_pooled_each_with_its_own_mean():
    rate, N = 20.0, 1e-6
    n_stop, n_turn = 6000, 400
    parts, labels = [], []
    for k in range(12):
        parts.append(increments(n_stop, rate, N=N, rate=1e-3 * np.sin(k), seed=(20, k)))
        labels.append(np.full(n_stop, k % 4))
        parts.append(np.full(n_turn, 0.3 / rate))           # a turn, 0.3 rad/s
        labels.append(np.full(n_turn, -1))
    inc, label = np.concatenate(parts), np.concatenate(labels)
    segs = A.stop_segments(label)
    assert len(segs) == 12 and all(b - a == n_stop for a, b in segs)
    c = A.allan_curve(inc, rate, segs)
    # pooled = mean of the stops' curves weighted by their terms (equal stops: the plain mean)
    each = [A.allan_curve(inc[a:b], rate, ms=np.rint(c.taus * rate).astype(int)) for a, b in segs]
    np.testing.assert_allclose(c.avar, np.mean([e.avar for e in each], axis=0), rtol=1e-12)
    np.testing.assert_allclose(c.edf, np.sum([e.edf for e in each], axis=0), rtol=1e-12)
    assert np.all(_inside(c, N / np.sqrt(c.taus)))
    # the whole record through the turns is something else entirely
    assert A.allan_curve(inc, rate).adev[3] > 100 * N / math.sqrt(8 / rate)


def test_time_stamp_gaps_cut_segments():
    label = np.zeros(100, dtype=int)
    t = (np.arange(100) + 1.0) / 10.0
    t[50:] += 0.3                      # three samples dropped
    assert A.stop_segments(label, t, 10.0) == [(0, 50), (50, 100)]


def test_cli_outputs_and_figure(tmp_path, capsys):
    data = imu_data(40_000, 10.0, GYRO, ACCEL, seed=3)
    path = write_dataset(tmp_path / "d.npz", data)
    js, fig = tmp_path / "a.json", tmp_path / "a.png"
    assert main(["allan", str(path), "--json", str(js), "--plot", str(fig), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "N deg/sqrt(h)" in out and "B ug" in out and "chi2/dof" in out
    assert fig.stat().st_size > 10_000 and json.loads(js.read_text())["format"] == "rins-cal allan"
    # never overwritten without --force
    assert main(["allan", str(path), "--json", str(js), "--quiet"]) == 2
    assert main(["allan", str(path), "--json", str(js), "--quiet", "--force"]) == 0


@pytest.mark.parametrize("argv,msg", [
    (["allan", "missing.npz"], "not found"),
    (["allan", "{d}", "--plot", "a.txt"], ".png, .svg or .pdf"),
    (["allan", "{d}", "--mode", "stops"], "no stop"),
    (["allan", "{short}"], "too short"),
])
def test_bad_input_exit_2(tmp_path, capsys, argv, msg):
    d = write_dataset(tmp_path / "d.npz", imu_data(2000, 10.0, GYRO, ACCEL, seed=1, label=np.full(2000, -1)))
    lab = np.full(2000, -1)
    lab[100:110] = 0
    short = write_dataset(tmp_path / "s.npz", imu_data(2000, 10.0, GYRO, ACCEL, seed=1, label=lab))
    argv = [a.format(d=d, short=short) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def _simulated(hours, rate_hz, **errors):
    from rins_cal.scenario import load_scenario
    from rins_cal.scheme import load_scheme
    from rins_cal.sensors import SensorErrors
    from rins_cal.simulate import simulate

    sc = load_scenario("jo2023").with_(scheme=load_scheme("none"), duration=hours * u.HOUR, rate_hz=rate_hz)
    return simulate(sc, SensorErrors(**errors))


def test_simulator_processes_recovered():
    """The project's simulator (rins_cal.processes): Gauss-Markov gyro bias, rate random walk
    of the accelerometer, white noise and a quantum below the per-sample noise, 24 h at 10 Hz."""
    gm_sigma, gm_tau, arw, q = 0.01 * u.DEG_PER_H, 300.0, 0.0005 * u.DEG_PER_SQRT_H, 0.006 * u.ARCSEC
    vrw, rrw = 10 * u.UG, 100 * u.UG_PER_SQRT_H
    d = _simulated(24, 10.0, gyro_arw=arw, gyro_bi_sigma=gm_sigma, gyro_bi_tau=gm_tau, gyro_quantum=q,
                   accel_vrw=vrw, accel_rrw=rrw)
    r = A.analyse(d)
    assert r.mode == "whole"
    for ax in "xyz":
        g, a = r.axis("gyro", ax).fit, r.axis("accel", ax).fit
        assert g.terms["N"].value == pytest.approx(arw, rel=0.02)
        assert g.terms["Q"].value == pytest.approx(q / math.sqrt(12), rel=0.15)
        # the flat B does not describe a Gauss-Markov bias (its health says so), the reading does
        assert g.chi2 / g.dof > 5 and g.gm_chi2 / g.gm_dof < 2
        assert g.gm_sigma.value == pytest.approx(gm_sigma, rel=0.1)
        assert g.gm_tau.value == pytest.approx(gm_tau, rel=0.35)
        assert g.gm_sigma.lo95 < gm_sigma < g.gm_sigma.hi95 and g.gm_tau.lo95 < gm_tau < g.gm_tau.hi95
        assert a.terms["N"].value == pytest.approx(vrw, rel=0.02)
        assert a.terms["K"].value == pytest.approx(rrw, rel=0.1)
        assert a.terms["B"].upper_limit
    assert "warning: chi2/dof > 3" in r.format_table()


def test_simulator_realistic_quantum_is_flagged():
    """A 1.5 arcsec RLG quantum at rest without dither (0.15 arcsec of Earth rate a 100 Hz
    sample): the rounding error is a sawtooth, not white, and the fit's health says so."""
    d = _simulated(1, 100.0, gyro_arw=0.001 * u.DEG_PER_SQRT_H, gyro_quantum=1.5 * u.ARCSEC, accel_vrw=10 * u.UG)
    r = A.analyse(d)
    worst = max(r.axis("gyro", ax).fit.chi2 / r.axis("gyro", ax).fit.dof for ax in "xyz")
    assert worst > 10


def test_shipped_turntable_dataset_on_its_stops(capsys):
    """The shipped calibration record (27 stops at 1 Hz, the paper's 0.001 deg/sqrt(h), no
    accelerometer noise): N on the pooled stops, the noise-free accelerometer skipped."""
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "datasets" / "cal-dwell-zyy-coil-1hz.npz"
    assert main(["allan", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "27 stops" in out and "not analysed: accel x, accel y, accel z" in out
    from rins_cal.dataset import read_dataset
    r = A.analyse(read_dataset(path))
    for ax in "xyz":
        assert r.axis("gyro", ax).fit.terms["N"].value == pytest.approx(0.001 * u.DEG_PER_SQRT_H, rel=0.02)


@pytest.mark.parametrize("term", ["N", "B", "K"])
def test_exact_covariance_diagonal_is_greenhall_edf(term):
    """For one noise type the exact variance of the estimates (rins_cal.allan.basis_covariance)
    gives Greenhall's edf (allantools) from 32 samples on, within 4 %. Below, Greenhall's
    approximation is off: 4000 records of white noise, 3600 samples, give var / Greenhall's
    1.21, 0.99, 0.85, 0.91 at m = 1, 2, 4, 8 and var / exact 1.03, 1.04, 0.96, 0.99 (2 %
    standard error); the Monte Carlo test below checks the exact one there."""
    rate, n = 10.0, 36_000
    c = A.allan_curve(increments(n, rate, N=1e-6, seed=5), rate, stride_div=None)
    M = A.basis_covariance(c)
    k = "QNBK".index(term)
    model = A._BASIS[term](c.taus)
    edf_exact = 2.0 * model ** 2 / M[np.arange(len(c.taus)), np.arange(len(c.taus)), k, k]
    ms = np.rint(c.taus * rate).astype(int)
    edf_g = np.array([A._edf(A._ALPHA[term], int(m), n + 1) for m in ms])
    np.testing.assert_allclose(edf_exact[ms >= 32], edf_g[ms >= 32], rtol=0.04)


def test_exact_covariance_against_monte_carlo():
    """The covariance of the strided estimates of white noise, quantisation and random walk
    together against 300 independent records (tests/allan_noise.py): standard deviations
    within 15 % (Monte Carlo standard error 4 %), correlations within 0.2 (0.05), at the first
    ten octaves, neighbours two apart included."""
    rate, n = 10.0, 12_000
    g = {"N": GYRO["N"], "K": GYRO["K"], "q": GYRO["q"]}
    curves = [A.allan_curve(increments(n, rate, seed=(41, r), **g), rate) for r in range(300)]
    av = np.array([c.avar for c in curves])[:, :10]
    th = np.array([(g["q"] / math.sqrt(12.0)) ** 2, g["N"] ** 2, 0.0, g["K"] ** 2])
    V = np.einsum("abij,i,j->ab", A.basis_covariance(curves[0]), th, th)[:10, :10]
    E = np.cov(av.T)
    assert np.all(np.abs(np.sqrt(np.diag(E) / np.diag(V)) - 1.0) < 0.15)
    cor = lambda S: S / np.sqrt(np.outer(np.diag(S), np.diag(S)))  # noqa: E731
    for lag in (1, 2):
        assert np.all(np.abs(np.diag(cor(E), lag) - np.diag(cor(V), lag)) < 0.2), lag


def test_compiled_pair_covariance_is_the_generalised_covariance():
    """The compiled sum of the nine lags (rins_cal.allan._pair_c) against the plain form
    of each term's generalised covariance (rins_cal.allan._gencov)."""
    delta = np.arange(-40, 61, dtype=np.int64)
    ma, mb, tau0 = 4, 16, 0.1
    got = A._pair_c(delta, ma, mb, tau0, True)
    for ti, term in enumerate("QNBK"):
        ref = sum(wu * wv * A._gencov(term, delta + v * mb - u * ma, tau0)
                  for u, wu in enumerate((1.0, -2.0, 1.0)) for v, wv in enumerate((1.0, -2.0, 1.0)))
        np.testing.assert_allclose(got[ti], ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())

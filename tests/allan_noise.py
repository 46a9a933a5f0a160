"""An independent generator of IMU increment noise for the Allan tests (plain numpy, not the
project's simulator): white rate noise, flicker (bias instability), rate random walk,
first-order Gauss-Markov and quantisation with the remainder carried."""
import math

import numpy as np


def increments(n, rate_hz, *, N=0.0, B=0.0, K=0.0, gm_sigma=0.0, gm_tau=1.0, q=0.0, rate=0.0, seed=0):
    """(n,) increments of one axis, SI: white N [unit/sqrt(s)], flicker with Allan floor
    sqrt(2 ln2/pi) B, rate random walk K [unit/s/sqrt(s)], Gauss-Markov (gm_sigma [unit/s],
    gm_tau [s]), a constant ``rate``, quantised to q with the remainder carried."""
    rng = np.random.default_rng(list(np.atleast_1d(seed)))
    dt = 1.0 / rate_hz
    w = np.full(n, float(rate))
    if N:
        w += N / math.sqrt(dt) * rng.standard_normal(n)
    if B:
        # one-sided PSD h/f with h = B^2/pi, so that sigma^2 = 2 ln2 h = (2 ln2/pi) B^2 (IEEE 952)
        f = np.fft.rfftfreq(2 * n, dt)
        z = np.fft.rfft(rng.standard_normal(2 * n))
        shape = np.zeros_like(f)
        shape[1:] = np.sqrt(flicker_sample_psd(f[1:], B ** 2 / math.pi, rate_hz) / (2.0 * dt))
        w += np.fft.irfft(z * shape, 2 * n)[:n]
    if K:
        w += np.cumsum(K * math.sqrt(dt) * rng.standard_normal(n))
    if gm_sigma:
        phi = math.exp(-dt / gm_tau)
        e = gm_sigma * math.sqrt(1.0 - phi ** 2) * rng.standard_normal(n)
        e[0] = gm_sigma * rng.standard_normal()
        from scipy.signal import lfilter
        w += lfilter([1.0], [1.0, -phi], e)
    inc = w * dt
    if q:
        total = np.cumsum(inc)
        counts = np.rint(total / q)
        inc = np.diff(np.concatenate([[0.0], counts])) * q
    return inc


def flicker_sample_psd(f, h, rate_hz):
    """One-sided PSD, at 0 < f <= rate_hz / 2, of the sample means of a continuous flicker
    rate of PSD h/f: what an integrating sensor's increment / dt sees. The continuous PSD
    times the sample average's sinc^2, folded over the aliases f + k rate_hz, k != 0, whose
    sum is h sin^2(pi x) / (pi^2 rate_hz) (zeta(3, 1 + x) + zeta(3, 1 - x)), x = f / rate_hz
    (Hurwitz zeta). Samples of h/f itself (no average, no aliases) have an Allan variance
    19 % above 2 ln2 h at one sample, 9 % at two, 3 % at four: not the IEEE 952 flat floor
    the fit assumes."""
    from scipy.special import zeta

    x = np.asarray(f, dtype=float) / rate_hz
    alias = np.sin(np.pi * x) ** 2 / (np.pi ** 2 * rate_hz) * (zeta(3.0, 1.0 + x) + zeta(3.0, 1.0 - x))
    return h * (np.sinc(x) ** 2 / (x * rate_hz) + alias)


def imu_data(n, rate_hz, gyro: dict, accel: dict, seed=0, label=None):
    """An ImuData of a static unit (or with ``label`` for stops): every gyro axis with the
    noise ``gyro`` (keywords of :func:`increments`), every accelerometer axis with ``accel``,
    independent streams per axis; Earth rate and gravity as constant rates."""
    from rins_cal.simulate import ImuData

    dth = np.stack([increments(n, rate_hz, seed=(seed, 0, k), rate=7e-5 * (k + 1), **gyro) for k in range(3)], axis=1)
    dv = np.stack([increments(n, rate_hz, seed=(seed, 1, k), rate=(0.1, -0.2, 9.8)[k], **accel) for k in range(3)],
                  axis=1)
    q = np.zeros((n, 4))
    q[:, 0] = 1.0
    label = np.zeros(n, dtype=np.int8) if label is None else np.asarray(label, dtype=np.int8)
    return ImuData(dth, dv, q, label, np.zeros(n, dtype=np.int16), float(rate_hz),
                   {"note": "tests/allan_noise.py", "date": "2023-01-01",   # site and date: required by format v2
                    "site": {"lat": 0.6344, "lon": 2.2232, "alt": 100.0}})

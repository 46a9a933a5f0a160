"""Sensor processes of a realistic instrument: bias instability, rate random walk, quantisation.

SPEC "Realistic instrument". Each process acts on the increments of one sensor triad
(gyro: rad, accelerometer: m/s) after the deterministic errors; quantisation comes last.

**Gauss-Markov bias instability** ``b' = -b / tau + w`` (stationary sigma, correlation time
tau, white w of two-sided density ``q = 2 sigma^2 / tau``). Over a sample interval h the
pair (b_{k+1}, I_k = Int b dt) given b_k is Gaussian and discretises exactly:

    b_{k+1} = phi b_k + sigma sqrt(1 - phi^2) z_k,           phi = exp(-h / tau)
    I_k     = tau tanh(h / (2 tau)) (b_k + b_{k+1}) + e_k,

the second line being the conditional mean of the integral given both end values (by the
time reversibility of the stationary process it weighs them equally) plus a residual
``e_k`` independent of every state draw, of variance
``sigma^2 tau^2 [2 f(x) - (1 - phi)^3 / (1 + phi)]``, ``f(x) = x - 2 (1 - e^-x) + (1 - e^-2x)/2``,
``x = h / tau`` (about ``q h^3 / 12``). The state starts stationary, ``b_0 ~ N(0, sigma^2)``.

**Rate random walk** ``b' = w`` (density K^2): ``b_{k+1} = b_k + K sqrt(h) z_k``,
``I_k = h (b_k + b_{k+1}) / 2 + e_k``, ``Var(e_k) = K^2 h^3 / 12`` (the Brownian bridge);
it starts at zero (the turn-on bias is the constant bias).

The residuals e_k are white and independent of the white noise of the same sensor.

**What the simulator draws: the innovations form.** Only the sum of the three terms is
observed, one number a sample and axis: y_k = I_gm,k + I_rrw,k + v_k (v_k the white noise,
of variance ``R = arw^2 h + Var(e_gm) + Var(e_rrw)``). With the state x_k = (b_gm, b_rrw)
of one axis, ``x_{k+1} = F x_k + w_k`` (F = diag(phi, 1), Q = diag(s_gm^2, s_rw^2)) and
``y_k = H x_k + A w_k + v_k`` (A = (w_gm, w_rrw), H = A (I + F)), the output sequence is a
Gaussian process whose law is that of the Kalman filter's innovations:

    S_k = H P_k H^T + A Q A^T + R,           K_k = (F P_k H^T + Q A^T) / S_k,
    y_k = H xh_k + sqrt(S_k) z_k,            xh_{k+1} = F xh_k + K_k sqrt(S_k) z_k,
    P_{k+1} = F P_k F^T + Q - K_k S_k K_k^T,

z_k standard normal. Started from the known turn-on state (xh_0 = (b_gm,0, 0), P_0 = 0, the
Gauss-Markov start drawn stationary) this is the *exact* joint law of the outputs given that
state, at the cost of one normal a sample and axis (the white noise's own) instead of three:
P, K and S are deterministic and common to the three axes (isotropic processes), so the
recursion costs a few multiplications a sample. What is not realised is the hidden bias
itself, which no output of the instrument shows either. With every process off, S_k = R and
K_k = 0: the white noise is what it was.

**Quantisation** is pulse counting (``quantiser = "counter"``): the true increment is added
to an accumulator, the whole number of quanta in it is output and the remainder carried to
the next sample. The accumulator starts at a uniform draw in [0, q) (the instrument's phase
at turn-on). For any window of samples the sum of the outputs differs from the sum of the
true increments by the difference of two remainders, so by less than one quantum, whatever
the increments' size. At rest an axis with (almost) no rate keeps its remainder frozen for a
whole stop: the accumulated error is not white.

``quantiser = "dithered"``: a dithered RLG with the dither subtracted (the mechanical dither's
angle is known from its pick-off). The counter counts the true increment plus the change of
the dither angle d_k, and the output is the count minus that change:

    acc = r_{k-1} + x_k + (d_k - d_{k-1}),   n_k = floor(acc / q),   r_k = acc - n_k q,
    y_k = n_k q - (d_k - d_{k-1}),

with d_k = q u_k, u_k uniform on [0, 1) fresh every sample (a dither amplitude of hundreds
of quanta, incommensurate with the sampling, leaves a phase uniform modulo one quantum).
The summed output's error is again r_0 - r_k, but r_k is now uniform and independent from
sample to sample: the accumulated error is the white, uniform, variance q^2/12 sequence the
linear engine's quantisation row models (:mod:`rins_cal.linear.process`), offset by the
turn-on phase r_0 - q/2 (a constant attitude / velocity offset at the first sample,
variance q^2/12, of the kind of an initial-attitude error). Sums over any window stay
within one quantum of the true sums, as for the counter; the outputs are not whole quanta.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import Decimal, localcontext

import numpy as np

__all__ = ["gauss_markov_coefficients", "rrw_coefficients", "ProcessState", "TriadProcess",
           "quantise", "quantise_dithered", "triad_kernel", "triad_kernel_gains", "innovation_step", "finish_axis",
           "DRAW_BLOCK", "QUANTISERS"]

from .jit import numba  # noqa: E402
from .pcg import DRAW_BLOCK, fill  # noqa: E402,F401  (DRAW_BLOCK re-exported)
from .sources import QUANTISERS  # noqa: E402,F401  (declared with the sources: no numba to read a scenario)


def _gm_residual_factor(x: float) -> float:
    """2 f(x) - (1 - e^-x)^3 / (1 + e^-x), x = h / tau, in 60-digit arithmetic (the
    terms cancel to x^3 / 6 for small x)."""
    with localcontext() as ctx:
        ctx.prec = 60
        xd = Decimal(repr(float(x)))
        e1 = (-xd).exp()
        e2 = (-2 * xd).exp()
        f = xd - 2 * (1 - e1) + (1 - e2) / 2
        return float(2 * f - (1 - e1) ** 3 / (1 + e1))


def gauss_markov_coefficients(sigma: float, tau: float, h: float):
    """(phi, innovation sigma, integral weight, residual variance) of a first-order
    Gauss-Markov process of stationary ``sigma`` and correlation time ``tau`` over a step ``h``:
    ``b_{k+1} = phi b_k + s z``, ``Int b dt = w (b_k + b_{k+1}) + e``, ``Var(e)`` as returned."""
    if not (sigma >= 0 and math.isfinite(sigma)):
        raise ValueError(f"Gauss-Markov sigma must be finite and >= 0, got {sigma}")
    if not (tau > 0 and math.isfinite(tau)):
        raise ValueError(f"Gauss-Markov correlation time must be finite and > 0, got {tau}")
    x = h / tau
    phi = math.exp(-x)
    s = sigma * math.sqrt(-math.expm1(-2.0 * x))
    w = tau * math.tanh(0.5 * x)
    var_e = sigma ** 2 * tau ** 2 * max(_gm_residual_factor(x), 0.0)
    return phi, s, w, var_e


def rrw_coefficients(k: float, h: float):
    """The same four numbers for a rate random walk of density ``k`` (b' = w)."""
    if not (k >= 0 and math.isfinite(k)):
        raise ValueError(f"rate random walk must be finite and >= 0, got {k}")
    return 1.0, k * math.sqrt(h), 0.5 * h, k ** 2 * h ** 3 / 12.0


@dataclass
class TriadProcess:
    """The coefficients of one sensor triad's processes over one sample interval."""

    gm: tuple = (1.0, 0.0, 0.0, 0.0)
    rrw: tuple = (1.0, 0.0, 0.0, 0.0)
    quantum: float = 0.0

    @classmethod
    def of(cls, sigma, tau, k, quantum, h) -> "TriadProcess":
        if not (quantum >= 0 and math.isfinite(quantum)):
            raise ValueError(f"quantum must be finite and >= 0, got {quantum}")
        gm = gauss_markov_coefficients(sigma, tau, h) if sigma > 0 else (1.0, 0.0, 0.0, 0.0)
        rrw = rrw_coefficients(k, h) if k > 0 else (1.0, 0.0, 0.0, 0.0)
        return cls(gm, rrw, float(quantum))

    @property
    def active(self) -> bool:
        return self.gm[1] > 0 or self.rrw[1] > 0

    @property
    def residual_variance(self) -> float:
        """Variance of the integral residuals (part of the white noise's variance R)."""
        return self.gm[3] + self.rrw[3]

    def innovations(self, white_sigma: float) -> np.ndarray:
        """The constants of :func:`triad_kernel` for white noise of 1-sigma ``white_sigma``
        a sample: (white sigma, active, phi, H0, H1, Q0, Q1, A0, A1, A Q A^T, R) with R the
        white variance plus the integral residuals (module docstring)."""
        phi, s_gm, w_gm, _ = self.gm
        _, s_rw, w_rw, _ = self.rrw
        q0, q1 = s_gm * s_gm, s_rw * s_rw
        r = white_sigma * white_sigma + self.residual_variance
        return np.array([white_sigma, 1.0 if self.active else 0.0, phi, w_gm * (1.0 + phi), 2.0 * w_rw,
                         q0, q1, w_gm, w_rw, w_gm * w_gm * q0 + w_rw * w_rw * q1, r])


@dataclass
class ProcessState:
    """The carried state of one triad: Gauss-Markov and random-walk biases, quantiser remainder."""

    gm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    rrw: np.ndarray = field(default_factory=lambda: np.zeros(3))
    remainder: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: the innovations form's predicted state (3 axes x (Gauss-Markov, random walk)) and its
    #: error covariance (P00, P01, P11), common to the axes; the dither angle of the last sample
    xhat: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))
    cov: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dither: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def to_dict(self) -> dict:
        return {"gm": self.gm.tolist(), "rrw": self.rrw.tolist(), "remainder": self.remainder.tolist()}


#: the relative margin of :func:`_count`'s fast path: an accumulator farther than this from a
#: multiple of the quantum (relative to itself) has the same whole number of quanta from
#: ``acc * (1 / q)`` as from ``acc / q`` (both are within 2^-52 of acc / q; 1e-15 = 4.5 2^-52)
COUNT_MARGIN = 1e-15


@numba.njit(cache=True, nogil=True, inline="always")
def _count(acc, q, iq):
    """(whole quanta in ``acc``, remainder in [0, q)), the remainder kept in range against
    round-off in acc / q. An accumulator already inside (0, q) (an axis at rest against a
    quantum larger than its increments) holds no quantum: (0, acc) at once. (Without this
    branch the same path gives the same (0, acc): ``acc * iq`` < 1 floors to 0 and leaves acc;
    rounded up to 1 it leaves a negative remainder, which the division and its correction
    bring back. The branch is kept for the gyro at rest against a 1.5 arcsec quantum, where
    it is taken sample after sample and predicted: the closed form's case (a) ran 5-10 %
    slower without it, in runs taking turns with it on a quiet machine.)
    ``iq`` = 1 / q: the count comes from a multiplication (4 cycles on the remainder's carried
    chain, not the division's 14) unless the remainder it leaves lies within
    :data:`COUNT_MARGIN` of 0 or q, where the two could differ and the division decides: the
    numbers of ``floor(acc / q)``, bit for bit."""
    if 0.0 < acc < q:
        return 0.0, acc
    count = math.floor(acc * iq)
    r = acc - count * q
    tol = COUNT_MARGIN * abs(acc)
    if tol < r < q - tol:
        return count, r
    count = math.floor(acc / q)
    r = acc - count * q
    if r < 0.0:
        count -= 1.0
        r = acc - count * q
    elif r >= q:
        count += 1.0
        r = acc - count * q
    return count, r


@numba.njit(cache=True, nogil=True)
def quantise(x, q, remainder):
    """Pulse counting in place: ``x`` ``(m, 3)`` true increments become whole multiples of
    ``q``; ``remainder`` ``(3,)`` (in [0, q)) is carried in and out."""
    m = x.shape[0]
    iq = 1.0 / q
    for j in range(m):
        for c in range(3):
            count, r = _count(remainder[c] + x[j, c], q, iq)
            x[j, c] = count * q
            remainder[c] = r


@numba.njit(cache=True, nogil=True)
def quantise_dithered(x, q, remainder, last, dither):
    """The dithered counter in place (module docstring): ``x`` ``(m, 3)`` true increments,
    ``dither`` ``(m, 3)`` the dither angles d_k in [0, q) (modulo one quantum), ``last``
    ``(3,)`` the previous sample's dither angle and ``remainder`` ``(3,)``, carried in and out."""
    m = x.shape[0]
    iq = 1.0 / q
    for j in range(m):
        for c in range(3):
            dd = dither[j, c] - last[c]
            count, r = _count(remainder[c] + x[j, c] + dd, q, iq)
            x[j, c] = count * q - dd
            remainder[c] = r
            last[c] = dither[j, c]


@numba.njit(cache=True, nogil=True, inline="always")
def innovation_step(p00, p01, p11, ph, h0, h1, q0, q1, a0, a1, aq, rr):
    """One step of the innovations form's deterministic recursion (module docstring), common to
    the three axes of a triad: from the error covariance (P00, P01, P11) and the constants
    ``coef[2:]`` of :meth:`TriadProcess.innovations` (numbers, not the array: an array passed
    to an inlined function costs two reference-count operations a call), the next covariance,
    the gains (K0, K1) and sqrt(S)."""
    hp0 = h0 * p00 + h1 * p01
    hp1 = h0 * p01 + h1 * p11
    s = h0 * hp0 + h1 * hp1 + aq + rr
    c0 = ph * hp0 + q0 * a0
    c1 = hp1 + q1 * a1
    inv = 1.0 / s
    k0 = c0 * inv
    k1 = c1 * inv
    return ph * ph * p00 + q0 - k0 * c0, ph * p01 - k0 * c1, p11 + q1 - k1 * c1, k0, k1, math.sqrt(s)


@numba.njit(cache=True, nogil=True, inline="always")
def finish_axis(x, z, u, act, ss, k0, k1, w, ph, h0, h1, xh0, xh1, q, iq, dith, rem, last):
    """One axis of one sample: the deterministic increment ``x`` plus the innovations form's
    output (``act``; predicted state (xh0, xh1), gains from :func:`innovation_step`, ``ph``,
    ``h0``, ``h1`` = ``coef[2:5]``) or the white noise ``w z`` (``w`` = ``coef[0]``), ``z`` the
    axis's standard normal draw (0 when neither is on), then
    the counter of quantum ``q`` (``q > 0``, ``iq`` = 1 / q; ``dith``: the dithered counter, dither angle
    ``q u``, ``u`` the axis's uniform draw), remainder ``rem`` and last dither angle ``last``
    carried. Returns (x, xh0, xh1, rem, last). The draws are the caller's, so each stream is
    drawn where its loop runs (a generator passed down costs more than the step)."""
    if act:
        e = ss * z
        x = x + (h0 * xh0 + h1 * xh1 + e)
        xh0 = ph * xh0 + k0 * e
        xh1 = xh1 + k1 * e
    elif w > 0.0:
        x = x + z * w
    if q > 0.0:
        if dith:
            d = q * u
            dd = d - last
            count, r = _count(rem + x + dd, q, iq)
            x = count * q - dd
            last = d
        else:
            count, r = _count(rem + x, q, iq)
            x = count * q
        rem = r
    return x, xh0, xh1, rem, last


@numba.njit(cache=True, nogil=True, inline="always")
def _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, act, draw, quant, dith, pre, gains):
    """:func:`triad_kernel`'s loop; inlined with constant flags, one specialised loop per
    combination (with the flags known the compiler drops the branches and keeps the state in
    registers: 2.5 times faster than one loop testing them). ``pre``: the gains and sqrt(S) of
    each sample given in ``gains`` ``(m, 3)`` (computed, and ``cov`` carried, by the caller)."""
    p00, p01, p11 = cov[0], cov[1], cov[2]
    x00, x01, x10, x11, x20, x21 = xhat[0, 0], xhat[0, 1], xhat[1, 0], xhat[1, 1], xhat[2, 0], xhat[2, 1]
    r0, r1, r2, l0, l1, l2 = rem[0], rem[1], rem[2], last[0], last[1], last[2]
    k0 = k1 = ss = 0.0
    qq = q if quant else 0.0
    iq = 1.0 / q if quant else 0.0
    w, ph, h0, h1, q0, q1, a0, a1, aq, rr = (coef[0], coef[2], coef[3], coef[4], coef[5], coef[6], coef[7],
                                             coef[8], coef[9], coef[10])
    zb = np.zeros(3 * DRAW_BLOCK)
    ub = np.zeros(3 * DRAW_BLOCK)
    m = x.shape[0]
    for jb in range(0, m, DRAW_BLOCK):
        mb = min(DRAW_BLOCK, m - jb)
        if draw:
            fill(rng, True, zb, 3 * mb)
        if dith:
            fill(rngd, False, ub, 3 * mb)
        for jj in range(mb):
            j = jb + jj
            if act:
                if pre:
                    k0 = gains[j, 0]
                    k1 = gains[j, 1]
                    ss = gains[j, 2]
                else:
                    p00, p01, p11, k0, k1, ss = innovation_step(p00, p01, p11, ph, h0, h1, q0, q1, a0, a1, aq, rr)
            i = 3 * jj
            x[j, 0], x00, x01, r0, l0 = finish_axis(x[j, 0], zb[i], ub[i], act, ss, k0, k1, w, ph, h0, h1, x00, x01,
                                                    qq, iq, dith, r0, l0)
            x[j, 1], x10, x11, r1, l1 = finish_axis(x[j, 1], zb[i + 1], ub[i + 1], act, ss, k0, k1, w, ph, h0, h1,
                                                    x10, x11, qq, iq, dith, r1, l1)
            x[j, 2], x20, x21, r2, l2 = finish_axis(x[j, 2], zb[i + 2], ub[i + 2], act, ss, k0, k1, w, ph, h0, h1,
                                                    x20, x21, qq, iq, dith, r2, l2)
    if not pre:
        cov[0], cov[1], cov[2] = p00, p01, p11
    xhat[0, 0], xhat[0, 1], xhat[1, 0], xhat[1, 1], xhat[2, 0], xhat[2, 1] = x00, x01, x10, x11, x20, x21
    rem[0], rem[1], rem[2], last[0], last[1], last[2] = r0, r1, r2, l0, l1, l2


@numba.njit(cache=True, nogil=True)
def triad_kernel(x, rng, coef, cov, xhat, q, dith, rem, last, rngd):
    """The stochastic part of one sensor triad and its quantiser, in place on the deterministic
    increments ``x`` ``(m, 3)``. ``coef`` from :meth:`TriadProcess.innovations`: with the
    processes active each sample adds the innovations form's output (module docstring; ``cov``
    (P00, P01, P11) and ``xhat`` ``(3, 2)`` carried), else ``rng``'s white noise times
    ``coef[0]`` (numpy's draws, three a sample in axis order; 0: none drawn). Then, ``q > 0``,
    the counter (``dith`` False) or the dithered counter (dither angles ``q * rngd.random()``,
    three a sample), remainder ``rem`` and last dither angle ``last`` carried."""
    act = coef[1] > 0.0
    white = coef[0] > 0.0
    g = np.zeros((1, 3))
    if q > 0.0:
        if dith:
            if act:
                _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, True, True, False, g)
            else:
                _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, False, white, True, True, False, g)
        elif act:
            _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, True, False, False, g)
        else:
            _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, False, white, True, False, False, g)
    elif act:
        _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, False, False, False, g)
    else:
        _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, False, white, False, False, False, g)


@numba.njit(cache=True, nogil=True)
def triad_kernel_gains(x, gains, rng, coef, cov, xhat, q, dith, rem, last, rngd):
    """:func:`triad_kernel` for active processes whose deterministic recursion (the gains K0, K1
    and sqrt(S) of each sample, ``gains`` ``(m, 3)``, from :func:`innovation_step`; ``cov``
    carried) the caller has already run: a simulator lane runs it beside its own arithmetic,
    where its latency-bound chain (some 50 cycles a sample) costs nothing. The same numbers."""
    if q > 0.0:
        if dith:
            _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, True, True, True, gains)
        else:
            _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, True, False, True, gains)
    else:
        _triad_loop(x, rng, coef, cov, xhat, q, rem, last, rngd, True, True, False, False, True, gains)

"""Allan analysis of IMU increments: overlapping Allan deviation and the IEEE Std 952 terms.

Plain arrays in, typed results out::

    curve = allan_curve(dtheta[:, 0], rate_hz=100.0, segments=stops)   # AllanCurve
    fit = fit_ieee952(curve)                                           # NoiseFit
    result = analyse(imu_data)                                         # AllanResult (6 axes)

**Deviation.** The overlapping Allan variance of the *rate* (increment / dt) at the octave
cluster times tau = m tau0, m = 1, 2, 4, ..., from the second differences of the phase
(the cumulative increment, its segment mean rate removed): the estimator of
:func:`allantools.oadev` (equal to it to round-off, tested), in a compiled loop that is
about 6x faster per tau than allantools' numpy one. For m >= 16 the start points are
s = m/8 samples apart instead of 1: the estimate is still the unbiased overlapping one;
neighbouring terms of one cluster time are almost fully correlated, so this changes it by
much less than its confidence interval (tested) and saves most of the work on long records.
allantools provides the degrees of freedom and the intervals.

**Stops.** On a turntable the record is cut into its stops (contiguous samples with the same
stop label; turns and samples across a boundary, label -1, left out; also cut where the time
stamps have a gap). A stop's mean rate (Earth rate and bias seen in that attitude) differs
from stop to stop, so each stop is analysed alone and the stops are pooled: the variance at
each tau is the mean of all stops' second differences (each stop weighted by its number of
terms), and its degrees of freedom are the sum of the stops' (independent stops). A static
unit is one segment, the whole record.

**Confidence.** The equivalent degrees of freedom (edf) at each tau: before a fit,
Greenhall's (:func:`allantools.edf_greenhall`, overlapping ADEV) for the noise type of each
tau (quantisation alpha = 2, white alpha = 0, bias instability alpha = -1, rate random walk
and ramp alpha = -2); after a fit, 2 model^2 / var from the exact covariance of the
estimates under the fitted model (below), which also covers mixed noise types and the
strided estimator. The interval of the deviation is the chi-square one,
:func:`allantools.confidence_interval`. ``clusters`` is the number of independent clusters,
floor(n / m) summed over the stops.

**Fit.** IEEE Std 952 (Annex C), the Allan variance of the rate

    sigma^2(tau) = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3 [+ R^2 tau^2 / 2]

is linear in (Q^2, N^2, B^2, K^2, R^2): weighted least squares with every coefficient >= 0
(:func:`scipy.optimize.lsq_linear`), generalised least squares with the covariance of the
estimates taken from the model itself and iterated (weights from the noisy estimates would
bias the fit low); the first pass uses Greenhall's edf and no correlation.
Signatures (SPEC): white noise slope -1/2, N read at tau = 1 s; rate random walk slope +1/2,
K read at tau = 3 s; quantisation slope -1, Q = q / sqrt(12); bias instability flat at
0.664 B. The Gauss-Markov reading replaces the flat B term by a first-order Gauss-Markov
bias (stationary sigma, correlation time T_c),

    sigma^2(tau) = 2 sigma^2 T_c^2 / tau^2 (tau / T_c - (3 - 4 e^(-tau/T_c) + e^(-2 tau/T_c)) / 2)

(peak 0.618 sigma at tau = 1.89 T_c), fitted over T_c on a grid refined by a 1-d search.

Intervals of the coefficients come from the generalised least squares covariance with the
**exact covariance of the variance estimates** (:func:`basis_covariance`): the estimates at
all cluster times are quadratic forms of one Gaussian phase record, so with the generalised
covariance G of each IEEE 952 term (white phase, white rate, flicker rate, rate random walk:
:func:`_gencov`) Cov(avar_a, avar_b) is a sum over pairs of second differences of
2 C_ab^2 (Isserlis), counted exactly for the estimator as computed (its strides, each
segment with its own mean, pooled over segments) and weighted by the fitted coefficients;
it is iterated with the fit. It reproduces Greenhall's edf on the diagonal (within 2 % for
white rate, flicker and random walk beyond one sample), the Monte Carlo correlations of
neighbouring octaves, and mixed noise types (quantisation in white noise) that a one-type
edf misses. No factor is applied: over 150 records of 6 h at 10 Hz of white noise, flicker,
random walk and quantisation (tests/allan_noise.py), the standard deviation of
(estimate - truth) / sigma is 1.01, 1.01, 0.95, 0.97 for Q^2, N^2, B^2, K^2
(the Monte Carlo chain of neighbour correlations used before needed a factor 1.25).
Terms seen only in the last two or three octaves (a few clusters, skewed chi-square) can
still be too confident; the Gauss-Markov
reading's intervals are widened by ``GM_INTERVAL_INFLATION`` = 3. A coefficient at its bound (0) is
reported as an upper limit. ``chi2 / dof`` of the fit is its health: far above 1 means the
model does not describe the data (a sinusoid, a thermal transient, a missing term).
"""
from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from .jit import numba
from . import units
from .config import InputError

__all__ = ["AllanCurve", "Term", "NoiseFit", "AxisAnalysis", "AllanResult", "allan_curve", "fit_ieee952",
           "gm_avar", "stop_segments", "analyse", "TERMS", "plot_allan", "basis_covariance",
           "GM_INTERVAL_INFLATION"]

#: IEEE 952 terms, in order, and the Allan variance each contributes per unit coefficient^2
TERMS = ("Q", "N", "B", "K", "R")
_BASIS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "Q": lambda t: 3.0 / t ** 2,
    "N": lambda t: 1.0 / t,
    "B": lambda t: np.full_like(t, 2.0 * math.log(2.0) / math.pi),
    "K": lambda t: t / 3.0,
    "R": lambda t: t ** 2 / 2.0,
}
#: power-law noise exponent alpha (S_y ~ f^alpha) each term stands for (Greenhall's edf)
_ALPHA = {"Q": 2, "N": 0, "B": -1, "K": -2, "R": -2, "GM": -1}
#: factor on the Gauss-Markov reading's intervals (sigma, tau_c), whose linearised intervals were
#: about 3x narrower than the scatter over the axes of simulated records
#: (tests/test_allan.py::test_simulator_processes_recovered)
GM_INTERVAL_INFLATION = 3.0
_STRIDE_DIV = 8       # phase stride s = m // 8 for m >= 16
_Z68, _Z95 = 1.0, 1.959963984540054


# ---------------------------------------------------------------- the deviation
@dataclass
class AllanCurve:
    """Overlapping Allan variance of a rate at the cluster times ``taus`` (s), pooled over
    segments. ``avar`` in (unit/s)^2 for increments in unit; ``n_terms`` second differences
    summed; ``clusters`` independent clusters; ``edf`` Greenhall's equivalent degrees of
    freedom (for the noise type ``alpha`` assumed at each tau)."""

    taus: np.ndarray
    avar: np.ndarray
    n_terms: np.ndarray
    clusters: np.ndarray
    segment_lengths: np.ndarray
    rate_hz: float
    edf: np.ndarray = None
    alpha: np.ndarray = None
    strides: np.ndarray = None      # start-point stride of each tau's estimator (1: every start point)

    def __post_init__(self):
        if self.alpha is None:
            self.alpha = np.zeros(len(self.taus), dtype=int)
        if self.strides is None:
            self.strides = np.ones(len(self.taus), dtype=np.int64)
        if self.edf is None:
            self.set_alpha(self.alpha)

    @property
    def adev(self) -> np.ndarray:
        return np.sqrt(self.avar)

    def set_alpha(self, alpha: Sequence[int]) -> None:
        """Noise type per tau; recomputes the degrees of freedom."""
        self.alpha = np.asarray(alpha, dtype=int)
        m = np.rint(self.taus * self.rate_hz).astype(int)
        lengths, counts = np.unique(self.segment_lengths, return_counts=True)
        edf = np.zeros(len(m))
        for i, (mi, a) in enumerate(zip(m, self.alpha)):
            for n, c in zip(lengths, counts):
                if n >= 2 * mi + 1:   # phase points n + 1 >= 2 m + 2: at least one term
                    edf[i] += c * _edf(int(a), int(mi), int(n) + 1)
        self.edf = np.maximum(edf, 1e-9)

    def interval(self, level: float = 0.6826894921370859) -> tuple[np.ndarray, np.ndarray]:
        """Chi-square confidence interval (lo, hi) of the deviation at each tau."""
        import allantools

        lo, hi = np.empty(len(self.taus)), np.empty(len(self.taus))
        for i, (d, e) in enumerate(zip(self.adev, self.edf)):
            lo[i], hi[i] = allantools.confidence_interval(d, e, ci=level)
        return lo, hi


@functools.lru_cache(maxsize=4096)
def _edf(alpha: int, m: int, n_phase: int) -> float:
    """Greenhall's edf of the overlapping Allan variance (allantools), cached."""
    import allantools

    return float(allantools.edf_greenhall(alpha, 2, m, n_phase, overlapping=True))


def stop_segments(label: np.ndarray, t_stamp: np.ndarray | None = None, rate_hz: float | None = None,
                  min_samples: int = 8) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` of the contiguous runs of one stop label >= 0, cut where the
    time stamps jump by more than 1.5 sample intervals; runs shorter than ``min_samples``
    are dropped."""
    label = np.asarray(label)
    n = len(label)
    cut = np.zeros(n + 1, dtype=bool)
    cut[0] = cut[n] = True
    cut[1:n] |= label[1:] != label[:-1]
    if t_stamp is not None and rate_hz:
        cut[1:n] |= np.diff(np.asarray(t_stamp, dtype=float)) > 1.5 / rate_hz
    edges = np.flatnonzero(cut)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if label[a] >= 0 and b - a >= min_samples]


def _octave_ms(n_max: int) -> np.ndarray:
    """m = 1, 2, 4, ... with at least 4 independent clusters in the longest segment."""
    top = max(1, n_max // 4)
    return 2 ** np.arange(int(math.floor(math.log2(top))) + 1)


def allan_curve(increments: np.ndarray, rate_hz: float, segments: Sequence[tuple[int, int]] | None = None,
                ms: Sequence[int] | None = None, *, stride_div: int | None = _STRIDE_DIV) -> AllanCurve:
    """Overlapping Allan variance of the rate ``increments * rate_hz`` (``increments`` ``(n,)``,
    one sample interval each), pooled over ``segments`` (default: the whole record), at
    cluster sizes ``ms`` (default octaves up to a quarter of the longest segment).
    ``stride_div=None`` takes every start point (exactly :func:`allantools.oadev`)."""
    inc = np.asarray(increments, dtype=float)
    if inc.ndim != 1:
        raise ValueError(f"increments must be one axis, shape (n,), got {inc.shape}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz}")
    segments = [(0, len(inc))] if segments is None else list(segments)
    lengths = np.array([b - a for a, b in segments], dtype=int)
    if len(lengths) == 0 or lengths.max() < 8:
        raise ValueError("no segment of at least 8 samples")
    ms = _octave_ms(int(lengths.max())) if ms is None else np.asarray(ms, dtype=np.int64)
    strides = np.ones(len(ms), dtype=np.int64)
    if stride_div is not None:
        for j, m in enumerate(ms):      # the largest power of 2 <= m / stride_div dividing m
            s = 1 << int(math.floor(math.log2(max(1, m // stride_div))))
            while m % s:
                s //= 2
            strides[j] = s
    tau0 = 1.0 / rate_hz
    sum_sq = np.zeros(len(ms))
    n_terms = np.zeros(len(ms))
    clusters = np.zeros(len(ms))
    for a, b in segments:
        seg = inc[a:b]
        x = np.empty(len(seg) + 1)
        x[0] = 0.0
        np.cumsum(seg - seg.mean(), out=x[1:])          # phase; a constant rate changes nothing
        # the phase taken every s-th point, halving from level to level (contiguous arrays)
        xs, s_cur = x, 1
        for j in np.argsort(strides, kind="stable"):
            while s_cur < strides[j]:
                xs = np.ascontiguousarray(xs[::2])
                s_cur *= 2
            acc, k = _second_differences(xs, int(ms[j] // s_cur))
            sum_sq[j] += acc
            n_terms[j] += k
        clusters += len(seg) // ms
    keep = n_terms > 0
    taus = ms[keep] * tau0
    return AllanCurve(taus, sum_sq[keep] / n_terms[keep] / (2.0 * taus ** 2), n_terms[keep], clusters[keep],
                      lengths, float(rate_hz), strides=strides[keep])


@numba.njit(cache=True, nogil=True)
def _second_differences(x, m):
    """sum over i of (x[i+2m] - 2 x[i+m] + x[i])^2, and the number of terms."""
    acc = 0.0
    k = x.shape[0] - 2 * m
    for i in range(k):
        d = x[i + 2 * m] - 2.0 * x[i + m] + x[i]
        acc += d * d
    return acc, max(k, 0)


# ---------------------------------------------------------------- the fit
@dataclass
class Term:
    """One noise coefficient, SI: ``value`` and its 68 % and 95 % intervals; ``upper_limit``
    when the fit put it at zero (the 95 % bound is then the statement)."""

    name: str
    value: float
    lo68: float
    hi68: float
    lo95: float
    hi95: float
    upper_limit: bool = False

    def to_dict(self, factor: float = 1.0) -> dict:
        return {"value": self.value / factor, "ci68": [self.lo68 / factor, self.hi68 / factor],
                "ci95": [self.lo95 / factor, self.hi95 / factor], "upper_limit": self.upper_limit}


def gm_avar(tau: np.ndarray, sigma: float, tau_c: float) -> np.ndarray:
    """Allan variance of the rate of a first-order Gauss-Markov process (stationary sigma,
    correlation time tau_c)."""
    u = np.asarray(tau, dtype=float) / tau_c
    return 2.0 * sigma ** 2 / u ** 2 * (u - 0.5 * (3.0 - 4.0 * np.exp(-u) + np.exp(-2.0 * u)))


@dataclass
class NoiseFit:
    """IEEE 952 coefficients of one axis (SI: Q rad or m/s, N rad/sqrt(s) or m/s/sqrt(s),
    B rad/s or m/s^2, K rad/s/sqrt(s) or m/s^2/sqrt(s), R rad/s^2 or m/s^3) with the Gauss-
    Markov reading (``gm_sigma``, ``gm_tau``; None when no bump is seen), and the fit's health."""

    terms: dict[str, Term]
    coef: np.ndarray
    coef_cov: np.ndarray
    chi2: float
    dof: int
    gm_sigma: Term | None = None
    gm_tau: Term | None = None
    gm_terms: dict[str, Term] = field(default_factory=dict)
    gm_chi2: float = float("nan")
    gm_dof: int = 1
    names: tuple = TERMS[:4]

    def model(self, tau) -> np.ndarray:
        tau = np.asarray(tau, dtype=float)
        return sum(c * _BASIS[n](tau) for n, c in zip(self.names, self.coef))

    def gm_model(self, tau) -> np.ndarray | None:
        """The Gauss-Markov reading's Allan variance (None when no bump was seen)."""
        if self.gm_sigma is None:
            return None
        tau = np.asarray(tau, dtype=float)
        return sum(t.value ** 2 * _BASIS[n](tau) for n, t in self.gm_terms.items()) + \
            gm_avar(tau, self.gm_sigma.value, self.gm_tau.value)

    def contributions(self, tau) -> dict[str, np.ndarray]:
        tau = np.asarray(tau, dtype=float)
        return {n: c * _BASIS[n](tau) for n, c in zip(self.names, self.coef)}


# ------------------------------------------------- the covariance of the estimates
#: terms whose estimates' covariance is modelled (R, a deterministic ramp, adds none)
_COV_TERMS = ("Q", "N", "B", "K")
_LAG_FULL = 6                   # octaves apart up to which every start-point offset is summed


def _gencov(term: str, h: np.ndarray, tau0: float) -> np.ndarray:
    """Generalised covariance of the phase x (the summed increments) per unit coefficient^2,
    at lags of ``h`` samples: the function G with Cov(sum a_i x_i, sum b_j x_j) =
    sum a_i b_j G(t_i - t_j) for combinations that annihilate straight lines (second
    differences do). White phase (Q) G = [h = 0]; white rate (N) G = -|t| / 2 (x a Brownian
    motion); flicker rate (B) G = t^2 ln|t| / (2 pi) (order-1 intrinsic function; its
    4 ln2 / (2 pi) = (2 ln2 / pi) per B^2 is the IEEE 952 floor); rate random walk (K)
    G = |t|^3 / 12 (x an integrated Brownian motion). (Reference form of :func:`_pair_c`.)"""
    h = np.asarray(h)
    if term == "Q":
        return (h == 0).astype(float)
    t = np.abs(h * tau0)
    if term == "N":
        return -0.5 * t
    if term == "K":
        return t ** 3 / 12.0
    out = np.zeros(t.shape)
    nz = t > 0
    out[nz] = t[nz] ** 2 * np.log(t[nz]) / (2.0 * math.pi)
    return out


@numba.njit(cache=True, nogil=True)
def _pair_c(delta, ma, mb, tau0, with_q):
    """``(4, len(delta))``: covariance per unit coefficient^2 of (Q, N, B, K) of the second
    difference of cluster size ``ma`` at 0 and that of ``mb`` at ``delta`` (samples):
    sum_uv w_u w_v G(delta + v mb - u ma), G of :func:`_gencov`."""
    w = (1.0, -2.0, 1.0)
    out = np.zeros((4, delta.shape[0]))
    inv2pi = 1.0 / (2.0 * np.pi)
    for k in range(delta.shape[0]):
        cq = cn = cb = ck = 0.0
        for u in range(3):
            for v in range(3):
                h = delta[k] + v * mb - u * ma
                ww = w[u] * w[v]
                if h == 0:
                    cq += ww
                    continue
                t = abs(h) * tau0
                cn -= 0.5 * ww * t
                cb += ww * t * t * np.log(t) * inv2pi
                ck += ww * t * t * t / 12.0
        out[0, k] = cq if with_q else 0.0
        out[1, k] = cn
        out[2, k] = cb
        out[3, k] = ck
    return out


@numba.njit(cache=True, nogil=True)
def _pair_count(k, r, na, nb):
    """Number of pairs (i of a, j of b) with j r - i = k, 0 <= i < na, 0 <= j < nb."""
    out = np.zeros(k.shape[0])
    for q in range(k.shape[0]):
        lo = max(0, -((-k[q]) // r))
        hi = min(nb - 1, (na - 1 + k[q]) // r)
        if hi >= lo:
            out[q] = hi - lo + 1
    return out


def _n_starts(n: int, m: int, s: int) -> int:
    """Second differences of cluster size m at stride s in a segment of n samples."""
    return max(0, -(-(n + 1) // s) - 2 * (m // s))


def _pair_moments(ma, sa, mb, sb, lengths, counts, tau0) -> np.ndarray:
    """``(4, 4)``: sum over the segments and over the pairs of second differences (i of a,
    stride ``sa`` <= ``sb``; j of b) of 2 C^t_ij C^t'_ij, C^t the covariance of the two
    differences per unit coefficient^2 of term t (Isserlis: Cov(d_i^2, d_j^2) = 2 C_ij^2).
    The differences of a start ``sa`` apart (k = offset / sa); for each offset the number of
    pairs in a segment of n samples is counted exactly. Summed over offsets where C can
    matter: the windows overlap, plus 4 windows of b either side (the flicker's C falls as
    offset^-2 there: a tail below 1e-3). Pairs more than ``_LAG_FULL`` octaves apart take every
    g-th offset (g = 2^(lag - _LAG_FULL)), weighted g, and no white-phase part (it lives on
    coinciding points, a few in 10^4 of such a pair's sum)."""
    r = sb // sa
    lag = int(round(abs(math.log2(mb / ma))))
    g = 1 << max(0, lag - _LAG_FULL)
    tail = 4 * max(ma, mb)
    k = np.arange(-((2 * ma + tail) // sa), (2 * mb + tail) // sa + 1, g, dtype=np.int64)
    C = _pair_c(k * sa, ma, mb, tau0, g == 1)
    mult = np.zeros(len(k))
    for n, c in zip(lengths, counts):
        na, nb = _n_starts(int(n), ma, sa), _n_starts(int(n), mb, sb)
        if na and nb:
            mult += c * _pair_count(k, r, na, nb)
    return 2.0 * g * np.einsum("k,ik,jk->ij", mult, C, C)


@functools.lru_cache(maxsize=32)
def _basis_cov_cached(ms: tuple, strides: tuple, lengths: tuple, counts: tuple, tau0: float) -> np.ndarray:
    T = len(ms)
    nt = np.array([sum(c * _n_starts(n, m, s) for n, c in zip(lengths, counts)) for m, s in zip(ms, strides)], float)
    M = np.zeros((T, T, len(_COV_TERMS), len(_COV_TERMS)))
    for a in range(T):
        for b in range(a, T):
            lo, hi = (a, b) if strides[a] <= strides[b] else (b, a)
            P = _pair_moments(ms[lo], strides[lo], ms[hi], strides[hi], lengths, counts, tau0)
            M[a, b] = M[b, a] = P / (nt[a] * nt[b] * 4.0 * (ms[a] * tau0) ** 2 * (ms[b] * tau0) ** 2)
    M.flags.writeable = False
    return M


def basis_covariance(curve: AllanCurve) -> np.ndarray:
    """``(T, T, 4, 4)`` with Cov(avar_a, avar_b) = sum_tt' theta_t theta_t' M[a, b, t, t'] for
    Gaussian noise of coefficients theta = (Q^2, N^2, B^2, K^2): exact for the estimator as
    computed (its strides, each segment with its own mean, pooled), up to the truncations of
    :func:`_pair_moments`. Depends on the cluster sizes, strides and segment lengths only
    (cached: the six axes of one dataset share it)."""
    ms = tuple(int(m) for m in np.rint(curve.taus * curve.rate_hz))
    lengths, counts = np.unique(curve.segment_lengths, return_counts=True)
    return _basis_cov_cached(ms, tuple(int(s) for s in curve.strides), tuple(int(n) for n in lengths),
                             tuple(int(c) for c in counts), 1.0 / curve.rate_hz)


def _estimate_cov(M: np.ndarray, names: Sequence[str], coef: np.ndarray, floor_var: np.ndarray) -> np.ndarray:
    """Covariance of the variance estimates under the fitted model ``coef`` (of ``names``);
    each variance at least ``floor_var``."""
    theta = np.zeros(len(_COV_TERMS))
    for n, c in zip(names, coef):
        if n in _COV_TERMS:
            theta[_COV_TERMS.index(n)] = max(float(c), 0.0)
    V = np.einsum("abij,i,j->ab", M, theta, theta)
    d = np.sqrt(np.maximum(np.diag(V), 1e-300))
    R = V / np.outer(d, d)
    np.fill_diagonal(R, 1.0)
    sd = np.sqrt(np.maximum(np.diag(V), floor_var))
    return R * np.outer(sd, sd)


def _factor(V: np.ndarray) -> np.ndarray:
    """Cholesky factor of a covariance; the truncations can leave it a hair off positive
    definite: eigenvalues then clipped at 1e-9 of the largest (relative to the diagonal)."""
    d = np.sqrt(np.diag(V))
    R = V / np.outer(d, d)
    try:
        return np.linalg.cholesky(R) * d[:, None]
    except np.linalg.LinAlgError:
        w, U = np.linalg.eigh(R)
        R = (U * np.maximum(w, 1e-9 * w.max())) @ U.T
        return np.linalg.cholesky(R) * d[:, None]


def _whiten(A, y, L):
    rhs = np.column_stack([A, y])
    out = np.linalg.solve(L, rhs)
    return out[:, :-1], out[:, -1]


def _lsq(A, y, L):
    """Generalised least squares (covariance L L^T) with every coefficient >= 0."""
    from scipy.optimize import lsq_linear

    Aw, yw = _whiten(A, y, L)
    scale = np.linalg.norm(Aw, axis=0)
    scale[scale == 0] = 1.0
    res = lsq_linear(Aw / scale, yw, bounds=(0.0, np.inf), method="bvls")
    return res.x / scale


def _cov(A, L):
    Aw, _ = _whiten(A, np.zeros(A.shape[0]), L)
    scale = np.linalg.norm(Aw, axis=0)
    scale[scale == 0] = 1.0
    info = (Aw / scale).T @ (Aw / scale)
    return np.linalg.pinv(info) / np.outer(scale, scale)


def _chi2(r, L):
    _, rw = _whiten(np.zeros((len(r), 1)), r, L)
    return float(rw @ rw)


def _term(name, c, var) -> Term:
    """A coefficient from its square ``c`` with variance ``var`` (intervals mapped through
    sqrt); an upper limit when ``c`` is not above zero at 95 %."""
    s = math.sqrt(max(var, 0.0))
    root = lambda v: math.sqrt(max(v, 0.0))  # noqa: E731
    return Term(name, root(c), root(c - _Z68 * s), root(c + _Z68 * s), root(c - _Z95 * s), root(c + _Z95 * s),
                upper_limit=bool(c - _Z95 * s <= 0.0))


def fit_ieee952(curve: AllanCurve, terms: Sequence[str] = ("Q", "N", "B", "K"), *, gauss_markov: bool = True,
                iterations: int = 4) -> NoiseFit:
    """Weighted least squares of the IEEE 952 model on ``curve`` (see the module docstring).
    Also sets ``curve``'s noise type per tau (hence its edf) from the fitted model."""
    names = tuple(t for t in TERMS if t in terms)
    tau, y = curve.taus, curve.avar
    A = np.stack([_BASIS[n](tau) for n in names], axis=1)
    if not np.any(y > 0):
        raise ValueError("the Allan variance is zero at every tau (constant increments)")
    floor = 1e-12 * float(y.max())
    model = np.maximum(y, floor)
    M = basis_covariance(curve)
    L = np.diag(model * np.sqrt(2.0 / curve.edf))       # first pass: independent, Greenhall's edf
    for _ in range(iterations):
        coef = _lsq(A, y, L)
        model = np.maximum(A @ coef, np.maximum(1e-3 * y, floor))
        curve.set_alpha([_ALPHA[names[j]] for j in np.argmax(A * coef, axis=1)])
        V = _estimate_cov(M, names, coef, 2.0 / curve.edf * np.maximum(1e-3 * y, floor) ** 2)
        L = _factor(V)
    cov = _cov(A, L)
    chi2 = _chi2(y - model, L)
    curve.edf = np.maximum(2.0 * model ** 2 / np.diag(V), 1e-9)    # exact under the fitted model
    dof = max(1, len(y) - int((coef > 0).sum()))
    out = NoiseFit({n: _term(n, c, cov[j, j]) for j, (n, c) in enumerate(zip(names, coef))}, coef, cov, chi2, dof,
                   names=names)
    if gauss_markov:
        _fit_gm(out, curve, [n for n in names if n != "B"], L)
    return out


def _fit_gm(fit: NoiseFit, curve: AllanCurve, names: list[str], L: np.ndarray) -> None:
    """The Gauss-Markov reading: the flat B term replaced by gm_avar(sigma, T_c); T_c on a
    log grid over the cluster times, then a bounded 1-d search."""
    from scipy.optimize import minimize_scalar

    tau, y = curve.taus, curve.avar
    if len(tau) < len(names) + 2:
        return
    A0 = np.stack([_BASIS[n](tau) for n in names], axis=1)

    def solve(log_tc):
        A = np.column_stack([A0, gm_avar(tau, 1.0, math.exp(log_tc))])
        c = _lsq(A, y, L)
        return _chi2(A @ c - y, L), c, A

    grid = np.linspace(math.log(tau[0] / 4.0), math.log(tau[-1]), 40)
    chi = [solve(g)[0] for g in grid]
    k = int(np.argmin(chi))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    best = minimize_scalar(lambda g: solve(g)[0], bounds=(lo, hi), method="bounded",
                           options={"xatol": 1e-4}).x if hi > lo else grid[k]
    chi2, c, A = solve(best)
    if c[-1] <= 0.0:
        return
    tc = math.exp(best)
    # covariance of (coefficients, sigma^2, log T_c): the Jacobian with d/dlogT_c of the GM column
    h = 1e-4
    dcol = (gm_avar(tau, 1.0, tc * math.exp(h)) - gm_avar(tau, 1.0, tc * math.exp(-h))) / (2 * h)
    J = np.column_stack([A, c[-1] * dcol])
    cov = _cov(J, L)
    fit.gm_terms = {n: _term(n, ci, cov[j, j]) for j, (n, ci) in enumerate(zip(names, c[:-1]))}
    fit.gm_sigma = _term("GM sigma", c[-1], cov[-2, -2] * GM_INTERVAL_INFLATION ** 2)
    s = math.sqrt(max(cov[-1, -1], 0.0)) * GM_INTERVAL_INFLATION
    ex = lambda z: math.exp(min(z * s, 700.0))  # noqa: E731  (an undetermined tau_c: intervals 0..inf)
    fit.gm_tau = Term("GM tau_c", tc, tc / ex(_Z68), tc * ex(_Z68), tc / ex(_Z95), tc * ex(_Z95))
    fit.gm_chi2 = chi2
    fit.gm_dof = max(1, len(y) - int((c > 0).sum()) - 1)


# ---------------------------------------------------------------- a dataset
#: display unit (label, SI factor) of each term, per sensor
DISPLAY = {
    "gyro": {"Q": ("arcsec", units.ARCSEC), "N": ("deg/sqrt(h)", units.DEG_PER_SQRT_H), "B": ("deg/h", units.DEG_PER_H),
             "K": ("deg/h/sqrt(h)", units.DEG_PER_H_PER_SQRT_H), "R": ("deg/h/h", units.DEG_PER_H_PER_H),
             "GM sigma": ("deg/h", units.DEG_PER_H), "GM tau_c": ("s", units.SECOND), "adev": ("deg/h", units.DEG_PER_H)},
    "accel": {"Q": ("m/s", 1.0), "N": ("m/s/sqrt(h)", units.M_PER_S_PER_SQRT_H), "B": ("ug", units.UG),
              "K": ("ug/sqrt(h)", units.UG_PER_SQRT_H), "R": ("ug/h", units.UG_PER_H),
              "GM sigma": ("ug", units.UG), "GM tau_c": ("s", units.SECOND), "adev": ("ug", units.UG)},
}


@dataclass
class AxisAnalysis:
    sensor: str          # "gyro" or "accel"
    axis: str            # "x", "y", "z" of the IMU frame s
    curve: AllanCurve
    fit: NoiseFit

    def to_dict(self) -> dict:
        disp = DISPLAY[self.sensor]
        lab, f = disp["adev"]
        lo, hi = self.curve.interval()
        d = {"sensor": self.sensor, "axis": self.axis,
             "curve": {"tau_s": self.curve.taus.tolist(), f"adev_{lab}": (self.curve.adev / f).tolist(),
                       f"ci68_lo_{lab}": (lo / f).tolist(), f"ci68_hi_{lab}": (hi / f).tolist(),
                       "edf": self.curve.edf.tolist(), "clusters": self.curve.clusters.tolist(),
                       "alpha": self.curve.alpha.tolist()},
             "ieee952": {n: {"unit": disp[n][0], **t.to_dict(disp[n][1])} for n, t in self.fit.terms.items()},
             "chi2": self.fit.chi2, "dof": self.fit.dof}
        if self.fit.gm_sigma is not None:
            d["gauss_markov"] = {
                "sigma": {"unit": disp["GM sigma"][0], **self.fit.gm_sigma.to_dict(disp["GM sigma"][1])},
                "tau_c": {"unit": "s", **self.fit.gm_tau.to_dict()},
                **{n: {"unit": disp[n][0], **t.to_dict(disp[n][1])} for n, t in self.fit.gm_terms.items()},
                "chi2": self.fit.gm_chi2, "dof": self.fit.gm_dof}
        return d


@dataclass
class AllanResult:
    axes: list[AxisAnalysis]
    rate_hz: float
    n_segments: int
    seconds_used: float
    mode: str
    source: str = ""
    skipped: list = field(default_factory=list)     # "sensor axis" without any noise (constant increments)

    def axis(self, sensor: str, axis: str) -> AxisAnalysis:
        return next(a for a in self.axes if a.sensor == sensor and a.axis == axis)

    def to_json(self) -> str:
        return json.dumps({"format": "rins-cal allan", "version": 1, "source": self.source, "rate_hz": self.rate_hz,
                           "mode": self.mode, "segments": self.n_segments, "seconds_used": self.seconds_used,
                           "skipped_noise_free": self.skipped,
                           "model": "IEEE Std 952: sigma^2 = 3Q^2/tau^2 + N^2/tau + (2 ln2/pi) B^2 + K^2 tau/3"
                                    " [+ R^2 tau^2/2]; Gauss-Markov reading with B replaced by (sigma, tau_c)",
                           "axes": [a.to_dict() for a in self.axes]}, indent=1) + "\n"

    def format_table(self) -> str:
        seg = "whole record" if self.mode == "whole" else f"{self.n_segments} stops"
        lines = [f"Allan analysis: {self.source or 'data'}, {self.rate_hz:g} Hz, {seg}, "
                 f"{self.seconds_used / 3600:.3g} h analysed",
                 "overlapping ADEV at octave cluster times; IEEE 952 weighted least-squares fit; "
                 "value [68 % interval]; '<' = 95 % upper limit", ""]
        for sensor in ("gyro", "accel"):
            rows = [a for a in self.axes if a.sensor == sensor]
            if not rows:
                continue
            disp = DISPLAY[sensor]
            names = rows[0].fit.names
            head = f"{sensor:<8}" + "".join(f"{n + ' ' + disp[n][0]:>32}" for n in names) + f"{'chi2/dof':>10}" + \
                f"  |{'GM sigma ' + disp['GM sigma'][0]:>28}{'GM tau_c s':>26}{'chi2/dof':>10}"
            lines += [head, "-" * len(head)]
            for a in rows:
                cells = "".join(_cell(a.fit.terms[n], disp[n][1], 32) for n in names)
                if a.fit.gm_sigma is not None and not a.fit.gm_sigma.upper_limit:
                    gm = _cell(a.fit.gm_sigma, disp["GM sigma"][1], 28) + _cell(a.fit.gm_tau, 1.0, 26) + \
                        f"{a.fit.gm_chi2 / a.fit.gm_dof:>10.2f}"
                else:
                    gm = f"{'not seen':>28}{'-':>26}{'-':>10}"
                lines.append(f"  {a.axis:<6}" + cells + f"{a.fit.chi2 / a.fit.dof:>10.2f}  |" + gm)
            bad = [a.axis for a in rows if a.fit.chi2 / a.fit.dof > 3.0]
            if bad:
                lines.append(f"  warning: chi2/dof > 3 on {', '.join(bad)}: the IEEE 952 model does not describe "
                             "these data (a Gauss-Markov bias, quantisation without dither, a transient?)")
            lines.append("")
        if self.skipped:
            lines.append(f"no noise at all (constant increments), not analysed: {', '.join(self.skipped)}")
        return "\n".join(lines) + "\n"


def _cell(t: Term, factor: float, width: int) -> str:
    if t.upper_limit:
        s = f"< {t.hi95 / factor:.3g}"
    else:
        s = f"{t.value / factor:.3g} [{t.lo68 / factor:.3g}, {t.hi68 / factor:.3g}]"
    return f" {s:>{width - 1}}"


def analyse(data, *, mode: str = "auto", terms: Sequence[str] = ("Q", "N", "B", "K"),
            progress: Callable[[float, float], None] | None = None, source: str = "") -> AllanResult:
    """Allan analysis of an :class:`rins_cal.simulate.ImuData`, gyro and accelerometer, per
    axis. ``mode``: "stops" (each stop alone, pooled), "whole" (one segment: a static unit),
    "auto" (stops when the record has turns, label -1, else whole)."""
    if mode not in ("auto", "stops", "whole"):
        raise InputError(f"mode {mode!r} is not auto, stops or whole", key="--mode")
    label = np.asarray(data.label)
    if mode == "auto":
        mode = "stops" if (label < 0).any() else "whole"
    if mode == "whole":
        segs = stop_segments(np.zeros(data.n, dtype=int), getattr(data, "t_stamp", None), data.rate_hz)
    else:
        segs = stop_segments(label, getattr(data, "t_stamp", None), data.rate_hz)
    if not segs:
        raise InputError("no stop of at least 8 samples in the record", source=source or None, key="label",
                         fix="give a record with stops, or --mode whole for a static unit")
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):     # tiny matrices: BLAS threads only cost
        return _analyse(data, segs, mode, terms, progress, source)


def _analyse(data, segs, mode, terms, progress, source) -> AllanResult:
    axes, skipped = [], []
    jobs = [("gyro", data.dtheta), ("accel", data.dv)]
    total, done = 6, 0
    for sensor, inc in jobs:
        for k, ax in enumerate("xyz"):
            curve = allan_curve(inc[:, k], data.rate_hz, segs)
            if len(curve.taus) < 3:
                raise InputError(f"the stops are too short for an Allan analysis ({len(curve.taus)} cluster times)",
                                 source=source or None, fix="use longer stops or a static record (--mode whole)")
            if not np.any(curve.avar > 0):
                skipped.append(f"{sensor} {ax}")
                continue
            axes.append(AxisAnalysis(sensor, ax, curve, fit_ieee952(curve, terms)))
            done += 1
            if progress:
                progress(done, total)
    if not axes:
        raise InputError("the increments are constant on every segment: no noise to analyse", source=source or None,
                         fix="check the file (a simulation without noise?)")
    used = sum(b - a for a, b in segs) / data.rate_hz
    return AllanResult(axes, float(data.rate_hz), len(segs), used, mode, source, skipped)


# ---------------------------------------------------------------- the figure
_COLORS = {"x": "tab:blue", "y": "tab:orange", "z": "tab:green"}
_SLOPES = {"Q": "-1", "N": "-1/2", "B": "0", "K": "+1/2", "R": "+1"}
_STYLE = {"Q": ":", "N": "--", "B": "-.", "K": (0, (5, 1, 1, 1, 1, 1)), "R": (0, (1, 3))}


def plot_allan(result: AllanResult, path) -> list:
    """One log-log panel per sensor: the deviation of each axis with its 68 % interval,
    the fitted model, and each term's line labelled with its slope and value."""
    import matplotlib
    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from pathlib import Path

    from .outputs import atomic_write

    path = Path(path)
    sensors = [s for s in ("gyro", "accel") if any(a.sensor == s for a in result.axes)]
    fig = Figure(figsize=(7.0 * len(sensors), 5.6))
    FigureCanvasAgg(fig)
    for i, sensor in enumerate(sensors):
        axp = fig.add_subplot(1, len(sensors), i + 1)
        disp = DISPLAY[sensor]
        lab, f = disp["adev"]
        lows, highs = [], []
        for a in (r for r in result.axes if r.sensor == sensor):
            c = _COLORS[a.axis]
            lo, hi = a.curve.interval()
            axp.errorbar(a.curve.taus, a.curve.adev / f, yerr=[(a.curve.adev - lo) / f, (hi - a.curve.adev) / f],
                         fmt="o", ms=3.5, color=c, capsize=2, lw=0.9, label=f"{a.axis} data (68 %)")
            tt = np.geomspace(a.curve.taus[0], a.curve.taus[-1], 200)
            axp.plot(tt, np.sqrt(a.fit.model(tt)) / f, "-", color=c, lw=1.3,
                     label=f"{a.axis} fit, chi2/dof {a.fit.chi2 / a.fit.dof:.2f}")
            gm = a.fit.gm_model(tt)
            if gm is not None and not a.fit.gm_sigma.upper_limit:
                axp.plot(tt, np.sqrt(gm) / f, "--", color=c, lw=1.1,
                         label=f"{a.axis} Gauss-Markov reading: sigma {a.fit.gm_sigma.value / disp['GM sigma'][1]:.3g} "
                               f"{disp['GM sigma'][0]}, tau_c {a.fit.gm_tau.value:.3g} s, "
                               f"chi2/dof {a.fit.gm_chi2 / a.fit.gm_dof:.2f}")
            if a.axis == "x":
                for n, v in a.fit.contributions(tt).items():
                    t = a.fit.terms[n]
                    if t.upper_limit or not np.any(v > 0):
                        continue
                    axp.plot(tt, np.sqrt(v) / f, linestyle=_STYLE[n], color="0.35", lw=1.0,
                             label=f"x: {n} (slope {_SLOPES[n]}) = {t.value / disp[n][1]:.3g} {disp[n][0]}")
            lows.append(np.min(lo[lo > 0]) / f if np.any(lo > 0) else np.min(a.curve.adev) / f)
            highs.append(np.max(hi) / f)
        axp.set_ylim(min(lows) / 2.0, max(highs) * 2.0)
        axp.set_xscale("log")
        axp.set_yscale("log")
        axp.set_xlabel("cluster time tau, s")
        axp.set_ylabel(f"Allan deviation, {lab}")
        axp.set_title(f"{'Gyroscope' if sensor == 'gyro' else 'Accelerometer'} ({result.mode}, "
                      f"{result.seconds_used / 3600:.3g} h); grey: the x axis' IEEE 952 terms", fontsize=9.5)
        axp.grid(True, which="both", lw=0.3, alpha=0.6)
        axp.legend(fontsize=7, loc="best", ncol=1, framealpha=0.85)
    fig.tight_layout()
    ext = path.suffix.lstrip(".").lower() or "png"
    meta = {"Date": None} if ext == "svg" else ({"Software": None} if ext == "png" else {})
    with matplotlib.rc_context({"svg.hashsalt": "rins-cal"}):
        atomic_write(path, lambda fh: fig.savefig(fh, format=ext, dpi=110, metadata=meta))
    return [path]

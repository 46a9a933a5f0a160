"""The one adapter to ``filterpy``: a linear Kalman filter in scaled units.

This is the only module of the project that imports filterpy; the rest speaks in SI
arrays. ``filterpy.kalman.KalmanFilter`` keeps the textbook names (x, P, F, Q, H, R,
K, y, S) and its ``update`` is the Joseph form

    P+ = (I - K H) P- (I - K H)^T + K R K^T,

chosen here because it stays symmetric positive semi-definite for any gain, also when
round-off makes K slightly sub-optimal: the alignment's states span fifteen orders of
magnitude in SI (a 1e-9 rad/s drift beside a 1e-2 rad heading) and the short form
(I - K H) P loses symmetry and definiteness over a day of updates. Two more guards:
the states are scaled by their prior sigmas (so P is about the identity at the start),
and P is symmetrised after every step. The innovation covariance is inverted through
its Cholesky factor, and the standardised innovation L^-1 y (L L^T = S) is returned for
diagnostics: over a consistent run its elements are N(0, 1).
"""
from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from dataclasses import dataclass

import numpy as np

from rins_cal.jit import numba


def _import_kalman_filter():
    """``filterpy.kalman.KalmanFilter``, imported without the rest of filterpy.

    ``import filterpy`` imports every subpackage (``discrete_bayes`` pulls in
    ``scipy.ndimage``) and ``filterpy.kalman`` imports ``filterpy.stats``, which imports
    ``scipy.stats`` at module level for log-likelihoods: together about two seconds of
    CPU at every ``rins-cal align`` call, more than the filter loop of an hour's
    alignment. So, when filterpy is not loaded yet, its package module is created from
    its spec without running its ``__init__`` (subpackages still import on demand), and
    while ``filterpy.kalman`` loads, ``filterpy.stats`` is a stand-in whose ``logpdf``
    imports the real module on first use; the stand-in is removed afterwards, so an
    explicit ``import filterpy.stats`` gets the real module."""
    if "filterpy" in sys.modules:
        from filterpy.kalman import KalmanFilter as kf_class
        return kf_class
    spec = importlib.util.find_spec("filterpy")
    pkg = importlib.util.module_from_spec(spec)
    sys.modules["filterpy"] = pkg
    stub = types.ModuleType("filterpy.stats")

    def logpdf(*args, **kwargs):
        return importlib.import_module("filterpy.stats").logpdf(*args, **kwargs)

    stub.logpdf = logpdf
    sys.modules["filterpy.stats"] = stub
    try:
        from filterpy.kalman import KalmanFilter as kf_class
    finally:
        if sys.modules.get("filterpy.stats") is stub:
            del sys.modules["filterpy.stats"]
        if getattr(pkg, "stats", None) is stub:
            delattr(pkg, "stats")
    return kf_class


KalmanFilter = _import_kalman_filter()


@numba.njit(cache=True)
def _chol_inverse(s):
    """(S^-1, L^-1, ok) through the Cholesky factor L of S (LAPACK); ok False if S is not PD."""
    n = s.shape[0]
    for i in range(n):
        if not s[i, i] > 0.0:
            return np.zeros_like(s), np.zeros_like(s), False
    li = np.linalg.inv(np.linalg.cholesky(s))
    return li.T @ li, li, True


@numba.njit(cache=True)
def _min_eigenvalue(p):
    return np.linalg.eigvalsh(p)[0]


@numba.njit(cache=True)
def _cholesky_ok(p):
    """True if the Cholesky factorisation of ``p`` succeeds (p positive definite): a
    tenth of the cost of the eigenvalues of a 30 x 30 matrix."""
    n = p.shape[0]
    a = p.copy()
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            t = a[i, j]
            for k in range(j):
                t -= a[i, k] * a[j, k]
            a[i, j] = t / d
    return True


@numba.njit(cache=True)
def _scale_transition(phi, qd, inv_d, d, dd, f_out, q_out):
    """F = Phi / d_i * d_j and Q = Qd / (d_i d_j) into ``f_out``, ``q_out``: the transition
    and the process noise in scaled units (the same arithmetic as numpy's
    ``phi * inv_d[:, None] * d[None, :]`` and ``qd / dd``, element by element)."""
    n = phi.shape[0]
    for i in range(n):
        for j in range(n):
            f_out[i, j] = phi[i, j] * inv_d[i] * d[j]
            q_out[i, j] = qd[i, j] / dd[i, j]


@numba.njit(cache=True)
def _symmetrise(p):
    """P <- (P + P^T) / 2 in place (each pair summed once: the same value on both sides)."""
    n = p.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (p[i, j] + p[j, i])
            p[i, j] = s
            p[j, i] = s


@numba.njit(cache=True)
def inverse_plus_identity(m):
    """(I + M)^-1 of a 3x3 M (the compensation of an estimated scale factor and misalignment),
    C-ordered like the identity it replaces (LAPACK's result is Fortran-ordered: the
    strapdown kernel would otherwise be loaded a second time for that layout)."""
    return np.ascontiguousarray(np.linalg.inv(np.eye(3) + m))


@numba.njit(cache=True)
def feed_back_triad(m, x, cols, ii, jj, m_inv):
    """The feedback of a triad's estimated scale factors and misalignments, in place:
    ``M[ii[k], jj[k]] += x[cols[k]]`` (each entry once) and ``m_inv <- (I + M)^-1``."""
    for k in range(len(cols)):
        m[ii[k], jj[k]] += x[cols[k]]
    m_inv[:, :] = inverse_plus_identity(m)


__all__ = ["KalmanCore", "Innovation", "inverse_plus_identity", "feed_back_triad"]


@dataclass
class Innovation:
    """Innovation y, its covariance S (SI) and the standardised innovation L^-1 y."""

    y: np.ndarray
    S: np.ndarray
    std: np.ndarray


class KalmanCore:
    """A filterpy ``KalmanFilter`` on the state scaled by ``scale`` (SI per unit).

    ``x`` and ``P`` come out in SI. ``predict(Phi, Qd)`` and ``update(z, H, R)`` take SI
    matrices; ``reset()`` zeroes the state after its estimate was fed back (error-state
    filter)."""

    def __init__(self, p0: np.ndarray, scale: np.ndarray, dim_z: int):
        self._d = np.asarray(scale, dtype=float)
        self._dd = np.outer(self._d, self._d)
        self._id = 1.0 / self._d
        self._h_cache = (None, None, None)
        n = len(self._d)
        self._kf = KalmanFilter(dim_x=n, dim_z=dim_z)
        self._kf.inv = self._chol_inv
        self._l_inv = None
        self._kf.x = np.zeros((n, 1))
        self._kf.P = np.asarray(p0, dtype=float) / np.outer(self._d, self._d)
        self._dd_diag = np.diag(self._dd).copy()
        self._f = np.empty((n, n))          # the scaled transition and process noise (reused)
        self._q = np.empty((n, n))

    def _chol_inv(self, s: np.ndarray) -> np.ndarray:
        """S^-1 = L^-T L^-1 through the Cholesky factor L of S (LinAlgError if S is not PD);
        L^-1 is kept for the standardised innovation."""
        try:
            s_inv, li, ok = _chol_inverse(np.ascontiguousarray(s))
        except Exception:          # numba's cholesky raises on a matrix that is not PD
            ok = False
        if not ok:
            raise np.linalg.LinAlgError("the innovation covariance S is not positive definite")
        self._l_inv = li
        return s_inv

    @property
    def x(self) -> np.ndarray:
        return self._kf.x[:, 0] * self._d

    @property
    def P(self) -> np.ndarray:
        return self._kf.P * self._dd

    @property
    def P_scaled(self) -> np.ndarray:
        return self._kf.P

    def sigma(self, n: int | None = None) -> np.ndarray:
        """1-sigma (SI) of the first ``n`` states (all by default): the root of the diagonal
        of :attr:`P` without forming the whole matrix."""
        return np.sqrt(np.diag(self._kf.P)[:n] * self._dd_diag[:n])

    def predict(self, phi: np.ndarray, qd: np.ndarray) -> None:
        _scale_transition(np.ascontiguousarray(phi, dtype=float), np.ascontiguousarray(qd, dtype=float), self._id,
                          self._d, self._dd, self._f, self._q)
        self._kf.predict(F=self._f, Q=self._q)
        _symmetrise(self._kf.P)

    def update(self, z: np.ndarray, h: np.ndarray, r: np.ndarray, zscale: float = 1.0) -> Innovation:
        """Measurement ``z = H x + v``, ``v ~ N(0, R)``; ``zscale`` conditions z (SI per unit)."""
        z_s = np.asarray(z, dtype=float).reshape(-1, 1) / zscale
        h0, r0, cached = self._h_cache
        if h0 is h and r0 is r and cached[2] == zscale:
            h_s, r_s = cached[0], cached[1]
        else:
            h_s, r_s = h * self._d[None, :] / zscale, r / zscale ** 2
            self._h_cache = (h, r, (h_s, r_s, zscale))
        self._kf.update(z_s, R=r_s, H=h_s)
        _symmetrise(self._kf.P)
        y = self._kf.y[:, 0]
        s = self._kf.S
        std = self._l_inv @ y
        return Innovation(y * zscale, s * zscale ** 2, std)

    def reset(self, n: int | None = None) -> None:
        """Zero the first ``n`` states (all by default): those fed back."""
        self._kf.x[:n] = 0.0

    def positive_definite(self) -> bool:
        """Whether the scaled covariance is positive definite (its Cholesky factor exists)."""
        return bool(_cholesky_ok(self._kf.P))

    def min_eigenvalue(self) -> float:
        """Smallest eigenvalue of the scaled covariance (positive when P is PD)."""
        return float(_min_eigenvalue(np.ascontiguousarray(self._kf.P)))

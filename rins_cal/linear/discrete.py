"""Exact discretisation of the error model over one piece (matrix exponentials, Van Loan).

For a piece of length h with forcing ``u(s) = E5 Bmat w(s)``, ``w(s) = e^{S s} w(0)`` the
forcing basis of :mod:`.model` and ``E5`` the embedding of the five forced states (phi,
dv_E, dv_N) into the seven, put ``Y(s) = Bmat e^{S s}`` (5 x 8) into the state: with
``zeta = [x; vec Y]`` (7 + 40) the system is autonomous and linear,

    zeta' = A zeta,   A = [[F, w0^T (x) E5], [0, S^T (x) I5]],

whatever ``Bmat`` is, so ``e^{A h}`` gives ``Phi = e^{F h}`` and ``Psi`` (7 x 40) with
``x(h) = Phi x(0) + Psi vec(Bmat)`` exactly, and the Van Loan integral
``W = Int_0^h e^{A^T s} C^T C e^{A s} ds`` gives the exact integral of the squared output
``Int |C x(s)|^2 ds = zeta(0)^T W zeta(0)`` over the piece.

White noise (density Q, constant in n): with ``y = [vec P; 1; J]``,
``vec P' = (I (x) F + F (x) I) vec P + vec Q`` and ``J' = tr(C P C^T)``, one exponential of
a 51 x 51 matrix gives ``P(h) = Phi P Phi^T + Qd`` and the exact increment of the
mean-square integral ``tr(Wxx P(0)) + c0``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model import BASIS0, N_FORCED, N_INPUT, N_STATE, generator

__all__ = ["PieceDynamics", "piece_dynamics", "NoiseStep", "noise_step", "output_gramian"]

_NZ = N_INPUT                 # 40 input states


_EXPM: list = []       # [scipy.linalg.expm, a threadpoolctl controller of the BLAS libraries]


def _expm(a: np.ndarray) -> np.ndarray:
    """scipy.linalg.expm, imported at the first exponential (scipy.linalg costs about 0.3 s
    of a fresh command that reads its engine from the store), on one BLAS thread always.
    scipy brings its own OpenBLAS: imported after a caller limited BLAS to one thread (the
    budget does, for its tasks) it would run with all cores' threads, whose other order of
    summation changed the process models' steps at 1e-8, so the numbers depended on
    whether scipy had been imported before (``tests/test_budget_store.py``)."""
    if not _EXPM:
        from scipy.linalg import expm
        from threadpoolctl import ThreadpoolController
        _EXPM[:] = [expm, ThreadpoolController()]
    expm, ctl = _EXPM
    with ctl.limit(limits=1, user_api="blas"):
        return expm(a)


@dataclass
class PieceDynamics:
    """Exact transition of one (rate, length) piece; arrays in the scaled state."""

    phi: np.ndarray      # (7, 7)
    psi: np.ndarray      # (7, 40): x(h) += psi @ vec(Bmat), vec index 5 k + a
    wxx: np.ndarray      # (7, 7)   Gramian blocks of zeta = [x; vec Bmat]
    wxg: np.ndarray      # (7, 40)
    wgg: np.ndarray      # (40, 40)
    rho: float           # e^{-h / T_th}


def augmented_matrix(f: np.ndarray, rate: float, lam: float) -> np.ndarray:
    s = generator(rate, lam)
    a = np.zeros((N_STATE + _NZ, N_STATE + _NZ))
    a[:N_STATE, :N_STATE] = f
    a[:N_STATE, N_STATE:] = np.kron(BASIS0[None, :], np.eye(N_STATE)[:, :N_FORCED])
    a[N_STATE:, N_STATE:] = np.kron(s.T, np.eye(N_FORCED))
    return a


def piece_dynamics(f: np.ndarray, c: np.ndarray, rate: float, h: float, lam: float) -> PieceDynamics:
    """Transition and output Gramian of a piece of length ``h`` turning at ``rate``.

    The Van Loan block ``e^{-A^T h}`` grows like ``e^{h / T_th}``; for a fast thermal lag
    the piece is halved until ``h / T_th <= 1`` and the Gramian doubled back,
    ``W(2h) = W(h) + e^{A^T h} W(h) e^{A h}`` (every term bounded, no cancellation)."""
    a = augmented_matrix(f, rate, lam)
    n = a.shape[0]
    halvings = int(math.ceil(math.log2(lam * h))) if lam * h > 1.0 else 0
    h0 = h / 2.0 ** halvings
    ct = np.zeros((c.shape[0], n))
    ct[:, :N_STATE] = c
    van = np.zeros((2 * n, 2 * n))
    van[:n, :n] = -a.T
    van[:n, n:] = ct.T @ ct
    van[n:, n:] = a
    e = _expm(van * h0)
    ea = e[n:, n:]
    w = ea.T @ e[:n, n:]
    for _ in range(halvings):
        w = w + ea.T @ w @ ea
        ea = ea @ ea
    w = 0.5 * (w + w.T)
    return PieceDynamics(ea[:N_STATE, :N_STATE].copy(), ea[:N_STATE, N_STATE:].copy(),
                         w[:N_STATE, :N_STATE].copy(), w[:N_STATE, N_STATE:].copy(),
                         w[N_STATE:, N_STATE:].copy(), float(np.exp(-lam * h)))


def output_gramian(f: np.ndarray, c: np.ndarray, h: float) -> np.ndarray:
    """Int_0^h e^{F^T s} C^T C e^{F s} ds (7 x 7)."""
    n = f.shape[0]
    van = np.zeros((2 * n, 2 * n))
    van[:n, :n] = -f.T
    van[:n, n:] = c.T @ c
    van[n:, n:] = f
    e = _expm(van * h)
    w = e[n:, n:].T @ e[:n, n:]
    return 0.5 * (w + w.T)


@dataclass
class NoiseStep:
    """Exact white-noise step of length h: P+ = phi P phi^T + qd, and the increment of
    Int tr(C P C^T) ds over the step: tr(wxx P) + c0."""

    phi: np.ndarray
    qd: np.ndarray
    wxx: np.ndarray
    c0: float
    sqrt_qd: np.ndarray      # L with L L^T = qd (eigen square root, PSD)


def noise_step(f: np.ndarray, q: np.ndarray, c: np.ndarray, h: float) -> NoiseStep:
    n = f.shape[0]
    nn = n * n
    big = np.zeros((nn + 2, nn + 2))
    eye = np.eye(n)
    # vec column-major: vec(F P + P F^T) = (I (x) F + F (x) I) vec P
    big[:nn, :nn] = np.kron(eye, f) + np.kron(f, eye)
    big[:nn, nn] = q.reshape(-1, order="F")
    big[nn + 1, :nn] = (c.T @ c).reshape(-1, order="F")
    e = _expm(big * h)
    qd = e[:nn, nn].reshape(n, n, order="F")
    qd = 0.5 * (qd + qd.T)
    wxx = e[nn + 1, :nn].reshape(n, n, order="F")
    wxx = 0.5 * (wxx + wxx.T)
    phi = _expm(f * h)
    val, vec = np.linalg.eigh(qd)
    sq = vec * np.sqrt(np.clip(val, 0.0, None))[None, :]
    return NoiseStep(phi, qd, wxx, float(e[nn + 1, nn]), sq)
